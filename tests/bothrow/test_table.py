"""Greedy decisions against a dense search, and decision tables, for every registered preset.

Each preset learns from one small projectile run (40 throws, refitted every 10), cached for the
module; its greedy actions (``best``, ``best_many`` and the decision table's) must reach, at every
one of 200 contexts, within ``GAP`` of the best success probability that a dense search of the
same model finds. A new preset is covered by registering it.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from botorch.generation.gen import gen_candidates_scipy

from bothrow.acquisition import EpsilonGreedyPolicy, ProbabilityOfSuccess
from bothrow.controller import Controller
from bothrow.presets import PRESETS
from bothrow.table import build_table, tabulated_acquisitions
from sims import ProjectileCell

GAP = 0.02
CONTEXTS = np.linspace(-0.2, 0.2, 200)
_RUNS: dict[str, Controller] = {}


def _run(preset: str) -> Controller:
    """A controller of ``preset`` after 40 throws on the projectile world (cached)."""
    if preset not in _RUNS:
        ctrl = Controller.preset(preset, seed=0, refit_every=10)
        cell = ProjectileCell(seed=0, space=ctrl.space)
        for _ in range(40):
            s = cell.next_object()
            a = ctrl.act(s)
            ctrl.observe(s, a, cell.throw(s, a))
        assert ctrl.model.is_fitted
        _RUNS[preset] = ctrl
    return _RUNS[preset]


def _dense_best(ctrl: Controller, S: np.ndarray, points: int = 1000, polish: int = 8) -> np.ndarray:
    """Best mean ``P(success)`` at each context: a grid over the action box, then L-BFGS-B.

    The grid has about ``points`` actions; the ``polish`` best of each context's grid are refined
    with L-BFGS-B (to convergence), and the best value of grid and refinement is returned.
    """
    model = ctrl.model
    U = torch.as_tensor(ctrl.space.context.to_unit(S.reshape(-1, 1)), dtype=torch.float64)
    m, d_s = U.shape
    d_a = ctrl.space.action.dim
    g = max(2, int(points ** (1.0 / d_a)))
    axis = torch.linspace(0.0, 1.0, g, dtype=torch.float64)
    grid = torch.cartesian_prod(*[axis] * d_a).reshape(-1, d_a)
    k = grid.shape[0]
    X = torch.cat([U[:, None, :].expand(m, k, d_s), grid[None].expand(m, k, d_a)], dim=-1)
    with torch.no_grad():
        P = model.probability(X.reshape(-1, d_s + d_a)).reshape(m, k)
    top = P.topk(polish, dim=1).indices
    X0 = torch.cat([U[:, None, :].expand(m, polish, d_s), grid[top]], dim=-1).reshape(
        -1, 1, d_s + d_a
    )
    lower, upper = X0.clone(), X0.clone()
    lower[..., d_s:] = 0.0
    upper[..., d_s:] = 1.0
    _, values = gen_candidates_scipy(
        X0,
        ProbabilityOfSuccess(model),
        lower_bounds=lower,
        upper_bounds=upper,
        options={"maxiter": 2000},
        use_parallel_mode=False,
    )
    return torch.maximum(values.reshape(m, polish).max(dim=1).values, P.max(dim=1).values).numpy()


def _dense(preset: str) -> np.ndarray:
    ctrl = _run(preset)
    key = f"{preset}:dense"
    if key not in _DENSE:
        _DENSE[key] = _dense_best(ctrl, CONTEXTS)
    return _DENSE[key]


_DENSE: dict[str, np.ndarray] = {}


def _gaps(preset: str, A: np.ndarray, S: np.ndarray = CONTEXTS) -> np.ndarray:
    ctrl = _run(preset)
    assert A.shape == (S.size, ctrl.space.action.dim)
    assert all(ctrl.space.action.contains(a) for a in A)
    idx = np.searchsorted(CONTEXTS, S)
    return _dense(preset)[idx] - ctrl.success_probability(S, A)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_best_many_reaches_the_dense_search_at_every_context(preset):
    ctrl = _run(preset)
    gap = _gaps(preset, ctrl.best_many(CONTEXTS, rng=np.random.default_rng(1)))
    assert gap.max() <= GAP, f"worst context s={CONTEXTS[gap.argmax()]:.3f}: gap {gap.max():.3f}"


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_best_reaches_the_dense_search_one_context_at_a_time(preset):
    ctrl = _run(preset)
    S = CONTEXTS[::8]
    rng = np.random.default_rng(2)
    gap = _gaps(preset, np.stack([ctrl.best(s, rng=rng) for s in S]), S)
    assert gap.max() <= GAP, f"worst context s={S[gap.argmax()]:.3f}: gap {gap.max():.3f}"


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_decision_table_builds_and_decides_like_direct_optimisation(preset):
    ctrl = _run(preset)
    acqs = tabulated_acquisitions(ctrl)
    table = build_table(ctrl.model, acqs, 1, ctrl.space.action.dim, np.random.default_rng(3))
    assert table is not None and table.model is ctrl.model
    assert set(table.entries) == {id(a) for a in acqs}
    for entry in table.entries.values():
        assert entry.coverage > 0.5 and entry.max_error <= table.tolerance
    ctrl.attach_table(table)
    try:
        rng = np.random.default_rng(4)
        best = np.stack([ctrl.best(s, rng=rng) for s in CONTEXTS])
        acted = np.stack([ctrl.act(s, rng=rng) for s in CONTEXTS[::8]])
    finally:
        ctrl.attach_table(None)
    gap = _gaps(preset, best)
    assert gap.max() <= GAP, f"worst context s={CONTEXTS[gap.argmax()]:.3f}: gap {gap.max():.3f}"
    assert all(ctrl.space.action.contains(a) for a in acted)
    # The exploratory choice from the table is worth, by the acquisition's own measure, what a
    # direct optimisation at the same contexts finds (within the table's tolerance).
    acq = (
        ctrl.acquisition.inner
        if isinstance(ctrl.acquisition, EpsilonGreedyPolicy)
        else ctrl.acquisition
    )
    if id(acq) in table.entries:
        S = CONTEXTS[::8]
        U = torch.as_tensor(ctrl.space.context.to_unit(S[:, None]), dtype=torch.float64)
        rng = np.random.default_rng(5)
        A_tab = np.stack([table.choose(acq, u.numpy(), rng) for u in U])
        A_dir = acq.choose_many(ctrl.model, U, ctrl.space.action.dim, rng).numpy()
        fn = acq.function(ctrl.model, U, np.random.default_rng(6))
        with torch.no_grad():
            v_tab, v_dir = (
                fn(torch.cat([U, torch.as_tensor(A)], 1)[:, None, :]).numpy()
                for A in (A_tab, A_dir)
            )
        assert (v_dir - v_tab).max() <= 2 * table.tolerance + 1e-3

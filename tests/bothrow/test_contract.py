"""The contract every controller preset keeps, run for every registered preset.

In the style of gpytorch's abstract test cases: :class:`ControllerContract` holds the checks and
a ``create_controller`` hook; :class:`TestEveryPreset` runs them once for each entry of
:data:`bothrow.presets.PRESETS`, so registering a preset puts it under the contract. Another
suite (a third party's preset, a preset with options) subclasses :class:`ControllerContract`
and gives its own ``spec`` fixture.

The checks: a preset builds and decides before its first fit; after a fit, ``act``, ``best``,
``act_many`` and ``best_many`` give actions of the right shape inside the bounds and refuse bad
contexts; probabilities and bands are probabilities; a decision table builds for the preset's
model and decides inside the bounds; the uncertainty maps compute and save; the same seed gives
the same throws; a failed refit keeps the last model and a successful one leaves the old model
as it was. Each preset is fitted once, on 16 random throws (the model is small; the point is
the contract, not the quality, which tests/bothrow/test_table.py measures).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bothrow import Controller, maps
from bothrow.acquisition.base import Policy
from bothrow.errors import FitWarning, InvalidInput
from bothrow.models.base import SuccessModel
from bothrow.presets import PRESETS, parse_spec
from bothrow.table import build_table, tabulated_acquisitions
from sims import ProjectileCell

CONTEXTS = np.array([-0.2, 0.03, 0.2])
_FITTED: dict[str, tuple[Controller, ProjectileCell]] = {}


def _observe_random(ctrl: Controller, cell: ProjectileCell, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    S = cell.space.context.sample(rng, n)[:, 0]
    A = cell.space.action.sample(rng, n)
    for s, a, r in zip(S, A, cell.simulate(S, A, rng), strict=True):
        ctrl.observe(s, a, int(r))


def _loop(ctrl: Controller, seed: int, n: int) -> np.ndarray:
    cell = ProjectileCell(seed=seed)
    out = []
    for _ in range(n):
        s = cell.next_object()
        a = ctrl.act(s)
        ctrl.observe(s, a, cell.throw(s, a))
        out.append(a)
    return np.stack(out)


class ControllerContract:
    """The checks; a subclass provides the ``spec`` fixture (a preset spec)."""

    def create_controller(self, spec: str, seed: int = 0) -> Controller:
        """A fresh controller of ``spec`` that refits only when told."""
        return Controller.preset(spec, seed=seed, refit_every=0)

    @pytest.fixture
    def fitted(self, spec: str) -> tuple[Controller, ProjectileCell]:
        """A controller of ``spec`` fitted on 16 random throws (built once per spec)."""
        if spec not in _FITTED:
            ctrl, cell = self.create_controller(spec), ProjectileCell(seed=0)
            _observe_random(ctrl, cell, 16, seed=0)
            assert ctrl.refit(), f"{spec} did not fit 16 throws"
            _FITTED[spec] = (ctrl, cell)
        return _FITTED[spec]

    def test_builds_and_decides_before_its_first_fit(self, spec):
        ctrl = self.create_controller(spec)
        assert ctrl.name == parse_spec(spec)[0]
        assert isinstance(ctrl.model, SuccessModel)
        assert isinstance(ctrl.acquisition, Policy) and isinstance(ctrl.greedy, Policy)
        assert ctrl.greedy.deterministic, "best() must not depend on chance beyond its starts"
        box = ctrl.space.action
        assert box.contains(ctrl.act(0.0)) and box.contains(ctrl.best(0.1))
        assert ctrl.act_many(CONTEXTS).shape == (3, box.dim)
        if not ctrl.model.is_fitted:  # (a model with a prior of its own is usable at once)
            with pytest.raises(InvalidInput, match="no fitted model"):
                ctrl.success_probability(0.0, box.sample(np.random.default_rng(0)))

    def test_every_decision_is_an_action_inside_the_bounds(self, fitted):
        ctrl, _ = fitted
        box = ctrl.space.action
        rng = np.random.default_rng(1)
        for s in CONTEXTS:
            for a in (ctrl.act(s, rng=rng), ctrl.best(s, rng=rng)):
                assert a.shape == (box.dim,) and a.dtype == np.float64 and box.contains(a)
        for A in (ctrl.act_many(CONTEXTS, rng=rng), ctrl.best_many(CONTEXTS, rng=rng)):
            assert A.shape == (CONTEXTS.size, box.dim)
            assert all(box.contains(a) for a in A)

    def test_best_many_is_reproducible_from_its_generator(self, fitted):
        ctrl, _ = fitted
        a = ctrl.best_many(CONTEXTS, rng=np.random.default_rng(2))
        b = ctrl.best_many(CONTEXTS, rng=np.random.default_rng(2))
        np.testing.assert_array_equal(a, b)

    @pytest.mark.parametrize(
        "context", [0.25, -0.21, math.nan, [0.0, 0.1]], ids=["above", "below", "nan", "shape"]
    )
    def test_refuses_a_context_outside_its_box(self, fitted, context):
        ctrl, _ = fitted
        for decide in (ctrl.act, ctrl.best):
            with pytest.raises(InvalidInput):
                decide(context)
        with pytest.raises(InvalidInput):
            ctrl.best_many([0.0, context] if np.ndim(context) == 0 else [context])

    def test_probabilities_and_bands_are_probabilities(self, fitted):
        ctrl, _ = fitted
        A = ctrl.best_many(CONTEXTS, rng=np.random.default_rng(3))
        p = ctrl.success_probability(CONTEXTS, A)
        assert p.shape == (CONTEXTS.size,) and np.all((p >= 0.0) & (p <= 1.0))
        if ctrl.model.has_uncertainty:
            lo, hi = ctrl.success_interval(CONTEXTS, A, level=0.9)
            assert np.all((lo >= 0.0) & (lo <= hi) & (hi <= 1.0))
        else:
            with pytest.raises(NotImplementedError):
                ctrl.success_interval(CONTEXTS, A)

    def test_a_decision_table_builds_and_decides_inside_the_bounds(self, fitted):
        ctrl, _ = fitted
        acqs = tabulated_acquisitions(ctrl)
        rng = np.random.default_rng(4)
        table = build_table(ctrl.model, acqs, 1, ctrl.space.action.dim, rng, size=5, refine=1)
        assert table is not None and set(table.entries) == {id(a) for a in acqs}
        ctrl.attach_table(table)
        try:
            rng = np.random.default_rng(5)
            for s in CONTEXTS:
                assert ctrl.space.action.contains(ctrl.best(s, rng=rng))
                assert ctrl.space.action.contains(ctrl.act(s, rng=rng))
        finally:
            ctrl.attach_table(None)

    def test_maps_compute_and_save(self, fitted, tmp_path):
        ctrl, cell = fitted
        m = maps.uncertainty_map(
            ctrl, n_contexts=5, n_action=3, n_heat_contexts=2, truth=cell.success_probability
        )
        assert m.controller == ctrl.name and m.has_uncertainty == ctrl.model.has_uncertainty
        assert m.probability.shape == (5,) and np.all((m.probability >= 0) & (m.probability <= 1))
        assert (m.lower is not None) == ctrl.model.has_uncertainty
        assert np.isfinite(m.calibration()["best_action"]["mae"])
        d = maps.distance_map(ctrl, cell.config.bucket_near, base=m)
        paths = maps.save_map(m, tmp_path, distance=d)
        assert all(p.exists() for p in paths.values())

    @pytest.mark.slow
    def test_maps_draw(self, fitted, tmp_path):
        ctrl, cell = fitted
        m = maps.uncertainty_map(ctrl, n_contexts=5, n_action=3, n_heat_contexts=2)
        d = maps.distance_map(ctrl, cell.config.bucket_near, base=m)
        maps.plot_map(m, tmp_path / "map.png")
        maps.plot_heat(m, tmp_path / "heat.png")
        maps.plot_distance(d, tmp_path / "distance.png")
        assert all((tmp_path / f).stat().st_size > 0 for f in ("map.png", "heat.png"))

    def test_the_same_seed_gives_the_same_throws(self, spec):
        runs = []
        for _ in range(2):
            ctrl = self.create_controller(spec, seed=7)
            ctrl.refit_every = 4
            runs.append(_loop(ctrl, seed=1, n=6))
        np.testing.assert_array_equal(runs[0], runs[1])
        other = self.create_controller(spec, seed=8)
        assert not np.array_equal(_loop(other, seed=1, n=1)[0], runs[0][0])

    def test_a_failed_refit_keeps_the_last_model(self, fitted, monkeypatch):
        ctrl, cell = fitted
        good = ctrl.model
        X = torch.as_tensor(ctrl.space.joint_unit(CONTEXTS[:, None], ctrl.best_many(CONTEXTS)))
        before = good.probability(X).detach().clone()

        def broken(X, y, seed):
            raise torch.linalg.LinAlgError("the kernel matrix is not positive definite")

        monkeypatch.setattr(ctrl, "fit_model", broken)
        with pytest.warns(FitWarning, match="keeping the last good model"):
            assert not ctrl.refit()
        assert ctrl.model is good
        assert ctrl.space.action.contains(ctrl.best(0.0))
        torch.testing.assert_close(good.probability(X).detach(), before, rtol=0.0, atol=0.0)

    def test_a_refit_leaves_the_previous_model_as_it_was(self, spec):
        ctrl = self.create_controller(spec)
        cell = ProjectileCell(seed=0)
        _observe_random(ctrl, cell, 8, seed=2)
        assert ctrl.refit()
        old = ctrl.model
        X = torch.rand(6, ctrl.space.dim, generator=torch.Generator().manual_seed(0))
        X = X.to(torch.float64)
        before = old.probability(X).detach().clone()
        _observe_random(ctrl, cell, 8, seed=3)
        assert ctrl.refit() and ctrl.model is not old
        torch.testing.assert_close(old.probability(X).detach(), before, rtol=0.0, atol=0.0)


class TestEveryPreset(ControllerContract):
    """The contract for each registered preset, with its registered options."""

    @pytest.fixture(params=list(PRESETS))
    def spec(self, request: pytest.FixtureRequest) -> str:
        return str(request.param)

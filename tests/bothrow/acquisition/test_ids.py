from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import Tensor

from bothrow import Controller
from bothrow.acquisition import IDSPolicy, InformationRatio
from bothrow.errors import InvalidInput
from bothrow.models import GPClassifier
from bothrow.models.base import normal_cdf
from bothrow.objectives import Throughput

T64 = torch.float64


class TwoWorlds:
    """``K`` draws ``f_k = mu + sd z_k`` of the fixed posterior with chosen ``z`` (``d_a = 1``).

    ``mu = 2 - 20 (a - 0.5)^2`` at ``s = 0.5``, ``sd = 0.2 + a``: draw ``k`` peaks at
    ``a = 0.5 + z_k / 40``.
    """

    name = "two-worlds"
    dim = 2

    def __init__(self, z: list[float]) -> None:
        self.z = torch.tensor(z, dtype=T64)

    def latent(self, X: Tensor) -> tuple[Tensor, Tensor]:
        s, a = X[..., 0], X[..., 1]
        return 2.0 - 20.0 * (a - 0.3 - 0.4 * s) ** 2, 0.2 + a

    def sample_paths(self, generator, n, num_features=512):
        assert n == len(self.z)

        def paths(X: Tensor, which: Tensor | None = None) -> Tensor:
            mu, sd = self.latent(X)
            if which is None:
                return mu.unsqueeze(-1) + sd.unsqueeze(-1) * self.z
            return mu + sd * self.z[which]

        return paths


def test_information_ratio_by_hand():
    model = TwoWorlds([-1.0, 1.0])
    paths = model.sample_paths(None, 2)
    contexts = torch.tensor([[0.5]], dtype=T64)
    best = torch.tensor([[0.999, 0.9999]], dtype=T64)
    acqf = InformationRatio(model, paths, contexts, best, torch.zeros(1, 2, 1, dtype=T64))
    X = torch.tensor([[[0.5, 0.45]]], dtype=T64)
    # f = 2 - 20 * 0.05^2 = 1.95 -/+ 0.65 for the two draws.
    p = normal_cdf(torch.tensor([1.95 - 0.65, 1.95 + 0.65], dtype=T64))
    regret = float((best[0] - p).mean())
    spread = float(p.std(correction=0))
    assert float(acqf(X)) == pytest.approx(-regret / spread, rel=1e-6)


def test_agreeing_draws_throw_their_common_best():
    acq = IDSPolicy(draws=2, num_restarts=4, raw_samples=64)
    a = acq.choose(
        TwoWorlds([0.0, 0.0]), torch.tensor([0.5], dtype=T64), 1, np.random.default_rng(0)
    )
    assert float(a) == pytest.approx(0.5, abs=2e-3)


def test_disagreeing_draws_throw_between_their_bests_not_at_one():
    # The draws peak at 0.475 and 0.525; a throw between them risks least for what it tells.
    acq = IDSPolicy(draws=2, num_restarts=4, raw_samples=64)
    picks = [
        float(acq.choose(TwoWorlds([-1.0, 1.0]), torch.tensor([0.5]), 1, np.random.default_rng(i)))
        for i in range(3)
    ]
    # (It sits nearer the draw with more to lose: at 0.478 here.)
    assert all(0.476 < p < 0.524 for p in picks)


def test_ids_refuses_other_objectives_few_draws_and_models_without_draws(fixed_model):
    with pytest.raises(InvalidInput, match="draws=1"):
        IDSPolicy(draws=1)
    with pytest.raises(InvalidInput, match="throughput"):
        IDSPolicy().set_objective(Throughput())
    with pytest.raises(InvalidInput, match="draws posterior functions"):
        IDSPolicy().function(fixed_model, torch.zeros(1, 1), np.random.default_rng(0))


def _fitted_gp() -> GPClassifier:
    gen = torch.Generator().manual_seed(0)
    X = torch.rand(40, 3, dtype=T64, generator=gen)
    y = (X[:, 1] + 0.3 * X[:, 0] > 0.6).to(T64)
    return GPClassifier(3, max_inducing=32).fitted(X, y)


def test_batched_paths_agree_with_each_draw_and_with_one_path():
    from bothrow.models.physics import PhysicsGP
    from bothrow.space import paper_space

    X = torch.rand(30, 4, dtype=T64, generator=torch.Generator().manual_seed(1))
    for model, Xm in ((_fitted_gp(), X[:, :3]), (PhysicsGP(paper_space()), X)):
        paths = model.sample_paths(torch.Generator().manual_seed(5), 4, 64)
        every = paths(Xm)
        assert every.shape == (30, 4)
        which = torch.arange(30) % 4
        torch.testing.assert_close(paths(Xm, which), every[torch.arange(30), which])
        one = model.sample_path(torch.Generator().manual_seed(5), 64)(Xm)
        again = model.sample_paths(torch.Generator().manual_seed(5), 1, 64)(Xm)[:, 0]
        torch.testing.assert_close(one, again)
        assert not torch.allclose(every[:, 0], every[:, 1])


def test_ids_is_a_physics_preset_policy_and_throws_inside_the_box():
    ctrl = Controller.preset("gp-phys:policy=ids,draws=4", seed=0)
    assert isinstance(ctrl.acquisition, IDSPolicy)
    assert ctrl.acquisition.draws == 4 and ctrl.acquisition.maxiter == 0
    a1 = ctrl.act(0.05, rng=np.random.default_rng(3))
    a2 = ctrl.act(0.05, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a1, a2)
    assert ctrl.space.action.contains(a1)

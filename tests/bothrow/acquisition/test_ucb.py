from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bothrow.acquisition import LatentUCB, UCBPolicy, optimize_actions
from bothrow.errors import InvalidInput


def test_ucb_matches_hand_computed_values(fixed_model):
    X = torch.tensor([[[0.5, 0.5]], [[0.0, 0.1]]], dtype=torch.float64)
    values = LatentUCB(fixed_model, kappa=1.5)(X)
    # x1: mu = 2 - 20 * 0^2 = 2, sd = 0.7 -> 2 + 1.05; x2: mu = 2 - 20 * 0.04 = 1.2, sd = 0.3.
    assert values.tolist() == pytest.approx([3.05, 1.2 + 0.45], abs=1e-12)


@pytest.mark.parametrize("kappa", [0.0, 1.0, 2.0])
def test_ucb_choice_is_the_bound_maximiser_at_each_context(fixed_model, grid, kappa):
    acq = UCBPolicy(kappa=kappa)
    contexts = grid[:, 0, :1]
    chosen = acq.choose_many(fixed_model, contexts, 1, np.random.default_rng(0))
    assert chosen.shape == (5, 1)
    assert bool(((chosen >= 0) & (chosen <= 1)).all())
    mu, sd = fixed_model.latent(grid)
    best = grid[torch.arange(5), (mu + kappa * sd).argmax(dim=1), 1]
    assert chosen[:, 0].tolist() == pytest.approx(best.tolist(), abs=6e-3)
    # Analytic maximiser of 2 - 20 (a - c)^2 + kappa (0.2 + a): a = c + kappa / 40, clipped.
    c = 0.3 + 0.4 * contexts[:, 0]
    assert chosen[:, 0].tolist() == pytest.approx((c + kappa / 40).clamp(0, 1).tolist(), abs=1e-4)


def test_optimisation_keeps_contexts_fixed_and_actions_in_bounds(fixed_model):
    seen = []

    class Spy(LatentUCB):
        def forward(self, X):
            seen.append(X.detach().clone())
            return super().forward(X)

    contexts = torch.tensor([[0.0], [0.25], [1.0]], dtype=torch.float64)
    optimize_actions(Spy(fixed_model, 5.0), contexts, 1, np.random.default_rng(1), 3, 16)
    for X in seen:
        assert bool(((X >= 0) & (X <= 1)).all())
        ctx = X[..., 0].reshape(-1)
        assert set(ctx.tolist()) <= {0.0, 0.25, 1.0}


def test_ucb_rejects_negative_kappa():
    with pytest.raises(InvalidInput, match="kappa"):
        UCBPolicy(kappa=-1.0)
    with pytest.raises(InvalidInput, match="kappa"):
        UCBPolicy(kappa=math.nan)


def test_ucb_is_deterministic_by_seed(fixed_model):
    acq = UCBPolicy()
    ctx = torch.tensor([0.3], dtype=torch.float64)
    a1 = acq.choose(fixed_model, ctx, 1, np.random.default_rng(3))
    a2 = acq.choose(fixed_model, ctx, 1, np.random.default_rng(3))
    assert torch.equal(a1, a2)


def test_lcb_is_the_lower_bound_and_prefers_the_surer_throw(fixed_model):
    from bothrow.acquisition import LCBPolicy

    X = torch.tensor([[[0.5, 0.5]], [[0.0, 0.1]]], dtype=torch.float64)
    acq = LCBPolicy(kappa=1.5)
    values = acq.function(fixed_model, X[:, 0, :1], np.random.default_rng(0))(X)
    # mu - 1.5 sd: 2 - 1.05 and 1.2 - 0.45.
    assert values.tolist() == pytest.approx([0.95, 0.75], abs=1e-12)
    with pytest.raises(InvalidInput, match="kappa=-1"):
        LCBPolicy(kappa=-1)


@pytest.mark.parametrize("kappa", [0.5, 1.0, 2.0])
def test_latent_ucb_is_botorchs_upper_confidence_bound(kappa):
    from botorch.acquisition import UpperConfidenceBound

    from bothrow.models import GPClassifier

    g = torch.Generator().manual_seed(0)
    X = torch.rand(60, 2, generator=g, dtype=torch.float64)
    model = GPClassifier(dim=2).fitted(X, (X[:, 0] > 0.5).double(), seed=0)
    Q = torch.rand(50, 1, 2, generator=g, dtype=torch.float64)
    ours = LatentUCB(model, kappa)(Q)
    theirs = UpperConfidenceBound(model, beta=kappa**2)(Q)
    torch.testing.assert_close(ours, theirs, atol=1e-12, rtol=0)


def test_botorchs_monte_carlo_ucb_reads_the_marginals_as_the_analytic_one(fixed_model):
    from botorch.acquisition import qUpperConfidenceBound
    from botorch.sampling import SobolQMCNormalSampler

    X = torch.tensor([[[0.5, 0.5]], [[0.0, 0.1]], [[1.0, 0.9]]], dtype=torch.float64)
    sampler = SobolQMCNormalSampler(torch.Size([4096]), seed=0)
    mc = qUpperConfidenceBound(fixed_model, beta=1.5**2, sampler=sampler)(X)
    exact = LatentUCB(fixed_model, kappa=1.5)(X)
    torch.testing.assert_close(mc, exact, atol=1e-2, rtol=0)

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import integrate, stats

from bothrow.acquisition import EIPolicy, ProbabilityEI, expected_probability_improvement


def _hand_ei(mu: float, sd: float, best: float) -> float:
    c = stats.norm.ppf(best)
    value, _ = integrate.quad(
        lambda f: (stats.norm.cdf(f) - best) * stats.norm.pdf(f, mu, sd), c, mu + 12 * sd
    )
    return value


@pytest.mark.parametrize(
    ("mu", "sd", "best"), [(0.0, 1.0, 0.5), (1.0, 0.3, 0.8), (-1.0, 2.0, 0.9), (2.0, 0.5, 0.2)]
)
def test_ei_matches_numerical_integration(mu, sd, best):
    value = float(
        expected_probability_improvement(
            torch.tensor([mu]), torch.tensor([sd]), torch.tensor([best])
        )
    )
    assert value == pytest.approx(_hand_ei(mu, sd, best), abs=2e-3)


def test_incumbent_is_the_best_mean_probability_at_each_context(fixed_model, grid):
    contexts = grid[:, 0, :1]
    inc = EIPolicy().incumbents(fixed_model, contexts, 1, np.random.default_rng(0))
    best_on_grid = fixed_model.probability(grid).max(dim=1).values
    assert inc.tolist() == pytest.approx(best_on_grid.tolist(), abs=1e-4)


def test_each_point_uses_its_own_context_incumbent(fixed_model):
    contexts = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    acqf = ProbabilityEI(fixed_model, contexts, torch.tensor([0.99, 0.01], dtype=torch.float64))
    X = torch.tensor([[[0.0, 0.3]], [[1.0, 0.7]]], dtype=torch.float64)
    mu, sd = fixed_model.latent(X.squeeze(-2))
    expected = expected_probability_improvement(
        mu, sd, torch.tensor([0.99, 0.01], dtype=torch.float64)
    )
    assert acqf(X).tolist() == pytest.approx(expected.tolist(), abs=1e-12)


def test_ei_choice_in_bounds_and_better_than_greedy_on_uncertainty(fixed_model, grid):
    acq = EIPolicy()
    contexts = grid[:, 0, :1]
    chosen = acq.choose_many(fixed_model, contexts, 1, np.random.default_rng(0))
    assert bool(((chosen >= 0) & (chosen <= 1)).all())
    # EI values positive; larger sd at larger a pulls the choice above the greedy optimum.
    greedy = 0.3 + 0.4 * contexts[:, 0]
    assert bool((chosen[:, 0] >= greedy - 1e-3).all())
    one = acq.choose(fixed_model, contexts[1], 1, np.random.default_rng(0))
    assert one.shape == (1,)
    assert math.isfinite(float(one))

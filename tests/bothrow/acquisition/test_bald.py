from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import integrate, stats

from bothrow.acquisition import BALDPolicy, ProbitBALD, bald_information


def _h(p: float) -> float:
    return -(p * math.log2(p) + (1 - p) * math.log2(1 - p))


def _exact_information(mu: float, sd: float) -> float:
    """Mutual information by numerical integration (no approximation of E[h(Phi(f))])."""
    p = stats.norm.cdf(mu / math.sqrt(1 + sd**2))
    expected, _ = integrate.quad(
        lambda f: _h(min(max(stats.norm.cdf(f), 1e-300), 1 - 1e-16)) * stats.norm.pdf(f, mu, sd),
        mu - 10 * sd,
        mu + 10 * sd,
    )
    return _h(p) - expected


@pytest.mark.parametrize(("mu", "sd"), [(0.0, 0.1), (0.0, 1.0), (1.0, 0.5), (-2.0, 2.0)])
def test_bald_closed_form_matches_hand_computed_value(mu, sd):
    C = math.sqrt(math.pi * math.log(2) / 2)
    hand = _h(stats.norm.cdf(mu / math.sqrt(sd**2 + 1))) - C / math.sqrt(sd**2 + C**2) * math.exp(
        -(mu**2) / (2 * (sd**2 + C**2))
    )
    value = float(bald_information(torch.tensor(mu), torch.tensor(sd)))
    assert value == pytest.approx(hand, abs=1e-6)
    # Houlsby's approximation stays close to the exact mutual information.
    assert value == pytest.approx(_exact_information(mu, sd), abs=0.02)


def test_bald_prefers_uncertain_boundary_points(fixed_model):
    X = torch.tensor([[[0.5, 0.5]], [[0.5, 0.9]], [[0.5, 0.0]]], dtype=torch.float64)
    values = ProbitBALD(fixed_model)(X)
    assert bool((values >= 0).all())
    # a = 0.9: mu = 2 - 20 * 0.16 = -1.2, sd = 1.1 (uncertain, near the boundary): most informative.
    assert int(values.argmax()) == 1


def test_bald_choice_maximises_the_information(fixed_model, grid):
    chosen = BALDPolicy().choose(fixed_model, grid[2, 0, :1], 1, np.random.default_rng(0))
    mu, sd = fixed_model.latent(grid[2])
    best = grid[2, bald_information(mu, sd).argmax(), 1]
    assert float(chosen) == pytest.approx(float(best), abs=6e-3)

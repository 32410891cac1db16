from __future__ import annotations

import numpy as np
import pytest
import torch

from bothrow.acquisition import PathSample, ThompsonPolicy, optimize_action
from bothrow.errors import InvalidInput
from bothrow.models import GPClassifier


def test_path_sample_is_the_models_sampled_function(fixed_model):
    gen = torch.Generator().manual_seed(4)
    acqf = PathSample(fixed_model, gen)
    z = torch.randn((), generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    X = torch.tensor([[[0.5, 0.5]], [[0.0, 0.1]]], dtype=torch.float64)
    # x1: 2 + 0.7 z; x2: 1.2 + 0.3 z (hand-computed from the fixed posterior).
    assert acqf(X).tolist() == pytest.approx([2 + 0.7 * float(z), 1.2 + 0.3 * float(z)])


def test_thompson_maximises_the_sample_and_varies_between_draws(fixed_model, grid):
    acq = ThompsonPolicy()
    assert not acq.deterministic
    rng = np.random.default_rng(0)
    ctx = grid[2, 0, :1]
    picks = []
    for _ in range(6):
        acqf = acq.function(fixed_model, ctx.reshape(1, -1), rng)
        pick = float(optimize_action(acqf, ctx, 1, rng, acq.num_restarts, acq.raw_samples))
        # Recover the draw's z from one evaluation: path = mu + sd z at any point.
        x = torch.tensor([[[0.5, 0.5]]], dtype=torch.float64)
        mu, sd = fixed_model.latent(x.reshape(1, 2))
        z = float((acqf(x) - mu) / sd)
        # The sample mu + sd z = 2 - 20 (a - 0.5)^2 + (0.2 + a) z peaks at a = 0.5 + z / 40.
        assert pick == pytest.approx(min(max(0.5 + z / 40, 0.0), 1.0), abs=1e-4)
        picks.append(pick)
    assert len(set(np.round(picks, 4))) > 1
    assert all(0.0 <= p <= 1.0 for p in picks)


def test_thompson_is_reproducible_by_seed(fixed_model, grid):
    acq = ThompsonPolicy()
    ctx = grid[:, 0, :1]
    a1 = acq.choose_many(fixed_model, ctx, 1, np.random.default_rng(9))
    a2 = acq.choose_many(fixed_model, ctx, 1, np.random.default_rng(9))
    assert torch.equal(a1, a2)


def test_botorch_matheron_paths_serve_a_gp_without_its_own_sampler():
    # GPClassifier has sample_path; botorch's draw_matheron_paths must give the same law.
    from botorch.sampling.pathwise import draw_matheron_paths

    g = torch.Generator().manual_seed(0)
    X = torch.rand(40, 2, generator=g, dtype=torch.float64)
    y = (X[:, 0] > 0.5).double()
    model = GPClassifier(2).fitted(X, y)
    Xt = torch.tensor([[0.2, 0.5], [0.8, 0.5]], dtype=torch.float64)
    torch.manual_seed(0)
    botorch_draws = draw_matheron_paths(model, sample_shape=torch.Size([400]))(Xt)
    gen = torch.Generator().manual_seed(1)
    ours = torch.stack([model.sample_path(gen)(Xt) for _ in range(400)])
    mu, sd = model.latent(Xt)
    for draws in (botorch_draws.detach(), ours.detach()):
        assert draws.mean(0).tolist() == pytest.approx(mu.tolist(), abs=0.25)
        assert draws.std(0).tolist() == pytest.approx(sd.tolist(), rel=0.2)


def test_thompson_or_greedy_throws_the_greedy_action_at_its_rate(fixed_model, grid):
    from bothrow.acquisition import GreedyPolicy, ThompsonOrGreedy

    ctx = grid[:, 0, :1].repeat(40, 1)  # 200 contexts
    always = ThompsonOrGreedy(1.0).choose_many(fixed_model, ctx, 1, np.random.default_rng(0))
    greedy = GreedyPolicy(8, 256).choose_many(fixed_model, ctx, 1, np.random.default_rng(0))
    # The greedy throw of this posterior (probit of mu / sqrt(1 + sd^2)) is one point a context.
    assert torch.allclose(always, greedy, atol=1e-3)
    never = ThompsonOrGreedy(0.0).choose_many(fixed_model, ctx, 1, np.random.default_rng(0))
    half = ThompsonOrGreedy(0.5).choose_many(fixed_model, ctx, 1, np.random.default_rng(0))
    is_greedy = (half - greedy).abs().reshape(-1) < 1e-3
    assert not bool(((never - greedy).abs() < 1e-3).all())
    assert 60 <= int(is_greedy.sum()) <= 140
    again = ThompsonOrGreedy(0.5).choose_many(fixed_model, ctx, 1, np.random.default_rng(0))
    assert torch.equal(half, again)
    with pytest.raises(InvalidInput, match="greedy_rate=1.5"):
        ThompsonOrGreedy(1.5)

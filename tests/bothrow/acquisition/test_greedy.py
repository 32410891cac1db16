import numpy as np
import pytest
import torch

from bothrow.acquisition import (
    EpsilonGreedyPolicy,
    GreedyPolicy,
    ProbabilityOfSuccess,
    optimize_actions,
)
from bothrow.models.base import NormalMarginals, SuccessModel


class BumpModel(SuccessModel):
    """A fixed, known probability surface: a Gaussian bump whose peak moves with the context."""

    name = "bump"

    def __init__(self):
        super().__init__()
        self.peak_offset = torch.tensor([0.2, 0.7, 0.4], dtype=torch.float64)

    @property
    def is_fitted(self):
        return True

    def fitted(self, X, y, seed=0):
        return self

    def optimum(self, s):
        return (self.peak_offset + 0.5 * (s - 0.5)).clamp(0, 1)

    def probability(self, X):
        s, a = X[..., :1], X[..., 1:]
        d2 = ((a - self.optimum(s)) ** 2).sum(-1)
        return 0.95 * torch.exp(-d2 / 0.05)

    def latent(self, X):
        p = self.probability(X)
        return torch.logit(p.clamp(1e-9, 1 - 1e-9)), torch.zeros_like(p)

    def posterior(self, X, *args, **kwargs):
        mean, std = self.latent(X)
        return NormalMarginals(mean, std * std)


def test_probability_of_success_values():
    model = BumpModel()
    X = torch.tensor([[[0.5, 0.2, 0.7, 0.4]], [[0.5, 0.0, 0.0, 0.0]]], dtype=torch.float64)
    vals = ProbabilityOfSuccess(model)(X)
    assert vals[0].item() == pytest.approx(0.95)
    assert vals[1].item() == pytest.approx(0.95 * np.exp(-(0.04 + 0.49 + 0.16) / 0.05))


@pytest.mark.parametrize("s", [0.0, 0.3, 0.5, 1.0])
def test_greedy_finds_known_optimum_with_context_fixed(s):
    model = BumpModel()
    a = GreedyPolicy().choose(
        model, torch.tensor([s], dtype=torch.float64), 3, np.random.default_rng(0)
    )
    torch.testing.assert_close(
        a, model.optimum(torch.tensor([s], dtype=torch.float64)), atol=2e-3, rtol=0
    )


def test_batched_optimisation_keeps_contexts_and_bounds():
    model = BumpModel()
    contexts = torch.linspace(0, 1, 7, dtype=torch.float64).unsqueeze(-1)
    A = optimize_actions(ProbabilityOfSuccess(model), contexts, 3, np.random.default_rng(1), 5, 64)
    assert A.shape == (7, 3)
    assert torch.all((A >= 0) & (A <= 1))
    torch.testing.assert_close(A, model.optimum(contexts), atol=2e-3, rtol=0)


def test_epsilon_greedy_explores_at_rate_epsilon():
    model = BumpModel()
    acq = EpsilonGreedyPolicy(0.3, GreedyPolicy(num_restarts=2))
    rng = np.random.default_rng(2)
    ctx = torch.tensor([0.5], dtype=torch.float64)
    opt = model.optimum(ctx)
    far = [bool((acq.choose(model, ctx, 3, rng) - opt).abs().max() > 0.01) for _ in range(300)]
    assert 0.2 < np.mean(far) < 0.4
    many = acq.choose_many(model, ctx.expand(400, 1), 3, np.random.default_rng(3))
    assert 0.2 < ((many - opt).abs().max(-1).values > 0.01).double().mean() < 0.4


@pytest.mark.parametrize("eps", [-0.1, 1.5])
def test_epsilon_outside_unit_interval(eps):
    with pytest.raises(ValueError, match="epsilon"):
        EpsilonGreedyPolicy(eps)

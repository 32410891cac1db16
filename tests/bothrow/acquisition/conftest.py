"""A small fixed posterior for the acquisition tests (no GP fit involved)."""

from __future__ import annotations

import pytest
import torch
from torch import Tensor

from bothrow.models.base import NormalMarginals, SuccessModel


class FixedPosterior(SuccessModel):
    """Latent ``N(mu(x), sd(x)^2)`` on the joint cube ``(s, a)``, ``d_s = 1``, ``d_a = 1``.

    ``mu = 2 - 20 (a - 0.3 - 0.4 s)^2``: the best action at context ``s`` is ``0.3 + 0.4 s``.
    ``sd = 0.2 + a``: uncertainty grows with the action, so exploration pulls to larger ``a``.
    """

    name = "fixed"
    has_uncertainty = True
    dim = 2

    @property
    def is_fitted(self) -> bool:
        return True

    def fitted(self, X: Tensor, y: Tensor, seed: int = 0) -> FixedPosterior:
        return self

    def latent(self, X: Tensor) -> tuple[Tensor, Tensor]:
        s, a = X[..., 0], X[..., 1]
        return 2.0 - 20.0 * (a - 0.3 - 0.4 * s) ** 2, 0.2 + a

    def posterior(self, X: Tensor, *args, **kwargs) -> NormalMarginals:
        # botorch's MockModel in spirit: the posterior is the fixed marginals.
        mu, sd = self.latent(X)
        return NormalMarginals(mu, sd * sd)

    def probability(self, X: Tensor) -> Tensor:
        mu, sd = self.latent(X)
        return torch.distributions.Normal(0.0, 1.0).cdf(mu / torch.sqrt(1 + sd**2))

    def sample_path(self, generator: torch.Generator, num_features: int = 512):
        # A posterior "function sample" of this fixed posterior: mean plus sd times one shared
        # standard normal (a valid sample of the marginals, perfectly correlated).
        z = torch.randn((), generator=generator, dtype=torch.float64)

        def path(X: Tensor) -> Tensor:
            mu, sd = self.latent(X)
            return mu + sd * z

        return path


@pytest.fixture
def fixed_model() -> FixedPosterior:
    return FixedPosterior()


@pytest.fixture
def grid() -> Tensor:
    """Joint points ``(s, a)``: 5 contexts x 201 actions, shape ``5 x 201 x 2``."""
    s = torch.linspace(0.0, 1.0, 5, dtype=torch.float64)
    a = torch.linspace(0.0, 1.0, 201, dtype=torch.float64)
    S, A = torch.meshgrid(s, a, indexing="ij")
    return torch.stack([S, A], dim=-1)

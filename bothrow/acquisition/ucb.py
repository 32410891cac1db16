"""Upper confidence bound on the latent function (GP-UCB, Srinivas et al. 2010)."""

from __future__ import annotations

import numpy as np
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.acquisition.base import Policy
from bothrow.errors import InvalidInput
from bothrow.models.base import SuccessModel, latent_moments

__all__ = ["LatentUCB", "LCBPolicy", "UCBPolicy"]


class LatentUCB(AcquisitionFunction):
    """``mu(x) + kappa * sigma(x)`` of the latent function at ``X`` (``b x 1 x d``), shape ``b``.

    The probit is monotone, so maximising the latent bound maximises the bound
    ``Phi(mu + kappa sigma)`` of the success probability.

    Args:
        model: A fitted :class:`~bothrow.models.SuccessModel` with uncertainty.
        kappa: Width of the bound in posterior standard deviations.
    """

    def __init__(self, model: SuccessModel, kappa: float) -> None:
        super().__init__(model=model)
        self.kappa = float(kappa)

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate the bound at each of the ``b`` points (queried flat: ``b x d``)."""
        mean, std = latent_moments(self.model, X)
        return mean + self.kappa * std


class UCBPolicy(Policy):
    """Choose the action maximising the latent UCB at the context.

    Args:
        kappa: Exploration weight (>= 0); 1 beat 2 on the projectile simulator.
        num_restarts: L-BFGS-B starts.
        raw_samples: Random candidates screened for the starts.
    """

    name = "ucb"
    scale = "latent"

    def __init__(self, kappa: float = 1.0, num_restarts: int = 8, raw_samples: int = 256) -> None:
        if not float(kappa) >= 0.0:
            raise InvalidInput(f"kappa={kappa!r} must be >= 0")
        super().__init__(num_restarts, raw_samples)
        self.kappa = float(kappa)

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """:class:`LatentUCB` of ``model``."""
        return LatentUCB(model, self.kappa)

    def __repr__(self) -> str:
        return f"UCBPolicy(kappa={self.kappa})"


class LCBPolicy(UCBPolicy):
    """Choose the action maximising the latent *lower* bound ``mu - kappa * sigma``.

    A cautious greedy policy: among throws the model rates alike, the one it is surest of,
    i.e. near throws that were seen to succeed. A model whose prior mean carries knowledge of
    the problem (the physics-informed classifier) rates untried corners of the action box as
    high as tried throws; this policy prefers the tried ones until the data say otherwise.

    Args:
        kappa: Posterior standard deviations below the mean (>= 0; 0 is the latent mean).
        num_restarts: Starts of the search.
        raw_samples: Random candidates screened for the starts.
    """

    name = "lcb"

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """:class:`LatentUCB` of ``model`` with ``-kappa``."""
        return LatentUCB(model, -self.kappa)

    def __repr__(self) -> str:
        return f"LCBPolicy(kappa={self.kappa})"


#: :class:`UCBPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
UpperConfidenceBound = UCBPolicy
#: :class:`LCBPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
LowerConfidenceBound = LCBPolicy

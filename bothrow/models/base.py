"""The interface every success-probability model offers the controller and the acquisitions."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import torch
from torch import Tensor

__all__ = ["SuccessModel", "as_tensor", "normal_cdf", "probit_probability"]


def as_tensor(X: object) -> Tensor:
    """Convert an array-like of unit-cube inputs to a float64 tensor (no copy when possible)."""
    if isinstance(X, Tensor):
        return X.to(torch.float64)
    return torch.as_tensor(X, dtype=torch.float64)


def normal_cdf(x: Tensor) -> Tensor:
    """Standard normal CDF ``Phi(x)``, differentiable (through ``erfc``, accurate in the tails)."""
    return 0.5 * torch.erfc(-x / math.sqrt(2.0))


def probit_probability(mean: Tensor, std: Tensor) -> Tensor:
    """``P(r = 1) = Phi(mean / sqrt(1 + std^2))``: the probit averaged over ``N(mean, std^2)``."""
    return normal_cdf(mean / torch.sqrt(1.0 + std * std))


class SuccessModel(ABC):
    """A model of ``P(success | s, a)`` over the joint unit cube ``[0, 1]^(d_s + d_a)``.

    Concrete models are also botorch :class:`~botorch.models.model.Model` objects whose
    posterior is over the *latent* function (the GP's ``f``, the MLP's logit), so botorch's
    acquisition functions and optimisers apply to them. Models are immutable once fitted:
    :meth:`fitted` returns a new model (warm-started from this one) and leaves this one usable,
    which lets a background refit swap models atomically.
    """

    #: Short name used in presets, stores and reports.
    name: str = "model"
    #: Whether :meth:`interval` and :meth:`latent` carry posterior uncertainty.
    has_uncertainty: bool = False
    #: The cycle-time model fitted alongside (a :class:`~bothrow.models.cycle.CycleTimeModel`,
    #: set by the controller under an objective that needs it), or None.
    cycle: Any = None

    @property
    @abstractmethod
    def is_fitted(self) -> bool:
        """Whether the model has been fitted to data."""

    @abstractmethod
    def fitted(self, X: Tensor, y: Tensor, seed: int = 0) -> SuccessModel:
        """Return a new model fitted to ``X`` (``n x d``, unit cube) and ``y`` (``n``, 0/1).

        Args:
            X: Inputs in the unit cube, shape ``n x d``.
            y: Labels, shape ``n``, 1 for success and 0 for failure.
            seed: Seed for the fit's own randomness (initialisation, mini-batches).

        Raises:
            Exception: Any failure of the numerical fit; the caller keeps the previous model.
        """

    @abstractmethod
    def probability(self, X: Tensor) -> Tensor:
        """Mean success probability, differentiable in ``X``.

        Args:
            X: Inputs, shape ``batch x d``.

        Returns:
            Probabilities, shape ``batch``.
        """

    @abstractmethod
    def latent(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior mean and standard deviation of the latent function, each shape ``batch``.

        The standard deviation is zero for a model without uncertainty.
        """

    def interval(self, X: Tensor, level: float = 0.9) -> tuple[Tensor, Tensor]:
        """Equal-tailed credible band of the success probability at ``X``.

        The probability is a monotone map of the latent function, so the band is that of the
        latent marginal, mapped (``Phi`` for a probit model).

        Args:
            X: Inputs, shape ``batch x d``.
            level: Probability mass inside the band, in (0, 1).

        Returns:
            ``(lower, upper)``, each shape ``batch``.
        """
        raise NotImplementedError(f"model {self.name!r} has no credible band")

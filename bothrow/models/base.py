"""The interface every success-probability model offers the controller and the policies."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import torch
from botorch.models.model import Model
from botorch.posteriors import Posterior, TorchPosterior
from botorch.posteriors.ensemble import EnsemblePosterior
from torch import Tensor

from bothrow.errors import InvalidInput

__all__ = [
    "SuccessModel",
    "as_tensor",
    "latent_moments",
    "NormalMarginals",
    "normal_cdf",
    "probit_probability",
]

#: Smallest latent variance an acquisition takes a standard deviation of (botorch's analytic
#: acquisition functions clamp at the same value).
MIN_VARIANCE = 1e-12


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


class NormalMarginals(Posterior):
    """A botorch posterior of independent normal marginals at ``batch x q`` points.

    What a model without a joint covariance offers, and what the GP classifiers give at
    ``q = 1`` (where the marginal is the whole posterior): ``mean`` and ``variance`` are
    ``batch x q x 1`` and hold exactly the values given, so reading them costs nothing beyond
    the model's own computation (a ``GPyTorchPosterior`` wraps them in linear operators, about
    0.5 ms per query here, paid at every step of every search). It samples like botorch's
    posteriors (``rsample``, ``rsample_from_base_samples``), so botorch's Monte-Carlo
    acquisition functions apply too.

    Args:
        mean: Latent means, shape ``batch x q``.
        variance: Latent variances, shape ``batch x q``.
    """

    def __init__(self, mean: Tensor, variance: Tensor) -> None:
        if mean.shape != variance.shape:
            raise InvalidInput(
                f"mean {tuple(mean.shape)} and variance {tuple(variance.shape)} differ in shape"
            )
        self._mean = mean.unsqueeze(-1)
        self._variance = variance.unsqueeze(-1)

    @property
    def mean(self) -> Tensor:
        """The means, ``batch x q x 1``."""
        return self._mean

    @property
    def variance(self) -> Tensor:
        """The variances, ``batch x q x 1``."""
        return self._variance

    @property
    def device(self) -> torch.device:
        """The device of the moments."""
        return self._mean.device

    @property
    def dtype(self) -> torch.dtype:
        """The dtype of the moments."""
        return self._mean.dtype

    def _extended_shape(self, sample_shape: torch.Size = torch.Size()) -> torch.Size:  # noqa: B008
        return torch.Size(sample_shape) + self._mean.shape

    @property
    def base_sample_shape(self) -> torch.Size:
        """One standard normal per point: ``batch x q x 1``."""
        return self._mean.shape

    @property
    def batch_range(self) -> tuple[int, int]:
        """The t-batch dimensions of :attr:`base_sample_shape` (all but the last two)."""
        return (0, -2)

    def rsample_from_base_samples(self, sample_shape: torch.Size, base_samples: Tensor) -> Tensor:
        """Samples ``sample_shape x batch x q x 1`` from standard normal ``base_samples``."""
        return self._mean + self._variance.clamp_min(0.0).sqrt() * base_samples

    def rsample(self, sample_shape: torch.Size | None = None) -> Tensor:
        """Reparameterised samples, ``sample_shape x batch x q x 1``."""
        shape = self._extended_shape(torch.Size() if sample_shape is None else sample_shape)
        base = torch.randn(shape, dtype=self.dtype, device=self.device)
        return self.rsample_from_base_samples(shape[: -self._mean.ndim], base)


def latent_moments(model: Model, X: Tensor) -> tuple[Tensor, Tensor]:
    """Mean and standard deviation of the latent at ``X`` (``b x 1 x d``), each shape ``b``.

    Read from ``model.posterior(X)`` as botorch's analytic acquisition functions read it
    (``AnalyticAcquisitionFunction._mean_and_sigma``: the variance clamped at
    :data:`MIN_VARIANCE` before its square root).
    """
    posterior = model.posterior(X)
    if not isinstance(posterior, (NormalMarginals, TorchPosterior, EnsemblePosterior)):
        raise InvalidInput(f"{model!r} gives a {type(posterior).__name__}, not mean and variance")
    mean = posterior.mean.reshape(X.shape[:-2])
    std = posterior.variance.clamp_min(MIN_VARIANCE).sqrt().reshape(mean.shape)
    return mean, std


class SuccessModel(Model, ABC):
    """A model of ``P(success | s, a)`` over the joint unit cube ``[0, 1]^(d_s + d_a)``.

    Every model is a botorch :class:`~botorch.models.model.Model` whose ``posterior(X)`` is
    over the *latent* function (the GP classifiers' ``f`` on the probit scale, a
    ``GPyTorchPosterior``; the MLP's logit, a deterministic ``EnsemblePosterior``), so botorch's
    acquisition functions and optimisers apply to them, and bothrow's acquisition functions
    read it as botorch's do (:func:`latent_moments`). A model with marginals only returns
    them as :class:`NormalMarginals`. Models are immutable once fitted:
    :meth:`fitted` returns a new model (warm-started from this one) and leaves this one usable,
    which lets a background refit swap models atomically.
    """

    #: Short name used in presets, stores and reports.
    name: str = "model"
    #: Input dimension ``d_s + d_a``.
    dim: int
    #: Whether :meth:`interval` and :meth:`latent` carry posterior uncertainty.
    has_uncertainty: bool = False
    #: The cycle-time model fitted alongside (a :class:`~bothrow.models.cycle.CycleTimeModel`,
    #: set by the controller under an objective that needs it), or None.
    cycle: Any = None

    @property
    @abstractmethod
    def is_fitted(self) -> bool:
        """Whether the model has been fitted to data."""

    #: Whether :meth:`fitted` uses the side of a miss (``side``); a model that does not treats
    #: every miss as a failure.
    uses_sides: bool = False

    @abstractmethod
    def fitted(
        self, X: Tensor, y: Tensor, seed: int = 0, side: Tensor | None = None
    ) -> SuccessModel:
        """Return a new model fitted to ``X`` (``n x d``, unit cube) and ``y`` (``n``, 0/1).

        Args:
            X: Inputs in the unit cube, shape ``n x d``.
            y: Labels, shape ``n``, 1 for success and 0 for failure.
            seed: Seed for the fit's own randomness (initialisation, mini-batches).
            side: Where each miss landed (``n``: -1 short, +1 long, 0 a success or a miss of
                unknown side), for a model that :attr:`uses_sides`; the others ignore it.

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

        The standard deviation is zero for a model without uncertainty. These are the
        marginals of ``posterior(X)``, computed without building a posterior object.
        """

    def conditioned(self, X: Tensor, y: Tensor) -> SuccessModel:
        """This model with outcomes it was not fitted on folded in, without a refit.

        What a decision uses while a refit is still running (the online loop's
        :attr:`~bothrow.controller.Controller.catch_up`): the hyper-parameters stay, the
        posterior moves by the new outcomes. A model that cannot do this raises
        ``NotImplementedError`` (the controller then decides with the model as it is).

        Args:
            X: Inputs of the new outcomes, ``k x d`` (unit cube).
            y: Their labels, ``k`` (0/1).
        """
        del X, y
        raise NotImplementedError(f"model {self.name!r} cannot fold in outcomes without a refit")

    @property
    def num_outputs(self) -> int:
        """One output: the latent of the success probability."""
        return 1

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


def _latent_only(
    model: Model, output_indices: list[int] | None, observation_noise: bool | Tensor
) -> None:
    """Refuse the posterior options a latent of a single Bernoulli outcome has no use for."""
    if output_indices is not None or (
        observation_noise is not False and bool(torch.as_tensor(observation_noise).any())
    ):
        raise NotImplementedError(
            f"{type(model).__name__}.posterior has one output and no observation noise "
            f"(output_indices={output_indices!r}, observation_noise={observation_noise!r})"
        )

r"""Expected improvement on the success probability at the context (Tesch et al. 2013).

For a probit model the improvement is measured on ``p = Phi(f)``, not on the latent: at context
``s`` the incumbent is the best *mean* success probability reachable there,
``p*(s) = max_a Pbar(s, a)``, and

.. math:: EI(s, a) = E_{f \sim N(\mu, \sigma^2)}\left[\max(\Phi(f) - p^*(s), 0)\right],

computed by Gauss-Hermite quadrature over the latent marginal (differentiable in ``a``).

Under another objective (:mod:`bothrow.objectives`) the improvement is measured in its units.
``throughput``: the incumbent is the best mean ``p / T_hat`` at the context and
``EI = E_f[max(Phi(f) / T_hat - p^*, 0)]``. ``fastest-above`` is the constrained expected
improvement of Gardner et al. (2014), botorch's ``ConstrainedExpectedImprovement`` for a
probit constraint: the expected improvement of ``-log T`` over the fastest feasible incumbent
(the cycle-time GP's posterior), times the probability of feasibility
``P(Phi(f) >= q) = Phi((mu - Phi^{-1}(q)) / sigma)``; at a context where no action is feasible
yet the value is the probability of feasibility alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.acquisition.base import Policy, ProbabilityOfSuccess, optimize_actions
from bothrow.errors import InvalidInput
from bothrow.models.base import SuccessModel, latent_moments, normal_cdf
from bothrow.objectives import FastestAbove, Success, Throughput

__all__ = [
    "ConstrainedTimeEI",
    "EIPolicy",
    "ProbabilityEI",
    "ThroughputEI",
    "expected_probability_improvement",
]

_GH_X, _GH_W = (
    torch.as_tensor(a, dtype=torch.float64) for a in np.polynomial.hermite.hermgauss(64)
)


def expected_probability_improvement(mean: Tensor, std: Tensor, incumbent: Tensor) -> Tensor:
    """``E[max(Phi(f) - incumbent, 0)]`` for ``f ~ N(mean, std^2)`` (64-point Gauss-Hermite)."""
    f = mean.unsqueeze(-1) + math.sqrt(2.0) * std.unsqueeze(-1) * _GH_X
    p = normal_cdf(f)
    gain = torch.relu(p - incumbent.unsqueeze(-1))
    return gain @ _GH_W / math.sqrt(math.pi)


def _incumbent_of(flat: Tensor, contexts: Tensor, incumbents: Tensor) -> Tensor:
    """Each point's incumbent: that of the nearest listed context (``b``)."""
    if contexts.shape[0] == 1:
        return incumbents.expand(flat.shape[0])
    idx = torch.cdist(flat[:, : contexts.shape[-1]].detach(), contexts).argmin(dim=-1)
    return incumbents[idx]


class ProbabilityEI(AcquisitionFunction):
    """EI on the success probability at ``X`` (``b x 1 x d``), shape ``b``.

    Each point's incumbent is the one of its context: ``contexts`` (``m x d_s``) lists the
    contexts and ``incumbents`` (``m``) their best mean probabilities; a point is matched to
    the nearest listed context (the optimiser keeps contexts pinned, so it is an exact match).

    Args:
        model: A fitted model with uncertainty.
        contexts: Contexts in the unit cube, shape ``m x d_s``.
        incumbents: Best mean success probability at each context, shape ``m``.
    """

    def __init__(self, model: SuccessModel, contexts: Tensor, incumbents: Tensor) -> None:
        super().__init__(model=model)
        self.contexts = contexts.to(torch.float64).reshape(incumbents.shape[0], -1)
        self.incumbents = incumbents.to(torch.float64).reshape(-1)

    def incumbent_of(self, flat: Tensor) -> Tensor:
        """The incumbent of each point's context, for joint points ``b x d``: shape ``b``."""
        return _incumbent_of(flat, self.contexts, self.incumbents)

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate EI at each of the ``b`` points."""
        flat = X.squeeze(-2)
        best = _incumbent_of(flat, self.contexts, self.incumbents)
        mean, std = latent_moments(self.model, X)
        return expected_probability_improvement(mean, std, best)


class ThroughputEI(ProbabilityEI):
    """EI on the throughput ``Phi(f) / T_hat`` at ``X`` (``b x 1 x d``), shape ``b``.

    ``E[max(Phi(f) / T - p^*, 0)] = E[max(Phi(f) - p^* T, 0)] / T`` for the predicted cycle
    time ``T`` (its uncertainty is left out: the cycle time is measured almost exactly).

    Args:
        model: A fitted model with uncertainty.
        cycle: The fitted :class:`~bothrow.models.cycle.CycleTimeModel`.
        contexts: Contexts in the unit cube, shape ``m x d_s``.
        incumbents: Best mean throughput at each context, objects/s, shape ``m``.
    """

    def __init__(
        self, model: SuccessModel, cycle: Any, contexts: Tensor, incumbents: Tensor
    ) -> None:
        super().__init__(model, contexts, incumbents)
        self.cycle = cycle

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate EI at each of the ``b`` points."""
        flat = X.squeeze(-2)
        best = _incumbent_of(flat, self.contexts, self.incumbents)
        mean, std = latent_moments(self.model, X)
        T = self.cycle.mean_time(flat)
        return expected_probability_improvement(mean, std, best * T) / T


class ConstrainedTimeEI(ProbabilityEI):
    """Constrained EI of ``-log T`` with the constraint ``Phi(f) >= q``, shape ``b``.

    Args:
        model: A fitted model (with uncertainty, or a step-shaped feasibility without).
        cycle: The fitted :class:`~bothrow.models.cycle.CycleTimeModel`.
        contexts: Contexts in the unit cube, shape ``m x d_s``.
        incumbents: ``-log T`` of the fastest feasible action at each context (``-inf`` where
            none is feasible), shape ``m``.
        latent_floor: ``Phi^-1(q)``.
    """

    def __init__(
        self,
        model: SuccessModel,
        cycle: Any,
        contexts: Tensor,
        incumbents: Tensor,
        latent_floor: float,
    ) -> None:
        super().__init__(model, contexts, incumbents)
        self.cycle = cycle
        self.latent_floor = float(latent_floor)

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate the constrained EI at each of the ``b`` points."""
        flat = X.squeeze(-2)
        best = _incumbent_of(flat, self.contexts, self.incumbents)
        mean, std = latent_moments(self.model, X)
        feasible = normal_cdf((mean - self.latent_floor) / std.clamp_min(1e-6))
        log_t, sd = self.cycle.log_time(flat)
        z = (-log_t - best) / sd
        pdf = torch.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
        ei = sd * (z * normal_cdf(z) + pdf)
        return torch.where(torch.isfinite(best), ei, torch.ones_like(ei)) * feasible


class EIPolicy(Policy):
    """Choose the action with the largest expected gain over the context's incumbent.

    :meth:`function` computes the incumbents of the contexts it is given (one batched greedy
    optimisation), so it is called like every other acquisition's.

    Args:
        num_restarts: L-BFGS-B starts.
        raw_samples: Random candidates screened for the starts.
    """

    name = "ei"

    def __init__(self, num_restarts: int = 8, raw_samples: int = 256) -> None:
        super().__init__(num_restarts, raw_samples)

    def incumbents(
        self, model: SuccessModel, contexts: Tensor, action_dim: int, rng: np.random.Generator
    ) -> Tensor:
        """Best mean success probability at each context (``m x d_s``), shape ``m``."""
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        pos = ProbabilityOfSuccess(model)
        A = optimize_actions(pos, contexts, action_dim, rng, self.num_restarts, self.raw_samples)
        with torch.no_grad():
            return model.probability(torch.cat([contexts, A], dim=-1))

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """:class:`ProbabilityEI` of ``model`` with the incumbents of ``contexts``.

        The action dimension is the model's input dimension (its ``dim``) less the contexts'.

        Raises:
            InvalidInput: For contexts as wide as the model's input (no action left).
        """
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        dim = int(getattr(model, "dim", 0))
        action_dim = dim - contexts.shape[-1]
        if action_dim < 1:
            raise InvalidInput(
                f"contexts of width {contexts.shape[-1]} leave no action in the {dim} inputs of "
                f"{model!r}"
            )
        return ProbabilityEI(model, contexts, self.incumbents(model, contexts, action_dim, rng))

    def objective_function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """EI in the objective's units: :class:`ThroughputEI` or :class:`ConstrainedTimeEI`.

        The incumbents are the greedy choices under the objective at ``contexts``; under
        ``success`` (or before cycle times are known) this is :meth:`function`.
        """
        objective, cycle = self.objective, getattr(model, "cycle", None)
        if isinstance(objective, Success) or cycle is None:
            return self.function(model, contexts, rng)
        if not isinstance(objective, (Throughput, FastestAbove)):
            raise InvalidInput(f"expected improvement has no version for {objective!r}")
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        action_dim = int(getattr(model, "dim", 0)) - contexts.shape[-1]
        greedy = objective.wrap(ProbabilityOfSuccess(model), "probability", model)
        A = optimize_actions(greedy, contexts, action_dim, rng, self.num_restarts, self.raw_samples)
        X = torch.cat([contexts, A], dim=-1)
        with torch.no_grad():
            if isinstance(objective, FastestAbove):
                ok = model.probability(X) >= objective.floor
                none = torch.full(ok.shape, -math.inf, dtype=X.dtype)
                inc = torch.where(ok, -cycle.log_time(X)[0], none)
                return ConstrainedTimeEI(model, cycle, contexts, inc, objective.latent_floor)
            inc = greedy(X.unsqueeze(-2))
        return ThroughputEI(model, cycle, contexts, inc)


#: :class:`EIPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
ExpectedImprovement = EIPolicy

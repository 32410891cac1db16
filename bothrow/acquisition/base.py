"""The pieces every acquisition shares: the acquisition-function base and the optimiser.

An :class:`Acquisition` turns a fitted model and one context into an action. The deterministic
ones build a botorch :class:`~botorch.acquisition.AcquisitionFunction` over the joint input and
maximise it over the action columns with the context columns held fixed
(:func:`optimize_action`, botorch's ``optimize_acqf`` with ``fixed_features``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from botorch.optim import optimize_acqf
from botorch.utils.transforms import t_batch_mode_transform
from torch import Tensor

from bothrow.models.base import SuccessModel

__all__ = ["Acquisition", "ProbabilityOfSuccess", "optimize_action"]


class ProbabilityOfSuccess(AcquisitionFunction):
    """The model's mean success probability at ``X`` (``b x 1 x d``), shape ``b``.

    Args:
        model: A fitted :class:`~bothrow.models.SuccessModel`.
    """

    def __init__(self, model: SuccessModel) -> None:
        super().__init__(model=model)  # type: ignore[arg-type]

    @t_batch_mode_transform(expected_q=1)
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate ``P(success)`` at each of the ``b`` points."""
        return self.model.probability(X.squeeze(-2))  # type: ignore[operator]


def optimize_action(
    acqf: AcquisitionFunction,
    context: Tensor,
    action_dim: int,
    rng: np.random.Generator,
    num_restarts: int = 20,
    raw_samples: int | None = None,
    maxiter: int = 200,
) -> Tensor:
    """Maximise ``acqf`` over the action with the context fixed, by batched L-BFGS-B.

    With ``raw_samples=None`` the ``num_restarts`` starting actions are uniform random (the
    paper's 20 random restarts); otherwise the best ``num_restarts`` of ``raw_samples`` random
    actions start the search. Starts come from ``rng``, so the result is reproducible.

    Args:
        acqf: The acquisition function over the joint unit cube.
        context: The context in the unit cube, shape ``d_s``.
        action_dim: ``d_a``.
        rng: Source of the starting points.
        num_restarts: Number of L-BFGS-B starts (run as one batch).
        raw_samples: Candidates screened for the starts, or None for random starts.
        maxiter: L-BFGS-B iteration cap.

    Returns:
        The best action in the unit cube, shape ``d_a``, clamped to ``[0, 1]``.
    """
    d_s = context.shape[-1]
    n0 = num_restarts if raw_samples is None else max(raw_samples, num_restarts)
    starts = torch.as_tensor(rng.random((n0, action_dim)), dtype=torch.float64)
    ctx = context.to(torch.float64).expand(n0, d_s)
    X0 = torch.cat([ctx, starts], dim=-1).unsqueeze(-2)
    if raw_samples is not None:
        with torch.no_grad():
            values = acqf(X0)
        X0 = X0[values.topk(num_restarts).indices]
    bounds = torch.zeros(2, d_s + action_dim, dtype=torch.float64)
    bounds[1] = 1.0
    candidate, _ = optimize_acqf(
        acqf,
        bounds=bounds,
        q=1,
        num_restarts=X0.shape[0],
        batch_initial_conditions=X0,
        fixed_features={i: float(context[i]) for i in range(d_s)},
        options={"maxiter": maxiter},
        retry_on_optimization_warning=False,
    )
    return candidate.reshape(-1)[d_s:].clamp(0.0, 1.0).detach()


class Acquisition(ABC):
    """How an action is chosen for one context, given a fitted model.

    Subclasses implement :meth:`choose`; the deterministic ones also :meth:`function`, the
    botorch acquisition function they maximise (used to tabulate decisions).
    """

    #: Short name used in presets, stores and reports.
    name: str = "acquisition"
    #: Whether :meth:`choose` depends only on the model and context (no randomness).
    deterministic: bool = True

    def __init__(self, num_restarts: int = 8, raw_samples: int | None = 256) -> None:
        self.num_restarts = num_restarts
        self.raw_samples = raw_samples

    @abstractmethod
    def function(self, model: SuccessModel, rng: np.random.Generator) -> AcquisitionFunction:
        """The botorch acquisition function this acquisition maximises for ``model``."""

    def choose(
        self, model: SuccessModel, context: Tensor, action_dim: int, rng: np.random.Generator
    ) -> Tensor:
        """Return the chosen action in the unit cube, shape ``d_a``.

        Args:
            model: A fitted model.
            context: The context in the unit cube, shape ``d_s``.
            action_dim: ``d_a``.
            rng: Source of randomness (restarts, exploration, posterior samples).
        """
        return optimize_action(
            self.function(model, rng),
            context,
            action_dim,
            rng,
            num_restarts=self.num_restarts,
            raw_samples=self.raw_samples,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

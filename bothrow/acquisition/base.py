"""The pieces every acquisition shares: the acquisition-function base and the optimiser.

An :class:`Acquisition` turns a fitted model and one context into an action. The deterministic
ones build a botorch :class:`~botorch.acquisition.AcquisitionFunction` over the joint input and
maximise it over the action columns with the context columns held fixed
(:func:`optimize_actions`: batched L-BFGS-B over the action coordinates only).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from botorch.generation.gen import gen_candidates_scipy
from botorch.utils.transforms import t_batch_mode_transform
from torch import Tensor

from bothrow.models.base import SuccessModel

__all__ = ["Acquisition", "ProbabilityOfSuccess", "optimize_action", "optimize_actions"]


class ProbabilityOfSuccess(AcquisitionFunction):
    """The model's mean success probability at ``X`` (``b x 1 x d``), shape ``b``.

    Args:
        model: A fitted :class:`~bothrow.models.SuccessModel`.
    """

    def __init__(self, model: SuccessModel) -> None:
        super().__init__(model=model)  # type: ignore[arg-type]

    @t_batch_mode_transform(expected_q=1)  # type: ignore[arg-type]
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate ``P(success)`` at each of the ``b`` points."""
        return self.model.probability(X.squeeze(-2))  # type: ignore[operator]


def optimize_actions(
    acqf: AcquisitionFunction,
    contexts: Tensor,
    action_dim: int,
    rng: np.random.Generator,
    num_restarts: int = 20,
    raw_samples: int | None = None,
    maxiter: int = 200,
) -> Tensor:
    """Maximise ``acqf`` over the action for each of ``m`` contexts held fixed.

    All ``m x num_restarts`` searches run as one L-BFGS-B problem (botorch's
    ``gen_candidates_scipy``); each search's context columns have equal lower and upper
    bounds, so they cannot move, and the actions stay inside ``[0, 1]^d_a``. With
    ``raw_samples=None`` the starts are uniform random actions (the paper's 20 random
    restarts); otherwise, for each context, the best
    ``num_restarts`` of ``raw_samples`` random actions start the search. Starts come from
    ``rng``, so the result is reproducible.

    Args:
        acqf: The acquisition function over the joint unit cube.
        contexts: Contexts in the unit cube, shape ``m x d_s``.
        action_dim: ``d_a``.
        rng: Source of the starting points.
        num_restarts: L-BFGS-B starts per context.
        raw_samples: Candidates screened for the starts, or None for random starts.
        maxiter: L-BFGS-B iteration cap.

    Returns:
        The best action for each context in the unit cube, shape ``m x d_a``.
    """
    contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
    m, d_s = contexts.shape
    n0 = num_restarts if raw_samples is None else max(raw_samples, num_restarts)
    starts = torch.as_tensor(rng.random((m, n0, action_dim)), dtype=torch.float64)
    if raw_samples is not None:
        with torch.no_grad():
            values = acqf(_joint(contexts, starts)).reshape(m, n0)
        idx = values.topk(num_restarts, dim=1).indices
        starts = torch.gather(starts, 1, idx.unsqueeze(-1).expand(-1, -1, action_dim))
    k = starts.shape[1]
    X0 = _joint(contexts, starts)
    # Equal lower and upper bounds pin each search's context columns: L-BFGS-B never moves them.
    lower = X0.clone()
    lower[..., d_s:] = 0.0
    upper = X0.clone()
    upper[..., d_s:] = 1.0
    candidates, values = gen_candidates_scipy(
        X0,
        acqf,
        lower_bounds=lower,
        upper_bounds=upper,
        options={"maxiter": maxiter},
        use_parallel_mode=False,
    )
    best = values.reshape(m, k).argmax(dim=1)
    chosen = candidates.reshape(m, k, d_s + action_dim)[torch.arange(m), best, d_s:]
    return chosen.clamp(0.0, 1.0).detach()


def _joint(contexts: Tensor, actions: Tensor) -> Tensor:
    """Joint points ``(m * k) x 1 x d`` from contexts ``m x d_s`` and actions ``m x k x d_a``."""
    m, k, _ = actions.shape
    ctx = contexts.unsqueeze(1).expand(m, k, contexts.shape[-1])
    return torch.cat([ctx, actions], dim=-1).reshape(m * k, 1, -1)


def optimize_action(
    acqf: AcquisitionFunction,
    context: Tensor,
    action_dim: int,
    rng: np.random.Generator,
    num_restarts: int = 20,
    raw_samples: int | None = None,
    maxiter: int = 200,
) -> Tensor:
    """:func:`optimize_actions` for one context (shape ``d_s``); returns shape ``d_a``."""
    return optimize_actions(
        acqf, context.reshape(1, -1), action_dim, rng, num_restarts, raw_samples, maxiter
    )[0]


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

    def choose_many(
        self, model: SuccessModel, contexts: Tensor, action_dim: int, rng: np.random.Generator
    ) -> Tensor:
        """Chosen actions for ``m`` contexts (``m x d_s``) in one batch, shape ``m x d_a``."""
        return optimize_actions(
            self.function(model, rng),
            contexts,
            action_dim,
            rng,
            num_restarts=self.num_restarts,
            raw_samples=self.raw_samples,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

"""Greedy and epsilon-greedy action choice (the paper's exploration)."""

from __future__ import annotations

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow.acquisition.base import Policy, ProbabilityOfSuccess
from bothrow.errors import InvalidInput
from bothrow.models.base import SuccessModel
from bothrow.objectives import Objective

__all__ = ["EpsilonGreedyPolicy", "GreedyPolicy"]


class GreedyPolicy(Policy):
    """Maximise the mean success probability (the paper's Eq. 2).

    Args:
        num_restarts: L-BFGS-B starts; the paper uses 20.
        raw_samples: Candidates screened for the starts; None means the starts are uniform
            random, as in the paper.
    """

    name = "greedy"

    def __init__(self, num_restarts: int = 20, raw_samples: int | None = None) -> None:
        super().__init__(num_restarts, raw_samples)

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """:class:`~bothrow.acquisition.base.ProbabilityOfSuccess` of ``model``."""
        return ProbabilityOfSuccess(model)


class EpsilonGreedyPolicy(Policy):
    """With probability ``epsilon`` a uniform random action, else the inner acquisition's choice.

    Args:
        epsilon: Exploration probability in [0, 1]; the paper uses 0.1.
        inner: What to do otherwise (greedy with the paper's 20 random restarts by default).
    """

    name = "epsilon-greedy"
    deterministic = False

    def __init__(self, epsilon: float = 0.1, inner: Policy | None = None) -> None:
        if not 0.0 <= float(epsilon) <= 1.0:
            raise InvalidInput(f"epsilon={epsilon!r} is outside [0, 1]")
        self.epsilon = float(epsilon)
        self.inner = inner or GreedyPolicy()
        super().__init__(self.inner.num_restarts, self.inner.raw_samples)

    @property
    def scale(self) -> str | None:  # type: ignore[override]
        """The inner acquisition's scale."""
        return self.inner.scale

    def set_objective(self, objective: Objective) -> None:
        """Make this acquisition's and its inner acquisition's choices maximise ``objective``."""
        self.objective = objective
        self.inner.set_objective(objective)

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """The inner acquisition's function (used when exploiting)."""
        return self.inner.function(model, contexts, rng)

    def objective_function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """The inner acquisition's objective function (used when exploiting)."""
        return self.inner.objective_function(model, contexts, rng)

    def choose(
        self,
        model: SuccessModel,
        context: Tensor,
        action_dim: int,
        rng: np.random.Generator,
        seeds: Tensor | None = None,
    ) -> Tensor:
        """Explore uniformly with probability ``epsilon``, else defer to the inner acquisition."""
        if rng.random() < self.epsilon:
            return torch.as_tensor(rng.random(action_dim), dtype=torch.float64)
        return self.inner.choose(model, context, action_dim, rng, seeds=seeds)

    def choose_many(
        self,
        model: SuccessModel,
        contexts: Tensor,
        action_dim: int,
        rng: np.random.Generator,
        seeds: Tensor | None = None,
    ) -> Tensor:
        """Explore each of the ``m`` contexts independently with probability ``epsilon``."""
        m = contexts.shape[0]
        explore = rng.random(m) < self.epsilon
        out = torch.as_tensor(rng.random((m, action_dim)), dtype=torch.float64)
        if (~explore).any():
            keep = torch.as_tensor(~explore)
            inner_seeds = None if seeds is None else seeds[keep]
            out[keep] = self.inner.choose_many(
                model, contexts[keep], action_dim, rng, seeds=inner_seeds
            )
        return out

    def __repr__(self) -> str:
        return f"EpsilonGreedyPolicy(epsilon={self.epsilon})"


#: :class:`GreedyPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
Greedy = GreedyPolicy
#: :class:`EpsilonGreedyPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
EpsilonGreedy = EpsilonGreedyPolicy

"""Thompson sampling: maximise one posterior sample of the latent function at the context."""

from __future__ import annotations

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.acquisition.base import Policy
from bothrow.errors import InvalidInput
from bothrow.models.base import SuccessModel
from bothrow.objectives import Objective

__all__ = ["PathSample", "ThompsonOrGreedy", "ThompsonPolicy"]


class PathSample(AcquisitionFunction):
    """One sampled latent function evaluated at ``X`` (``b x 1 x d``), shape ``b``.

    The sample is a whole function (pathwise), so every L-BFGS-B restart and every context of a
    batch see the same draw and gradients are exact. Models with a ``sample_path(generator)``
    method (:class:`~bothrow.models.GPClassifier`) supply it; any other botorch GP is sampled
    with botorch's ``draw_matheron_paths``.

    Args:
        model: A fitted model with uncertainty.
        generator: Source of the draw.
        num_features: Random Fourier features of the prior path.
    """

    def __init__(
        self, model: SuccessModel, generator: torch.Generator, num_features: int = 512
    ) -> None:
        super().__init__(model=model)
        sample_path = getattr(model, "sample_path", None)
        if sample_path is not None:
            self.path = sample_path(generator, num_features=num_features)
        else:
            from botorch.sampling.pathwise import draw_matheron_paths

            with torch.random.fork_rng():
                torch.manual_seed(int(torch.randint(2**31, (1,), generator=generator)))
                paths = draw_matheron_paths(model, sample_shape=torch.Size([1]))
            self.path = lambda X: paths(X).reshape(X.shape[:-1])

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate the sampled function at each of the ``b`` points."""
        return self.path(X.squeeze(-2))


class ThompsonPolicy(Policy):
    """Throw the action that is best under one fresh posterior draw (Thompson 1933).

    The probit is monotone, so the argmax of the sampled latent is the argmax of the sampled
    success probability. A new function is drawn at every decision.

    Args:
        num_restarts: L-BFGS-B starts.
        raw_samples: Random candidates screened for the starts.
        num_features: Random Fourier features of each sampled path.
    """

    name = "thompson"
    deterministic = False
    scale = "latent"

    def __init__(
        self, num_restarts: int = 8, raw_samples: int = 256, num_features: int = 512
    ) -> None:
        super().__init__(num_restarts, raw_samples)
        self.num_features = int(num_features)

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """A :class:`PathSample` of ``model`` seeded from ``rng``."""
        gen = torch.Generator().manual_seed(int(rng.integers(2**63 - 1)))
        return PathSample(model, gen, self.num_features)


class ThompsonOrGreedy(Policy):
    """Thompson sampling, with a fraction of the throws the greedy throw instead.

    Thompson sampling throws what one plausible world says is best; the greedy throw is what
    the whole posterior says is best, and the two can differ for many throws (a greedy action
    that no sampled world prefers is never tried, so nothing checks it). Throwing the greedy
    action a fraction ``greedy_rate`` of the time tests the action the controller would
    exploit, where the model is least checked for what it matters most.

    Args:
        greedy_rate: Probability in [0, 1] that a throw is the greedy one.
        thompson: The Thompson-sampling policy of the other throws.
        greedy: The greedy policy (the controller's, for the same search settings).
    """

    name = "thompson-greedy"
    deterministic = False

    def __init__(
        self,
        greedy_rate: float = 0.5,
        thompson: ThompsonPolicy | None = None,
        greedy: Policy | None = None,
    ) -> None:
        from bothrow.acquisition.greedy import GreedyPolicy

        rate = float(greedy_rate)
        if not 0.0 <= rate <= 1.0:
            raise InvalidInput(f"greedy_rate={greedy_rate!r} is outside [0, 1]")
        self.greedy_rate = rate
        self.thompson = thompson or ThompsonPolicy()
        self.greedy = greedy or GreedyPolicy(self.thompson.num_restarts, self.thompson.raw_samples)
        super().__init__(self.thompson.num_restarts, self.thompson.raw_samples)

    @property
    def maxiter(self) -> int:  # noqa: D102 - the searches' setting, shared by both policies
        return self.thompson.maxiter

    @maxiter.setter
    def maxiter(self, value: int) -> None:
        self.thompson.maxiter = self.greedy.maxiter = int(value)

    scale = "latent"

    def set_objective(self, objective: Objective) -> None:
        """Make both policies' choices maximise ``objective``."""
        self.objective = objective
        self.thompson.set_objective(objective)
        self.greedy.set_objective(objective)

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """The Thompson-sampling function (a fresh draw)."""
        return self.thompson.function(model, contexts, rng)

    def choose_many(
        self,
        model: SuccessModel,
        contexts: Tensor,
        action_dim: int,
        rng: np.random.Generator,
        seeds: Tensor | None = None,
    ) -> Tensor:
        """Each of the ``m`` contexts greedy with probability ``greedy_rate``, else sampled."""
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        greedy = torch.as_tensor(rng.random(contexts.shape[0]) < self.greedy_rate)
        out = torch.empty(contexts.shape[0], action_dim, dtype=torch.float64)
        for policy, rows in ((self.greedy, greedy), (self.thompson, ~greedy)):
            if bool(rows.any()):
                part = None if seeds is None else seeds[rows]
                out[rows] = policy.choose_many(model, contexts[rows], action_dim, rng, part)
        return out

    def __repr__(self) -> str:
        return f"ThompsonOrGreedy(greedy_rate={self.greedy_rate})"


#: :class:`ThompsonPolicy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
ThompsonSampling = ThompsonPolicy

"""The pieces every acquisition shares: the acquisition-function base and the optimiser.

A :class:`Policy` turns a fitted model and one context into an action. The deterministic
ones build a botorch :class:`~botorch.acquisition.AcquisitionFunction` over the joint input and
maximise it over the action columns with the context columns held fixed
(:func:`optimize_actions`: batched L-BFGS-B over the action coordinates only).
"""

from __future__ import annotations

import logging
import math
import warnings
from abc import ABC, abstractmethod

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from botorch.exceptions import OptimizationWarning
from botorch.generation.gen import gen_candidates_scipy
from scipy.stats import qmc
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.models.base import SuccessModel
from bothrow.objectives import Objective, Success

__all__ = [
    "NEIGHBOURS",
    "SEEDING_ROUNDS",
    "START_SEPARATION",
    "Policy",
    "ProbabilityOfSuccess",
    "optimize_action",
    "optimize_actions",
]

log = logging.getLogger(__name__)

#: Nearest contexts of a batch whose solutions seed each context's search.
NEIGHBOURS = 8
#: Rounds of neighbour seeding at most (each one lets a better basin spread further).
SEEDING_ROUNDS = 3
#: Smallest distance between two screened starts of one context (unit action cube).
START_SEPARATION = 0.25
#: Gain in the acquisition's value below which a neighbour's solution is not worth a search.
IMPROVEMENT = 1e-6
_PENALTY = 1e6


class ProbabilityOfSuccess(AcquisitionFunction):
    """The model's mean success probability at ``X`` (``b x 1 x d``), shape ``b``.

    The latent posterior's mean mapped through the model's likelihood
    (:meth:`~bothrow.models.SuccessModel.probability`: the probit averaged over the marginal for
    the GP classifiers, the logistic of the logit for the MLP).

    Args:
        model: A fitted :class:`~bothrow.models.SuccessModel`.
    """

    model: SuccessModel

    def __init__(self, model: SuccessModel) -> None:
        super().__init__(model=model)

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate ``P(success)`` at each of the ``b`` points."""
        return self.model.probability(X.squeeze(-2))


def optimize_actions(
    acqf: AcquisitionFunction,
    contexts: Tensor,
    action_dim: int,
    rng: np.random.Generator,
    num_restarts: int = 20,
    raw_samples: int | None = None,
    maxiter: int = 200,
    seeds: Tensor | None = None,
    neighbours: int = NEIGHBOURS,
) -> Tensor:
    """Maximise ``acqf`` over the action for each of ``m`` contexts held fixed.

    Each context's search runs in three steps:

    1. **Starts.** With ``raw_samples=None`` the starts are ``num_restarts`` uniform random
       actions (the paper's random restarts). Otherwise ``raw_samples`` candidates, a scrambled
       Sobol set shifted at random for each context (so no two contexts share their starts),
       are screened and ``num_restarts`` of them start the search: the best, then each time the
       best candidate farther than :data:`START_SEPARATION` from the starts already taken (the
       best ones of a screen sit in one basin; a narrow higher basin elsewhere would get no
       start). Any ``seeds`` are added to the starts.
    2. **L-BFGS-B** from every start, each search a problem of its own with its own
       convergence test (botorch's batched L-BFGS-B; one summed problem over all the
       searches would stop them all together, many before they converge). A search whose line
       search fails (status ``ABNORMAL``, common on a piecewise-linear MLP) keeps its last
       iterate, which is evaluated like every other.
    3. **Neighbour seeding** (``m > 1``): each context's solution is compared, at that context,
       with the solutions of its ``neighbours`` nearest contexts; where a neighbour's is better,
       the search restarts from it. The optimum moves smoothly with the context, so a context
       whose search fell into a lower basin than its neighbours' (an isolated spike in the greedy
       action along the conveyor) is repaired. Repeated while it improves, up to
       :data:`SEEDING_ROUNDS` times.

    Starts come from ``rng``, so the result is reproducible.

    Args:
        acqf: The acquisition function over the joint unit cube.
        contexts: Contexts in the unit cube, shape ``m x d_s``.
        action_dim: ``d_a``.
        rng: Source of the starting points.
        num_restarts: L-BFGS-B starts per context.
        raw_samples: Candidates screened for the starts, or None for random starts.
        maxiter: L-BFGS-B iteration cap of each search; 0 searches without gradients
            (shrinking random clouds around each start, :func:`_local_search`).
        seeds: Further starts for each context (unit cube), shape ``m x j x d_a``.
        neighbours: Nearest contexts whose solutions seed a context's search (0: none).

    Returns:
        The best action for each context in the unit cube, shape ``m x d_a``.
    """
    contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
    m = contexts.shape[0]
    known = None
    if raw_samples is None:
        starts = torch.as_tensor(rng.random((m, num_restarts, action_dim)), dtype=torch.float64)
    else:
        starts, known = _screened_starts(acqf, contexts, action_dim, rng, num_restarts, raw_samples)
    if seeds is not None:
        seeds = seeds.to(torch.float64).reshape(m, -1, action_dim).clamp(0.0, 1.0)
        starts = torch.cat([starts, seeds], dim=1)
    A, value = _polish(acqf, contexts, starts, maxiter, rng, known)
    if neighbours > 0 and m > 1:
        near = _nearest(contexts, min(int(neighbours) + 1, m))
        for _ in range(SEEDING_ROUNDS):
            offers = A[near]  # m x k x d_a: the neighbours' solutions
            with torch.no_grad():
                offered = acqf(_joint(contexts, offers)).reshape(m, -1)
            top, j = offered.max(dim=1)
            todo = (top > value + IMPROVEMENT).nonzero().reshape(-1)
            if todo.numel() == 0:
                break
            start = offers[todo, j[todo]].unsqueeze(1)
            A_new, v_new = _polish(acqf, contexts[todo], start, maxiter, rng)
            won = v_new > value[todo]
            A[todo[won]] = A_new[won]
            value[todo[won]] = v_new[won]
    return A


def _screened_starts(
    acqf: AcquisitionFunction,
    contexts: Tensor,
    action_dim: int,
    rng: np.random.Generator,
    k: int,
    n: int,
) -> tuple[Tensor, Tensor]:
    """``k`` well-separated good starts for each context from a screen of ``n``.

    Returns:
        The starts, ``m x k x d_a``, and their values, ``m x k``.
    """
    m = contexts.shape[0]
    n = max(int(n), int(k))
    sobol = qmc.Sobol(action_dim, scramble=True, seed=rng).random(n)
    cand = torch.as_tensor(
        (sobol[None] + rng.random((m, 1, action_dim))) % 1.0, dtype=torch.float64
    )
    with torch.no_grad():
        value = acqf(_joint(contexts, cand)).reshape(m, n)
    score = value.clone()
    rows = torch.arange(m)
    picks = []
    for _ in range(k):
        j = score.argmax(dim=1)
        picks.append(j)
        far = (cand - cand[rows, j].unsqueeze(1)).norm(dim=-1)
        # Candidates near a start drop below every candidate far from all of them.
        score = torch.where(far < START_SEPARATION, score - _PENALTY, score)
        score[rows, j] = -math.inf
    idx = torch.stack(picks, dim=1)
    starts = torch.gather(cand, 1, idx.unsqueeze(-1).expand(-1, -1, action_dim))
    return starts, torch.gather(value, 1, idx)


#: Derivative-free search (``maxiter=0``): the first and the last half-width of the local
#: clouds (unit cube), the points per start in each, and the rounds at most.
LOCAL_RADIUS = (0.1, 0.004)
LOCAL_POINTS = 32
LOCAL_ROUNDS = 12
#: A round whose gain is below this keeps the better point but shrinks the cloud all the same.
#: The gain is measured on the acquisition's ``gain_scale`` where it has one (a function of its
#: values: a search of a latent whose success probability is what matters, :func:`normal_cdf`),
#: on its values otherwise.
LOCAL_TOLERANCE = 1e-3


def _local_search(
    acqf: AcquisitionFunction,
    contexts: Tensor,
    starts: Tensor,
    rng: np.random.Generator,
    known: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Derivative-free search from each start: a pattern search with random clouds.

    For acquisition functions whose gradients cost more than a batch of evaluations (the
    physics-informed model's landing integrals). Each round evaluates :data:`LOCAL_POINTS`
    uniform points in a box of half-width ``r`` around each start's best point so far (clipped
    to the action box), and the best point with each coordinate moved onto either face of the
    box (throws' optima often lie on a face or a corner), in one batch for every start and
    context; a search that improved keeps its ``r``, one that
    did not shrinks it 2.5 times, until every ``r`` is below the last of :data:`LOCAL_RADIUS`
    or :data:`LOCAL_ROUNDS` rounds have run. A round improves a search when it gains more than
    :data:`LOCAL_TOLERANCE` on the acquisition's ``gain_scale`` (its values where it has none):
    a search of a draw's latent deep inside its success region, where each round still gains
    on the latent but not on the success probability, shrinks and stops instead of climbing
    towards the region's centre for all its rounds.

    ``known`` (``m x j``) are the values of the first ``j`` starts, when the screen that chose
    them has evaluated them already; the rest are evaluated here.

    Returns:
        Best action ``m x d_a`` and its value ``m``.
    """
    m, k, d_a = starts.shape
    best = starts.clone()
    first, last = LOCAL_RADIUS
    radius = torch.full((m, k, 1, 1), first, dtype=torch.float64)
    rows, cols = torch.arange(m)[:, None], torch.arange(k)[None, :]
    j = 0 if known is None else int(known.shape[1])
    scale = getattr(acqf, "gain_scale", None) or (lambda v: v)
    with torch.no_grad():
        value = torch.empty(m, k, dtype=torch.float64)
        if j > 0:
            assert known is not None
            value[:, :j] = known
        if j < k:
            value[:, j:] = acqf(_joint(contexts, best[:, j:])).reshape(m, k - j)
        for _ in range(LOCAL_ROUNDS):
            if bool((radius < last).all()):
                break
            unit = torch.as_tensor(rng.uniform(-1.0, 1.0, (m, k, LOCAL_POINTS, d_a)))
            cloud = (best.unsqueeze(2) + radius * unit).clamp(0.0, 1.0)
            # The best point with one coordinate moved onto either face of the box.
            snapped = best.unsqueeze(2).repeat(1, 1, 2 * d_a, 1)
            for c in range(d_a):
                snapped[:, :, 2 * c, c] = 0.0
                snapped[:, :, 2 * c + 1, c] = 1.0
            cloud = torch.cat([cloud, snapped], dim=2)
            n = cloud.shape[2]
            v = acqf(_joint(contexts, cloud.reshape(m, k * n, d_a)))
            top, j = v.reshape(m, k, n).max(dim=-1)
            better = top > value
            gained = scale(top) > scale(value) + LOCAL_TOLERANCE
            best = torch.where(better.unsqueeze(-1), cloud[rows, cols, j], best)
            value = torch.where(better, top, value)
            radius = torch.where(gained[..., None, None], radius, radius / 2.5)
    i = value.argmax(dim=1)
    return best[torch.arange(m), i], value[torch.arange(m), i]


def _polish(
    acqf: AcquisitionFunction,
    contexts: Tensor,
    starts: Tensor,
    maxiter: int,
    rng: np.random.Generator | None = None,
    known: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """L-BFGS-B from each start (``m x k x d_a``): best action ``m x d_a`` and its value ``m``.

    ``maxiter=0`` searches without gradients instead (:func:`_local_search`, which takes the
    first starts' ``known`` values instead of evaluating them again).
    """
    if maxiter == 0:
        return _local_search(acqf, contexts, starts, rng or np.random.default_rng(0), known)
    m, k, d_a = starts.shape
    d_s = contexts.shape[-1]
    X0 = _joint(contexts, starts)
    # The context columns are fixed features (one value per search), so they never move and may
    # lie outside [0, 1] (maps beyond the belt); the actions stay inside [0, 1]^d_a.
    fixed = {j: X0[:, 0, j].clone() for j in range(d_s)}
    zeros = torch.zeros(d_s + d_a, dtype=torch.float64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OptimizationWarning)
        X, values = gen_candidates_scipy(
            X0,
            acqf,
            lower_bounds=zeros,
            upper_bounds=zeros + 1.0,
            options={"maxiter": maxiter},
            fixed_features=fixed,
            use_parallel_mode=True,
        )
    if caught:
        log.debug("%d of %d L-BFGS-B searches stopped early", len(caught), m * k)
    values = values.reshape(m, k).detach()
    best = values.argmax(dim=1)
    rows = torch.arange(m)
    chosen = X.reshape(m, k, d_s + d_a)[rows, best, d_s:].clamp(0.0, 1.0).detach()
    return chosen, values[rows, best]


def _nearest(contexts: Tensor, k: int) -> Tensor:
    """Indices of each context's ``k`` nearest contexts (itself included), shape ``m x k``."""
    out = [
        torch.cdist(block, contexts).topk(k, dim=1, largest=False).indices
        for block in contexts.split(1024)
    ]
    return torch.cat(out)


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
    seeds: Tensor | None = None,
) -> Tensor:
    """:func:`optimize_actions` for one context (shape ``d_s``); returns shape ``d_a``.

    ``seeds``, if given, are further starts of shape ``j x d_a``.
    """
    return optimize_actions(
        acqf,
        context.reshape(1, -1),
        action_dim,
        rng,
        num_restarts,
        raw_samples,
        maxiter,
        seeds=None if seeds is None else seeds.reshape(1, -1, action_dim),
    )[0]


class Policy(ABC):
    """How an action is chosen for given contexts, from a fitted model.

    Every acquisition is called the same way: :meth:`function` ``(model, contexts, rng)`` is
    the botorch acquisition function it maximises at those contexts (what the decision table
    evaluates), and :meth:`choose` / :meth:`choose_many` maximise it over the action with the
    contexts held fixed (:func:`optimize_actions`). A caller never needs to know which
    acquisition it holds.
    """

    #: Short name used in presets, stores and reports.
    name: str = "acquisition"
    #: Whether :meth:`choose` depends only on the model and context (no randomness).
    deterministic: bool = True

    #: L-BFGS-B iteration cap of each search (0: a derivative-free local search).
    maxiter: int = 200
    #: What :meth:`function` returns: ``"probability"`` (a success probability), ``"latent"``
    #: (a value on the probit scale: a bound or a posterior draw of ``f``), or None (a value an
    #: objective does not apply to, such as information).
    scale: str | None = "probability"

    def __init__(self, num_restarts: int = 8, raw_samples: int | None = 256) -> None:
        self.num_restarts = num_restarts
        self.raw_samples = raw_samples
        #: What the choice maximises (:mod:`bothrow.objectives`); ``success`` by default.
        self.objective: Objective = Success()

    def set_objective(self, objective: Objective) -> None:
        """Make every choice of this acquisition maximise ``objective``."""
        self.objective = objective

    def objective_function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """:meth:`function` turned into the objective's value (itself for ``success``).

        What :meth:`choose_many` maximises and the decision table evaluates.
        """
        return self.objective.wrap(self.function(model, contexts, rng), self.scale, model)

    @abstractmethod
    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """The botorch acquisition function maximised for ``model`` at ``contexts``.

        Args:
            model: A fitted model.
            contexts: The contexts it will be evaluated and maximised at, in the unit cube,
                shape ``m x d_s`` (an acquisition with a per-context reference, such as expected
                improvement's incumbent, computes it for these; the others ignore them).
            rng: Source of randomness (posterior samples, the incumbents' restarts).

        Returns:
            A function of joint points ``b x 1 x d`` whose contexts are among ``contexts``.
        """

    def choose(
        self,
        model: SuccessModel,
        context: Tensor,
        action_dim: int,
        rng: np.random.Generator,
        seeds: Tensor | None = None,
    ) -> Tensor:
        """Return the chosen action in the unit cube, shape ``d_a``.

        Args:
            model: A fitted model.
            context: The context in the unit cube, shape ``d_s``.
            action_dim: ``d_a``.
            rng: Source of randomness (restarts, exploration, posterior samples).
            seeds: Further L-BFGS-B starts (unit cube), shape ``j x d_a``.
        """
        return self.choose_many(
            model,
            context.reshape(1, -1),
            action_dim,
            rng,
            seeds=None if seeds is None else seeds.reshape(1, -1, action_dim),
        )[0]

    def choose_many(
        self,
        model: SuccessModel,
        contexts: Tensor,
        action_dim: int,
        rng: np.random.Generator,
        seeds: Tensor | None = None,
    ) -> Tensor:
        """Chosen actions for ``m`` contexts (``m x d_s``) in one batch, shape ``m x d_a``.

        ``seeds``, if given, are further starts for each context, shape ``m x j x d_a``.
        """
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        return optimize_actions(
            self.objective_function(model, contexts, rng),
            contexts,
            action_dim,
            rng,
            num_restarts=self.num_restarts,
            raw_samples=self.raw_samples,
            maxiter=self.maxiter,
            seeds=seeds,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


#: :class:`Policy` under its earlier name, importable for code written against it (the
#: policy; botorch's acquisition functions have names of their own).
Acquisition = Policy

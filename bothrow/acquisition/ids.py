r"""Information-directed sampling: explore where it teaches most for the stones it risks.

Thompson sampling throws what one plausible world says is best, whatever that throw risks under
the others; the greedy throw risks least and often teaches nothing. Information-directed
sampling (Russo & Van Roy, "Learning to optimize via information-directed sampling", 2018)
weighs the two for every candidate throw ``a`` at the context: its **expected regret** (the
success probability it gives up against the best throw, averaged over what the controller
believes) and its **information** (how much its outcome would tell about which throw is best),
and throws the one that minimises

.. math:: \frac{\Delta(a)^2}{v(a)}, \qquad
    \Delta(a) = \frac1K \sum_k \big(p_k^* - p_k(a)\big), \qquad
    v(a) = \frac1K \sum_k \big(p_k(a) - \bar p(a)\big)^2,

for ``K`` posterior draws ``p_k = Phi(f_k)`` of the success probability, each with its own best
throw ``p_k^*`` at the context (a search of the draw, as Thompson sampling does). ``v`` is the
variance-based information ratio's information term: with each draw's best throw distinct, the
variance of the success probability across the draws. Where the draws agree that an action is
best, its regret is ~0 and it is thrown; where they disagree, the throw that separates them at
the least expected cost is. A line where every miss is a re-sort wants exactly this: the
cumulative misses of learning, not only the time to the ceiling.

**Where the outcome says more than hit or miss.** With miss sides (a miss lands short or long;
the physics-informed model with ``sides``), the observation has three classes, and the
information term is the variance form's for a vector observation, the trace of the draws'
covariance, halved:

.. math:: v(a) = \frac12 \sum_{c \in \{\text{in}, \text{short}, \text{long}\}}
    \frac1K \sum_k \big(p_{k,c}(a) - \bar p_c(a)\big)^2,
    \qquad p_{k,\text{short}} = (1 - p_k)\, q_k, \quad p_{k,\text{long}} = (1 - p_k)(1 - q_k),

with ``q_k`` the share of draw ``k``'s misses that land short (its cell's physics). With two
classes it is the binary ``v`` above; a throw whose misses would land short under some draws
and long under others now counts as informative even where the draws agree on ``p``: its
side tells them apart.

**The information as entropy** (``info="entropy"``, the default; ``"variance"`` is the ``v``
above). Russo and Van Roy's ratio divides by the
mutual information between the outcome and the optimum; with each draw's best throw distinct,
the optimum names the draw, so it is the mutual information between the outcome and the draw,

.. math:: I(a) = \sum_c \Big[ H\big(\bar p_c(a)\big) - \frac1K \sum_k H\big(p_{k,c}(a)\big)
    \Big], \qquad H(q) = -q \log q,

over the two classes (three with sides), used halved: near a probability of one half it is the
variance form, ``I / 2 ~ v / (4 \bar p (1 - \bar p))``; where the draws agree that a throw
almost surely lands but not how surely (0.97 against 0.99) it is many times the variance, so
a throw the line wants anyway can also be the one that teaches.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Collection

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.acquisition.base import Policy, _joint, optimize_actions
from bothrow.errors import InvalidInput
from bothrow.models.base import SuccessModel, normal_cdf
from bothrow.objectives import Objective, Success

__all__ = ["IDSPolicy", "InformationRatio"]

#: Floor of the regret and the information terms (their ratio stays finite).
_TINY = 1e-12


#: The precisions the drawn paths may be evaluated in.
_PRECISIONS = {"double": torch.float64, "single": torch.float32}

#: The scales a draw's search may measure its progress on.
_GAINS = ("latent", "probability")

#: The information terms of the ratio: the draws' variance of the outcome's probabilities, or
#: the mutual information between the outcome and the draw.
_INFOS = ("variance", "entropy")


def _unit(p: Tensor) -> Tensor:
    """Probabilities clipped to ``[0, 1]`` (a class's share may round a hair below 0)."""
    return p.clamp(0.0, 1.0)


def _entropy(p: Tensor) -> Tensor:
    """``-p log p`` of class probabilities, elementwise (``0 log 0 = 0``)."""
    return -torch.special.xlogy(p, p)


def _one_of(name: str, value: object, choices: Collection[str]) -> str:
    """A named choice among ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise InvalidInput(f"{name}={value!r} must be one of {sorted(choices)}")
    return value


def _count(name: str, value: object, least: int, default: int) -> int:
    """A count option, at least ``least``; None takes ``default``."""
    if value is None:
        return int(default)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise InvalidInput(f"{name}={value!r} must be an integer >= {least}")
    return int(value)


def _flag(name: str, value: object) -> bool:
    """A yes/no option given as a bool, 0/1 or true/false (a preset spec's text)."""
    words = {"true": True, "yes": True, "1": True, "false": False, "no": False, "0": False}
    if isinstance(value, str) and value.lower() in words:
        return words[value.lower()]
    if isinstance(value, (bool, int, np.integer)) and int(value) in (0, 1):
        return bool(value)
    raise InvalidInput(f"{name}={value!r} must be true or false")


class DrawIndexed(AcquisitionFunction):
    """Draw ``j`` of ``paths`` at each joint point whose last context column holds ``j``.

    The searches of every draw's best throw run as one batch: the contexts are repeated once
    per draw, tagged with the draw's index. The values are latents; with ``gain="probability"``
    the derivative-free search measures its progress on the success probability instead
    (``gain_scale``), and stops once a draw's best throw is as sure as it gets.
    """

    def __init__(
        self,
        model: SuccessModel,
        paths: Callable[..., Tensor],
        d_s: int,
        gain: str = "latent",
    ) -> None:
        gain = _one_of("gain", gain, _GAINS)
        super().__init__(model=model)
        self.paths = paths
        self.d_s = d_s
        #: The scale the derivative-free search's tolerance applies to (None: the values').
        self.gain_scale: Callable[[Tensor], Tensor] | None = (
            normal_cdf if gain == "probability" else None
        )

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """The tagged draw's latent at each of the ``b`` points."""
        X = X.squeeze(-2)
        which = X[:, self.d_s - 1].detach().round().long()
        return self.paths(torch.cat([X[:, : self.d_s - 1], X[:, self.d_s :]], dim=-1), which)


class InformationRatio(AcquisitionFunction):
    """``-Delta(a) / sqrt(v(a))``, the information ratio's root, at ``X`` (``b x 1 x d``): ``b``.

    Args:
        model: The fitted model the draws come from.
        paths: ``K`` posterior draws of the latent, ``paths(X)`` of shape ``batch x K``.
        contexts: The contexts the draws' best values are known at, ``m x d_s``.
        best: Each draw's best success probability at each context, ``m x K``.
        optima: Each draw's best action at each context, ``m x K x d_a`` (the ratio's search
            starts from them).
        sides: Count the information of a miss's side (three outcome classes); needs
            ``paths.classes`` (the draws' latents and short shares).
        info: ``"variance"`` (the draws' variance of the classes' probabilities, halved over
            three classes) or ``"entropy"`` (the mutual information between the outcome and
            the draw, halved: the variance form near a probability of one half, larger
            where the draws agree that a throw almost surely lands or misses but not how
            surely).

    Raises:
        InvalidInput: For ``sides`` with paths that do not say where a miss lands, or an
            unknown ``info``.
    """

    def __init__(
        self,
        model: SuccessModel,
        paths: Callable[..., Tensor],
        contexts: Tensor,
        best: Tensor,
        optima: Tensor,
        sides: bool = False,
        info: str = "entropy",
    ) -> None:
        info = _one_of("info", info, _INFOS)
        super().__init__(model=model)
        if sides and getattr(paths, "classes", None) is None:
            raise InvalidInput("sides=True needs paths that say where a miss lands (classes)")
        self.paths = paths
        self.contexts = contexts
        self.best = best
        self.optima = optima
        self.sides = bool(sides)
        self.info = info

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate the negative log information ratio at each of the ``b`` points."""
        X = X.squeeze(-2)
        d_s = self.contexts.shape[-1]
        row = torch.cdist(X[:, :d_s].detach(), self.contexts).argmin(dim=1)
        classes: tuple[Tensor, ...]
        if self.sides:
            f, short_share = self.paths.classes(X)  # type: ignore[attr-defined]
            p = normal_cdf(f)
            short = (1.0 - p) * short_share
            classes = (p, short, 1.0 - p - short)
        else:
            p = normal_cdf(self.paths(X))
            classes = (p, 1.0 - p)
        if self.info == "entropy":
            # I(outcome; draw) = H(mean over draws) - mean over draws of H, summed over classes.
            info = 0.5 * sum(
                (_entropy(q.mean(-1)) - _entropy(q).mean(-1) for q in map(_unit, classes)),
                start=torch.zeros_like(p[..., 0]),
            ).clamp_min(0.0)
        elif self.sides:
            info = 0.5 * sum(
                (q.var(-1, correction=0) for q in classes), start=torch.zeros_like(p[..., 0])
            )
        else:
            info = p.var(-1, correction=0)
        # A draw's search may have missed a better throw than its best: the best is at least p.
        best = torch.maximum(self.best[row], p)
        regret = (best - p).mean(-1)
        # -sqrt(ratio): the same order as the ratio, in units of the success probability's
        # spread (so the search's tolerance means the same here as on a probability).
        return -regret / torch.sqrt(info + _TINY)


class IDSPolicy(Policy):
    """Throw the action of least squared expected regret per unit of information.

    Needs a model that draws whole posterior functions (``sample_paths``: the GP classifier and
    the physics-informed model).

    Args:
        draws: Posterior draws ``K`` behind each decision.
        num_restarts: Starts of each search (the draws' and the ratio's).
        raw_samples: Candidates screened for the starts.
        num_features: Random Fourier features of each drawn path.
        side_info: Where the model learns from miss sides, count what a miss's side tells
            (the three-class information term); False: hit or miss only.
        precision: ``"single"`` or ``"double"``: the floating-point precision the drawn paths'
            residuals are evaluated in during the searches, where the model's paths take one
            (single: about twice as fast; the paths differ by about 1e-4 of their spread at
            most); a model whose paths do not draws them in its own.
        draw_restarts: Starts of each draw's search for its best throw (default: 2, or
            ``num_restarts`` if fewer).
        ratio_restarts: Screened starts of the ratio's search, beside the two draws' best
            throws of least ratio (default 0: those two alone).
        draw_gain: What a draw's derivative-free search must gain, by 1e-3, to keep its
            step: ``"latent"`` (the draw's latent: the search climbs towards the middle of the
            draw's success region) or ``"probability"`` (its success probability: it stops once
            the throw is as sure as it gets, about half the rounds, and lost stones on 20 drawn
            cells, ``docs/studies/physics.md``).
        ratio_search: Search the ratio from the draws' best throws (True), or throw the
            draws' best throw of least ratio as it is (False: about a fifth less decision
            time, and it lost stones on the same cells).
        info: The ratio's information term: ``"entropy"`` (the default: the mutual
            information between the outcome and the draw, :class:`InformationRatio`) or
            ``"variance"`` (the variance form, the earlier default).

    The defaults (single precision, two starts per draw, the ratio searched from the draws'
    best throws alone) cost about a third of the decision time of double precision with
    ``num_restarts`` starts per draw and half as many screened starts of the ratio, and lost
    no stone on 20 cells drawn from the prior; the entropy form missed 1.25-1.55 fewer stones
    in 100 there than the variance form, and 1.3-3.3 fewer on 12 rim worlds
    (``docs/studies/physics.md``).
    """

    name = "ids"
    deterministic = False
    scale = None

    def __init__(
        self,
        draws: int = 8,
        num_restarts: int = 8,
        raw_samples: int | None = 256,
        num_features: int = 512,
        side_info: bool = True,
        precision: str = "single",
        draw_restarts: int | None = None,
        ratio_restarts: int | None = None,
        draw_gain: str = "latent",
        ratio_search: bool = True,
        info: str = "entropy",
    ) -> None:
        super().__init__(num_restarts, raw_samples)
        self.draws = _count("draws", draws, 2, 8)
        self.num_features = int(num_features)
        self.side_info = _flag("side_info", side_info)
        self.precision = _one_of("precision", precision, _PRECISIONS)
        self.draw_restarts = _count("draw_restarts", draw_restarts, 1, min(2, num_restarts))
        self.ratio_restarts = _count("ratio_restarts", ratio_restarts, 0, 0)
        self.draw_gain = _one_of("draw_gain", draw_gain, _GAINS)
        self.ratio_search = _flag("ratio_search", ratio_search)
        self.info = _one_of("info", info, _INFOS)

    def set_objective(self, objective: Objective) -> None:
        """Only ``success``: the ratio is defined on the success probability.

        Raises:
            InvalidInput: For any other objective.
        """
        if not isinstance(objective, Success):
            raise InvalidInput(
                f"policy ids maximises P(success); objective {objective.name!r} needs another "
                "policy (ucb, ts, greedy)"
            )
        self.objective = objective

    def function(
        self, model: SuccessModel, contexts: Tensor, rng: np.random.Generator
    ) -> AcquisitionFunction:
        """The ratio of ``K`` fresh draws, each draw's best throw searched at ``contexts``."""
        sample_paths = getattr(model, "sample_paths", None)
        if sample_paths is None:
            raise InvalidInput(
                f"policy ids needs a model that draws posterior functions; {model.name!r} does not"
            )
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        m, d_s = contexts.shape
        d_a = int(model.dim) - d_s
        k = self.draws
        gen = torch.Generator().manual_seed(int(rng.integers(2**63 - 1)))
        extra = {}
        if "precision" in inspect.signature(sample_paths).parameters:
            extra["precision"] = _PRECISIONS[self.precision]
        paths = sample_paths(gen, k, self.num_features, **extra)
        # Every draw's best throw at every context, as one batched search.
        tag = torch.arange(k, dtype=torch.float64).repeat_interleave(m).unsqueeze(-1)
        tagged = torch.cat([contexts.repeat(k, 1), tag], dim=-1)
        A = optimize_actions(
            DrawIndexed(model, paths, d_s + 1, gain=self.draw_gain),
            tagged,
            d_a,
            rng,
            num_restarts=self.draw_restarts,
            raw_samples=self.raw_samples,
            maxiter=self.maxiter,
            neighbours=0,
        )
        with torch.no_grad():
            X = torch.cat([contexts.repeat(k, 1), A], dim=-1)
            best = normal_cdf(paths(X, torch.arange(k).repeat_interleave(m)))
        optima = A.reshape(k, m, d_a).transpose(0, 1)
        sides = self.side_info and bool(getattr(model, "sides", False))
        sides = sides and getattr(paths, "classes", None) is not None
        return InformationRatio(
            model, paths, contexts, best.reshape(k, m).mT, optima, sides, self.info
        )

    def choose_many(
        self,
        model: SuccessModel,
        contexts: Tensor,
        action_dim: int,
        rng: np.random.Generator,
        seeds: Tensor | None = None,
    ) -> Tensor:
        """Minimise the ratio at each of ``m`` contexts, searching from the draws' best throws.

        The ratio is often least at or near one draw's best throw: the two draws' best throws
        of least ratio start a search each, beside half the usual starts from a screen a
        quarter the size of the draws' own.
        """
        contexts = contexts.to(torch.float64).reshape(-1, contexts.shape[-1])
        m = contexts.shape[0]
        acqf = self.function(model, contexts, rng)
        assert isinstance(acqf, InformationRatio)
        optima = acqf.optima  # m x K x d_a
        with torch.no_grad():
            ratio = acqf(_joint(contexts, optima)).reshape(m, self.draws)
        top = ratio.topk(min(2, self.draws), dim=1).indices
        picked = torch.gather(optima, 1, top.unsqueeze(-1).expand(-1, -1, action_dim))
        starts = picked if seeds is None else torch.cat([seeds, picked], dim=1)
        if not self.ratio_search:
            # The start of least ratio, unsearched (the draws' ratios are known already).
            value = torch.gather(ratio, 1, top)
            if seeds is not None:
                with torch.no_grad():
                    seeded = acqf(_joint(contexts, starts[:, : seeds.shape[1]])).reshape(m, -1)
                value = torch.cat([seeded, value], dim=1)
            return starts[torch.arange(m), value.argmax(dim=1)]
        raw = None  # no screen without screened starts
        if self.ratio_restarts > 0 and self.raw_samples is not None:
            raw = max(self.num_restarts, self.raw_samples // 4)
        return optimize_actions(
            acqf,
            contexts,
            action_dim,
            rng,
            num_restarts=self.ratio_restarts,
            raw_samples=raw,
            maxiter=self.maxiter,
            seeds=starts,
        )

    def __repr__(self) -> str:
        return (
            f"IDSPolicy(draws={self.draws}, side_info={self.side_info}, "
            f"precision={self.precision!r})"
        )


#: :class:`IDSPolicy` under its earlier name, importable for code written against it.
InformationDirected = IDSPolicy

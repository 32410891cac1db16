r"""What a controller optimises: the surest throw, the most sorted per second, the fastest sure one.

A plant wants objects in the right bucket per minute, with a floor on the success rate because
a miss costs a re-sort. With ``p = P(success | s, a)`` and the cycle time ``T(s, a)`` from the
trigger to the robot ready for the next pick (learned from the log,
:class:`~bothrow.models.cycle.CycleTimeModel`), an objective turns the two into the value an
acquisition maximises:

``success`` (the paper's, the default)
    ``p``: the acquisitions as they are; no cycle-time model is fitted.
``throughput``
    ``p / T``: expected objects sorted per second of robot time at this context (a miss
    counts as lost time).
``fastest-above`` (a floor ``q``, e.g. 0.95)
    minimise ``T`` subject to ``p >= q``: the value ``-log T - K w softplus((q - p) / w)``
    with ``K = 10 / (1 - q)`` and ``w = (1 - q) / 10``, a smoothed ``K max(q - p, 0)``: a
    shortfall of a tenth of the allowed miss rate costs as much as a cycle ``e`` times longer,
    and where nothing reaches the floor the search climbs ``p``. The smoothing (width ``w``)
    keeps the value differentiable at the floor, where the optimum lies, so L-BFGS-B does not
    zigzag on a kink; it also keeps the optimum a few ``w`` inside the feasible side.

    With a ``quantile`` ``alpha`` (e.g. 0.1; none by default) the constraint is on the lower
    credible bound of the success probability instead of its mean: ``p_alpha >= q``, where
    ``p_alpha`` is the ``alpha`` quantile of ``P(success)`` under the posterior
    (:meth:`SuccessModel.interval <bothrow.models.SuccessModel.interval>`: ``Phi(mu + z_alpha
    sigma)`` for a probit model). The mean constraint puts the chosen throw where the model
    expects ``q``, so about half the time the truth sits below it; the bound buys a margin where
    the model is unsure and costs nothing where it is sure. It applies where the policy's value
    is the mean success probability (the greedy choice: :meth:`Controller.best
    <bothrow.Controller.best>`, the decision table); an exploratory value (a UCB bound, a
    posterior draw) is kept as it is, since it is meant to be optimistic.

Each acquisition says on which scale its value lives (:attr:`Policy.scale
<bothrow.acquisition.base.Policy.scale>`): the greedy choice gives the mean ``p`` itself,
UCB, LCB and Thompson sampling a latent value ``f`` (a bound or a posterior draw) whose
probability is ``Phi(f)``, so ``throughput`` under UCB maximises the optimistic
``Phi(mu + kappa sigma) / T`` and ``fastest-above`` under Thompson sampling throws the fastest
action that a posterior draw deems feasible. Expected improvement has constrained versions of
its own (:mod:`bothrow.acquisition.ei`); BALD explores for information whatever the objective
(its greedy choice follows the objective).

Until the controller has cycle times (its first fit, or a cell that reports none) every
objective is ``success``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from bothrow._batch import one_point_batches
from bothrow.errors import InvalidInput
from bothrow.models.base import normal_cdf

__all__ = [
    "OBJECTIVES",
    "FastestAbove",
    "Objective",
    "ObjectiveValue",
    "Success",
    "Throughput",
    "make_objective",
]


class Objective(ABC):
    """How success probability and cycle time combine into the value a controller maximises."""

    #: Short name used in preset specs, stores and reports.
    name: str = "objective"
    #: Whether the controller must learn cycle times for it.
    needs_cycle_time: bool = True

    @abstractmethod
    def value(self, p: Tensor, log_t: Tensor) -> Tensor:
        """The objective at success probabilities ``p`` and log cycle times ``log_t`` (``b``)."""

    def wrap(self, acqf: AcquisitionFunction, scale: str | None, model: Any) -> AcquisitionFunction:
        """The acquisition function ``acqf`` turned into this objective's value.

        Args:
            acqf: An acquisition function of joint points ``b x 1 x d``.
            scale: What ``acqf`` returns: ``"probability"``, ``"latent"`` (probit scale) or
                None (a value the objective does not apply to, returned unchanged).
            model: The fitted success model; its ``cycle`` attribute holds the fitted
                :class:`~bothrow.models.cycle.CycleTimeModel` (None: ``acqf`` unchanged).
        """
        cycle = getattr(model, "cycle", None)
        if scale is None or cycle is None:
            return acqf
        return ObjectiveValue(acqf, scale, self, cycle)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class Success(Objective):
    """Maximise ``P(success)`` (the paper's objective): acquisitions unchanged."""

    name = "success"
    needs_cycle_time = False

    def value(self, p: Tensor, log_t: Tensor) -> Tensor:
        """``p``."""
        return p

    def wrap(self, acqf: AcquisitionFunction, scale: str | None, model: Any) -> AcquisitionFunction:
        """``acqf`` itself."""
        return acqf


class Throughput(Objective):
    """Maximise expected objects sorted per second, ``p / T``.

    Example:
        >>> import torch
        >>> round(float(Throughput().value(torch.tensor([0.9]), torch.log(torch.tensor([0.3])))), 6)
        3.0
    """

    name = "throughput"

    def value(self, p: Tensor, log_t: Tensor) -> Tensor:
        """``p exp(-log_t)``, objects per second."""
        return p * (-log_t).exp()


class FastestAbove(Objective):
    """Minimise the cycle time subject to ``P(success) >= floor``.

    Args:
        floor: The success-rate floor, in (0, 1).
        quantile: None (the default) constrains the mean success probability; a number in
            (0, 0.5) constrains that lower quantile of it under the posterior instead (a lower
            credible bound, e.g. 0.1), where the policy's value is the mean probability.

    Raises:
        InvalidInput: For a floor outside (0, 1) or a quantile outside (0, 0.5).

    Example:
        >>> import torch
        >>> obj = FastestAbove(0.95)
        >>> [round(v, 3) for v in obj.value(torch.tensor([0.99, 0.94]), torch.zeros(2)).tolist()]
        [-0.0, -2.127]
    """

    name = "fastest-above"

    def __init__(self, floor: float = 0.95, quantile: float | None = None) -> None:
        f = float(floor)
        if not 0.0 < f < 1.0:
            raise InvalidInput(f"floor={floor!r} is outside (0, 1)")
        if quantile is not None:
            if isinstance(quantile, bool) or not isinstance(quantile, (int, float)):
                raise InvalidInput(f"quantile={quantile!r} is not a number in (0, 0.5)")
            if not 0.0 < float(quantile) < 0.5:
                raise InvalidInput(f"quantile={quantile!r} is outside (0, 0.5)")
            quantile = float(quantile)
        self.floor = f
        self.quantile = quantile
        self.penalty = 10.0 / (1.0 - f)
        self.width = (1.0 - f) / 10.0

    def value(self, p: Tensor, log_t: Tensor) -> Tensor:
        """``-log_t - K w softplus((floor - p) / w)``."""
        shortfall = self.width * torch.nn.functional.softplus((self.floor - p) / self.width)
        return -log_t - self.penalty * shortfall

    @property
    def latent_floor(self) -> float:
        """``Phi^-1(floor)``: the latent value at which a throw reaches the floor."""
        from statistics import NormalDist

        return NormalDist().inv_cdf(self.floor)

    def constrained_probability(self, model: Any, X: Tensor, p: Tensor) -> Tensor:
        """What the floor constrains at ``X`` (``b x d``): ``p`` itself, or its lower bound.

        Args:
            model: The fitted success model.
            X: Joint points, shape ``b x d``.
            p: The mean success probability at ``X``, shape ``b``.

        Raises:
            InvalidInput: With a quantile, for a model without a credible band (the MLP).
        """
        if self.quantile is None:
            return p
        try:
            lower, _ = model.interval(X, level=1.0 - 2.0 * self.quantile)
        except NotImplementedError:
            raise InvalidInput(
                f"fastest-above with quantile={self.quantile} needs a model with a credible "
                f"band; model {getattr(model, 'name', model)!r} has none"
            ) from None
        return lower

    def __repr__(self) -> str:
        q = "" if self.quantile is None else f", quantile={self.quantile}"
        return f"FastestAbove(floor={self.floor}{q})"


class ObjectiveValue(AcquisitionFunction):
    """An objective's value of an acquisition function at ``X`` (``b x 1 x d``), shape ``b``.

    Args:
        acqf: The acquisition function (values on ``scale``).
        scale: ``"probability"`` or ``"latent"`` (``Phi`` maps it to a probability).
        objective: The objective.
        cycle: The fitted cycle-time model.
    """

    def __init__(
        self, acqf: AcquisitionFunction, scale: str, objective: Objective, cycle: Any
    ) -> None:
        super().__init__(model=acqf.model)
        if scale not in ("probability", "latent"):
            raise InvalidInput(f"scale={scale!r} is not 'probability' or 'latent'")
        self.acqf = acqf
        self.scale = scale
        self.objective = objective
        self.cycle = cycle

    @one_point_batches
    def forward(self, X: Tensor) -> Tensor:
        """Evaluate the objective at each of the ``b`` points."""
        v = self.acqf(X)
        p = normal_cdf(v) if self.scale == "latent" else v
        flat = X.squeeze(-2)
        if self.scale == "probability" and isinstance(self.objective, FastestAbove):
            p = self.objective.constrained_probability(self.acqf.model, flat, p)
        log_t, _ = self.cycle.log_time(flat)
        return self.objective.value(p, log_t)


#: Objectives by name: ``name -> builder(**options)``.
OBJECTIVES: dict[str, type[Objective]] = {
    "success": Success,
    "throughput": Throughput,
    "fastest-above": FastestAbove,
}


def make_objective(objective: str | Objective | None = None, **options: Any) -> Objective:
    """An objective by name (``"success"``, ``"throughput"``, ``"fastest-above"``) or as given.

    Args:
        objective: A name, an :class:`Objective` (returned as is) or None (``success``).
        **options: The objective's options (``floor`` and ``quantile`` for
            ``fastest-above``).

    Raises:
        InvalidInput: For an unknown name or an option the objective does not take.

    Example:
        >>> make_objective("fastest-above", floor=0.9)
        FastestAbove(floor=0.9)
    """
    if isinstance(objective, Objective):
        if options:
            raise InvalidInput(f"options {sorted(options)} given with a built objective")
        return objective
    name = "success" if objective is None else str(objective)
    if name not in OBJECTIVES:
        raise InvalidInput(f"unknown objective {name!r}; known: {', '.join(OBJECTIVES)}")
    try:
        return OBJECTIVES[name](**options)
    except TypeError:
        raise InvalidInput(
            f"objective {name!r} does not take the option(s) {', '.join(sorted(options))}"
        ) from None

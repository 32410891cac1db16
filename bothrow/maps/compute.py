"""The maps' computation: a fitted controller evaluated along the context and over the actions.

Everything here returns plain data (numpy arrays in dataclasses); :mod:`bothrow.maps.files`
writes it and :mod:`bothrow.maps.plot` draws it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from bothrow.controller import Controller
from bothrow.errors import InvalidInput

__all__ = [
    "DistanceMap",
    "Evaluation",
    "HeatMap",
    "UNSURE_WIDTH",
    "Truth",
    "UncertaintyMap",
    "band_name",
    "calibration",
    "distance_map",
    "evaluate",
    "uncertainty_map",
]

#: A true success probability: ``truth(S, A)`` with contexts ``n x d_s`` and actions ``n x d_a``
#: in SI units, returning ``n`` probabilities (e.g. a simulator's ``success_probability``).
Truth = Callable[[np.ndarray, np.ndarray], np.ndarray]

_CHUNK = 4096

#: The controller is unsure of a throw whose band of ``P(success)`` is wider than this (the
#: 5-95% band: wider than 0.2 means it cannot tell 0.7 from 0.9). Below it everywhere, no throw
#: is worth making to learn (:meth:`UncertaintyMap.teaches_most`); the maps and the dashboard
#: both mark "unsure" with it.
UNSURE_WIDTH = 0.2


@dataclass(frozen=True)
class Evaluation:
    """A model's view of ``n`` joint points.

    Attributes:
        probability: Mean ``P(success)``, shape ``n``.
        latent_mean: Posterior mean of the latent function, shape ``n``.
        latent_std: Its standard deviation (zero without uncertainty), shape ``n``.
        lower: Lower end of the credible band, shape ``n`` (None without uncertainty).
        upper: Upper end of the band, shape ``n`` (None without uncertainty).
    """

    probability: np.ndarray
    latent_mean: np.ndarray
    latent_std: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None


def evaluate(controller: Controller, S: Any, A: Any, level: float = 0.9) -> Evaluation:
    """Evaluate the controller's model at contexts ``S`` and actions ``A`` (SI units).

    Points are evaluated in chunks, with flat ``n x d`` inputs (botorch posteriors are much
    slower on ``n x 1 x d``).

    Args:
        controller: A controller with a fitted model.
        S: Contexts, shape ``n x d_s`` (or ``n`` for a 1-D context).
        A: Actions, shape ``n x d_a``.
        level: Mass inside the credible band, in (0, 1).

    Returns:
        The :class:`Evaluation` at the ``n`` points.

    Raises:
        InvalidInput: If the model is not fitted, ``level`` is outside (0, 1), or a point is
            outside the spaces.
    """
    _check_level(level)
    model = controller.model
    if not model.is_fitted:
        raise InvalidInput("the controller has no fitted model yet: observe some throws first")
    X = torch.as_tensor(controller.space.joint_unit(S, A), dtype=torch.float64)
    prob, mean, std, lo, hi = [], [], [], [], []
    with torch.no_grad():
        for start in range(0, X.shape[0], _CHUNK):
            Xc = X[start : start + _CHUNK]
            prob.append(model.probability(Xc).reshape(-1).numpy())
            m, s = model.latent(Xc)
            mean.append(m.reshape(-1).numpy())
            std.append(s.reshape(-1).numpy())
            if model.has_uncertainty:
                low, high = model.interval(Xc, level)
                lo.append(low.reshape(-1).numpy())
                hi.append(high.reshape(-1).numpy())
    cat = np.concatenate
    return Evaluation(
        cat(prob),
        cat(mean),
        cat(std),
        cat(lo) if model.has_uncertainty else None,
        cat(hi) if model.has_uncertainty else None,
    )


def _check_level(level: float) -> None:
    if not (isinstance(level, (int, float)) and 0.0 < float(level) < 1.0):
        raise InvalidInput(f"level={level!r} is outside (0, 1)")


@dataclass
class HeatMap:
    """``P(success)`` over the context and one action dimension, the others at their best.

    Attributes:
        action: Name of the action dimension on the vertical axis.
        unit: Its unit (SI).
        contexts: Mapped context coordinate along the horizontal axis, shape ``m``.
        values: Action values along the vertical axis, shape ``k``.
        probability: Mean probability, shape ``k x m``.
        latent_std: Latent standard deviation, shape ``k x m``.
        lower: Lower band, shape ``k x m`` (None without uncertainty).
        upper: Upper band, shape ``k x m`` (None without uncertainty).
        true_probability: The truth at the same points, shape ``k x m`` (None without one).
    """

    action: str
    unit: str
    contexts: np.ndarray
    values: np.ndarray
    probability: np.ndarray
    latent_std: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    true_probability: np.ndarray | None = None

    @property
    def band_width(self) -> np.ndarray | None:
        """``upper - lower``: the uncertainty of the probability (None without a band)."""
        if self.lower is None or self.upper is None:
            return None
        return self.upper - self.lower


@dataclass
class UncertaintyMap:
    """What a controller believes along the conveyor width (see :func:`uncertainty_map`).

    Contexts and actions are in SI units. For a multi-dimensional context, the map runs along
    ``context_name`` with the other context dimensions held at ``context_fixed``.

    Attributes:
        controller: The controller's name.
        model: The model's name.
        n_observations: Known outcomes the model was fitted on.
        has_uncertainty: Whether the model has a credible band.
        level: Mass inside the band (0.9: the 5-95% band).
        context_name: Name of the mapped context dimension.
        context_unit: Its unit.
        contexts: Full context points of the grid, shape ``m x d_s``.
        action_names: Action dimension names.
        action_units: Action units.
        best_actions: Greedy action at each context, shape ``m x d_a``.
        probability: Mean ``P(success)`` at the greedy action, shape ``m``.
        latent_mean: Latent posterior mean there, shape ``m``.
        latent_std: Latent posterior standard deviation there, shape ``m``.
        lower: Lower end of the band, shape ``m`` (None without uncertainty).
        upper: Upper end of the band, shape ``m`` (None without uncertainty).
        true_probability: The truth at the greedy action, shape ``m`` (None without one).
        heat: Heat maps, one per action dimension.
        observed_contexts: Contexts of the observed throws, shape ``n x d_s``.
        observed_actions: Their actions, shape ``n x d_a``.
        observed_outcomes: Their outcomes (1 success, 0 failure), shape ``n``.
        context_axis: Index of the mapped context dimension.
        truth_tolerance: Slack of the tolerant coverage (see :func:`calibration`).
        meta: Free-form provenance (cell, seed, command, ...), saved with the map.
        objective: What the greedy action maximises (:mod:`bothrow.objectives`).
        cycle_time: The learnt cycle time at the greedy action, s, shape ``m`` (None when the
            model carries no cycle-time model: objective ``success``, or no cycle times yet).
        true_cycle_time: The simulator's cycle time there, s, shape ``m`` (None without one).
    """

    controller: str
    model: str
    n_observations: int
    has_uncertainty: bool
    level: float
    context_name: str
    context_unit: str
    contexts: np.ndarray
    action_names: tuple[str, ...]
    action_units: tuple[str, ...]
    best_actions: np.ndarray
    probability: np.ndarray
    latent_mean: np.ndarray
    latent_std: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    true_probability: np.ndarray | None
    heat: list[HeatMap]
    observed_contexts: np.ndarray
    observed_actions: np.ndarray
    observed_outcomes: np.ndarray
    context_axis: int = 0
    truth_tolerance: float = 0.01
    meta: dict[str, Any] = field(default_factory=dict)
    objective: str = "success"
    cycle_time: np.ndarray | None = None
    true_cycle_time: np.ndarray | None = None

    @property
    def s(self) -> np.ndarray:
        """The mapped context coordinate of every grid point, shape ``m``."""
        return self.contexts[:, self.context_axis]

    @property
    def band_width(self) -> np.ndarray | None:
        """Width of the credible band of ``P(success)``, shape ``m`` (None without one)."""
        if self.lower is None or self.upper is None:
            return None
        return self.upper - self.lower

    def teaches_most(
        self, share: float = 0.1, min_width: float = UNSURE_WIDTH
    ) -> np.ndarray | None:
        """Where throws would teach the controller most: where it is unsure, and most so.

        The band of ``P(success)`` at the greedy action is where the controller is least sure
        of the throw it would make; an outcome there narrows it most. The operator's reading of
        the latent posterior standard deviation, in the probability's own units. The marked
        contexts are the widest ``share`` of the belt among those where the controller is
        unsure (band wider than ``min_width``): early in a run, the widest tenth rather than the
        whole belt; once the band is narrow everywhere, none. The maps (:func:`plot_map`) and
        the dashboard mark the same contexts.

        Args:
            share: Fraction of the grid marked at most: the points whose band is at least as
                wide as the ``1 - share`` quantile of the band widths.
            min_width: Least band width marked (:data:`UNSURE_WIDTH`; 0 marks the widest
                ``share`` whatever its width).

        Returns:
            A boolean mask over the grid, shape ``m`` (None without a band).

        Raises:
            InvalidInput: For a ``share`` outside (0, 1] or a negative ``min_width``.
        """
        if not 0.0 < share <= 1.0:
            raise InvalidInput(f"share={share!r} must be in (0, 1]")
        if not min_width >= 0.0:
            raise InvalidInput(f"min_width={min_width!r} must be >= 0")
        width = self.band_width
        if width is None:
            return None
        return (width >= np.quantile(width, 1.0 - share)) & (width > min_width)

    @property
    def context_columns(self) -> list[str]:
        """Column names of the context points (the mapped one by its name)."""
        d_s = self.contexts.shape[1]
        if d_s == 1:
            return [self.context_name]
        return [self.context_name if i == self.context_axis else f"context_{i}" for i in range(d_s)]

    def calibration(self) -> dict[str, Any]:
        """Calibration against the truth; see :func:`calibration`.

        Raises:
            InvalidInput: If the map has no truth.
        """
        if self.true_probability is None:
            raise InvalidInput("this map has no true probability: pass truth= to uncertainty_map")
        out: dict[str, Any] = {
            "level": self.level,
            "best_action": calibration(
                self.probability,
                self.true_probability,
                self.lower,
                self.upper,
                self.truth_tolerance,
            ),
        }
        if self.heat and all(h.true_probability is not None for h in self.heat):

            def flat(attr: str) -> np.ndarray | None:
                parts = [getattr(h, attr) for h in self.heat]
                return None if parts[0] is None else np.concatenate([v.ravel() for v in parts])

            out["heat"] = calibration(
                flat("probability"),  # type: ignore[arg-type]
                flat("true_probability"),  # type: ignore[arg-type]
                flat("lower"),
                flat("upper"),
                self.truth_tolerance,
            )
        return out

    def summary(self) -> dict[str, Any]:
        """Plain-data summary: names, sizes, the probability range and calibration if known."""
        out: dict[str, Any] = {
            "controller": self.controller,
            "model": self.model,
            "n_observations": self.n_observations,
            "has_uncertainty": self.has_uncertainty,
            "level": self.level,
            "band": band_name(self.level) if self.has_uncertainty else None,
            "context": {"name": self.context_name, "unit": self.context_unit},
            "n_contexts": int(self.contexts.shape[0]),
            "mean_probability": float(np.mean(self.probability)),
            "min_probability": float(np.min(self.probability)),
            "mean_latent_std": float(np.mean(self.latent_std)),
            "max_latent_std": float(np.max(self.latent_std)),
            "meta": self.meta,
        }
        width = self.band_width
        if self.has_uncertainty and width is not None:
            out["mean_band_width"] = float(np.mean(width))
            i = int(np.argmax(width))
            out["widest_band"] = {"context": float(self.s[i]), "width": float(width[i])}
        if self.true_probability is not None:
            out["mean_true_probability"] = float(np.mean(self.true_probability))
            out["calibration"] = self.calibration()
        out["objective"] = self.objective
        if self.cycle_time is not None:
            out["mean_cycle_time_s"] = float(np.mean(self.cycle_time))
        if self.true_cycle_time is not None:
            out["mean_true_cycle_time_s"] = float(np.mean(self.true_cycle_time))
        return out


def calibration(
    probability: np.ndarray,
    truth: np.ndarray,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    tolerance: float = 0.01,
) -> dict[str, Any]:
    """How well predicted probabilities match the true ones.

    A probit band ``[Phi(mu - z sigma), Phi(mu + z sigma)]`` never contains a true
    probability of exactly 0 or 1 (the projectile world is full of them), so coverage is also
    reported with a tolerance: a point counts as covered when the truth lies within
    ``tolerance`` of the band.

    Args:
        probability: Predicted mean probabilities, shape ``n``.
        truth: True probabilities at the same points, shape ``n``.
        lower: Lower ends of the credible band (None: no band).
        upper: Upper ends of the credible band.
        tolerance: Slack of ``coverage_tol`` (e.g. the truth's own Monte Carlo error).

    Returns:
        ``n``; ``mae`` (mean absolute error); ``max_abs_error``; ``bias`` (mean of predicted
        minus true); and with a band, ``coverage`` (fraction of points whose true probability
        lies inside the band), ``coverage_tol`` (within ``tolerance`` of it), ``tolerance``,
        ``coverage_interior`` over the ``n_interior`` points whose truth lies in (0.05, 0.95)
        (where a probit band can cover it) and ``mean_band_width``. The coverages are None
        without a band.

    Example:
        >>> import numpy as np
        >>> c = calibration(np.array([0.5, 0.9]), np.array([0.6, 0.9]),
        ...                 np.array([0.4, 0.8]), np.array([0.55, 0.95]))
        >>> round(c["mae"], 3), c["coverage"]
        (0.05, 0.5)
    """
    p = np.asarray(probability, dtype=np.float64).ravel()
    t = np.asarray(truth, dtype=np.float64).ravel()
    if p.shape != t.shape or p.size == 0:
        raise InvalidInput(f"probability {p.shape} and truth {t.shape} must be equal, non-empty")
    err = p - t
    out: dict[str, Any] = {
        "n": int(p.size),
        "mae": float(np.mean(np.abs(err))),
        "max_abs_error": float(np.max(np.abs(err))),
        "bias": float(np.mean(err)),
        "coverage": None,
        "coverage_tol": None,
        "tolerance": float(tolerance),
        "coverage_interior": None,
        "n_interior": 0,
    }
    if lower is not None and upper is not None:
        lo = np.asarray(lower, dtype=np.float64).ravel()
        hi = np.asarray(upper, dtype=np.float64).ravel()
        inside = (t >= lo) & (t <= hi)
        out["coverage"] = float(np.mean(inside))
        out["coverage_tol"] = float(np.mean((t >= lo - tolerance) & (t <= hi + tolerance)))
        interior = (t > 0.05) & (t < 0.95)
        out["n_interior"] = int(interior.sum())
        out["coverage_interior"] = float(np.mean(inside[interior])) if interior.any() else None
        out["mean_band_width"] = float(np.mean(hi - lo))
    return out


def band_name(level: float) -> str:
    """The band's percentiles as people write them: ``band_name(0.9) == "5-95%"``."""
    lo = 100.0 * (1.0 - level) / 2.0
    return f"{lo:g}-{100.0 - lo:g}%"


def _context_grid(controller: Controller, n: int, axis: int, fixed: Any) -> np.ndarray:
    box = controller.space.context
    if not (isinstance(axis, int) and 0 <= axis < box.dim):
        raise InvalidInput(f"context_axis={axis!r} is not one of 0..{box.dim - 1}")
    base = 0.5 * (box.lower_array + box.upper_array) if fixed is None else box.validate(fixed)
    S = np.repeat(base[None, :], n, axis=0)
    S[:, axis] = np.linspace(box.lower[axis], box.upper[axis], n)
    return S


def _best_actions(controller: Controller, S: np.ndarray, seed: int) -> np.ndarray:
    # A generator of its own: the map must not advance the controller's random state, or mapping
    # a run half-way would change the rest of it.
    return controller.best_many(S, rng=np.random.default_rng(seed))


def uncertainty_map(
    controller: Controller,
    n_contexts: int = 201,
    level: float = 0.9,
    truth: Truth | None = None,
    truth_tolerance: float = 0.01,
    n_action: int = 41,
    n_heat_contexts: int = 51,
    heat_truth: bool = True,
    context_axis: int = 0,
    context_fixed: Any = None,
    seed: int = 0,
    meta: dict[str, Any] | None = None,
    cycle_truth: Any = None,
) -> UncertaintyMap:
    """Map a fitted controller along the context (the conveyor width).

    Args:
        controller: A controller with a fitted model (any :class:`SuccessModel`).
        n_contexts: Points of the fine context grid (the greedy-action curves).
        level: Mass inside the credible band (0.9: the 5-95% band).
        truth: The true success probability, ``truth(S, A) -> n`` (SI units), for calibration.
        truth_tolerance: Slack of the tolerant coverage (e.g. a Monte Carlo truth's error).
        n_action: Points along each action dimension of the heat maps.
        n_heat_contexts: Context points of the heat maps (a sub-grid of the fine grid, so the
            greedy actions are shared); 0 skips the heat maps.
        heat_truth: Evaluate the truth on the heat maps too (costly for a Monte Carlo truth).
        context_axis: Which context dimension the map runs along.
        context_fixed: Values of the other context dimensions (default: the box centre).
        seed: Seed of the greedy optimiser's restarts (the controller's own generator is not
            touched).
        meta: Provenance saved with the map.
        cycle_truth: The true cycle time of actions, ``cycle_truth(A) -> m`` (s), shown beside
            the learnt one (a simulator's ``mean_cycle_time``).

    Returns:
        The :class:`UncertaintyMap`.

    Raises:
        InvalidInput: If the model is not fitted or an argument is out of range.
    """
    _check_level(level)
    if not controller.model.is_fitted:
        raise InvalidInput("the controller has no fitted model yet: observe some throws first")
    if int(n_contexts) < 2:
        raise InvalidInput(f"n_contexts={n_contexts!r} must be at least 2")
    if int(n_action) < 2 or int(n_heat_contexts) < 0 or int(n_heat_contexts) == 1:
        raise InvalidInput(
            f"n_action={n_action!r} must be >= 2 and n_heat_contexts={n_heat_contexts!r} 0 or >= 2"
        )
    space = controller.space
    box = space.context
    S = _context_grid(controller, int(n_contexts), context_axis, context_fixed)
    A = _best_actions(controller, S, seed)
    ev = evaluate(controller, S, A, level)
    true_p = None if truth is None else _call_truth(truth, S, A)

    heat: list[HeatMap] = []
    if n_heat_contexts:
        idx = np.unique(np.linspace(0, len(S) - 1, int(n_heat_contexts)).round().astype(int))
        heat = [
            _heat(
                controller,
                S[idx],
                A[idx],
                j,
                int(n_action),
                level,
                truth if heat_truth else None,
                context_axis,
            )
            for j in range(space.action.dim)
        ]

    X, y = controller.training_data()
    Xn = X.numpy()
    d_s = box.dim
    return UncertaintyMap(
        controller=controller.name,
        model=controller.model.name,
        n_observations=controller.n_observations,
        has_uncertainty=bool(controller.model.has_uncertainty),
        level=float(level),
        context_name=box.names[context_axis],
        context_unit=box.units[context_axis],
        contexts=S,
        action_names=space.action.names,
        action_units=space.action.units,
        best_actions=A,
        probability=ev.probability,
        latent_mean=ev.latent_mean,
        latent_std=ev.latent_std,
        lower=ev.lower,
        upper=ev.upper,
        true_probability=true_p,
        heat=heat,
        observed_contexts=box.from_unit(Xn[:, :d_s]).reshape(-1, d_s),
        observed_actions=space.action.from_unit(Xn[:, d_s:]).reshape(-1, space.action.dim),
        observed_outcomes=y.numpy().astype(np.float64),
        context_axis=context_axis,
        truth_tolerance=float(truth_tolerance),
        meta=dict(meta or {}),
        objective=controller.objective.name,
        cycle_time=_cycle_time(controller, S, A),
        true_cycle_time=None if cycle_truth is None else np.asarray(cycle_truth(A), dtype=float),
    )


def _cycle_time(controller: Controller, S: np.ndarray, A: np.ndarray) -> np.ndarray | None:
    """The controller's learnt cycle time at ``(S, A)``, s (None without a cycle-time model)."""
    if getattr(controller.model, "cycle", None) is None:
        return None
    return np.asarray(controller.cycle_time(S, A), dtype=float).reshape(-1)


def _call_truth(truth: Truth, S: np.ndarray, A: np.ndarray) -> np.ndarray:
    # Simulators of a 1-D context take contexts of shape n; richer ones n x d_s.
    arg = S[:, 0] if S.shape[1] == 1 else S
    p = np.asarray(truth(arg, A), dtype=np.float64).reshape(-1)
    if p.shape != (S.shape[0],):
        raise InvalidInput(f"truth returned shape {p.shape}; expected ({S.shape[0]},)")
    return p


def _heat(
    controller: Controller,
    S: np.ndarray,
    A: np.ndarray,
    j: int,
    k: int,
    level: float,
    truth: Truth | None,
    axis: int,
) -> HeatMap:
    action = controller.space.action
    values = np.linspace(action.lower[j], action.upper[j], k)
    m = S.shape[0]
    # Row-major k x m: row i is action value i across all contexts.
    SS = np.tile(S, (k, 1))
    AA = np.tile(A, (k, 1))
    AA[:, j] = np.repeat(values, m)
    ev = evaluate(controller, SS, AA, level)

    def grid(v: np.ndarray | None) -> np.ndarray | None:
        return None if v is None else v.reshape(k, m)

    return HeatMap(
        action=action.names[j],
        unit=action.units[j],
        contexts=S[:, axis],
        values=values,
        probability=ev.probability.reshape(k, m),
        latent_std=ev.latent_std.reshape(k, m),
        lower=grid(ev.lower),
        upper=grid(ev.upper),
        true_probability=None if truth is None else grid(_call_truth(truth, SS, AA)),
    )


# -- the paper's Fig. 5 ------------------------------------------------------------------------


@dataclass
class DistanceMap:
    """``P(success)`` at the greedy action against the distance from the bucket (Fig. 5).

    Attributes:
        distance: Distance from the bucket's near wall, ``bucket_near - s``, m, shape ``m``.
        contexts: The contexts, m, shape ``m``.
        inside: Whether each context lies on the belt (inside the context box), shape ``m``.
        best_actions: Greedy actions, shape ``m x d_a``.
        probability: Mean probability, shape ``m``.
        lower: Lower band (None without uncertainty).
        upper: Upper band (None without uncertainty).
        true_probability: The truth (None without one, and NaN off the belt).
        level: Band mass.
        bucket_near: Position of the bucket's near wall, m.
        model: The model's name.
        n_observations: Training set size.
        controller: The controller's name (a preset's, such as ``gp-ucb``).
    """

    distance: np.ndarray
    contexts: np.ndarray
    inside: np.ndarray
    best_actions: np.ndarray
    probability: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    true_probability: np.ndarray | None
    level: float
    bucket_near: float
    model: str
    n_observations: int
    controller: str = ""


def distance_map(
    controller: Controller,
    bucket_near: float,
    n: int = 201,
    extend: float = 0.0,
    level: float = 0.9,
    truth: Truth | None = None,
    seed: int = 0,
    base: UncertaintyMap | None = None,
) -> DistanceMap:
    """The paper's Fig. 5: probability at the greedy action against the distance to the bucket.

    The distance is ``bucket_near - s`` for a 1-D context ``s`` (the bucket on the ``+`` side).
    With ``extend > 0`` the grid reaches ``extend`` metres beyond each end of the belt: the
    model extrapolates there (the paper's figure shows the probability falling off outside the
    range of possible throws); the truth is only evaluated on the belt.

    Args:
        controller: A controller with a fitted model and a 1-D context.
        bucket_near: Lateral position of the bucket's near wall, m.
        n: Grid points.
        extend: Extrapolation beyond the context box on each side, m (>= 0).
        level: Band mass.
        truth: True success probability ``truth(S, A)`` (SI), evaluated on the belt.
        seed: Seed of the optimiser's restarts.
        base: A map of the same controller: its grid, greedy actions and truth are reused on
            the belt (``n`` is then ignored there) and only the extension is optimised.

    Raises:
        InvalidInput: For a multi-dimensional context, an unfitted model or bad arguments.
    """
    _check_level(level)
    space = controller.space
    if space.context.dim != 1:
        raise InvalidInput(f"distance_map needs a 1-D context; this space has {space.context.dim}")
    if not controller.model.is_fitted:
        raise InvalidInput("the controller has no fitted model yet: observe some throws first")
    if not (math.isfinite(extend) and extend >= 0.0) or int(n) < 2:
        raise InvalidInput(f"extend={extend!r} must be >= 0 and n={n!r} >= 2")
    lo, hi = space.context.lower[0], space.context.upper[0]
    model = controller.model
    if base is None:
        s = np.linspace(lo - extend, hi + extend, int(n))
        todo = np.ones(s.shape, dtype=bool)
    else:
        if base.n_observations != controller.n_observations or base.model != model.name:
            raise InvalidInput("base= must be a map of this controller in its current state")
        step = float(base.s[1] - base.s[0])
        k = int(math.ceil(extend / step - 1e-9)) if extend > 0 else 0
        s = np.concatenate(
            [lo - step * np.arange(k, 0, -1), base.s, hi + step * np.arange(1, k + 1)]
        )
        todo = np.ones(s.shape, dtype=bool)
        todo[k : k + len(base.s)] = False
    inside = (s >= lo) & (s <= hi)
    A = np.empty((len(s), space.action.dim))
    if base is not None:
        A[~todo] = base.best_actions
    if todo.any():
        # Off the belt the contexts are outside the box, so the optimiser is called on the
        # model directly (the context columns stay pinned at unit-cube values < 0 or > 1).
        U = torch.as_tensor(space.context.to_unit(s[todo, None]), dtype=torch.float64)
        rng = np.random.default_rng(seed)
        A_u = controller.greedy.choose_many(model, U, space.action.dim, rng)
        A[todo] = space.action.clip(space.action.from_unit(A_u.numpy()))
    U_all = torch.as_tensor(space.context.to_unit(s[:, None]), dtype=torch.float64)
    X = torch.cat([U_all, torch.as_tensor(space.action.to_unit(A), dtype=torch.float64)], dim=1)
    with torch.no_grad():
        p = model.probability(X).reshape(-1).numpy()
        band = model.interval(X, level) if model.has_uncertainty else None
    true_p = None
    if truth is not None:
        true_p = np.full(s.shape, np.nan)
        if base is not None and base.true_probability is not None:
            true_p[~todo] = base.true_probability
        need = inside & np.isnan(true_p)
        if need.any():
            true_p[need] = _call_truth(truth, s[need, None], A[need])
    return DistanceMap(
        distance=bucket_near - s,
        contexts=s,
        inside=inside,
        best_actions=A,
        probability=p,
        lower=None if band is None else band[0].reshape(-1).numpy(),
        upper=None if band is None else band[1].reshape(-1).numpy(),
        true_probability=true_p,
        level=float(level),
        bucket_near=float(bucket_near),
        model=model.name,
        n_observations=controller.n_observations,
        controller=controller.name,
    )

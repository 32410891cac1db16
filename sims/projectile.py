"""The paper's simulator: projectile motion of an object released by the throwing move.

Assumptions, as in the paper: (1) projectile motion with no air friction; (2) the gripper really
opens 80-90 ms (uniform) after the open command sent at ``t``; (3) the move obeys the robot's
speed and acceleration limits (:class:`~sims.motion.ThrowMove`).

Geometry (the vertical plane across the belt; ``x`` lateral from the belt's centre line, ``h``
height above the belt surface): the object is held at ``(s, pick_height)``; the bucket stands on
the ``+`` side, its opening spans ``[bucket_near, bucket_far]`` at the rim height ``rim_height``
(below the belt). A throw succeeds when the object's centre crosses the rim plane, descending,
at least one object radius inside both walls. The defaults give every context in [-0.2, 0.2] m
actions that succeed with probability 1, while a uniformly random action succeeds ~20% of the
time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bothrow.space import Space, paper_space
from bothrow.types import Outcome
from sims.drift import Drift, as_drift, drifted
from sims.motion import ThrowMove

__all__ = ["ProjectileCell", "ProjectileConfig"]

GRAVITY = 9.81


@dataclass(frozen=True)
class ProjectileConfig:
    """Geometry and physics of the projectile world (SI units).

    Args:
        move: The throwing move and gripper release model.
        bucket_near: Lateral position of the bucket's near inner wall, m.
        bucket_far: Lateral position of the bucket's far inner wall, m.
        rim_height: Height of the bucket's rim relative to the belt surface, m.
        object_radius: Radius of the thrown object, m.
        gravity: Gravitational acceleration, m/s^2.
    """

    move: ThrowMove = field(default_factory=ThrowMove)
    bucket_near: float = 0.25
    bucket_far: float = 0.40
    rim_height: float = -0.10
    object_radius: float = 0.015
    gravity: float = GRAVITY

    @classmethod
    def drawn(
        cls,
        description: Any,
        rng: np.random.Generator,
        profile: str | None = None,
        release_latency: tuple[float, float] | None = None,
    ) -> ProjectileConfig:
        """A cell drawn from a cell description's prior (a new cell as it may really be).

        The fixed geometry is the description's; the bucket walls, release latency and
        spread, and the speed and acceleration limits are drawn uniformly from its priors.

        Args:
            description: A :class:`bothrow.physics.CellDescription`.
            rng: Source of the draw.
            profile: Motion law of the drawn robot (the description's by default): another
                law makes a world whose physics the model does not have.
            release_latency: Draw the release latency from this range (s) instead of the
                prior's (e.g. outside the prior's bulk).
        """
        theta = description.sample_theta(rng)
        latency = float(theta["release_latency"])
        if release_latency is not None:
            latency = float(rng.uniform(*release_latency))
        half = 0.5 * float(theta["release_spread"])
        move = ThrowMove(
            pick_height=description.pick_height,
            latency=description.move_latency,
            max_speed=float(theta["max_speed"]),
            max_acceleration=float(theta["max_acceleration"]),
            delay_low=latency - half,
            delay_high=latency + half,
            profile=profile or description.motion,
        )
        return cls(
            move=move,
            bucket_near=float(theta["bucket_near"]),
            bucket_far=float(theta["bucket_far"]),
            rim_height=description.rim_height,
            object_radius=description.object_radius,
            gravity=description.gravity,
        )


class ProjectileCell:
    """The paper's projectile simulator, a Cell.

    Args:
        seed: Seed or generator for contexts and release delays.
        config: Geometry and physics (before any drift).
        space: Context and action spaces (the paper preset by default).
        drift: A drift scenario (:class:`~sims.drift.Drift`, or ``KIND@THROW`` such as
            ``"step-delay@1000"``): the cell changes from that throw on. None: it never does.
        drift_size: Size of the drift (s or m; the kind's default when None).
        drift_throws: Length of a ``ramp-delay`` drift, throws (2,000 when None).

    Example:
        >>> cell = ProjectileCell(seed=0)
        >>> s = cell.next_object()
        >>> cell.throw(s, [0.08, 0.07, 0.06]).name in ("SUCCESS", "FAILURE")
        True
    """

    name = "projectile"

    def __init__(
        self,
        seed: int | np.random.Generator | None = None,
        config: ProjectileConfig | None = None,
        space: Space | None = None,
        drift: Drift | str | None = None,
        drift_size: float | None = None,
        drift_throws: int | None = None,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        #: The cell before any drift.
        self.base_config = config or ProjectileConfig()
        self.drift = as_drift(drift, drift_size, drift_throws)
        #: Throws made so far (a drift counts from them).
        self.throws_made = 0
        #: The cell as the next throw meets it.
        self.config = drifted(self.base_config, self.drift, 1)
        self.space = space or paper_space()
        #: Stones at rest in the bucket (dicts for :func:`sims.bucket_view.render_bucket`).
        self.bucket: list[dict[str, Any]] = []
        #: Stones that missed, where they crossed the rim's height (shown with an apron).
        self.missed: list[dict[str, Any]] = []

    def next_object(self) -> float:
        """Draw the next object's lateral position, uniform over the context box, m."""
        return float(self.space.context.sample(self.rng)[0])

    def advance(self, throws: int) -> None:
        """Count ``throws`` more throws as made (a resumed run's earlier throws) for the drift."""
        self.throws_made += int(throws)
        self.config = drifted(self.base_config, self.drift, self.throws_made + 1)

    def landing(self, S: Any, A: Any, delay: Any) -> np.ndarray:
        """Lateral position where the object's centre crosses the rim plane, m.

        Args:
            S: Contexts, shape ``n`` (broadcasts).
            A: Actions ``(t, y, z)``, shape ``n x 3``.
            delay: Release delays after the open command, s (broadcasts against ``n``).
        """
        A = np.asarray(A, dtype=np.float64)
        c = self.config
        x, h, vx, vh = c.move.release(np.asarray(S), A[..., 1], A[..., 2], A[..., 0], delay)
        # Descending root of h + vh T - g T^2 / 2 = rim_height; the rim is below every release.
        flight = (vh + np.sqrt(vh**2 + 2.0 * c.gravity * (h - c.rim_height))) / c.gravity
        return x + vx * flight

    def _margin(self, x_land: np.ndarray) -> np.ndarray:
        c = self.config
        return np.minimum(
            x_land - (c.bucket_near + c.object_radius), (c.bucket_far - c.object_radius) - x_land
        )

    def simulate(self, S: Any, A: Any, rng: np.random.Generator | None = None) -> np.ndarray:
        """Throw a batch (vectorised): success flags of shape ``n``.

        Args:
            S: Contexts, shape ``n``.
            A: Actions, shape ``n x 3``.
            rng: Generator for the delays (the cell's own by default).
        """
        S = np.asarray(S, dtype=np.float64).reshape(-1)
        rng = self.rng if rng is None else rng
        delay = self.config.move.sample_delay(rng, S.shape[0])
        return self._margin(self.landing(S, A, delay)) > 0.0

    def mean_cycle_time(self, A: Any, nodes: int = 65) -> np.ndarray:
        """Expected cycle time of actions (``n x 3``), averaged over the release delay, s."""
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        m = self.config.move
        delays = np.linspace(m.delay_low, m.delay_high, nodes)[None, :]
        T = m.cycle_time(A[:, 1:2], A[:, 2:3], A[:, 0:1], delays)
        return np.asarray(T).mean(axis=1)

    def success_probability(self, S: Any, A: Any, nodes: int = 65) -> np.ndarray:
        """Exact success probability of actions, integrating the uniform release delay.

        The landing point is smooth in the delay, so the set of delays that succeed is found on
        a grid of ``nodes`` delays with its boundaries placed by linear interpolation of the
        margin to the nearest wall (error ``O(h^2)``, below 1e-4 at the default).

        Args:
            S: Contexts, shape ``n`` (or a scalar).
            A: Actions, shape ``n x 3`` (or ``3``).
            nodes: Grid size over the delay interval.

        Returns:
            Probabilities, shape ``n``.
        """
        S = np.atleast_1d(np.asarray(S, dtype=np.float64)).reshape(-1)
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        m = self.config.move
        delays = np.linspace(m.delay_low, m.delay_high, nodes)
        g = self._margin(self.landing(S[:, None], A[:, None, :], delays[None, :]))
        return _positive_fraction(g)

    def throw(self, context: Any, action: Any) -> Outcome:
        """Throw one object and return its outcome (``direct``, ``short`` or ``long``).

        The outcome's ``cycle_time`` is the move's (:meth:`sims.motion.ThrowMove.cycle_time`)
        with the delay this throw drew.
        """
        outcome = self._throw(context, action)
        self.advance(1)
        return outcome

    def _throw(self, context: Any, action: Any) -> Outcome:
        s = float(self.space.context.validate(context)[0])
        a = self.space.action.validate(action)
        delay = float(self.config.move.sample_delay(self.rng))
        x = float(self.landing(np.array(s), a, delay))
        c = self.config
        details = {"landing_x": x, "delay": delay}
        cycle = float(c.move.cycle_time(a[1], a[2], a[0], delay))
        if self._margin(np.array(x)) > 0.0:
            # It comes to rest where it fell, its centre at least 2 cm from the walls.
            rest = float(np.clip(x, c.bucket_near + 0.02, c.bucket_far - 0.02))
            self.bucket.append({"x": rest, "seed": len(self.bucket)})
            return Outcome(1, "direct", details, cycle_time=cycle)
        reason = "short" if x < 0.5 * (c.bucket_near + c.bucket_far) else "long"
        self.missed.append(
            {"x": x, "seed": len(self.missed), "side": -1 if reason == "short" else 1}
        )
        return Outcome(0, reason, details, cycle_time=cycle)

    def bucket_view(
        self, rng: np.random.Generator | int | None = None, **render: Any
    ) -> np.ndarray:
        """The bucket camera's frame: a top-down BGR image with every stone that landed in it.

        With ``apron=`` (m) the view also shows the floor in front of and beyond the bucket
        and the stones that missed, resting there.

        Args:
            rng: Generator (or seed) for the sensor noise.
            **render: Passed to :func:`sims.bucket_view.render_bucket` (size, lighting,
                ``apron``, ...).
        """
        from sims.bucket_view import render_bucket

        return render_bucket(self.bucket, rng=rng, missed=self.missed, **render)

    def empty_bucket(self) -> None:
        """Remove every stone from the bucket and from the floor beside it."""
        self.bucket.clear()
        self.missed.clear()


def _positive_fraction(g: np.ndarray) -> np.ndarray:
    """Fraction of ``[0, 1]`` where a function sampled on a uniform grid is positive.

    Args:
        g: Samples, shape ``n x k``, at ``k`` evenly spaced points (last axis).

    Returns:
        Shape ``n``: measure of ``{g > 0}`` with crossings placed by linear interpolation.
    """
    a, b = g[:, :-1], g[:, 1:]
    both = (a > 0) & (b > 0)
    cross = (a > 0) != (b > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(a > 0, a / (a - b), b / (b - a))
    seg = np.where(both, 1.0, np.where(cross, frac, 0.0))
    return seg.sum(axis=1) / (g.shape[1] - 1)

r"""The rim simulator: a 2D rigid-body world (pymunk) in which stones meet the bucket's rim.

The vertical plane across the conveyor, with :mod:`sims.projectile`'s conventions: ``x`` is
lateral from the belt's centre line, ``h`` the height above the belt surface, the bucket on the
``+`` side with its inner walls at ``bucket_near`` and ``bucket_far`` and its rim ``rim_height``
below the belt. The world holds

- the belt, a thick segment whose rounded ends are the rollers, with a low side guard along
  each edge (a stone that falls back onto the belt stays on it);
- the bucket: a floor and two walls of real thickness whose rounded tops are the rim;
- the ground, at the level of the bucket's bottom;
- the gripper, a kinematic palm that follows :class:`~sims.motion.ThrowMove` exactly; its jaws
  close along the belt (out of this plane), so only the palm above the stone can touch it;
- one stone: a random convex polygon, granite-like, with its own friction and restitution.

The stone rides in the gripper until the real release at ``t + delay``, so the simulation starts
there, from the move's state plus a small release disturbance (velocity error and spin). It runs
with a fixed step ``dt`` (``substeps`` steps per check) and ends as soon as the outcome is
decided:

- *in*: the centre is between the inner walls, below the rim, and its total energy cannot lift
  it back to the rim (:math:`h + E_k/(m g) < h_{rim} - \text{margin}`);
- *out*: the same energy bound below the rim outside the walls, or below the guards' top on the
  belt, or flying away beyond the far wall or behind the belt, or at rest anywhere else; the time
  limit decides by position.

With ``settle`` (the default for :meth:`RimCell.throw`) a stone that is in keeps being simulated
until it rests, so its rest pose can be drawn by the bucket camera.

The step is chosen against tunnelling (pymunk has no continuous collision detection): no point of
the stone moves more than half the sum of the wall's half-thickness and the stone's smallest
inradius in one step at the highest speed the action bounds allow
(:meth:`RimCell.max_speed`); the constructor refuses a configuration that breaks this.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymunk

from bothrow.errors import InvalidInput
from bothrow.space import Space, paper_space
from bothrow.types import Outcome
from sims.drift import Drift, as_drift, drifted
from sims.motion import ThrowMove

__all__ = ["REASONS", "RimCell", "RimConfig", "ThrowDraw", "ThrowTrace"]

logger = logging.getLogger(__name__)

GRAVITY = 9.81
REASONS = ("direct", "rim-in", "rim-out", "short", "long", "bounced-out")
"""Every ``Outcome.reason`` a :class:`RimCell` gives."""

_STONE, _WALL, _PALM, _OTHER = 1, 2, 3, 4


@dataclass(frozen=True)
class RimConfig:
    """Everything the rim world is made of (SI units; ranges are ``(low, high)``, uniform).

    Args:
        move: The throwing move and the release-delay model, shared with ``ProjectileCell``.
        bucket_near: Lateral position of the near wall's inner face, m.
        bucket_far: Lateral position of the far wall's inner face, m.
        rim_height: Height of the top of the rim relative to the belt surface, m.
        bucket_depth: From the rim's top to the floor's upper face, m.
        wall_thickness: Thickness of the walls and floor; their tops are half-round (the rim), m.
        belt_half_width: Half the belt's width, rollers included, m.
        roller_radius: Radius of the belt's end rollers (half the belt's thickness), m.
        guard_height: Height of the side guards along both belt edges above the belt, m.
        guard_thickness: Thickness of the side guards, m.
        stone_size: Range of the stone's largest diameter, m.
        stone_aspect: Range of the ratio of its smallest to largest diameter.
        stone_vertices: Range of the number of polygon vertices (integers, inclusive).
        vertex_jitter: Angular jitter of the vertices, as a fraction of their even spacing.
        radius_jitter: Smallest factor applied to each vertex's radius (largest is 1).
        stone_density: Density of the stone, kg/m^3 (granite ~2,700); the 2D slice is given a
            depth equal to its mean diameter.
        stone_friction: Range of the stone's friction coefficient against the bucket.
        stone_restitution: Range of the stone's restitution against the bucket.
        belt_friction: Factor on the stone's friction against the rubber belt.
        belt_restitution: Factor on the stone's restitution against the belt.
        velocity_error: Half-width of the uniform release velocity error, per component, m/s.
        release_spin: Half-width of the uniform spin at release, rad/s.
        gripper_contact: Whether the gripper's palm collides with the released stone.
        palm_width: Width of the palm, m.
        palm_thickness: Thickness of the palm, m.
        palm_gap: Gap between the top of the held stone and the palm, m.
        dt: Simulation step, s.
        substeps: Steps between two checks of the stopping rules.
        time_limit: Longest simulated time after the release, s.
        rest_speed: Below this speed (and ``rest_spin``) the stone counts as still, m/s.
        rest_spin: Below this spin (and ``rest_speed``) the stone counts as still, rad/s.
        rest_time: How long the stone must stay still to be at rest, s.
        energy_margin: Margin below the rim for the energy bound that decides early, m.
        settle: Whether ``throw`` simulates a stone that is in until it rests (for its pose).
        solver_iterations: pymunk solver iterations per step.
        collision_slop: pymunk's allowed overlap between shapes, m.
        gravity: Gravitational acceleration, m/s^2.
    """

    move: ThrowMove = field(default_factory=ThrowMove)
    bucket_near: float = 0.25
    bucket_far: float = 0.40
    rim_height: float = -0.10
    bucket_depth: float = 0.20
    wall_thickness: float = 0.008
    belt_half_width: float = 0.23
    roller_radius: float = 0.02
    guard_height: float = 0.02
    guard_thickness: float = 0.004
    stone_size: tuple[float, float] = (0.02, 0.04)
    stone_aspect: tuple[float, float] = (0.6, 1.0)
    stone_vertices: tuple[int, int] = (6, 10)
    vertex_jitter: float = 0.25
    radius_jitter: float = 0.85
    stone_density: float = 2700.0
    stone_friction: tuple[float, float] = (0.4, 0.7)
    stone_restitution: tuple[float, float] = (0.2, 0.5)
    belt_friction: float = 1.3
    belt_restitution: float = 0.5
    velocity_error: float = 0.03
    release_spin: float = 10.0
    gripper_contact: bool = True
    palm_width: float = 0.05
    palm_thickness: float = 0.01
    palm_gap: float = 0.03
    dt: float = 0.0005
    substeps: int = 4
    time_limit: float = 3.0
    rest_speed: float = 0.01
    rest_spin: float = 0.5
    rest_time: float = 0.05
    energy_margin: float = 0.01
    settle: bool = True
    solver_iterations: int = 10
    collision_slop: float = 1e-4
    gravity: float = GRAVITY

    def __post_init__(self) -> None:
        positive = ("dt", "time_limit", "wall_thickness", "bucket_depth", "roller_radius")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidInput(f"{name} {getattr(self, name)!r} must be positive")
        if int(self.substeps) < 1:
            raise InvalidInput(f"substeps {self.substeps!r} must be at least 1")
        if not self.bucket_near < self.bucket_far:
            raise InvalidInput(
                f"bucket_near {self.bucket_near} must be below bucket_far {self.bucket_far}"
            )
        for name in ("stone_size", "stone_aspect", "stone_vertices", "stone_friction"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise InvalidInput(
                    f"{name} {getattr(self, name)!r} must be a range 0 < low <= high"
                )
        lo, hi = self.stone_restitution
        if not 0 <= lo <= hi <= 1:
            raise InvalidInput(f"stone_restitution {self.stone_restitution!r} must lie in [0, 1]")
        if self.stone_vertices[0] < 3:
            raise InvalidInput(f"stone_vertices {self.stone_vertices!r} needs at least 3 vertices")

    @property
    def floor_height(self) -> float:
        """Height of the floor's upper face, m."""
        return self.rim_height - self.bucket_depth

    @property
    def ground_height(self) -> float:
        """Height of the ground beside the bucket (the bucket's bottom face), m."""
        return self.floor_height - self.wall_thickness

    def min_inradius(self) -> float:
        """A lower bound on the inradius of any stone this configuration draws, m.

        Every vertex lies at least ``radius_jitter`` times the minor semi-axis from the origin
        and two neighbours are at most ``(1 + 2 vertex_jitter)`` even spacings apart, so every
        edge is at least ``r cos(gap / 2)`` from the origin.
        """
        gap = (1.0 + 2.0 * self.vertex_jitter) * 2.0 * math.pi / self.stone_vertices[0]
        minor = 0.5 * self.stone_size[0] * self.stone_aspect[0]
        return minor * self.radius_jitter * math.cos(min(gap, math.pi) / 2.0)


@dataclass(frozen=True)
class ThrowDraw:
    """The random part of one throw: the stone, the release delay and the release disturbance.

    Drawing these apart from the simulation lets one replay a throw, and lets
    :meth:`RimCell.success_probability` use the same draws for every action (common random
    numbers).

    Args:
        vertices: The stone's convex polygon in its body frame (centroid at the origin),
            ``k x 2``, m.
        friction: Stone friction coefficient.
        restitution: Stone restitution.
        delay: Time from the open command to the release, s.
        velocity_error: Release velocity error ``(dx, dh)``, m/s.
        spin: Angular velocity at release, rad/s (counter-clockwise positive).
        angle: Orientation of the stone at release, rad.
    """

    vertices: tuple[tuple[float, float], ...]
    friction: float
    restitution: float
    delay: float
    velocity_error: tuple[float, float]
    spin: float
    angle: float


@dataclass
class ThrowTrace:
    """A recorded throw, for rendering: poses from the trigger to the end.

    Args:
        time: Times after the trigger, s, shape ``n``.
        stone: Stone centre ``(x, h)``, m, shape ``n x 2``.
        angle: Stone orientation, rad, shape ``n``.
        gripper: Tool centre point ``(x, h)``, m, shape ``n x 2``.
        vertices: The stone's polygon in its body frame, ``k x 2``, m.
        release_time: Time of the release after the trigger, s.
        palm_offset: Height of the palm's lower face above the tool centre point, m.
    """

    time: np.ndarray
    stone: np.ndarray
    angle: np.ndarray
    gripper: np.ndarray
    vertices: np.ndarray
    release_time: float
    palm_offset: float


@dataclass
class _Flight:
    """The state of one throw between the release and the end (see :meth:`RimCell.run`)."""

    body: pymunk.Body
    grip: pymunk.Body
    dt: float
    t_rel: float
    palm_offset: float
    release: tuple[float, float, float, float]
    radius: float
    gx: list[float]
    gh: list[float]
    n_grip: int
    every: int
    px: float
    ph: float
    steps: int = 0
    still: int = 0
    at_rest: bool = False
    entered: bool = False
    rim_plane_x: float | None = None
    rim: int = 0
    was_in: bool = False
    rec_t: list[float] = field(default_factory=list)
    rec_p: list[tuple[float, float]] = field(default_factory=list)
    rec_a: list[float] = field(default_factory=list)
    rec_g: list[tuple[float, float]] = field(default_factory=list)


class _Contacts:
    """Counts contacts that begin on a rounded wall top (the rim), and on the palm."""

    def __init__(self, rim_band: float) -> None:
        self.rim_band = rim_band
        self.count = 0
        self.palm = 0

    def begin_palm(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        self.palm += 1

    def begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        for point in arbiter.contact_point_set.points:
            if point.point_a.y >= self.rim_band or point.point_b.y >= self.rim_band:
                self.count += 1
                return


class RimCell:
    """The rim simulator, a Cell: stones thrown by the gripper bounce on the rim, in or out.

    Args:
        seed: Seed or generator for contexts, stones, delays and release disturbances.
        config: The world (the defaults match :class:`~sims.projectile.ProjectileConfig`'s bucket),
            before any drift.
        space: Context and action spaces (the paper preset by default).
        drift: A drift scenario (:class:`~sims.drift.Drift`, or ``KIND@THROW`` such as
            ``"bucket@500"``): the cell changes from that throw on. None: it never does.
        drift_size: Size of the drift (s or m; the kind's default when None).
        drift_throws: Length of a ``ramp-delay`` drift, throws (2,000 when None).

    Raises:
        InvalidInput: If the step lets the fastest stone tunnel through a wall.

    Example:
        >>> cell = RimCell(seed=0)
        >>> s = cell.next_object()
        >>> r = cell.throw(s, [0.08, 0.07, 0.06])
        >>> r.reason in REASONS
        True
    """

    name = "rim"

    def __init__(
        self,
        seed: int | np.random.Generator | None = None,
        config: RimConfig | None = None,
        space: Space | None = None,
        drift: Drift | str | None = None,
        drift_size: float | None = None,
        drift_throws: int | None = None,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        #: The world before any drift.
        self.base_config = config or RimConfig()
        self.drift = as_drift(drift, drift_size, drift_throws)
        #: Throws made so far (a drift counts from them).
        self.throws_made = 0
        #: The world as the next throw meets it.
        self.config = drifted(self.base_config, self.drift, 1)
        self.space = space or paper_space()
        self.bucket: list[dict[str, Any]] = []
        #: Stones that missed short or long, where they came down (shown with an apron).
        self.missed: list[dict[str, Any]] = []
        c = self.config
        step = self.max_speed() * c.dt
        limit = 0.5 * (0.5 * c.wall_thickness + c.min_inradius())
        if step > limit:
            raise InvalidInput(
                f"dt {c.dt} s lets the fastest stone ({self.max_speed():.2f} m/s) move "
                f"{step * 1e3:.2f} mm per step, above the {limit * 1e3:.2f} mm that keeps it from "
                "tunnelling through a wall: lower dt or thicken the walls"
            )
        self._world, self._rim = self._build_world()
        self._live: list[Any] = []
        self._gripper = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        w, th = 0.5 * c.palm_width, c.palm_thickness
        self._palm = pymunk.Poly(self._gripper, [(-w, 0.0), (w, 0.0), (w, th), (-w, th)])
        self._palm.friction = 1.0
        self._palm.elasticity = 1.0
        self._palm.collision_type = _PALM

    # -- the world -------------------------------------------------------------------------

    def _clear(self) -> None:
        """Take the last stone (and the palm) out of the world, even after an interrupted run."""
        if self._live:
            self._world.remove(*self._live)
            self._live = []

    def _build_world(self) -> tuple[pymunk.Space, _Contacts]:
        c = self.config
        world = pymunk.Space()
        world.gravity = (0.0, -c.gravity)
        world.iterations = c.solver_iterations
        world.collision_slop = c.collision_slop
        sb = world.static_body
        r = 0.5 * c.wall_thickness
        rg = 0.5 * c.guard_thickness
        near, far = c.bucket_near - r, c.bucket_far + r
        floor_c = c.floor_height - r
        shapes: list[tuple[pymunk.Shape, float, float, int]] = [
            # (shape, friction factor, restitution factor, collision type)
            (
                pymunk.Segment(
                    sb,
                    (-c.belt_half_width + c.roller_radius, -c.roller_radius),
                    (c.belt_half_width - c.roller_radius, -c.roller_radius),
                    c.roller_radius,
                ),
                c.belt_friction,
                c.belt_restitution,
                _OTHER,
            ),
            *(
                (
                    pymunk.Segment(
                        sb,
                        (side * (c.belt_half_width + rg), -2.0 * c.roller_radius),
                        (side * (c.belt_half_width + rg), c.guard_height - rg),
                        rg,
                    ),
                    1.0,
                    1.0,
                    _OTHER,
                )
                for side in (-1.0, 1.0)
            ),
            (pymunk.Segment(sb, (near, floor_c), (near, c.rim_height - r), r), 1.0, 1.0, _WALL),
            (pymunk.Segment(sb, (far, floor_c), (far, c.rim_height - r), r), 1.0, 1.0, _WALL),
            (pymunk.Segment(sb, (near, floor_c), (far, floor_c), r), 1.0, 1.0, _OTHER),
            (
                pymunk.Segment(sb, (-10.0, c.ground_height - r), (10.0, c.ground_height - r), r),
                1.0,
                1.0,
                _OTHER,
            ),
        ]
        for shape, mu, e, kind in shapes:
            shape.friction = mu
            shape.elasticity = e
            shape.collision_type = kind
            world.add(shape)
        rim = _Contacts(rim_band=c.rim_height - r)
        world.on_collision(_STONE, _WALL, begin=rim.begin)
        world.on_collision(_STONE, _PALM, begin=rim.begin_palm)
        return world, rim

    def _stone(self, draw: ThrowDraw) -> tuple[pymunk.Body, pymunk.Poly]:
        """A body and shape for the drawn stone (a 2D slice, as deep as its mean diameter)."""
        area = abs(_area(draw.vertices))
        mass = self.config.stone_density * area * 2.0 * math.sqrt(area / math.pi)
        body = pymunk.Body(mass, pymunk.moment_for_poly(mass, draw.vertices))
        stone = pymunk.Poly(body, draw.vertices)
        stone.friction = draw.friction
        stone.elasticity = draw.restitution
        stone.collision_type = _STONE
        return body, stone

    def launch(
        self,
        draw: ThrowDraw,
        position: tuple[float, float],
        velocity: tuple[float, float],
        duration: float,
        *,
        angle: float | None = None,
        spin: float | None = None,
    ) -> dict[str, np.ndarray]:
        """Put a drawn stone anywhere in the world with any velocity and follow it, step by step.

        For physics checks (energy, tunnelling) and pictures; the gripper is not involved.

        Args:
            draw: The stone (its delay and release disturbance are ignored).
            position: Initial centre ``(x, h)``, m.
            velocity: Initial velocity ``(vx, vh)``, m/s.
            duration: Simulated time, s.
            angle: Initial orientation, rad (the draw's by default).
            spin: Initial angular velocity, rad/s (the draw's by default).

        Returns:
            Arrays of shape ``n + 1`` (``n`` steps, the initial state first): ``time``, ``x``,
            ``h``, ``vx``, ``vh``, ``angle``, ``spin``, and ``energy`` (kinetic plus potential,
            relative to the belt surface, J), and the scalar ``mass`` (kg).
        """
        c = self.config
        body, stone = self._stone(draw)
        body.position = position
        body.velocity = (velocity[0], velocity[1] - 0.5 * c.gravity * c.dt)
        body.angle = draw.angle if angle is None else angle
        body.angular_velocity = draw.spin if spin is None else spin
        self._clear()
        self._world.add(body, stone)
        self._live = [body, stone]
        self._rim.count = 0
        n = int(math.ceil(duration / c.dt))
        out = np.empty((n + 1, 6))
        for i in range(n + 1):
            if i:
                self._world.step(c.dt)
            out[i] = (*body.position, *body.velocity, body.angle, body.angular_velocity)
        self._clear()
        m, inertia = body.mass, body.moment
        energy = (
            0.5 * m * (out[:, 2] ** 2 + out[:, 3] ** 2)
            + 0.5 * inertia * out[:, 5] ** 2
            + m * c.gravity * out[:, 1]
        )
        keys = ("x", "h", "vx", "vh", "angle", "spin")
        result: dict[str, np.ndarray] = {k: out[:, j] for j, k in enumerate(keys)}
        result["time"] = c.dt * np.arange(n + 1)
        result["energy"] = energy
        result["mass"] = np.asarray(m)
        return result

    def max_speed(self) -> float:
        """Highest speed any point of a stone can reach within the action bounds, m/s.

        The peak gripper speed of the cycloidal move is ``2 D / T`` (largest at the largest
        displacement), to which the release error adds; energy conservation then bounds the
        speed after the fall from the highest release (plus its rise) to the ground, and the
        spin adds ``omega R`` at the stone's edge.
        """
        c = self.config
        hi = self.space.action.upper_array
        y, z = hi[-2], hi[-1]
        dist = math.hypot(y, z)
        v_grip = 2.0 * dist / float(c.move.duration(np.array(y), np.array(z)))
        v_rel = v_grip + math.sqrt(2.0) * c.velocity_error
        top = c.move.pick_height + z + v_rel**2 / (2.0 * c.gravity)
        radius = 0.5 * c.stone_size[1]
        # The spin's share of the kinetic energy can turn into translation (I / m <= R^2 / 2).
        v_centre = math.sqrt(
            v_rel**2
            + 0.5 * (radius * c.release_spin) ** 2
            + 2.0 * c.gravity * (top - c.ground_height + radius)
        )
        return v_centre + radius * c.release_spin

    # -- the Cell protocol -----------------------------------------------------------------

    def next_object(self) -> float:
        """Draw the next object's lateral position, uniform over the context box, m."""
        return float(self.space.context.sample(self.rng)[0])

    def advance(self, throws: int) -> None:
        """Count ``throws`` more throws as made (a resumed run's earlier throws) for the drift."""
        self.throws_made += int(throws)
        before = self.config
        self.config = drifted(self.base_config, self.drift, self.throws_made + 1)
        if (before.bucket_near, before.bucket_far) != (
            self.config.bucket_near,
            self.config.bucket_far,
        ):
            self._clear()
            self._world, self._rim = self._build_world()

    def throw(self, context: Any, action: Any) -> Outcome:
        """Throw one stone (drawn from the cell's generator) and return its outcome.

        A stone that ends in the bucket joins :attr:`bucket` (see :meth:`bucket_view`).

        Returns:
            An :class:`Outcome` whose ``reason`` is one of :data:`REASONS` and whose details
            hold ``rim_contacts``, ``rest_x``, ``rest_angle``, ``stone_vertices``, ``delay``,
            ``rim_plane_x`` (where the centre first crossed the rim's height going down, or
            ``None``), ``entered``, ``release`` ``(x, h, vx, vh)``, ``sim_time`` and ``steps``.
        """
        s = float(self.space.context.validate(context)[0])
        a = self.space.action.validate(action)
        draw = self.draw()
        outcome, _ = self.run(s, a, draw, settle=self.config.settle)
        if outcome.succeeded and outcome.details["rest_x"] is not None:
            self.bucket.append(
                {
                    "x": outcome.details["rest_x"],
                    "seed": len(self.bucket),
                    "vertices": outcome.details["stone_vertices"],
                    "angle": outcome.details["rest_angle"],
                }
            )
        elif outcome.reason in ("short", "long"):
            d = outcome.details
            side = outcome.side
            x = d["rest_x"] if d["rest_x"] is not None else d["rim_plane_x"]
            if x is None:  # still above the rim when it was decided: beside the bucket
                x = self.config.bucket_near if side < 0 else self.config.bucket_far
            stone = {"x": float(x), "seed": len(self.missed), "side": side}
            self.missed.append({**stone, "vertices": d["stone_vertices"]})
        self.advance(1)
        return outcome

    def draw(self, rng: np.random.Generator | None = None) -> ThrowDraw:
        """Draw the random part of a throw (the cell's generator by default)."""
        rng = self.rng if rng is None else rng
        c = self.config
        k = int(rng.integers(c.stone_vertices[0], c.stone_vertices[1] + 1))
        size = rng.uniform(*c.stone_size)
        aspect = rng.uniform(*c.stone_aspect)
        spacing = 2.0 * np.pi / k
        theta = spacing * (np.arange(k) + rng.uniform(-c.vertex_jitter, c.vertex_jitter, k))
        radius = rng.uniform(c.radius_jitter, 1.0, k)
        a, b = 0.5 * size, 0.5 * size * aspect
        ellipse = a * b / np.hypot(b * np.cos(theta), a * np.sin(theta))
        pts = np.stack([np.cos(theta), np.sin(theta)], axis=1) * (ellipse * radius)[:, None]
        friction = float(rng.uniform(*c.stone_friction))
        restitution = float(rng.uniform(*c.stone_restitution))
        delay = float(c.move.sample_delay(rng))
        dv = rng.uniform(-c.velocity_error, c.velocity_error, 2)
        spin = float(rng.uniform(-c.release_spin, c.release_spin))
        angle = float(rng.uniform(-np.pi, np.pi))
        return ThrowDraw(
            vertices=_centred_hull(pts),
            friction=friction,
            restitution=restitution,
            delay=delay,
            velocity_error=(float(dv[0]), float(dv[1])),
            spin=spin,
            angle=angle,
        )

    # -- simulation ------------------------------------------------------------------------

    def run(
        self,
        context: float,
        action: Any,
        draw: ThrowDraw,
        *,
        settle: bool = False,
        follow: bool = False,
        record: bool = False,
        record_every: float = 0.0,
    ) -> tuple[Outcome, ThrowTrace | None]:
        """Simulate one throw with a given draw (no validation; :meth:`throw` validates).

        Three phases: the release (:meth:`_release`: the stone leaves the palm), the flight
        until the outcome is decided (:meth:`_fly`), and, when asked, the settling until the
        stone rests (:meth:`_settle`).

        Args:
            context: Lateral position of the stone on the belt, m.
            action: ``(t, y, z)``: open command time (s), displacements (m).
            draw: The stone, delay and disturbance (:meth:`draw`).
            settle: Simulate a stone that is in until it rests, for its rest pose.
            follow: Simulate every stone until it rests or the time limit, whatever the
                outcome (for pictures; the outcome is the same).
            record: Also return a :class:`ThrowTrace` from the trigger to the end.
            record_every: Interval between recorded poses, s (``0``: every step).

        Returns:
            ``(outcome, trace)``; ``trace`` is ``None`` unless ``record``.
        """
        t, y, z = (float(v) for v in action)
        s = float(context)
        f = self._release(s, t, y, z, draw, record, record_every)
        decided = self._fly(f)
        if decided is not None and not f.at_rest and (follow or (decided and settle)):
            self._settle(f)
        if f.every:
            _record(f.rec_t, f.rec_p, f.rec_a, f.rec_g, f.t_rel + f.steps * f.dt, f.body, f.grip)
        c = self.config
        x, h = f.body.position
        if decided is None:
            decided = c.bucket_near < x < c.bucket_far and h < c.rim_height
            f.rim, f.was_in = self._rim.count, f.entered
            logger.debug("throw reached the %.1f s time limit at x=%.3f h=%.3f", c.time_limit, x, h)
        self._clear()

        if decided:
            reason = "rim-in" if f.rim else "direct"
        elif f.rim:
            reason = "rim-out"
        elif f.was_in:
            reason = "bounced-out"
        else:
            reason = "short" if x < 0.5 * (c.bucket_near + c.bucket_far) else "long"
        rested = f.at_rest or (decided and (settle or follow))
        details = {
            "rim_contacts": f.rim,
            "palm_contacts": self._rim.palm,
            "rest_x": float(x) if rested else None,
            "rest_h": float(h) if rested else None,
            "rest_angle": float(f.body.angle) if rested else None,
            "stone_vertices": [list(v) for v in draw.vertices],
            "delay": draw.delay,
            "rim_plane_x": f.rim_plane_x,
            "entered": f.was_in,
            "release": f.release,
            "friction": draw.friction,
            "restitution": draw.restitution,
            "mass": f.body.mass,
            "sim_time": f.steps * f.dt,
            "steps": f.steps,
        }
        cycle = float(self.config.move.cycle_time(y, z, t, draw.delay))
        outcome = Outcome(1 if decided else 0, reason, details, cycle_time=cycle)
        trace = None
        if record:
            trace = self._trace(
                s, y, z, f.t_rel, f.palm_offset, draw, f.rec_t, f.rec_p, f.rec_a, f.rec_g
            )
        return outcome, trace

    def _release(
        self,
        s: float,
        t: float,
        y: float,
        z: float,
        draw: ThrowDraw,
        record: bool,
        record_every: float,
    ) -> _Flight:
        """Put the stone in the world as it leaves the palm, and plan the gripper's path."""
        c = self.config
        move = c.move
        dt = c.dt
        t_rel = t + draw.delay
        x0, h0, vx0, vh0 = (float(v) for v in move.release(s, y, z, t, draw.delay))
        vx0 += draw.velocity_error[0]
        vh0 += draw.velocity_error[1]

        verts = draw.vertices
        body, stone = self._stone(draw)
        body.position = (x0, h0)
        body.angle = draw.angle
        # Half-step velocity (leapfrog start): pymunk's symplectic Euler then follows the
        # parabola exactly at every step.
        body.velocity = (vx0, vh0 - 0.5 * c.gravity * dt)
        body.angular_velocity = draw.spin
        ca, sa = math.cos(draw.angle), math.sin(draw.angle)
        top = max(px * sa + py * ca for px, py in verts)
        palm_offset = top + c.palm_gap

        # The gripper's tool centre point from the release to the end of the move, per step.
        t_end = move.latency + float(move.duration(np.array(y), np.array(z)))
        n_grip = max(0, int(math.ceil((t_end - t_rel) / dt))) + 1
        taus = t_rel + dt * np.arange(n_grip + 1)
        gx, gh, _, _ = move.state(np.array(s), np.array(y), np.array(z), taus)
        grip = self._gripper
        f = _Flight(
            body=body,
            grip=grip,
            dt=dt,
            t_rel=t_rel,
            palm_offset=palm_offset,
            release=(x0, h0, vx0, vh0),
            radius=max(math.hypot(px, py) for px, py in verts),
            gx=gx.tolist(),
            gh=(gh + palm_offset).tolist(),
            n_grip=n_grip,
            every=max(1, int(round(record_every / dt))) if record else 0,
            px=x0,
            ph=h0,
        )
        grip.position = (f.gx[0], f.gh[0])
        grip.velocity = (0.0, 0.0)
        self._clear()
        self._world.add(body, stone)
        if c.gripper_contact:
            self._world.add(grip, self._palm)
        self._live = [body, stone, *((grip, self._palm) if c.gripper_contact else ())]
        self._rim.count = 0
        self._rim.palm = 0
        return f

    def _advance(self, f: _Flight) -> tuple[float, float, float, float, bool]:
        """Step the world to the next check (``substeps`` steps), the gripper on its path.

        Returns ``(x, h, vx, v2, inside)`` of the stone at the check (``v2``: squared speed)
        and updates the flight's rim crossing, whether it entered the bucket, and whether it
        is at rest.
        """
        c = self.config
        body, grip, dt, gx, gh, n_grip = f.body, f.grip, f.dt, f.gx, f.gh, f.n_grip
        for _ in range(c.substeps):
            steps = f.steps
            if steps + 1 < n_grip:
                grip.position = (gx[steps], gh[steps])
                grip.velocity = (
                    (gx[steps + 1] - gx[steps]) / dt,
                    (gh[steps + 1] - gh[steps]) / dt,
                )
            elif steps + 1 == n_grip:
                grip.position = (gx[-1], gh[-1])
                grip.velocity = (0.0, 0.0)
            if f.every and steps % f.every == 0:
                _record(f.rec_t, f.rec_p, f.rec_a, f.rec_g, f.t_rel + steps * dt, body, grip)
            self._world.step(dt)
            f.steps = steps + 1
        x, h = body.position
        vx, vh = body.velocity
        rim_h = c.rim_height
        if f.rim_plane_x is None and h < rim_h <= f.ph:
            f.rim_plane_x = f.px + (x - f.px) * (f.ph - rim_h) / (f.ph - h)
        f.px, f.ph = x, h
        inside = c.bucket_near < x < c.bucket_far and h < rim_h
        f.entered = f.entered or inside
        v2 = vx * vx + vh * vh
        if v2 < c.rest_speed**2 and abs(body.angular_velocity) < c.rest_spin:
            f.still += 1
            f.at_rest = f.still >= int(math.ceil(c.rest_time / (dt * c.substeps)))
        else:
            f.still = 0
        return x, h, vx, v2, inside

    def _fly(self, f: _Flight) -> bool | None:
        """Simulate until the outcome is decided: in (True), out (False), or None at the limit.

        The decision is the energy bound below the rim (in between the inner walls, out beyond
        the outer ones), a stone below the guards' top on the belt or flying away beyond the
        far wall or behind the belt (out), or a stone at rest (by where it rests).
        """
        c = self.config
        near_out = c.bucket_near - c.wall_thickness
        far_out = c.bucket_far + c.wall_thickness
        belt_back = -c.belt_half_width - c.guard_thickness
        belt_edge = c.belt_half_width
        bound = c.rim_height - c.energy_margin
        mass, inertia, g = f.body.mass, f.body.moment, c.gravity
        max_steps = int(math.ceil(c.time_limit / c.dt))
        while f.steps < max_steps:
            x, h, vx, v2, inside = self._advance(f)
            verdict: bool | None = None
            if f.at_rest:
                verdict = inside
            else:
                w = f.body.angular_velocity
                reach = h + (0.5 * mass * v2 + 0.5 * inertia * w * w) / (mass * g)
                if reach < bound and h < c.rim_height:
                    if inside:
                        verdict = True
                    elif x < near_out or x > far_out:
                        verdict = False
                if verdict is None and (
                    (reach < c.guard_height and -belt_edge < x < belt_edge)
                    or (x - f.radius > far_out and vx >= 0.0)
                    or (x + f.radius < belt_back and vx <= 0.0)
                ):
                    verdict = False
            if verdict is not None:
                f.rim, f.was_in = self._rim.count, f.entered
                return verdict
        return None

    def _settle(self, f: _Flight) -> None:
        """Simulate a decided stone on until it rests or the time limit, for its rest pose."""
        max_steps = int(math.ceil(self.config.time_limit / self.config.dt))
        while f.steps < max_steps:
            self._advance(f)
            if f.at_rest:
                return

    def _trace(
        self,
        s: float,
        y: float,
        z: float,
        t_rel: float,
        palm_offset: float,
        draw: ThrowDraw,
        rec_t: list[float],
        rec_p: list[tuple[float, float]],
        rec_a: list[float],
        rec_g: list[tuple[float, float]],
    ) -> ThrowTrace:
        """Prepend the held phase (trigger to release) to the recorded poses."""
        move = self.config.move
        step = rec_t[1] - rec_t[0] if len(rec_t) > 1 else self.config.dt
        held = np.arange(0.0, t_rel, step)
        hx, hh, _, _ = move.state(np.array(s), np.array(y), np.array(z), held)
        after = np.asarray(rec_t)
        grip_after = np.asarray(rec_g) - np.array([0.0, palm_offset])
        return ThrowTrace(
            time=np.concatenate([held, after]),
            stone=np.concatenate([np.stack([hx, hh], axis=1), np.asarray(rec_p)]),
            angle=np.concatenate([np.full(held.shape, draw.angle), np.asarray(rec_a)]),
            gripper=np.concatenate([np.stack([hx, hh], axis=1), grip_after]),
            vertices=np.asarray(draw.vertices),
            release_time=t_rel,
            palm_offset=palm_offset,
        )

    # -- studies ---------------------------------------------------------------------------

    def success_probability(self, S: Any, A: Any, repeats: int = 32, seed: int = 0) -> np.ndarray:
        """Estimate the success probability of actions by repeated simulation.

        Common random numbers: repeat ``i`` uses the same stone, delay and disturbance (drawn
        from ``default_rng([seed, i])``) for every action, so differences between actions are
        not drowned by the draws. The cell's own generator is left untouched.

        Args:
            S: Contexts, shape ``n`` (or a scalar).
            A: Actions, shape ``n x 3`` (or ``3``).
            repeats: Throws per action.
            seed: Seed of the draws.

        Returns:
            Fractions of successful throws, shape ``n``.

        Raises:
            InvalidInput: For contexts or actions outside the bounds, or ``repeats < 1``.
        """
        if int(repeats) < 1:
            raise InvalidInput(f"repeats {repeats!r} must be at least 1")
        S = np.atleast_1d(np.asarray(S, dtype=np.float64)).reshape(-1)
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        S = self.space.context.validate_batch(S[:, None])[:, 0]
        A = self.space.action.validate_batch(A)
        if S.shape[0] != A.shape[0]:
            raise InvalidInput(f"{S.shape[0]} contexts for {A.shape[0]} actions")
        draws = [self.draw(np.random.default_rng([seed, i])) for i in range(int(repeats))]
        wins = np.zeros(S.shape[0])
        for j in range(S.shape[0]):
            for d in draws:
                wins[j] += self.run(S[j], A[j], d)[0].code
        return wins / len(draws)

    # -- the bucket camera -----------------------------------------------------------------

    def empty_bucket(self) -> None:
        """Forget the stones that came to rest in the bucket and beside it."""
        self.bucket.clear()
        self.missed.clear()

    def bucket_view(
        self, rng: np.random.Generator | int | None = None, **kwargs: Any
    ) -> np.ndarray:
        """Top-down camera image of the bucket with the stones that came to rest in it.

        Args:
            rng: Generator (or seed) for the sensor noise (see
                :func:`sims.bucket_view.render_bucket`).
            **kwargs: Passed on to :func:`sims.bucket_view.render_bucket`; with ``apron=``
                (m) the view also shows the stones that missed short or long, beside it.

        Returns:
            A BGR ``uint8`` image.
        """
        from sims.bucket_view import render_bucket

        return render_bucket(list(self.bucket), rng=rng, missed=list(self.missed), **kwargs)


def _record(
    rec_t: list[float],
    rec_p: list[tuple[float, float]],
    rec_a: list[float],
    rec_g: list[tuple[float, float]],
    tau: float,
    body: pymunk.Body,
    grip: pymunk.Body,
) -> None:
    rec_t.append(tau)
    rec_p.append((body.position.x, body.position.y))
    rec_a.append(body.angle)
    rec_g.append((grip.position.x, grip.position.y))


def _area(verts: Any) -> float:
    p = np.asarray(verts)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _centred_hull(pts: np.ndarray) -> tuple[tuple[float, float], ...]:
    """Convex hull (counter-clockwise) of ``pts`` moved so its centroid is the origin."""
    hull = pymunk.Poly(None, [tuple(p) for p in pts.tolist()])
    verts = np.asarray([tuple(v) for v in hull.get_vertices()])
    x, y = verts[:, 0], verts[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    a = 0.5 * cross.sum()
    cx = ((x + np.roll(x, -1)) * cross).sum() / (6.0 * a)
    cy = ((y + np.roll(y, -1)) * cross).sum() / (6.0 * a)
    return tuple((float(px - cx), float(py - cy)) for px, py in verts)

r"""What bothrow knows about a throw before the first stone: kinematics, flight and a cell file.

A throw is not a black box. The robot moves the gripper from the pick pose ``(s, h0)`` by the
action's displacement ``(y, z)`` along a straight line with a known *motion law* under speed
and acceleration limits; the gripper lets go a release latency after the open command sent at
the action's ``t``; the object then flies ballistically to the bucket's rim plane. What a new
cell does not know is a handful of numbers, the cell's unknowns ``theta``:

========================  =============================================================
``bucket_near``            lateral position of the bucket's near inner wall, m
``bucket_far``             lateral position of the far inner wall, m
``release_latency``        mean time from the open command to the real release, s
``release_spread``         width of the (uniform) window the release falls in, s
``max_speed``              speed limit of the tool centre point, m/s
``max_acceleration``       acceleration limit of the tool centre point, m/s^2
========================  =============================================================

A :class:`CellDescription` says what a plant engineer can state from drawings and a data
sheet: the fixed geometry, and for each unknown a prior range (uniform). It is data, kept in a
TOML or JSON file (:meth:`CellDescription.load`); the paper's cell ships as
``bothrow/cells/paper.toml``.

Time ``0`` is the throw trigger; the move starts ``move_latency`` later and lasts
``T = max(k_v D / v_max, sqrt(k_a D / a_max))`` for a path of length ``D = sqrt(y^2 + z^2)``,
where ``k_v`` and ``k_a`` are the motion law's peak-speed and peak-acceleration factors
(cycloidal: ``u(sigma) = sigma - sin(2 pi sigma) / (2 pi)``, ``k_v = 2``, ``k_a = 2 pi``;
minimum jerk: ``u = 10 sigma^3 - 15 sigma^4 + 6 sigma^5``, ``k_v = 15/8``,
``k_a = 10 / sqrt(3)``). The object leaves at ``t + delay`` with the gripper's position and
velocity and lands where its centre crosses the rim plane, descending:

.. math::

    x_{land} = x_r + v_x \frac{v_h + \sqrt{v_h^2 + 2 g (h_r - h_{rim})}}{g}.

The robot is ready for the next pick when it is back at the pick pose: the return move starts
when the outward move has ended and the object has left the gripper, and takes as long as the
outward move (the same path under the same limits), so the *cycle time* is

.. math::

    T_{cycle} = \max(L + T, t + \delta) + T

for a move latency ``L`` and a release ``delta`` after the open command (:func:`cycle_time`).
A throw releases during the move, so its cycle is ``L + 2 T``; a drop (pick-and-place) waits
for the release after the move has stopped.

Every function here works on torch tensors (differentiable, broadcasting), so the
physics-informed model (:mod:`bothrow.models.physics`) optimises and samples through it.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from bothrow.errors import InvalidInput

__all__ = [
    "MOTION_LAWS",
    "THETA_NAMES",
    "CellDescription",
    "PriorRange",
    "cycle_time",
    "landing",
    "move_duration",
    "paper_cell",
]

#: The cell's unknowns, in the order of a ``theta`` vector.
THETA_NAMES = (
    "bucket_near",
    "bucket_far",
    "release_latency",
    "release_spread",
    "max_speed",
    "max_acceleration",
)
#: The doubted priors' floors, per unknown of :data:`THETA_NAMES`: bucket walls unbounded, no
#: negative latency or spread, limits at least half their stated low (``_DOUBT_FLOOR_SCALED``).
_DOUBT_FLOORS = (-math.inf, -math.inf, 0.0, 0.0, 0.5, 0.5)
_DOUBT_FLOOR_SCALED = (False, False, False, False, True, True)

#: Motion laws: name -> (peak-speed factor ``k_v``, peak-acceleration factor ``k_a``).
MOTION_LAWS = {"cycloidal": (2.0, 2.0 * math.pi), "minimum-jerk": (15.0 / 8.0, 10.0 / math.sqrt(3))}


def _profile(law: str, sigma: Tensor) -> tuple[Tensor, Tensor]:
    """Normalised path ``u(sigma)`` and its derivative ``du / dsigma`` for a motion law."""
    if law == "cycloidal":
        two_pi = 2.0 * math.pi
        return sigma - torch.sin(two_pi * sigma) / two_pi, 1.0 - torch.cos(two_pi * sigma)
    s2 = sigma * sigma
    return s2 * sigma * (10.0 - 15.0 * sigma + 6.0 * s2), 30.0 * s2 * (1.0 - sigma) ** 2


def move_duration(
    y: Tensor, z: Tensor, max_speed: Tensor | float, max_acceleration: Tensor | float, law: str
) -> Tensor:
    """Duration of the shortest move by ``(y, z)`` m that respects both limits, s."""
    k_v, k_a = MOTION_LAWS[law]
    dist = torch.sqrt(y * y + z * z).clamp_min(1e-9)
    return torch.maximum(k_v * dist / max_speed, torch.sqrt(k_a * dist / max_acceleration))


def cycle_time(
    t: Tensor,
    y: Tensor,
    z: Tensor,
    delay: Tensor | float,
    max_speed: Tensor | float,
    max_acceleration: Tensor | float,
    law: str,
    move_latency: Tensor | float,
) -> Tensor:
    """Time from the throw trigger to the robot back at the pick pose, s (broadcasting).

    ``max(L + T, t + delay) + T`` with ``T`` the move's duration (:func:`move_duration`): the
    return starts once the move has ended and the gripper has let go.

    Args:
        t: When the open command is sent, s after the trigger.
        y: The move's horizontal component (towards the bucket), m.
        z: The move's vertical component, m.
        delay: The release's lag behind the open command, s.
        max_speed: The tool centre point's speed limit, m/s.
        max_acceleration: Its acceleration limit, m/s^2.
        law: The motion law (a key of :data:`MOTION_LAWS`).
        move_latency: Time from the trigger to the start of the move, s.

    Example:
        >>> t, y, z, delay = (torch.tensor(v) for v in (0.08, 0.07, 0.06, 0.085))
        >>> round(float(cycle_time(t, y, z, delay, 4.0, 40.0, "cycloidal", 0.075)), 3)
        0.316
    """
    T = move_duration(y, z, max_speed, max_acceleration, law)
    release = torch.as_tensor(t + delay, dtype=T.dtype)
    return torch.maximum(move_latency + T, release) + T


@dataclass(frozen=True)
class PriorRange:
    """A uniform prior on one of the cell's unknowns.

    Args:
        low: Lower end, SI units.
        high: Upper end, SI units (``>= low``; equal ends fix the value).
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        for name in ("low", "high"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InvalidInput(f"prior {name}={v!r} is not a finite number")
            object.__setattr__(self, name, float(v))
        if self.high < self.low:
            raise InvalidInput(f"prior range [{self.low}, {self.high}] has high < low")

    @property
    def width(self) -> float:
        """``high - low``."""
        return self.high - self.low


def _number(data: Mapping[str, Any], key: str, where: str, positive: bool = False) -> float:
    if key not in data:
        raise InvalidInput(f"cell description: {where}.{key} is missing")
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InvalidInput(f"cell description: {where}.{key}={v!r} is not a finite number")
    if positive and v <= 0:
        raise InvalidInput(f"cell description: {where}.{key}={v!r} must be > 0")
    return float(v)


def _range(data: Mapping[str, Any], key: str, where: str) -> PriorRange:
    if key not in data:
        raise InvalidInput(f"cell description: {where}.{key} is missing")
    v = data[key]
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise InvalidInput(f"cell description: {where}.{key}={v!r} is not a [low, high] pair")
    try:
        return PriorRange(v[0], v[1])
    except InvalidInput as exc:
        raise InvalidInput(f"cell description: {where}.{key}: {exc}") from None


def _unknown_keys(data: Mapping[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(data) - allowed)
    if extra:
        raise InvalidInput(
            f"cell description: unknown key(s) {', '.join(extra)} in [{where}]; "
            f"allowed: {', '.join(sorted(allowed))}"
        )


@dataclass(frozen=True)
class CellDescription:
    """A cell as its drawings and data sheets state it: fixed geometry and priors on the unknowns.

    The unknowns' priors are uniform ranges (:class:`PriorRange`); the model learns where in
    them the cell really is. Lengths in metres, times in seconds inside the code; the file may
    give times in milliseconds (keys ending in ``_ms``, see :meth:`from_dict`).

    Args:
        name: A short name for reports.
        pick_height: Height of the held object's centre above the belt at the start of the
            move, m.
        rim_height: Height of the bucket's rim plane relative to the belt surface, m.
        object_radius: Radius of the thrown object, m (a landing counts inside when the centre
            is at least this far inside both walls).
        move_latency: Time from the throw trigger to the start of the move, s.
        motion: The motion law of the move (a key of :data:`MOTION_LAWS`).
        gravity: Gravitational acceleration, m/s^2.
        bucket_near: Prior on the near inner wall's position, m.
        bucket_far: Prior on the far inner wall's position, m.
        release_latency: Prior on the mean delay from the open command to the release, s.
        release_spread: Prior on the width of the release window, s.
        max_speed: Prior on the speed limit, m/s.
        max_acceleration: Prior on the acceleration limit, m/s^2.
        landing_noise: Standard deviation of the landing point around the physics, m (what
            no parameter explains: release disturbance, stone shape).
        outlier_rate: Probability that an outcome has nothing to do with the physics (a stone
            knocked aside, a detector error); keeps one odd throw from ruling out the truth.
        range_doubt: Prior probability that the stated ranges are wrong. The model keeps a
            second account of the cell in which every range is widened by its own width on
            each side (:meth:`theta_from_unit` with ``doubted``) and predicts with it once the
            outcomes favour it at these odds; 0 trusts the ranges as stated.
    """

    name: str = "cell"
    pick_height: float = 0.05
    rim_height: float = -0.10
    object_radius: float = 0.015
    move_latency: float = 0.075
    motion: str = "cycloidal"
    gravity: float = 9.81
    bucket_near: PriorRange = field(default_factory=lambda: PriorRange(0.20, 0.30))
    bucket_far: PriorRange = field(default_factory=lambda: PriorRange(0.35, 0.45))
    release_latency: PriorRange = field(default_factory=lambda: PriorRange(0.040, 0.120))
    release_spread: PriorRange = field(default_factory=lambda: PriorRange(0.0, 0.020))
    max_speed: PriorRange = field(default_factory=lambda: PriorRange(3.2, 4.8))
    max_acceleration: PriorRange = field(default_factory=lambda: PriorRange(32.0, 48.0))
    landing_noise: float = 0.005
    outlier_rate: float = 0.02
    range_doubt: float = 0.05

    def __post_init__(self) -> None:
        if self.motion not in MOTION_LAWS:
            raise InvalidInput(
                f"motion={self.motion!r} is not one of {', '.join(sorted(MOTION_LAWS))}"
            )
        for name in ("pick_height", "rim_height", "move_latency", "gravity"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise InvalidInput(f"{name}={v!r} is not finite")
        for name in ("object_radius", "gravity", "landing_noise"):
            if not getattr(self, name) > 0:
                raise InvalidInput(f"{name}={getattr(self, name)!r} must be > 0")
        if not 0.0 <= self.outlier_rate < 1.0:
            raise InvalidInput(f"outlier_rate={self.outlier_rate!r} is outside [0, 1)")
        if not 0.0 <= self.range_doubt < 1.0:
            raise InvalidInput(f"range_doubt={self.range_doubt!r} is outside [0, 1)")
        if self.move_latency < 0:
            raise InvalidInput(f"move_latency={self.move_latency!r} must be >= 0")
        if self.rim_height >= self.pick_height:
            raise InvalidInput(
                f"rim_height={self.rim_height!r} must be below pick_height={self.pick_height!r}"
            )
        if self.bucket_far.low - self.bucket_near.high <= 2 * self.object_radius:
            raise InvalidInput(
                f"bucket_far's prior {self.bucket_far.low}..{self.bucket_far.high} m overlaps "
                f"bucket_near's {self.bucket_near.low}..{self.bucket_near.high} m: the opening "
                "must be wider than the object at every value of the priors"
            )
        for name in ("release_latency", "release_spread", "max_speed", "max_acceleration"):
            r = getattr(self, name)
            if r.low < 0 or (name in ("max_speed", "max_acceleration") and r.low <= 0):
                raise InvalidInput(f"{name}'s prior [{r.low}, {r.high}] must be positive")

    # -- priors ---------------------------------------------------------------------------------

    @property
    def priors(self) -> tuple[PriorRange, ...]:
        """The unknowns' priors in the order of :data:`THETA_NAMES`."""
        return tuple(getattr(self, n) for n in THETA_NAMES)

    def theta_from_unit(self, U: Tensor, doubted: bool = False) -> Tensor:
        """Map points of the unit cube (``... x 6``) to ``theta`` (SI units) through the priors.

        With ``doubted``, through the *doubted* priors instead: each range ``[low, high]`` of
        width ``w`` widened to ``[low - w, high + w]`` (cut at the physical floor: no negative
        latency or spread, no limit below half its stated low), the stated range twice as
        dense as the widening, so it keeps half the mass when nothing is cut. A range of width
        0 (a value the file fixes) stays fixed. Each coordinate goes through the inverse of
        that piecewise-uniform distribution's CDF, so uniform points of the cube are draws
        from it, as they are from the stated ranges without ``doubted``.
        """
        lo = torch.as_tensor([p.low for p in self.priors], dtype=U.dtype)
        width = torch.as_tensor([p.width for p in self.priors], dtype=U.dtype)
        if not doubted:
            return lo + width * U
        hi = lo + width
        floor = torch.as_tensor(_DOUBT_FLOORS, dtype=U.dtype) * torch.where(
            torch.as_tensor(_DOUBT_FLOOR_SCALED), lo, torch.ones_like(lo)
        )
        a = torch.maximum(lo - width, floor).minimum(lo)
        b = hi + width
        # Masses of the three pieces (densities 1 : 2 : 1 per unit length), then their CDF knots.
        safe = torch.where(width > 0, width, torch.ones_like(width))
        m1, m3 = 0.5 * (lo - a) / safe, 0.5 * (b - hi) / safe
        total = m1 + 1.0 + m3
        u1, u2 = m1 / total, (m1 + 1.0) / total

        def part(u: Tensor, u0: Tensor, u_1: Tensor, x0: Tensor, x1: Tensor) -> Tensor:
            span = u_1 - u0
            frac = (u - u0) / torch.where(span > 0, span, torch.ones_like(span))
            return x0 + frac.clamp(0.0, 1.0) * (x1 - x0)

        out = torch.where(
            U < u1,
            part(U, torch.zeros_like(u1), u1, a, lo),
            torch.where(U <= u2, part(U, u1, u2, lo, hi), part(U, u2, torch.ones_like(u2), hi, b)),
        )
        return torch.where(width > 0, out, lo.expand_as(out))

    def sample_theta(self, rng: Any, n: int | None = None) -> dict[str, Any]:
        """Draw the unknowns from their priors (a numpy ``Generator``): name -> value(s)."""
        return {
            name: rng.uniform(p.low, p.high, n)
            for name, p in zip(THETA_NAMES, self.priors, strict=True)
        }

    # -- files ----------------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CellDescription:
        """Build from the file's structure (see ``bothrow/cells/paper.toml``), validating it all.

        Sections: ``[cell]`` (``name``, ``pick_height``, ``rim_height``, ``object_radius``,
        ``move_latency_ms``, ``motion``, ``gravity``), ``[bucket]`` (``near``, ``far``: drawn
        positions, m; ``tolerance``: +- m), ``[release]`` (``latency_ms``, ``spread_ms``:
        ``[low, high]``), ``[limits]`` (``max_speed``, ``max_acceleration``: data-sheet values;
        ``tolerance``: relative, e.g. 0.2 for +-20%), ``[model]`` (``landing_noise``,
        ``outlier_rate``, ``range_doubt``).

        Raises:
            InvalidInput: Naming the first missing, unknown or bad value.
        """
        if not isinstance(data, Mapping):
            raise InvalidInput(f"cell description must be a table, got {type(data).__name__}")
        sections = {"cell", "bucket", "release", "limits", "model"}
        _unknown_keys(data, sections, "top level")
        for sec in sections:
            if sec in data and not isinstance(data[sec], Mapping):
                raise InvalidInput(f"cell description: [{sec}] must be a table")
        for sec in ("cell", "bucket", "release", "limits"):
            if sec not in data:
                raise InvalidInput(f"cell description: section [{sec}] is missing")
        cell, bucket, release, limits = (data[k] for k in ("cell", "bucket", "release", "limits"))
        model = data.get("model", {})
        _unknown_keys(
            cell,
            {"name", "pick_height", "rim_height", "object_radius", "move_latency_ms", "motion"}
            | {"gravity"},
            "cell",
        )
        _unknown_keys(bucket, {"near", "far", "tolerance"}, "bucket")
        _unknown_keys(release, {"latency_ms", "spread_ms"}, "release")
        _unknown_keys(limits, {"max_speed", "max_acceleration", "tolerance"}, "limits")
        _unknown_keys(model, {"landing_noise", "outlier_rate", "range_doubt"}, "model")
        name = cell.get("name", "cell")
        if not isinstance(name, str) or not name:
            raise InvalidInput(f"cell description: cell.name={name!r} is not a non-empty string")
        motion = cell.get("motion", "cycloidal")
        if motion not in MOTION_LAWS:
            raise InvalidInput(
                f"cell description: cell.motion={motion!r} is not one of "
                f"{', '.join(sorted(MOTION_LAWS))}"
            )
        tol = _number(bucket, "tolerance", "bucket")
        if tol < 0:
            raise InvalidInput(f"cell description: bucket.tolerance={tol!r} must be >= 0")
        near, far = _number(bucket, "near", "bucket"), _number(bucket, "far", "bucket")
        rel = _number(limits, "tolerance", "limits")
        if not 0.0 <= rel < 1.0:
            raise InvalidInput(f"cell description: limits.tolerance={rel!r} is outside [0, 1)")
        v = _number(limits, "max_speed", "limits", positive=True)
        a = _number(limits, "max_acceleration", "limits", positive=True)
        lat, spread = (
            _range(release, "latency_ms", "release"),
            _range(release, "spread_ms", "release"),
        )
        kwargs: dict[str, Any] = {
            "name": name,
            "motion": motion,
            "pick_height": _number(cell, "pick_height", "cell"),
            "rim_height": _number(cell, "rim_height", "cell"),
            "object_radius": _number(cell, "object_radius", "cell", positive=True),
            "move_latency": _number(cell, "move_latency_ms", "cell") / 1e3,
            "bucket_near": PriorRange(near - tol, near + tol),
            "bucket_far": PriorRange(far - tol, far + tol),
            "release_latency": PriorRange(lat.low / 1e3, lat.high / 1e3),
            "release_spread": PriorRange(spread.low / 1e3, spread.high / 1e3),
            "max_speed": PriorRange(v * (1 - rel), v * (1 + rel)),
            "max_acceleration": PriorRange(a * (1 - rel), a * (1 + rel)),
        }
        if "gravity" in cell:
            kwargs["gravity"] = _number(cell, "gravity", "cell", positive=True)
        for key in ("landing_noise", "outlier_rate", "range_doubt"):
            if key in model:
                kwargs[key] = _number(model, key, "model")
        return cls(**kwargs)

    @classmethod
    def load(cls, path: str | Path) -> CellDescription:
        """Read a cell description from a ``.toml`` or ``.json`` file.

        Raises:
            InvalidInput: If the file is missing, unreadable, not TOML/JSON or invalid.
        """
        p = Path(path)
        if not p.is_file():
            raise InvalidInput(f"cell description {str(p)!r} does not exist")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InvalidInput(f"cannot read cell description {str(p)!r}: {exc}") from None
        try:
            if p.suffix.lower() == ".json":
                data = json.loads(text)
            elif p.suffix.lower() == ".toml":
                if sys.version_info >= (3, 11):
                    import tomllib
                else:  # pragma: no cover - Python 3.10
                    import tomli as tomllib
                data = tomllib.loads(text)
            else:
                raise InvalidInput(f"cell description {str(p)!r}: use a .toml or .json file")
        except (ValueError, TypeError) as exc:
            if isinstance(exc, InvalidInput):
                raise
            raise InvalidInput(f"cell description {str(p)!r} does not parse: {exc}") from None
        try:
            return cls.from_dict(data)
        except InvalidInput as exc:
            raise InvalidInput(f"{p}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """Every field as plain data (prior ranges as ``[low, high]``), SI units."""
        out = asdict(self)
        for f in fields(self):
            if isinstance(getattr(self, f.name), PriorRange):
                out[f.name] = [getattr(self, f.name).low, getattr(self, f.name).high]
        return out


def paper_cell() -> CellDescription:
    """The paper's cell as drawn (``bothrow/cells/paper.toml``)."""
    return CellDescription.load(Path(__file__).parent / "cells" / "paper.toml")


def landing(
    desc: CellDescription,
    s: Tensor,
    t: Tensor,
    y: Tensor,
    z: Tensor,
    delay: Tensor,
    max_speed: Tensor,
    max_acceleration: Tensor,
) -> Tensor:
    """Lateral position where the object's centre crosses the rim plane, m (broadcasting).

    Args:
        desc: The cell's fixed geometry and motion law.
        s: Lateral pick position, m.
        t: Open-command time after the trigger, s.
        y: Horizontal displacement towards the bucket, m.
        z: Vertical displacement, m.
        delay: Time from the open command to the release, s.
        max_speed: Speed limit, m/s.
        max_acceleration: Acceleration limit, m/s^2.
    """
    T = move_duration(y, z, max_speed, max_acceleration, desc.motion)
    sigma = ((t + delay - desc.move_latency) / T).clamp(0.0, 1.0)
    u, du = _profile(desc.motion, sigma)
    x = s + y * u
    h = desc.pick_height + z * u
    vx = y * du / T
    vh = z * du / T
    g = desc.gravity
    flight = (vh + torch.sqrt(vh * vh + 2.0 * g * (h - desc.rim_height))) / g
    return x + vx * flight

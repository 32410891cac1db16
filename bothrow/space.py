"""Context and action spaces as data: names, units, bounds, normalisation and validation.

The paper's cell is one preset (:func:`paper_space`); another cell (a second bucket, a wider
belt, the object's mass as extra context) is another :class:`Space`, with no code changes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bothrow.errors import InvalidInput

__all__ = [
    "SPACES",
    "ActionSpace",
    "Box",
    "ContextSpace",
    "Space",
    "named_space",
    "paper_space",
    "wide_space",
]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of named, unit-carrying variables.

    Args:
        names: One name per dimension, e.g. ``("t", "y", "z")``.
        lower: Lower bounds, SI units.
        upper: Upper bounds, SI units; strictly above ``lower``.
        units: One unit per dimension, e.g. ``("s", "m", "m")``.

    Example:
        >>> box = Box(("s",), (-0.2,), (0.2,), ("m",))
        >>> float(box.to_unit(0.0)[0])
        0.5
    """

    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    units: tuple[str, ...]

    def __post_init__(self) -> None:
        for attr in ("names", "lower", "upper", "units"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        object.__setattr__(self, "lower", tuple(float(v) for v in self.lower))
        object.__setattr__(self, "upper", tuple(float(v) for v in self.upper))
        d = len(self.names)
        if d == 0 or not (len(self.lower) == len(self.upper) == len(self.units) == d):
            raise InvalidInput(
                f"box needs one name, lower bound, upper bound and unit per dimension; got "
                f"{len(self.names)} names, {len(self.lower)} lower, {len(self.upper)} upper, "
                f"{len(self.units)} units"
            )
        if len(set(self.names)) != d:
            raise InvalidInput(f"box names {self.names} are not unique")
        for n, lo, hi in zip(self.names, self.lower, self.upper, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InvalidInput(f"bounds of {n!r} must be finite with lower < upper: {lo}, {hi}")

    @property
    def dim(self) -> int:
        """Number of dimensions."""
        return len(self.names)

    @property
    def lower_array(self) -> np.ndarray:
        """Lower bounds as a float64 array of shape ``d``."""
        return np.asarray(self.lower, dtype=np.float64)

    @property
    def upper_array(self) -> np.ndarray:
        """Upper bounds as a float64 array of shape ``d``."""
        return np.asarray(self.upper, dtype=np.float64)

    @property
    def kind(self) -> str:
        """What the box holds, for error messages (``"context"``, ``"action"``, ``"value"``)."""
        return "value"

    def _as_array(self, x: Any, batch: bool) -> np.ndarray:
        what = self.kind
        if isinstance(x, (str, bytes)) or x is None:
            raise InvalidInput(f"{what} {x!r} is not numeric")
        try:
            arr = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"{what} {x!r} is not numeric") from exc
        if batch:
            if arr.ndim == 1 and self.dim == 1:
                arr = arr[:, None]
            if arr.ndim != 2 or arr.shape[1] != self.dim:
                raise InvalidInput(
                    f"{what} batch has shape {arr.shape}; expected (n, {self.dim}) for {self.names}"
                )
        else:
            if arr.ndim == 0 and self.dim == 1:
                arr = arr.reshape(1)
            if arr.shape != (self.dim,):
                raise InvalidInput(
                    f"{what} {x!r} has shape {arr.shape}; expected ({self.dim},) for {self.names}"
                )
        return arr

    def validate(self, x: Any) -> np.ndarray:
        """Check one point and return it as a float64 array of shape ``d``.

        A scalar is accepted for a one-dimensional box.

        Raises:
            InvalidInput: If ``x`` is not numeric, has the wrong shape, holds NaN or infinity, or
                lies outside the box. The message names the value and the bound.
        """
        arr = self._as_array(x, batch=False)
        self._check(arr[None, :])
        return arr

    def validate_batch(self, X: Any) -> np.ndarray:
        """Check a batch of points and return it as a float64 array of shape ``n x d``.

        Raises:
            InvalidInput: As :meth:`validate`, for the first offending row.
        """
        arr = self._as_array(X, batch=True)
        self._check(arr)
        return arr

    def _check(self, arr: np.ndarray) -> None:
        finite = np.isfinite(arr)
        below = arr < self.lower_array
        above = arr > self.upper_array
        bad = ~finite | below | above
        if not bad.any():
            return
        row, col = map(int, np.argwhere(bad)[0])
        v = arr[row, col]
        name, unit = self.names[col], self.units[col]
        where = f" (row {row})" if arr.shape[0] > 1 else ""
        if not finite[row, col]:
            raise InvalidInput(f"{self.kind} {name}={v}{where} is not finite")
        raise InvalidInput(
            f"{self.kind} {name}={float(v)!r} {unit}{where} is outside its bounds "
            f"[{self.lower[col]}, {self.upper[col]}] {unit}"
        )

    def contains(self, x: Any) -> bool:
        """Whether ``x`` is a valid point of the box (never raises)."""
        try:
            self.validate(x)
        except InvalidInput:
            return False
        return True

    def to_unit(self, x: Any) -> np.ndarray:
        """Map points (shape ``d`` or ``n x d``) from SI units to the unit cube."""
        arr = np.asarray(x, dtype=np.float64)
        if arr.ndim == 0:
            arr = arr.reshape(1)
        return (arr - self.lower_array) / (self.upper_array - self.lower_array)

    def from_unit(self, u: Any) -> np.ndarray:
        """Map points (shape ``d`` or ``n x d``) from the unit cube to SI units."""
        arr = np.asarray(u, dtype=np.float64)
        return self.lower_array + arr * (self.upper_array - self.lower_array)

    def clip(self, x: Any) -> np.ndarray:
        """Clamp points into the box (for optimiser round-off, not to repair bad input)."""
        return np.clip(np.asarray(x, dtype=np.float64), self.lower_array, self.upper_array)

    def sample(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Draw uniformly from the box: shape ``d`` when ``n`` is None, else ``n x d``."""
        size = (self.dim,) if n is None else (n, self.dim)
        return self.from_unit(rng.random(size))

    def describe(self) -> list[dict[str, Any]]:
        """The box as plain data (for stores and reports)."""
        return [
            {"name": n, "lower": lo, "upper": hi, "unit": u}
            for n, lo, hi, u in zip(self.names, self.lower, self.upper, self.units, strict=True)
        ]


@dataclass(frozen=True)
class ContextSpace(Box):
    """The box of contexts ``s`` the line's sensors report (the object's lateral position, ...)."""

    @property
    def kind(self) -> str:
        """``"context"``."""
        return "context"


@dataclass(frozen=True)
class ActionSpace(Box):
    """The box of throwing actions the robot may execute."""

    @property
    def kind(self) -> str:
        """``"action"``."""
        return "action"


@dataclass(frozen=True)
class Space:
    """A context space and an action space, and the joint unit cube models are fitted on.

    Joint points are laid out as ``[context..., action...]``.

    Args:
        context: The context box.
        action: The action box.
    """

    context: ContextSpace
    action: ActionSpace

    @property
    def dim(self) -> int:
        """Joint dimension ``d_s + d_a``."""
        return self.context.dim + self.action.dim

    @property
    def context_columns(self) -> list[int]:
        """Indices of the context columns in a joint point."""
        return list(range(self.context.dim))

    @property
    def action_columns(self) -> list[int]:
        """Indices of the action columns in a joint point."""
        return list(range(self.context.dim, self.dim))

    def joint_unit(self, contexts: Any, actions: Any) -> np.ndarray:
        """Validate and map context/action batches (``n x d_s``, ``n x d_a``) to ``n x d``."""
        S = self.context.validate_batch(contexts)
        A = self.action.validate_batch(actions)
        if S.shape[0] != A.shape[0]:
            raise InvalidInput(f"{S.shape[0]} contexts but {A.shape[0]} actions")
        return np.concatenate([self.context.to_unit(S), self.action.to_unit(A)], axis=1)

    def describe(self) -> dict[str, Any]:
        """The space as plain data (for stores and reports)."""
        return {"context": self.context.describe(), "action": self.action.describe()}

    @classmethod
    def from_description(cls, data: dict[str, Any]) -> Space:
        """Rebuild a space from :meth:`describe` output."""

        def box(kind: type[Box], rows: Sequence[dict[str, Any]]) -> Any:
            return kind(
                tuple(r["name"] for r in rows),
                tuple(r["lower"] for r in rows),
                tuple(r["upper"] for r in rows),
                tuple(r["unit"] for r in rows),
            )

        try:
            return cls(box(ContextSpace, data["context"]), box(ActionSpace, data["action"]))
        except (KeyError, TypeError) as exc:
            raise InvalidInput(f"not a space description: {data!r}") from exc


PAPER_CONTEXT = ContextSpace(("s",), (-0.2,), (0.2,), ("m",))
PAPER_ACTION = ActionSpace(
    ("t", "y", "z"), (0.060, 0.04, 0.04), (0.110, 0.10, 0.09), ("s", "m", "m")
)

PAPER_SPACE_DATA: dict[str, list[dict[str, Any]]] = {
    "context": PAPER_CONTEXT.describe(),
    "action": PAPER_ACTION.describe(),
}


def paper_space() -> Space:
    """The paper's cell as a :class:`Space`.

    ``s`` in [-0.2, 0.2] m; ``t`` in [60, 110] ms, ``y`` in [0.04, 0.10] m, ``z`` in
    [0.04, 0.09] m.

    Example:
        >>> paper_space().action.names
        ('t', 'y', 'z')
    """
    return Space(PAPER_CONTEXT, PAPER_ACTION)


def _bounds(rows: Sequence[tuple[str, float, float, str]]) -> list[dict[str, Any]]:
    return [{"name": n, "lower": lo, "upper": hi, "unit": u} for n, lo, hi, u in rows]


#: Named spaces of the paper's cell, as data (:meth:`Space.describe`'s layout); see
#: :func:`named_space`.
SPACES: dict[str, dict[str, list[dict[str, Any]]]] = {
    "paper": PAPER_SPACE_DATA,
    "wide": {
        "context": PAPER_SPACE_DATA["context"],
        "action": _bounds(
            [("t", 0.060, 0.450, "s"), ("y", 0.04, 0.60, "m"), ("z", 0.04, 0.09, "m")]
        ),
    },
}


def named_space(name: str) -> Space:
    """A space from :data:`SPACES` by name (``"paper"``, ``"wide"``).

    Raises:
        InvalidInput: For an unknown name.

    Example:
        >>> named_space("wide").action.upper
        (0.45, 0.6, 0.09)
    """
    if name not in SPACES:
        raise InvalidInput(f"unknown space {name!r}; known: {', '.join(sorted(SPACES))}")
    return Space.from_description(SPACES[name])


def wide_space() -> Space:
    """The paper's cell with a wider action box, where speed and sureness trade off.

    The paper's context; ``t`` in [60, 450] ms, ``y`` in [0.04, 0.60] m, ``z`` in [0.04, 0.09]
    m: the gripper may carry the object over the bucket (``s + y`` inside the opening, for
    every context) and open there after the move has stopped, which drops it (pick-and-place:
    slow, near-certain), or throw it from a short, fast move as in the paper's box.
    """
    return named_space("wide")

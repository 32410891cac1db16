"""Drift scenarios: a simulated cell that changes while it throws (wear, a moved bucket).

A :class:`Drift` says how far one parameter of the cell has moved at a given throw, counted
from the cell's first throw (throw 1). Three kinds, with the sizes of a real line's changes:

``step-delay``
    The gripper's release delay grows by ``size`` (default +8 ms) from throw ``at`` on (a worn
    or re-plumbed pneumatic gripper): both ends of the delay's range move.
``ramp-delay``
    The release delay grows linearly from throw ``at``, by ``size`` (default +10 ms) over
    ``throws`` throws (default 2,000), then stays (gradual wear).
``bucket``
    The bucket is moved ``size`` (default +3 cm, away from the belt) at throw ``at``.

A drift is deterministic: it depends on the throw count only, never on a generator, so two cells
with the same seed and the same drift throw exactly alike. The cells take it as an option of
their spec, ``sim:projectile:drift=step-delay@1000`` (``drift_size=`` and ``drift_throws=``
change the size and the ramp's length), or as ``drift=`` of their constructor.

Example:
    >>> d = Drift.parse("ramp-delay@100", throws=200)
    >>> d.offset(100), round(d.offset(200), 4), d.offset(10_000)
    (0.0, 0.005, 0.01)
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from bothrow.errors import InvalidInput

__all__ = ["DRIFT_KINDS", "Drift", "as_drift", "drifted"]

#: Drift kinds and their default sizes (s for the delay, m for the bucket).
DRIFT_KINDS = {"step-delay": 0.008, "ramp-delay": 0.010, "bucket": 0.03}


@dataclass(frozen=True)
class Drift:
    """A change of the cell from a given throw on.

    Args:
        kind: One of :data:`DRIFT_KINDS`.
        at: The first throw (counted from 1) that meets the changed cell.
        size: How far the parameter moves: s for the delay kinds, m for the bucket (the
            kind's default when None).
        throws: Length of a ramp, throws (``ramp-delay`` only).
    """

    kind: str
    at: int
    size: float | None = None
    throws: int = 2000

    def __post_init__(self) -> None:
        if self.kind not in DRIFT_KINDS:
            raise InvalidInput(f"drift kind {self.kind!r} is not one of {', '.join(DRIFT_KINDS)}")
        if isinstance(self.at, bool) or int(self.at) != self.at or int(self.at) < 1:
            raise InvalidInput(f"drift at={self.at!r} must be a throw number >= 1")
        if self.size is not None and not abs(float(self.size)) < 1.0:
            raise InvalidInput(f"drift size={self.size!r} must be finite and below 1 (s or m)")
        if int(self.throws) < 1:
            raise InvalidInput(f"drift throws={self.throws!r} must be >= 1")

    @classmethod
    def parse(cls, text: str, size: float | None = None, throws: int = 2000) -> Drift:
        """A drift from ``KIND@AT`` (``step-delay@1000``), with an optional size and ramp length.

        Raises:
            InvalidInput: For an unknown kind or a throw number that is not an integer >= 1.
        """
        kind, at_sign, at = str(text).partition("@")
        if not at_sign or not at.strip().isdigit():
            raise InvalidInput(
                f"drift {text!r} is not KIND@THROW (KIND one of {', '.join(DRIFT_KINDS)}, "
                "THROW the first changed throw, e.g. step-delay@1000)"
            )
        return cls(kind.strip(), int(at), None if size is None else float(size), int(throws))

    @property
    def magnitude(self) -> float:
        """The full size of the change (s or m)."""
        return DRIFT_KINDS[self.kind] if self.size is None else float(self.size)

    def offset(self, throw: int) -> float:
        """How far the parameter has moved at throw number ``throw`` (s or m)."""
        n = int(throw) - int(self.at)
        if n < 0:
            return 0.0
        if self.kind == "ramp-delay":
            return self.magnitude * min(n / int(self.throws), 1.0)
        return self.magnitude

    def describe(self) -> dict[str, Any]:
        """The drift as JSON-ready data."""
        return {
            "kind": self.kind,
            "at": int(self.at),
            "size": self.magnitude,
            "throws": self.throws,
        }


def as_drift(drift: Drift | str | None, size: float | None, throws: int | None) -> Drift | None:
    """The cells' ``drift=`` option as a :class:`Drift` (None: the cell never changes)."""
    if drift is None or drift == "":
        if size is not None or throws is not None:
            raise InvalidInput("drift_size and drift_throws need a drift=KIND@THROW")
        return None
    if isinstance(drift, Drift):
        return drift
    return Drift.parse(drift, size, 2000 if throws is None else int(throws))


def drifted(config: Any, drift: Drift | None, throw: int) -> Any:
    """``config`` (a projectile or rim configuration) as the drift has changed it at ``throw``."""
    if drift is None:
        return config
    d = drift.offset(throw)
    if drift.kind == "bucket":
        return replace(config, bucket_near=config.bucket_near + d, bucket_far=config.bucket_far + d)
    move = config.move
    return replace(
        config, move=replace(move, delay_low=move.delay_low + d, delay_high=move.delay_high + d)
    )

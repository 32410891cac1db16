"""Small value types shared by the whole library: outcomes and throws."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

__all__ = ["Cell", "Outcome", "Throw"]

_NAMES = {1: "SUCCESS", 0: "FAILURE", -1: "UNKNOWN"}


@dataclass(frozen=True)
class Outcome:
    """The result of one throw: success, failure or unknown (the camera could not tell).

    Outcomes compare equal by their code alone, so ``r == Outcome.SUCCESS`` holds for a success
    of any kind; the ``reason`` (``"direct"``, ``"rim-in"``, ...) and ``details`` say more.

    Args:
        code: ``1`` success, ``0`` failure, ``-1`` unknown.
        reason: A short word saying why, e.g. ``"rim-out"``; empty when the cell cannot tell.
        details: Anything else the cell measured (landing point, rest position, ...).
        cycle_time: Time from the throw trigger to the robot ready for the next pick, s, as
            the cell measured or simulated it; None when the cell does not report it (an old
            robot module, a log written before cycle times were stored).

    Example:
        >>> Outcome.SUCCESS == Outcome(1, "rim-in")
        True
        >>> Outcome.from_label(0).name
        'FAILURE'
    """

    code: int
    reason: str = field(default="", compare=False)
    details: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)
    cycle_time: float | None = field(default=None, compare=False)

    SUCCESS: ClassVar[Outcome]
    FAILURE: ClassVar[Outcome]
    UNKNOWN: ClassVar[Outcome]

    def __post_init__(self) -> None:
        if self.code not in _NAMES:
            from bothrow.errors import InvalidInput

            raise InvalidInput(f"outcome code {self.code!r} is not one of 1, 0, -1")
        object.__setattr__(self, "details", MappingProxyType(dict(self.details)))
        c = self.cycle_time
        if c is not None:
            from bothrow.errors import InvalidInput

            if isinstance(c, bool) or not isinstance(c, (int, float, np.floating)):
                raise InvalidInput(f"cycle_time={c!r} is not a number of seconds")
            if not (math.isfinite(c) and c > 0):
                raise InvalidInput(f"cycle_time={c!r} s must be finite and > 0")
            object.__setattr__(self, "cycle_time", float(c))

    @property
    def name(self) -> str:
        """``"SUCCESS"``, ``"FAILURE"`` or ``"UNKNOWN"``."""
        return _NAMES[self.code]

    @property
    def known(self) -> bool:
        """Whether the outcome is success or failure (and so can be trained on)."""
        return self.code != -1

    @property
    def side(self) -> int:
        """Where a miss landed: ``-1`` short of the bucket, ``+1`` beyond it, ``0`` otherwise.

        Read from the reason (``"short"``, ``"long"``); ``0`` for a success, an unknown outcome
        and a miss whose side the cell could not see (``"rim-out"``, or no reason).

        Example:
            >>> Outcome(0, "short").side, Outcome(0, "rim-out").side, Outcome.SUCCESS.side
            (-1, 0, 0)
        """
        if self.code != 0:
            return 0
        return {"short": -1, "long": 1}.get(self.reason, 0)

    @property
    def succeeded(self) -> bool:
        """Whether the object ended in the bucket."""
        return self.code == 1

    @classmethod
    def from_label(cls, label: Any, reason: str = "") -> Outcome:
        """Build an outcome from a label: ``1``/``True`` success, ``0``/``False`` failure.

        Also accepts an :class:`Outcome` (returned as is) and ``-1`` or ``None`` for unknown.

        Raises:
            InvalidInput: For any other value (``-1``/``+1`` labels are *not* silently accepted
                as failure/success: ``-1`` means unknown).
        """
        if isinstance(label, Outcome):
            return label
        if label is None:
            return cls(-1, reason)
        if isinstance(label, (bool, np.bool_)):
            return cls(int(label), reason)
        if isinstance(label, (int, np.integer)) and int(label) in _NAMES:
            return cls(int(label), reason)
        if isinstance(label, (float, np.floating)) and float(label) in (0.0, 1.0):
            return cls(int(label), reason)
        if isinstance(label, str) and label.upper() in _NAMES.values():
            return {"SUCCESS": cls(1, reason), "FAILURE": cls(0, reason)}.get(
                label.upper(), cls(-1, reason)
            )
        from bothrow.errors import InvalidInput

        raise InvalidInput(
            f"outcome {label!r} is not a label: use 1/True (success), 0/False (failure), "
            "-1/None (unknown) or an Outcome"
        )

    def __repr__(self) -> str:
        extra = f", {self.reason!r}" if self.reason else ""
        return f"Outcome.{self.name}{extra}" if not extra else f"Outcome({self.name}{extra})"


Outcome.SUCCESS = Outcome(1)
Outcome.FAILURE = Outcome(0)
Outcome.UNKNOWN = Outcome(-1)


@dataclass(frozen=True)
class Throw:
    """One throw as the controller saw it.

    Args:
        context: The context ``s`` (shape ``d_s``), SI units.
        action: The action ``(t, y, z)`` (shape ``d_a``), seconds and metres.
        outcome: What happened.
    """

    context: np.ndarray
    action: np.ndarray
    outcome: Outcome


@runtime_checkable
class Cell(Protocol):
    """Anything bothrow can throw with: a simulator, the emulator or the real cell.

    ``next_object()`` blocks until the next object arrives and returns its context (a float for
    the paper's one-dimensional context, else an array of shape ``d_s``); ``throw(context,
    action)`` executes one throw and returns its :class:`Outcome`.
    """

    def next_object(self) -> Any:
        """Return the context of the next object on the belt."""
        ...

    def throw(self, context: Any, action: np.ndarray) -> Outcome:
        """Throw the object at ``context`` with ``action`` and report what happened."""
        ...

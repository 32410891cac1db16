"""Errors and warnings raised by bothrow.

Every exception derives from :class:`BothrowError`; every warning from :class:`BothrowWarning`,
mirroring botorch's ``BotorchError`` / ``BotorchWarning`` split.
"""

from __future__ import annotations

__all__ = [
    "BothrowError",
    "BothrowWarning",
    "FitWarning",
    "HardwareError",
    "InvalidInput",
    "ProtocolError",
    "StoreError",
]


class BothrowError(Exception):
    """Root of every bothrow exception."""


class InvalidInput(BothrowError, ValueError):
    """A context, action, outcome or file that is out of bounds, malformed or of the wrong shape.

    The message always names the offending value and the bound or rule it breaks.
    """


class HardwareError(BothrowError, RuntimeError):
    """The robot, the camera or the conveyor feed failed or did not answer in time."""


class ProtocolError(HardwareError):
    """A peer sent a message that does not follow the robot or conveyor protocol."""


class StoreError(BothrowError):
    """The throw log cannot be opened or does not match what the caller expects."""


class BothrowWarning(UserWarning):
    """Root of every bothrow warning."""


class FitWarning(BothrowWarning, RuntimeWarning):
    """A model refit failed; the last good model is kept."""

"""The RAPID throw server's limits, as the client and the emulator use them.

``BothrowThrow.mod`` (in this folder) is what runs on the controller; the constants below are
its ``CONST`` values, written once for Python. The client (:mod:`bothrow.cell.robot`), the
protocol (:mod:`bothrow.cell.protocol`) and the emulator (:mod:`bothrow.cell.emulator`) read
them from here, and ``tests/bothrow/cell/test_rapid.py`` parses the ``.mod`` file and checks
that every one of them equals the module's, so the three cannot drift apart.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = [
    "BOUNDS",
    "IDLE_TIMEOUT",
    "MAX_LINE",
    "MAX_NUMBER",
    "MAX_SEQ",
    "MIN_PROTOCOL_VERSION",
    "MOVE_LATENCY",
    "NAMES",
    "PROTOCOL_VERSION",
    "THROW_TIMEOUT",
    "module_path",
]

#: Newest protocol version the module speaks (2: ``DONE <seq> <cycle_s>``).
PROTOCOL_VERSION = 2
#: Oldest protocol version the module still speaks (1: ``DONE <seq>``, no cycle time).
MIN_PROTOCOL_VERSION = 1
#: Seconds of client silence after which the module drops the client.
IDLE_TIMEOUT = 30.0
#: Seconds a whole throw may take before the module aborts it with ``FAIL <seq> timeout``.
THROW_TIMEOUT = 5.0
#: Longest line, characters before its newline (a ``\r`` counts): a RAPID string holds 80.
MAX_LINE = 80
#: Longest number field the module parses (sign, digits, point; no exponent).
MAX_NUMBER = 12
#: Largest sequence number (integers up to 2**23 are exact in RAPID's ``num``).
MAX_SEQ = 2**23 - 1
#: Seconds from the throw trigger to the TCP leaving the pick pose (``MOVE_LATENCY``).
MOVE_LATENCY = 0.075
#: The values of a THROW, in order: context ``s``, then the action ``(t, y, z)``.
NAMES = ("s", "t", "y", "z")
#: The module's bounds ``S_MIN`` ... ``Z_MAX``, SI units, by name.
BOUNDS = {"s": (-0.2, 0.2), "t": (0.060, 0.110), "y": (0.04, 0.10), "z": (0.04, 0.09)}


def module_path() -> Path:
    """Path of the shipped ``BothrowThrow.mod``."""
    return Path(str(files("bothrow.cell.rapid") / "BothrowThrow.mod"))

"""Defaults of the online loop that the command line shows in its help without importing torch.

:mod:`bothrow.loop` publishes them (``bothrow.loop.DEFAULT_MAX_STALENESS``); they live here
because the loop imports torch, and ``bothrow learn --help`` must answer in a fraction of a
second.
"""

from __future__ import annotations

__all__ = ["MAX_STALENESS", "STALENESS_FRACTION"]

#: See :data:`bothrow.loop.DEFAULT_MAX_STALENESS`.
MAX_STALENESS = 8

#: See :data:`bothrow.loop.DEFAULT_STALENESS_FRACTION`.
STALENESS_FRACTION: float | None = None

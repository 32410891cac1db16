"""A live, read-only web page of a run: ``bothrow dashboard`` and ``bothrow learn --dashboard``.

The page shows the success over the last throws, the greedy policy's predicted ESR with its
band, misses, the throw rate, the refit state and the time split per throw, drift detections,
the last throws with their camera evidence, and the uncertainty map along the conveyor width,
updated as throws arrive. :class:`Dashboard` serves it; it reads the throw log read-only, in a
process of its own when ``bothrow learn`` starts it, so it never delays a decision.
"""

from bothrow.dashboard.server import DEFAULT_PORT, Dashboard, open_dashboard, parse_bind

__all__ = ["DEFAULT_PORT", "Dashboard", "open_dashboard", "parse_bind"]

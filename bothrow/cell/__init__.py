"""The real cell and its parts (robot, camera, conveyor feed), the emulator, and cell lookup.

Hardware libraries (OpenCV, sockets to the robot) are imported only inside this package.
"""

from bothrow.cell.registry import available_sims, open_cell

__all__ = ["available_sims", "open_cell"]

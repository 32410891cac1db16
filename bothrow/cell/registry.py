"""Find cells by name: simulators through the ``bothrow.cells`` entry-point group.

bothrow never imports the simulators: a distribution registers them, e.g.::

    [project.entry-points."bothrow.cells"]
    rim = "sims.rim:RimCell"

so a third party can add a world without touching bothrow.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from bothrow.errors import InvalidInput

__all__ = ["available_sims", "load_sim", "open_cell"]


def available_sims() -> list[str]:
    """Names of the registered simulators."""
    return sorted(ep.name for ep in entry_points(group="bothrow.cells"))


def load_sim(name: str) -> Any:
    """The simulator class (or factory) registered as ``name``.

    Raises:
        InvalidInput: If no simulator has that name.
    """
    for ep in entry_points(group="bothrow.cells"):
        if ep.name == name:
            return ep.load()
    raise InvalidInput(f"unknown simulator {name!r}; registered: {', '.join(available_sims())}")


def open_cell(spec: str, seed: int | None = None, **options: Any) -> Any:
    """Open a cell from a spec string.

    Args:
        spec: ``sim:NAME`` for a registered simulator (``sim:projectile``, ``sim:rim``).
        seed: Seed for a simulator.
        **options: Passed to the cell's constructor.

    Raises:
        InvalidInput: For a malformed spec or an unknown name.
    """
    kind, _, rest = spec.partition(":")
    if kind == "sim" and rest:
        return load_sim(rest)(seed=seed, **options)
    raise InvalidInput(f"cell spec {spec!r} is not one of sim:NAME ({', '.join(available_sims())})")

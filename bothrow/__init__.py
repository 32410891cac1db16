"""bothrow: a learning controller that throws waste into buckets beside a recycling conveyor."""

from importlib.metadata import PackageNotFoundError, version

from bothrow.controller import Controller
from bothrow.errors import BothrowError, InvalidInput
from bothrow.space import ActionSpace, Box, ContextSpace, Space, paper_space
from bothrow.types import Cell, Outcome, Throw

try:
    __version__ = version("bothrow")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0"

__all__ = [
    "ActionSpace",
    "BothrowError",
    "Box",
    "Cell",
    "ContextSpace",
    "Controller",
    "InvalidInput",
    "Outcome",
    "Space",
    "Throw",
    "__version__",
    "paper_space",
]

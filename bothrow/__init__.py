"""bothrow: a learning controller that throws waste into buckets beside a recycling conveyor.

The public names load on first use (PEP 562), so that ``import bothrow`` costs no torch (nor
numpy) and the command line's ``--help`` answers at once; ``from bothrow import Controller``
works as usual.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from bothrow.errors import BothrowError, InvalidInput

if TYPE_CHECKING:
    from bothrow.controller import Controller
    from bothrow.space import ActionSpace, Box, ContextSpace, Space, paper_space
    from bothrow.types import Cell, Outcome, Throw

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

#: Where each lazily loaded public name lives.
_LAZY = {
    "ActionSpace": "bothrow.space",
    "Box": "bothrow.space",
    "ContextSpace": "bothrow.space",
    "Space": "bothrow.space",
    "paper_space": "bothrow.space",
    "Cell": "bothrow.types",
    "Outcome": "bothrow.types",
    "Throw": "bothrow.types",
    "Controller": "bothrow.controller",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("bothrow")
    except PackageNotFoundError:  # pragma: no cover - a source tree without install
        return "0.0.0"


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif name == "__version__":
        value = _version()
    else:
        raise AttributeError(f"module 'bothrow' has no attribute {name!r}")
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

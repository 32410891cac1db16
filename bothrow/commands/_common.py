"""What several subcommands share: the preset option, opening an existing throw log."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_preset_argument", "existing_store", "preset_names", "preset_spec"]


def preset_names() -> list[str]:
    """The registered presets' names, sorted (read from the registry, which needs no torch)."""
    from bothrow.presets import PRESETS

    return sorted(PRESETS)


def preset_spec(text: str) -> str:
    """Check a ``--preset`` value's name against the registry, before anything is created.

    The options after the name (``gp-phys:particles=512``) are checked when the preset is
    built, which is still before a command writes anything.

    Raises:
        argparse.ArgumentTypeError: For a name that is not registered.
    """
    name = text.partition(":")[0]
    names = preset_names()
    if name not in names:
        raise argparse.ArgumentTypeError(
            f"unknown preset {name!r}; known: {', '.join(names)}"
            + (f" (from {text!r})" if name != text else "")
        )
    return text


def add_preset_argument(parser: Any, default: str) -> None:
    """Add ``--preset SPEC`` to ``parser`` (or an argument group), its help listing the presets.

    Args:
        parser: An :class:`argparse.ArgumentParser` or argument group.
        default: What the default is, in words ("gp-ucb", "the run's own").
    """
    parser.add_argument(
        "--preset",
        type=preset_spec,
        default=None,
        metavar="SPEC",
        help=f"controller preset, NAME[:KEY=VALUE,...] with NAME one of {', '.join(preset_names())}"
        f" (default {default})",
    )


def existing_store(path: str, check: str = "auto") -> Any:
    """Open the throw log at ``path`` for a command that reads it: never create one.

    Args:
        path: The throw log.
        check: Its integrity check on opening (:class:`~bothrow.store.Store`'s ``check``).

    Raises:
        StoreError: When there is no file at ``path``.
    """
    from bothrow.errors import StoreError
    from bothrow.store import Store

    if path != ":memory:" and not Path(path).is_file():
        what = "is a folder, not a throw log" if Path(path).is_dir() else "does not exist"
        raise StoreError(f"no throw log at {path!r}: the file {what}")
    return Store(path, check=check)

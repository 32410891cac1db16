"""The ``bothrow`` command.

Each subcommand lives in its own module under :mod:`bothrow.commands`, which defines
``register(subparsers)``; the modules import their heavy dependencies (torch, gpytorch,
botorch, matplotlib, OpenCV) only when run, so ``bothrow --help`` and every subcommand's
``--help`` answer in a fraction of a second. Every option's help shows its default.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import Any

from bothrow.errors import BothrowError

__all__ = ["build_parser", "main"]

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = ("demo", "learn", "runs", "dashboard", "study", "map", "emulate", "camera")


class HelpFormatter(argparse.HelpFormatter):
    """Help that shows every option's default, unless its text already says it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            action.option_strings
            and not action.required
            and action.nargs != 0
            and action.default not in (None, argparse.SUPPRESS, [])
            and "default" not in text
        ):
            text += " (default %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """An argument parser whose help shows the defaults (subcommands' parsers too)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


class _Version(argparse._VersionAction):
    """``--version``, read from the package metadata only when asked (that import is slow)."""

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        from bothrow import __version__

        self.version = f"bothrow {__version__}"
        super().__call__(parser, *args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = _Parser(
        prog="bothrow", description="Learn to throw objects into buckets beside a conveyor."
    )
    parser.add_argument("--version", action=_Version, help="show the version and exit")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"bothrow.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"bothrow.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def _single_thread_torch() -> None:
    """Run torch on one intra-op thread unless ``BOTHROW_TORCH_THREADS`` says otherwise.

    bothrow's tensors are small (hundreds of points, a few dimensions): extra threads only add
    synchronisation, and on a loaded machine OpenMP spin-waiting made fits 10x slower. Only
    for the commands that use torch (``set_defaults(torch=True)``): importing it takes seconds.
    """
    import os

    threads = int(os.environ.get("BOTHROW_TORCH_THREADS", "1"))
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


class _StderrHandler(logging.StreamHandler):
    """A log handler writing to ``sys.stderr`` as it is when a record comes.

    A progress bar redirects ``sys.stderr`` while it is drawn, so that log lines print above
    the bar instead of through it.
    """

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``bothrow`` command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "torch", False):
        _single_thread_torch()
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        handlers=[_StderrHandler()],
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BothrowError as exc:
        print(f"bothrow: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bothrow: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

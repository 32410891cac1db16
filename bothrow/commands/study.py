"""``bothrow study NAME ...``: run a study registered in the ``bothrow.studies`` entry points."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register"]


def _studies() -> dict[str, object]:
    from importlib.metadata import entry_points  # slow to import: only when studies are listed

    return {ep.name: ep for ep in entry_points(group="bothrow.studies")}


class _Help(argparse._HelpAction):
    """``--help`` that lists the registered studies (looked up only when help is asked for)."""

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        parser.epilog = "studies: " + ", ".join(sorted(_studies()))
        super().__call__(parser, *args, **kwargs)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` subcommand."""
    p = sub.add_parser(
        "study",
        help="run a study (figures and tables)",
        description="Run a study; the arguments after NAME go to the study "
        "(bothrow study NAME --help lists them).",
        add_help=False,
    )
    p.add_argument("-h", "--help", action=_Help, help="show this help message and exit")
    p.add_argument("name", nargs="?", help="study name (listed below)")
    p.add_argument("args", nargs=argparse.REMAINDER, help="the study's own arguments")
    p.set_defaults(func=_run, _parser=p)


def _run(args: argparse.Namespace) -> int:
    studies = _studies()
    if not args.name:
        args._parser.epilog = "studies: " + ", ".join(sorted(studies))
        args._parser.print_help()
        return 2
    if args.name not in studies:
        from bothrow.errors import InvalidInput

        raise InvalidInput(f"unknown study {args.name!r}; known: {', '.join(sorted(studies))}")
    if not {"-h", "--help"} & set(args.args):
        from bothrow.cli import _single_thread_torch

        _single_thread_torch()
    main = studies[args.name].load()  # type: ignore[attr-defined]
    return int(main(args.args) or 0)

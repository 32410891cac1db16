"""``bothrow study NAME ...``: run a study registered in the ``bothrow.studies`` entry points."""

from __future__ import annotations

import argparse
from importlib.metadata import entry_points

__all__ = ["register"]


def _studies() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group="bothrow.studies")}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` subcommand."""
    p = sub.add_parser(
        "study",
        help="run a study (figures and tables)",
        description="Run a study; the arguments after NAME go to the study "
        "(bothrow study NAME --help lists them).",
    )
    p.add_argument("name", nargs="?", help="study name: " + ", ".join(sorted(_studies())))
    p.add_argument("args", nargs=argparse.REMAINDER, help="the study's own arguments")
    p.set_defaults(func=_run, _parser=p)


def _run(args: argparse.Namespace) -> int:
    studies = _studies()
    if not args.name:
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

"""``bothrow dashboard``: a live, read-only web page of a run of a throw log.

Examples::

    bothrow dashboard --store throws.db                 # the latest run, http://127.0.0.1:8050/
    bothrow dashboard --store line.db --run 3 --bind 8060
    BOTHROW_DASHBOARD_TOKEN=... bothrow dashboard --store line.db --bind 0.0.0.0:8050 --allow-remote

It works on a log being written (``bothrow learn`` in another process) as on a finished one,
and never writes to it. ``bothrow learn --dashboard [HOST:]PORT`` starts the same page for the
run it learns.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["NICE_ENV", "PARENT_ENV", "TOKEN_ENV", "add_security_options", "register"]

#: Environment variable holding the token of a remote dashboard (a command line is visible to
#: every user of the machine; the environment is not).
TOKEN_ENV = "BOTHROW_DASHBOARD_TOKEN"

#: Set for the dashboard that ``bothrow learn`` starts: the learner's pid (the page stops when
#: that process is gone) and a niceness to add where no nice(1) started it.
PARENT_ENV = "BOTHROW_DASHBOARD_PARENT"
NICE_ENV = "BOTHROW_DASHBOARD_NICE"


def add_security_options(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """Add ``--allow-remote`` (named ``--{prefix}allow-remote``)."""
    p.add_argument(
        f"--{prefix}allow-remote",
        action="store_true",
        help="allow a non-loopback address; every client must then present a token "
        f"(${TOKEN_ENV}, or one generated and printed with the URL)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``dashboard`` subcommand."""
    p = sub.add_parser(
        "dashboard",
        help="live read-only web page of a run (a log being written, or a finished one)",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--store", required=True, help="throw log (SQLite file)")
    p.add_argument("--run", type=int, default=None, help="run id (default: the latest)")
    p.add_argument(
        "--bind",
        default="127.0.0.1:8050",
        metavar="[HOST:]PORT",
        help="address to serve on (default 127.0.0.1:8050; port 0: any free port)",
    )
    add_security_options(p)
    p.add_argument(
        "--window", type=int, default=50, help="throws in the recent figures (default 50)"
    )
    p.add_argument(
        "--map-interval",
        type=float,
        default=5.0,
        help="least seconds between two refits of the page's uncertainty map (default 5)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from bothrow.dashboard import open_dashboard

    # Set by 'bothrow learn --dashboard' (bothrow.dashboard.process) for the child it starts.
    nice = int(os.environ.pop(NICE_ENV, "0") or 0)
    parent = os.environ.pop(PARENT_ENV, "")
    parent_pid = int(parent) if parent.isdigit() else None
    if nice:
        os.nice(nice)
    if parent_pid is not None:
        import signal

        # Started by 'bothrow learn', it ends with it: Ctrl-C is the learner's to handle (it
        # finishes the throw in flight first).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    dash = open_dashboard(
        args.store,
        args.run,
        args.bind,
        allow_remote=args.allow_remote,
        token=os.environ.get(TOKEN_ENV) or None,
        window=args.window,
        map_interval=args.map_interval,
        parent_pid=parent_pid,
    )
    with dash:
        print(
            f"dashboard {dash.url}  (run {dash.info.id} of {args.store})",
            file=sys.stderr,
            flush=True,
        )
        dash.wait()
    return 0

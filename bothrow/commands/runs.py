"""``bothrow runs``: list the runs of a throw log with their figures; export and import CSV.

Each run's line ends with where its time per throw went: the mean ms per throw of the decision,
the robot, the detection, the store commit, the loop's refit time (synchronous fits and waits at
the staleness bound) and its table builds, then the refit backlog (mean/max known outcomes the
deciding model lacked) and the number of throws that waited for a refit. Where the cell reports
each throw's cycle time (trigger to ready for the next pick), the line shows the mean cycle time
and the objects sorted per minute of cycle time (misses count as lost time), over the run and
over its last ``--last`` throws; a run logged without cycle times shows ``-`` there.

Examples::

    bothrow runs --store throws.db
    bothrow runs --store throws.db --export 3 run3.csv
    bothrow runs --store other.db --import run3.csv
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import datetime, timezone
from typing import Any

__all__ = ["register", "run_figures"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``runs`` subcommand."""
    p = sub.add_parser(
        "runs",
        help="list stored runs with their figures; CSV export and import",
        description="List the runs of a throw log with their figures; export and import CSV.",
    )
    p.add_argument("--store", default="throws.db", help="throw log (SQLite file)")
    p.add_argument(
        "--last",
        type=int,
        default=100,
        help="window of the recent figures: success rate over the last LAST known outcomes, "
        "sorted/min over the last LAST throws (default 100)",
    )
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument(
        "--check",
        action="store_true",
        help="check every page of the file on opening (PRAGMA quick_check: seconds at a "
        "million throws); by default a log over 16 MiB gets a bounded check unless its last "
        "writer did not close cleanly",
    )

    p.add_argument(
        "--export",
        nargs=2,
        metavar=("RUN", "FILE"),
        help="write run RUN's throws to FILE (CSV); by default the runs are listed",
    )
    p.add_argument(
        "--import",
        dest="import_",
        metavar="FILE",
        help="import FILE (CSV) as a new run, creating the throw log if needed "
        "(default: no import)",
    )
    p.set_defaults(func=_run)


#: Time-split figures: name in the figures, ThrowRecord field.
SPLIT = (
    ("decision", "decision_s"),
    ("robot", "robot_s"),
    ("detect", "detect_s"),
    ("commit", "commit_s"),
    ("refit", "loop_refit_s"),
    ("table", "loop_table_s"),
)


def run_figures(store: Any, info: Any, last: int = 100) -> dict[str, Any]:
    """Figures of one run: counts, success rates (all and last ``last``), timings.

    Every figure is computed in the database (:meth:`~bothrow.store.Store.figures`), so a
    run of a million throws is listed in a fraction of a second. The time split
    (``*_ms_mean``: mean ms per throw of each phase, over the throws that logged it;
    ``backlog_mean``/``backlog_max``; ``refit_waits``, the throws whose decision waited for
    a refit) is None for a run logged before the time split existed; the cycle figures
    (``cycle_ms_mean``, ``sorted_per_min`` and its ``last`` window: successes per minute of
    cycle time over the throws that logged one) are None for a run logged without cycle times.

    Args:
        store: An open :class:`~bothrow.store.Store`.
        info: The run's :class:`~bothrow.store.RunInfo`.
        last: Window of the recent figures.
    """
    return _figures_row(store, info, store.figures(info.id, last), last)


def _figures_row(store: Any, info: Any, f: dict[str, Any], last: int) -> dict[str, Any]:
    """One run's line of ``bothrow runs`` from its :meth:`~bothrow.store.Store.figures`."""
    changes = store.detections(info.id)
    return {
        "run": info.id,
        "started": datetime.fromtimestamp(info.started_at, tz=timezone.utc).isoformat(
            timespec="seconds"
        ),
        "cell": info.config.get("cell", info.config.get("imported_from", "")),
        "preset": info.config.get("preset", ""),
        "throws": info.throws,
        "successes": info.successes,
        "misses": info.failures,
        "unknown": info.unknown,
        "last_seq": info.last_seq,
        "success_rate": info.success_rate,
        f"success_rate_last_{last}": f["success_rate_last"],
        "decision_ms_p50": f["decision_ms_p50"],
        "decision_ms_p99": f["decision_ms_p99"],
        "refit_s_max": f["refit_s_max"],
        **{f"{name}_ms_mean": f[f"{name}_ms_mean"] for name, _ in SPLIT},
        "backlog_mean": f["backlog_mean"],
        "backlog_max": f["backlog_max"],
        "refit_waits": f["refit_waits"],
        "cycle_ms_mean": f["cycle_ms_mean"],
        "sorted_per_min": f["sorted_per_min"],
        f"sorted_per_min_last_{last}": f["sorted_per_min_last"],
        "changes": len(changes),
        "last_change": changes[-1] if changes else None,
        "code_version": info.code_version,
    }


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if pct:
        return f"{100 * v:.1f}%"
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


def _time_cells(r: dict[str, Any]) -> list[str]:
    cells = [_fmt(r[f"{name}_ms_mean"]) for name, _ in SPLIT]
    if r["backlog_mean"] is None:
        return [*cells, "-", "-"]
    return [*cells, f"{r['backlog_mean']:.1f}/{r['backlog_max']}", str(r["refit_waits"])]


def _changes_cell(r: dict[str, Any]) -> str:
    last = r["last_change"]
    if last is None:
        return str(r["changes"])
    return f"{r['changes']} (last {last['seq']} from {last['change_seq']}, {last['adaptation']})"


def _run(args: argparse.Namespace) -> int:
    if args.import_:
        return _import(args)
    from bothrow.commands._common import existing_store

    if args.last < 1:
        from bothrow.errors import InvalidInput

        raise InvalidInput(f"--last {args.last} must be a positive number of throws")
    with existing_store(args.store, check="full" if args.check else "auto") as store:
        if args.export:
            run, path = args.export
            if not run.isdigit():
                from bothrow.errors import InvalidInput

                raise InvalidInput(f"--export RUN must be a run id, got {run!r}")
            n = store.export_csv(int(run), path)
            print(f"wrote {n} throws of run {run} to {path}", file=sys.stderr)
            return 0
        rows = [
            _figures_row(store, info, f, args.last)
            for info, f in store.runs_with_figures(args.last)
        ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if not rows:
        print("no runs")
        return 0
    last = f"last {args.last}"
    head = ["run", "started (UTC)", "cell", "preset", "throws", "misses", "unknown"]
    head += ["success", last, "cycle ms", "sorted/min", f"sorted/min {last}"]
    head += ["decision p50/p99 ms"]
    head += [f"{name} ms" for name, _ in SPLIT] + ["backlog mean/max", "waits", "changes"]
    table = [head]
    for r in rows:
        dec = (
            "-"
            if r["decision_ms_p50"] is None
            else f"{r['decision_ms_p50']:.2f}/{r['decision_ms_p99']:.2f}"
        )
        table.append(
            [
                str(r["run"]),
                r["started"].replace("+00:00", ""),
                str(r["cell"]),
                str(r["preset"]),
                str(r["throws"]),
                str(r["misses"]),
                str(r["unknown"]),
                _fmt(r["success_rate"], pct=True),
                _fmt(r[f"success_rate_last_{args.last}"], pct=True),
                _fmt(r["cycle_ms_mean"]),
                _fmt(r["sorted_per_min"]),
                _fmt(r[f"sorted_per_min_last_{args.last}"]),
                dec,
            ]
            + _time_cells(r)
            + [_changes_cell(r)]
        )
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    for row in table:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
    return 0


def _import(args: argparse.Namespace) -> int:
    """Import a CSV as a new run; a throw log this creates is removed again if the import fails."""
    from pathlib import Path

    from bothrow.commands.learn import remove_new_store
    from bothrow.store import Store

    created = not Path(args.store).exists()
    try:
        store = Store(args.store)
        try:
            if store.space is None:
                from bothrow.space import paper_space

                store.close()
                store = Store(args.store, space=paper_space())
            run_id = store.import_csv(args.import_)
        finally:
            store.close()
    except BaseException:
        if created:
            remove_new_store(args.store)
        raise
    print(f"imported {args.import_} as run {run_id}", file=sys.stderr)
    return 0

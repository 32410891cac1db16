"""How long the command line takes to answer ``--help``, and what its progress bar costs a decision.

Part 1 runs ``bothrow --help`` and ``bothrow learn --help`` (and every other subcommand's
``--help`` with ``--all``) in fresh interpreters, ``--repeats`` times each, and prints the median,
the fastest and the slowest wall time and the median CPU time (user + system: on a loaded machine
the wall time also waits for a core), beside a bare ``python -c pass`` for the interpreter's own
start. The target is under 0.5 s: ``--help`` imports neither torch nor numpy.

Part 2 (``--decisions N``) runs the learning loop twice on the projectile simulator with the
same seed, synchronous refits and no decision table (so both runs make the same decisions), once
with ``bothrow learn``'s progress bar drawing to a terminal and once without, and prints the
decision time's median and 99th percentile for each.

Example::

    python studies/bench_cli.py                 # help timings, median of 10
    python studies/bench_cli.py --decisions 60  # and the progress bar's cost per decision
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

HELPS = [[], ["learn"]]
ALL = [["demo"], ["runs"], ["study"], ["map"], ["emulate"], ["camera", "calibrate"]]


def wall_times(cmd: list[str], repeats: int) -> tuple[list[float], list[float]]:
    """Wall and CPU (user + system) times of ``repeats`` fresh runs of ``cmd``, s.

    The output is discarded; each run must exit 0. On a loaded machine the wall time waits for
    a core and the CPU time does not, so both are given.
    """
    wall, cpu = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return wall, cpu


def _row(name: str, times: tuple[list[float], list[float]]) -> str:
    wall, cpu = ([1e3 * t for t in ts] for ts in times)
    return (
        f"{name:<26} wall median {statistics.median(wall):7.1f} ms "
        f"(min {min(wall):6.1f}, max {max(wall):6.1f}), "
        f"CPU median {statistics.median(cpu):6.1f} ms   (n={len(wall)})"
    )


def decision_cost(throws: int, seed: int = 0) -> dict[str, list[float]]:
    """Decision times of two identical loops, with and without the progress bar drawing."""
    import io

    from bothrow import Controller
    from bothrow.commands.learn import status
    from bothrow.loop import run
    from bothrow.progress import ProgressBar
    from bothrow.store import Store
    from sims import ProjectileCell

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    out: dict[str, list[float]] = {}
    for name in ("without bar", "with bar"):
        ctrl = Controller.preset("gp-ucb", seed=seed)
        on = name == "with bar"
        bar = ProgressBar(throws, "learning", unit="throws", enabled=on, stream=Terminal())

        def progress(stats: Any, rec: Any, bar: ProgressBar = bar) -> None:
            bar.update(stats.throws, status=status(stats))

        with Store(":memory:", space=ctrl.space) as store, bar:
            stats = run(
                ProjectileCell(seed=seed),
                ctrl,
                store,
                throws,
                background=False,
                table=False,
                seed=seed,
                progress=progress,
            )
        out[name] = stats.decision_s
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=10, help="fresh runs per command (default 10)")
    p.add_argument("--all", action="store_true", help="every subcommand's --help too")
    p.add_argument(
        "--decisions",
        type=int,
        default=0,
        metavar="N",
        help="also time N decisions with and without the progress bar (default 0: skip)",
    )
    args = p.parse_args(argv)
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(
        f"python {sys.version.split()[0]}, {os.cpu_count()} cores, load average {load}; "
        f"{args.repeats} fresh processes each"
    )
    print(_row("python -c pass", wall_times([sys.executable, "-c", "pass"], args.repeats)))
    for sub in HELPS + (ALL if args.all else []):
        cmd = [sys.executable, "-m", "bothrow.cli", *sub, "--help"]
        print(_row(" ".join(["bothrow", *sub, "--help"]), wall_times(cmd, args.repeats)))
    if args.decisions:
        import numpy as np

        for name, times in decision_cost(args.decisions).items():
            ms = 1e3 * np.asarray(times[1:])  # the first decision has no model yet
            print(
                f"decision {name:<12} p50 {np.percentile(ms, 50):6.2f} ms   "
                f"p99 {np.percentile(ms, 99):6.2f} ms   (n={ms.size})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

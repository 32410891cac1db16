"""Benchmark: the throw log and ``bothrow runs`` after a year of throws.

Writes a synthetic run of ``--throws`` throws (1,000,000 by default: a line throwing a stone a
second for eleven days) through the store's own API (:meth:`bothrow.store.Store.record_many`,
in transactions of ``--batch`` throws, every field filled as the loop fills it), then times:

* opening the store with the full integrity check (``Store(check="full")``, ``bothrow runs
  --check``) and as ``bothrow runs`` opens it (``check="auto"``: bounded for a large log);
* :meth:`~bothrow.store.Store.runs`, :func:`bothrow.commands.runs.run_figures` (one run's
  figures, computed in SQL) and :meth:`~bothrow.store.Store.runs_with_figures` (what
  ``bothrow runs`` calls: every run with its figures, one pass over the throws);
* ``bothrow runs`` and ``bothrow runs --json``, each as a new process (what a user waits for,
  interpreter start included), the median of ``--repeats``;
* committing one more throw (the loop's per-throw cost at that size).

Nothing is asserted::

    python -m studies.bench_store --throws 1000000
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def fill(path: Path, throws: int, batch: int, seed: int = 0) -> float:
    """Write a run of ``throws`` synthetic throws to the store at ``path``; returns seconds."""
    from bothrow.space import paper_space
    from bothrow.store import Store, ThrowRecord

    space = paper_space()
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    with Store(path, space=space, synchronous="NORMAL") as store:
        run = store.start_run({"cell": "sim:projectile", "preset": "gp", "benchmark": True})
        t0 = 1.8e9
        for first in range(1, throws + 1, batch):
            n = min(batch, throws - first + 1)
            S = space.context.sample(rng, n)
            A = space.action.sample(rng, n)
            y = np.where(rng.random(n) < 0.95, 1, 0)
            y[rng.random(n) < 0.01] = -1
            p = rng.uniform(0.5, 1.0, n)
            cycle = rng.uniform(0.9, 1.1, n)
            recs = [
                ThrowRecord(
                    run_id=run,
                    seq=first + i,
                    started_at=t0 + first + i,
                    finished_at=t0 + first + i + 0.8,
                    context=(float(S[i, 0]),),
                    action=tuple(float(v) for v in A[i]),
                    outcome=int(y[i]),
                    reason="direct" if y[i] == 1 else ("short" if y[i] == 0 else "camera"),
                    details={"landing_x": float(S[i, 0]) + 0.3},
                    model="gp",
                    acquisition="ucb",
                    p_success=float(p[i]),
                    p_lower=float(p[i]) - 0.1,
                    p_upper=min(float(p[i]) + 0.1, 1.0),
                    decision_s=float(rng.uniform(2e-6, 5e-6)),
                    refit_s=0.3,
                    model_n=first + i - 2,
                    robot_s=0.7,
                    detect_s=0.1,
                    commit_s=0.004,
                    loop_refit_s=0.0,
                    loop_table_s=0.0,
                    backlog=1,
                    cycle_s=float(cycle[i]),
                )
                for i in range(n)
            ]
            store.record_many(recs)
    return time.perf_counter() - start


def _cli(args: list[str], repeats: int) -> tuple[float, float]:
    """Median wall and CPU seconds (user + system) of ``bothrow ARGS`` as a new process."""
    import resource

    walls, cpus = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "bothrow.cli", *args],
            check=True,
            stdout=subprocess.DEVNULL,
            env={**os.environ, "PYTHONPATH": os.getcwd()},
        )
        walls.append(time.perf_counter() - t)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return float(np.median(walls)), float(np.median(cpus))


class _Timer:
    """Wall and CPU seconds of a block, printed as ``label: wall s (cpu s CPU)``."""

    def __init__(self, label: str, extra: str = "") -> None:
        self.label, self.extra = label, extra

    def __enter__(self) -> _Timer:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        wall = time.perf_counter() - self.wall
        cpu = time.process_time() - self.cpu
        print(f"{self.label + ':':<26} {wall:8.3f} s ({cpu:.3f} s CPU){self.extra}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--throws", type=int, default=1_000_000, help="throws in the run")
    parser.add_argument("--batch", type=int, default=10_000, help="throws per transaction")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls of each command")
    parser.add_argument("--store", default="", help="store file (a temporary one by default)")
    args = parser.parse_args(argv)

    from bothrow.commands.runs import run_figures
    from bothrow.store import Store, ThrowRecord

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.store) if args.store else Path(tmp) / "year.db"
        if not path.exists():
            seconds = fill(path, args.throws, args.batch)
            rate = args.throws / seconds
            print(f"wrote {args.throws:,} throws in {seconds:.1f} s ({rate:,.0f} throws/s)")
        size = path.stat().st_size
        print(f"store {path.name}: {size / 1e6:.0f} MB")
        with _Timer("open, full check"):
            Store(path, check="full").close()
        timer = _Timer("open")
        with timer:
            store = Store(path)
        print(f"  (as bothrow runs opens it: the {store.checked} check)")
        with store:
            with _Timer("Store.runs()"):
                (info,) = store.runs()
            with _Timer("run_figures()"):
                run_figures(store, info)
            with _Timer("runs_with_figures()"):
                store.runs_with_figures()
            rec = ThrowRecord(info.id, info.last_seq + 1, 0.0, 0.5, (0.1,), (0.08, 0.07, 0.06), 1)
            with _Timer("one more commit"):
                store.record(rec)
        for extra in ([], ["--json"]):
            wall, cpu = _cli(["runs", "--store", str(path), *extra], args.repeats)
            label = " ".join(["bothrow runs", *extra])
            print(
                f"{label + ':':<26} {wall:8.3f} s ({cpu:.3f} s CPU; new process, "
                f"median of {args.repeats})"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: decision latency (with and without the table), refit time, loop throughput.

Prints figures and writes them as JSON; asserts nothing. Run::

    python studies/bench_latency.py                       # gp-ucb, the default sizes
    python studies/bench_latency.py --presets gp-ucb paper --sizes 300 1000 10000 100000

Figures:

- decision time, context to action (``Controller.act`` and ``best``), p50/p99 in ms, without a
  table (direct optimisation) and with one (a lookup), the latter also while a background refit
  runs in the same process; an exploratory acquisition the table does not hold (Thompson
  sampling, information-directed) is timed directly only;
- refit time against the number of stored throws: a fit from scratch, the warm-started refit
  as the data grows to that size, and the steady-state refit after 1% more throws (what the
  loop does), in seconds;
- the loop's throughput on ``ProjectileCell`` with the SQLite log (one committed transaction per
  throw) and background refits, and the longest gap between two throws (the loop never waits
  for a refit).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bothrow import Controller
from bothrow.loop import run
from bothrow.store import Store
from bothrow.table import build_table, serves_exploration, tabulated_acquisitions
from sims import ProjectileCell


def _data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` throws of a mix of random and near-optimal actions on the projectile world."""
    cell = ProjectileCell(seed=seed)
    rng = np.random.default_rng(seed)
    S = cell.space.context.sample(rng, n)[:, 0]
    A = cell.space.action.sample(rng, n)
    y = cell.simulate(S, A, rng).astype(np.int64)
    return S, A, y


def _controller(preset: str, S: np.ndarray, A: np.ndarray, y: np.ndarray) -> Controller:
    ctrl = Controller.preset(preset, seed=0, refit_every=0)
    for s, a, r in zip(S, A, y, strict=True):
        ctrl.observe(s, a, int(r), refit=False)
    return ctrl


def _pct(values: list[float]) -> dict[str, float]:
    v = 1e3 * np.asarray(values)
    return {
        "p50_ms": float(np.percentile(v, 50)),
        "p99_ms": float(np.percentile(v, 99)),
        "max_ms": float(v.max()),
        "n": len(values),
    }


#: Pause between two timed decisions, s: objects arrive one at a time on a line; back-to-back
#: calls would also time the scheduler's preemption of a process that never yields.
ARRIVAL_GAP = 0.0005


def _time_decisions(ctrl: Controller, fn: str, n: int, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    S = rng.uniform(-0.2, 0.2, n)
    f = getattr(ctrl, fn)
    f(0.0)
    out = []
    for s in S:
        time.sleep(ARRIVAL_GAP)
        t = time.perf_counter()
        f(float(s))
        out.append(time.perf_counter() - t)
    return _pct(out)


def bench_decisions(preset: str, n_train: int, n_direct: int, n_table: int) -> dict[str, Any]:
    S, A, y = _data(n_train, seed=1)
    ctrl = _controller(preset, S, A, y)
    ctrl.refit()
    res: dict[str, Any] = {"preset": preset, "n_train": n_train}
    res["act_direct"] = _time_decisions(ctrl, "act", n_direct, 2)
    res["best_direct"] = _time_decisions(ctrl, "best", n_direct, 3)
    t = time.perf_counter()
    table = build_table(
        ctrl.model, tabulated_acquisitions(ctrl), 1, 3, np.random.default_rng(0), size=101
    )
    res["table_build_s"] = time.perf_counter() - t
    res["table"] = None if table is None else table.summary()
    if table is not None:
        U = np.random.default_rng(9).random(100_000)
        res["table_fallback_fraction"] = float(
            np.mean([table.lookup(ctrl.greedy, [u]) is None for u in U])
        )
    ctrl.attach_table(table)
    tabulated = table is not None and serves_exploration(ctrl)
    # An exploratory acquisition the table does not hold (Thompson sampling, information-
    # directed) decides directly with or without it: its direct timing above is its cost.
    res["act_table"] = _time_decisions(ctrl, "act", n_table, 4) if tabulated else None
    res["best_table"] = _time_decisions(ctrl, "best", n_table, 5)
    # The same lookups while refits (fit + table, as the loop's worker does) run back to back
    # in a background thread of the same process.
    busy = threading.Event()
    done = threading.Event()
    X, Y = ctrl.training_data()

    def keep_refitting() -> None:
        seed = 0
        while not done.is_set():
            model = ctrl.fit_model(X, Y, seed)
            busy.set()
            build_table(model, tabulated_acquisitions(ctrl), 1, 3, np.random.default_rng(seed))
            seed += 1

    worker = threading.Thread(target=keep_refitting, daemon=True)
    worker.start()
    busy.wait()
    rng = np.random.default_rng(6)
    during: list[float] = []
    while len(during) < n_table:
        s = float(rng.uniform(-0.2, 0.2))
        time.sleep(ARRIVAL_GAP)
        t = time.perf_counter()
        ctrl.best(s)
        during.append(time.perf_counter() - t)
    done.set()
    worker.join()
    res["best_table_during_refit"] = _pct(during)
    return res


def bench_refits(preset: str, sizes: list[int], cold_max: int) -> list[dict[str, Any]]:
    biggest = max(sizes)
    S, A, y = _data(int(biggest * 1.01) + 1, seed=7)
    rows = []
    ctrl: Controller | None = None
    for n in sorted(sizes):
        row: dict[str, Any] = {"preset": preset, "n": n}
        if n <= cold_max:
            fresh = _controller(preset, S[:n], A[:n], y[:n])
            t = time.perf_counter()
            fresh.refit()
            row["cold_s"] = time.perf_counter() - t
        if ctrl is None:
            ctrl = fresh if n <= cold_max else _controller(preset, S[:n], A[:n], y[:n])
            if not ctrl.model.is_fitted:
                ctrl.refit()
        else:
            for i in range(ctrl.n_observations, n):
                ctrl.observe(S[i], A[i], int(y[i]), refit=False)
            t = time.perf_counter()
            ctrl.refit()
            row["grown_s"] = time.perf_counter() - t
        m = max(1, n // 100)
        for i in range(n, n + m):
            ctrl.observe(S[i], A[i], int(y[i]), refit=False)
        t = time.perf_counter()
        ctrl.refit()
        row["steady_s"] = time.perf_counter() - t
        row["steady_new_throws"] = m
        print(f"  refit {preset} n={n}: " + json.dumps({k: v for k, v in row.items()}), flush=True)
        rows.append(row)
    return rows


def bench_loop(preset: str, throws: int, synchronous: str) -> dict[str, Any]:
    ctrl = Controller.preset(preset, seed=0, refit_every=1)
    with tempfile.TemporaryDirectory() as tmp:
        with Store(Path(tmp) / "bench.db", space=ctrl.space, synchronous=synchronous) as store:
            starts: list[float] = []

            def progress(stats: Any, rec: Any) -> None:
                starts.append(time.perf_counter())

            t = time.perf_counter()
            stats = run(ProjectileCell(seed=0), ctrl, store, throws, progress=progress, seed=0)
            dt = time.perf_counter() - t
    gaps = np.diff(starts)
    return {
        "preset": preset,
        "synchronous": synchronous,
        "throws": throws,
        "seconds": dt,
        "throws_per_s": throws / dt,
        "refits_installed": stats.refits,
        "model_n_at_end": stats.model_n,
        "gap_p50_ms": float(1e3 * np.percentile(gaps, 50)),
        "gap_p99_ms": float(1e3 * np.percentile(gaps, 99)),
        "gap_max_ms": float(1e3 * gaps.max()),
        "decision": _pct(stats.decision_s),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", nargs="+", default=["gp-ucb"], help="controller presets")
    p.add_argument("--sizes", nargs="+", type=int, default=[300, 1000, 10_000, 100_000])
    p.add_argument("--cold-max", type=int, default=10_000, help="largest size fitted from scratch")
    p.add_argument("--n-train", type=int, default=300, help="throws behind the decision timings")
    p.add_argument("--direct", type=int, default=100, help="timed decisions without a table")
    p.add_argument("--table", type=int, default=3000, help="timed decisions with a table")
    p.add_argument("--loop-throws", type=int, default=2000, help="throws of the loop benchmark")
    p.add_argument("--skip", nargs="*", default=[], choices=["decisions", "refits", "loop"])
    p.add_argument("--out", default="runs/bench_latency", help="folder for results.json")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    results: dict[str, Any] = {
        "command": "python studies/bench_latency.py " + " ".join(argv or sys.argv[1:]),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "load_average_start": os.getloadavg(),
        "decisions": [],
        "refits": [],
        "loop": [],
    }
    for preset in args.presets:
        if "decisions" not in args.skip:
            d = bench_decisions(preset, args.n_train, args.direct, args.table)
            results["decisions"].append(d)
            print(f"decisions {preset} (n={args.n_train}):")
            for k in ("act_direct", "best_direct", "act_table", "best_table"):
                if d[k] is None:
                    print(f"  {k:26s} not tabulated: as act_direct")
                    continue
                print(f"  {k:26s} p50 {d[k]['p50_ms']:9.4f} ms  p99 {d[k]['p99_ms']:9.4f} ms")
            k = "best_table_during_refit"
            print(f"  {k:26s} p50 {d[k]['p50_ms']:9.4f} ms  p99 {d[k]['p99_ms']:9.4f} ms")
            print(f"  table build {d['table_build_s']:.2f} s: {d['table']}", flush=True)
            print(f"  contexts left to direct optimisation: {d.get('table_fallback_fraction')}")
        if "refits" not in args.skip:
            results["refits"] += bench_refits(preset, args.sizes, args.cold_max)
        if "loop" not in args.skip:
            for sync in ("FULL", "NORMAL"):
                lp = bench_loop(preset, args.loop_throws, sync)
                results["loop"].append(lp)
                print(
                    f"loop {preset} synchronous={sync}: {lp['throws_per_s']:.0f} throws/s over "
                    f"{lp['throws']} throws, {lp['refits_installed']} refits installed; gap "
                    f"between throws p50 {lp['gap_p50_ms']:.2f} ms, p99 {lp['gap_p99_ms']:.2f} "
                    f"ms, max {lp['gap_max_ms']:.1f} ms",
                    flush=True,
                )
    results["load_average_end"] = os.getloadavg()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of the rim simulator: throws per second per core, and speed-up across processes.

Throws are uniformly random in-bound actions at random contexts (the cell's own stream), with
rendering off. Single-core figures are medians over ``--repeats`` timed batches, for
``RimCell.throw`` (which simulates a stone that is in until it rests, for the bucket camera), for
``RimCell.run`` without that settling (what ``success_probability`` does), and for
``ProjectileCell.throw`` as the baseline measured in the same run. The parallel figure runs the
same total number of throws split over 1, 2, ... worker processes and divides the throughputs.

Example::

    python -m studies.bench_rim --throws 400 --repeats 5
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _throws(kind: str, n: int, seed: int) -> tuple[float, float]:
    """Wall and CPU seconds for ``n`` random throws: ``rim``, ``rim-nosettle``, ``projectile``."""
    from sims.projectile import ProjectileCell
    from sims.rim import RimCell

    cell = ProjectileCell(seed=seed) if kind == "projectile" else RimCell(seed=seed)
    rng = np.random.default_rng(seed + 1)
    S = [cell.next_object() for _ in range(n)]
    A = cell.space.action.sample(rng, n)
    if kind == "rim-nosettle":
        assert isinstance(cell, RimCell)
        draws = [cell.draw() for _ in range(n)]
        t0, c0 = time.perf_counter(), time.process_time()
        for s, a, d in zip(S, A, draws, strict=True):
            cell.run(s, a, d)
        return time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    for s, a in zip(S, A, strict=True):
        cell.throw(s, a)
    return time.perf_counter() - t0, time.process_time() - c0


def _parallel(workers: int, n: int, seed: int) -> tuple[float, float]:
    """Wall seconds for ``n`` rim throws in each of ``workers`` processes, and their CPU seconds."""
    with ProcessPoolExecutor(max_workers=workers) as pool:
        # warm the workers (imports) before timing
        list(pool.map(_throws, ["rim"] * workers, [2] * workers, range(workers)))
        t0 = time.perf_counter()
        done = list(
            pool.map(_throws, ["rim"] * workers, [n] * workers, range(seed, seed + workers))
        )
        return time.perf_counter() - t0, sum(cpu for _, cpu in done)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the benchmark's figures."""
    p = argparse.ArgumentParser(prog="bench_rim", description=__doc__.split("\n")[0])
    p.add_argument("--throws", type=int, default=400, help="throws per timed batch (default 400)")
    p.add_argument("--repeats", type=int, default=5, help="timed batches per figure (default 5)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="most processes")
    p.add_argument("--seed", type=int, default=0, help="seed of the first batch (default 0)")
    args = p.parse_args(argv)
    n = args.throws
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"rim simulator benchmark: {n} throws per batch, {args.repeats} batches, 1 core "
        f"({os.cpu_count()} cores, load average {load:.1f} at the start)"
    )
    rates = {}
    for kind in ("rim", "rim-nosettle", "projectile"):
        secs = np.asarray([_throws(kind, n, args.seed + r) for r in range(args.repeats)])
        per, cpu = secs[:, 0] / n, secs[:, 1] / n
        rates[kind] = 1.0 / float(np.median(per))
        print(
            f"  {kind:13s} {rates[kind]:9.1f} throws/s wall, {1.0 / np.median(cpu):9.1f} per "
            f"CPU-second; median {1e3 * np.median(per):.3f} ms, min {1e3 * per.min():.3f} ms, "
            f"max {1e3 * per.max():.3f} ms per throw"
        )
    print(f"  projectile / rim throughput ratio: {rates['projectile'] / rates['rim']:.0f}x")
    print(f"parallel speed-up (rim throw, {n} throws per worker, median of {args.repeats}):")
    base = None
    for w in range(1, max(1, args.workers) + 1):
        runs = np.asarray([_parallel(w, n, args.seed + 100 * r) for r in range(args.repeats)])
        wall, cpu = float(np.median(runs[:, 0])), float(np.median(runs[:, 1]))
        rate = w * n / wall
        base = base or rate
        print(
            f"  {w} process(es): {rate:8.1f} throws/s in total, speed-up {rate / base:.2f}x; "
            f"the workers got {cpu / wall:.2f} cores on average, {w * n / cpu:.1f} throws per "
            "CPU-second"
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

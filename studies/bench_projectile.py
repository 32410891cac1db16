"""Benchmark: ProjectileCell throughput and the paper's greedy decision (20 L-BFGS-B restarts).

Prints figures; asserts nothing. Run::

    python studies/bench_projectile.py
"""

from __future__ import annotations

import time

import numpy as np
import torch

from bothrow import Controller
from sims import ProjectileCell


def main() -> None:
    torch.set_num_threads(1)
    cell = ProjectileCell(seed=0)
    rng = np.random.default_rng(0)
    n = 1_000_000
    S = cell.space.context.sample(rng, n)[:, 0]
    A = cell.space.action.sample(rng, n)
    cell.simulate(S[:1000], A[:1000])
    t = time.perf_counter()
    ok = cell.simulate(S, A)
    dt = time.perf_counter() - t
    print(
        f"ProjectileCell.simulate: {n / dt:,.0f} throws/s (vectorised, {n:,} throws, "
        f"success rate {ok.mean():.3f})"
    )
    m = 20_000
    t = time.perf_counter()
    cell.success_probability(S[:m], A[:m])
    dt = time.perf_counter() - t
    print(f"ProjectileCell.success_probability: {m / dt:,.0f} actions/s (exact, 65 delay nodes)")
    t = time.perf_counter()
    for i in range(5000):
        cell.throw(S[i], A[i])
    dt = time.perf_counter() - t
    print(f"ProjectileCell.throw (one at a time, validated): {5000 / dt:,.0f} throws/s")

    ctrl = Controller.preset("paper", seed=0, refit_every=0)
    for _ in range(300):
        s = cell.next_object()
        a = ctrl.act(s)
        ctrl.observe(s, a, cell.throw(s, a))
    ctrl.refit()
    contexts = cell.space.context.sample(rng, 60)[:, 0]
    ctrl.best(contexts[0])
    times = []
    for s in contexts[1:]:
        t = time.perf_counter()
        ctrl.best(s)
        times.append(time.perf_counter() - t)
    ms = np.asarray(times) * 1e3
    print(
        f"paper greedy decision (MLP 70-80, 20 L-BFGS-B restarts, n=300): "
        f"p50 {np.percentile(ms, 50):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms"
    )
    t = time.perf_counter()
    ctrl.best_many(contexts)
    dt = time.perf_counter() - t
    print(f"paper greedy, 60 contexts in one batch: {dt / 60 * 1e3:.1f} ms per context")


if __name__ == "__main__":
    main()

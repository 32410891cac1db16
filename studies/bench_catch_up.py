"""Benchmark: how close a model conditioned on the outcomes it lacks comes to a refit.

A learning run of ``--preset`` on ``sim:projectile`` refits after every throw. Before each
throw, three models predict its outcome: the model fitted ``--lag`` outcomes earlier as it is
(what a decision behind a running refit used before catch-up), the same model conditioned on
those ``--lag`` outcomes (:meth:`~bothrow.models.base.SuccessModel.conditioned`, what it uses
now), and the model refitted on all of them (what a synchronous loop uses). Printed: the mean
log-likelihood of the outcomes under each (higher is better), over all the throws scored and
over the last half, and the median time of one conditioning. The run itself is the same whatever
is scored (every model only predicts). Nothing is asserted::

    python -m studies.bench_catch_up --lag 5 --throws 100 --seed 1
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np
import torch


def main(argv: Sequence[str] | None = None) -> int:
    """Print the predictive log-likelihood of the stale, conditioned and refitted models."""
    parser = argparse.ArgumentParser(prog="python -m studies.bench_catch_up")
    parser.add_argument("--preset", default="gp-ucb", help="a preset whose model is a GP")
    parser.add_argument("--lag", type=int, default=5, help="outcomes the stale model lacks")
    parser.add_argument("--throws", type=int, default=100, help="throws of the learning run")
    parser.add_argument("--seed", type=int, default=1, help="seed of the cell and controller")
    args = parser.parse_args(argv)
    if args.lag < 1 or args.throws <= args.lag:
        parser.error(f"need --lag >= 1 and --throws > --lag, got {args.lag} and {args.throws}")
    from bothrow import Controller
    from bothrow.models.base import SuccessModel
    from sims import ProjectileCell

    torch.set_num_threads(1)
    cell = ProjectileCell(seed=args.seed)
    ctrl = Controller.preset(args.preset, seed=args.seed, space=cell.space, refit_every=1)
    fitted: dict[int, SuccessModel] = {}  # known outcomes -> the model fitted on them
    ll: dict[str, list[float]] = {"stale": [], "conditioned": [], "refitted": []}
    seconds = []
    for _ in range(args.throws):
        s = cell.next_object()
        a = ctrl.act(s)
        r = cell.throw(s, a)
        n = ctrl.n_observations
        old = fitted.get(n - args.lag)
        if old is not None:
            X, y = ctrl.training_data()
            t = time.perf_counter()
            caught = old.conditioned(X[-args.lag :], y[-args.lag :])
            seconds.append(time.perf_counter() - t)
            x = torch.as_tensor(ctrl.space.joint_unit(np.array([[s]]), a[None]))
            for name, model in (("stale", old), ("conditioned", caught), ("refitted", ctrl.model)):
                p = float(model.probability(x).clamp(1e-4, 1 - 1e-4))
                ll[name].append(np.log(p if r.code == 1 else 1.0 - p))
        ctrl.observe(s, a, r)
        fitted[ctrl.n_observations] = ctrl.model
    half = len(ll["stale"]) // 2
    print(
        f"{args.preset}, seed {args.seed}, lag {args.lag}: mean log-likelihood of the next outcome"
    )
    print("| model | all scored throws | last half |")
    print("|---|---|---|")
    for name, values in ll.items():
        print(f"| {name} | {np.mean(values):.3f} | {np.mean(values[half:]):.3f} |")
    print(f"conditioning on {args.lag} outcomes: median {1e3 * np.median(seconds):.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

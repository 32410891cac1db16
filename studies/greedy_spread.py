"""What a physics-informed run's greedy ESR owes to its data, and what to the fit's randomness.

Replays a run of ``bothrow study physics`` (:func:`studies.doubt_trace.replay`: the same
world, seeds and contexts) and, after each throw of ``--at``, scores the greedy policy at the
study's scoring contexts for

* the run's own model, and the same model refitted once more on the same throws (a warm
  refit from itself: the residual gets another round of steps);
* fresh models fitted on the same throws with ``--fits`` other seeds (the particles' moves and
  the prediction particles drawn anew), for each number of prediction particles in
  ``--predict-particles``: the spread of these ESRs is the fit's own randomness, and their mean
  against the number of particles says whether a finer account of the same posterior would
  throw better;

and prints the posterior over the bucket's walls and the release latency beside a large
importance sample from the prior given the same throws (``--reference`` particles) and the
cell's truth: where the two posteriors agree, the particle filter is exact and the greedy ESR
is what those throws allow. Nothing is asserted::

    python -m studies.greedy_spread --world prior --preset gp-phys --seed 9 --at 3 6 9 15 30
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from studies.doubt_trace import replay

#: The unknowns printed, with their truth's name in a projectile cell's config.
_SHOWN = ("bucket_near", "bucket_far", "release_latency")


def _truth(cell: Any) -> dict[str, float]:
    cfg = cell.config
    move = cfg.move
    latency = 0.5 * (move.delay_low + move.delay_high)
    return {
        "bucket_near": cfg.bucket_near,
        "bucket_far": cfg.bucket_far,
        "release_latency": latency,
    }


def _esr(ctrl: Any, model: Any, cell: Any, S_eval: np.ndarray, seed: int) -> float:
    from studies.common import true_esr

    c = copy.copy(ctrl)
    c.model, c.table = model, None
    A = c.best_many(S_eval, rng=np.random.default_rng(0))
    return true_esr(cell, S_eval, A, seed, 8)


def _posterior(post: Any) -> str:
    est = post.summary()
    return ", ".join(f"{n} {1e3 * est[n][0]:.1f} +- {1e3 * est[n][1]:.1f}" for n in _SHOWN)


def main(argv: Sequence[str] | None = None) -> int:
    """Print one block per scored throw."""
    from bothrow.models.physics import LandingPosterior, PhysicsGP

    p = argparse.ArgumentParser(prog="python -m studies.greedy_spread")
    p.add_argument("--world", default="prior", help="prior or mismatch (projectile worlds)")
    p.add_argument("--preset", default="gp-phys")
    p.add_argument("--seed", type=int, default=9)
    p.add_argument("--at", nargs="+", type=int, default=[3, 6, 9, 15, 30])
    p.add_argument("--fits", type=int, default=4, help="fresh fits per particle count")
    p.add_argument("--predict-particles", nargs="+", type=int, default=[16, 64, 256])
    p.add_argument("--reference", type=int, default=65536, help="particles of the reference")
    p.add_argument("--eval-contexts", type=int, default=100)
    args = p.parse_args(argv)
    if args.world not in ("prior", "mismatch"):
        p.error(f"--world {args.world!r}: the truth is known on projectile worlds only")
    if min(args.at) < 1 or args.fits < 1:
        p.error("--at and --fits must be >= 1")
    at = set(args.at)
    for i, ctrl, cell, _ in replay(args.world, args.preset, args.seed, max(at)):
        if i == 0:
            S_eval = cell.space.context.sample(
                np.random.default_rng([args.seed, 7]), args.eval_contexts
            )[:, 0]
            truth = _truth(cell)
            print("truth: " + ", ".join(f"{n} {1e3 * truth[n]:.1f}" for n in _SHOWN) + " (mm, ms)")
        if i not in at:
            continue
        model = ctrl.model
        X, y = ctrl.training_data()
        side = ctrl.miss_sides()
        own = _esr(ctrl, model, cell, S_eval, args.seed)
        again = _esr(ctrl, model.fitted(X, y, seed=1, side=side), cell, S_eval, args.seed)
        print(f"\nafter {i} throws: the run's model ESR {own:.3f}; refitted once more {again:.3f}")
        for n_pred in args.predict_particles:
            esr = [
                _esr(
                    ctrl,
                    PhysicsGP(
                        ctrl.space,
                        model.description,
                        sides=model.sides,
                        particles=model.cell_posterior.n_particles,
                        predict_particles=n_pred,
                        residual=model.residual,
                        residual_scale=model.residual_scale,
                        seed=args.seed,
                        doubt=model.doubt,
                        **model.gp_options,
                    ).fitted(X, y, seed=k, side=side),
                    cell,
                    S_eval,
                    args.seed,
                )
                for k in range(args.fits)
            ]
            print(
                f"  fresh fits, {n_pred} prediction particles: ESR mean {np.mean(esr):.3f}"
                f" (min {min(esr):.3f}, max {max(esr):.3f}, {args.fits} fits)"
            )
        ref = LandingPosterior(
            model.description, ctrl.space, sides=model.sides, particles=args.reference, seed=1
        ).updated(X, y, side if model.sides else side * 0.0, np.random.default_rng(1))
        print(f"  run's posterior:  {_posterior(model.landing_posterior)}")
        print(f"  reference ({args.reference} particles): {_posterior(ref)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Trace: when the physics-informed model doubts its cell file's ranges, in the physics study.

Replays the training throws of ``bothrow study physics`` (the same world, seed, controller
seed and contexts; the study's scoring never changes what a controller throws) without the
scoring, and prints for each run the doubted account's log posterior odds
(:attr:`~bothrow.models.PhysicsGP.log_doubt_odds`): its largest value and when, the first
throw after which the model predicted with the doubted ranges (``-`` for never), the value at
the end, and the successes. A run whose model never doubted throws exactly what it would throw
with ``doubt=0``. Nothing is asserted::

    python -m studies.doubt_trace --world mismatch --seeds 0 1 --throws 300
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np


def replay(world: str, preset: str, seed: int, throws: int) -> Iterator[tuple[int, Any, Any, Any]]:
    """The training throws of one physics-study run, without its scoring.

    Yields ``(i, controller, cell, outcome)`` after the ``i``-th throw has been observed (the
    controller refitted on it), and first ``(0, controller, cell, None)`` before any throw: the
    study's world, seeds and contexts, so the controller is the scored run's.
    """
    import torch

    from bothrow import Controller
    from studies.common import parse_preset
    from studies.physics import make_world

    torch.set_num_threads(1)
    cell = make_world(world, seed)
    name, options = parse_preset(preset)
    ctrl = Controller.preset(name, seed=seed, refit_every=1, **options)
    ctx_rng = np.random.default_rng([seed, 1])  # the study's contexts
    yield 0, ctrl, cell, None
    for i in range(1, throws + 1):
        s = float(cell.space.context.sample(ctx_rng)[0])
        a = ctrl.act(s)
        r = cell.throw(s, a)
        ctrl.observe(s, a, r)
        yield i, ctrl, cell, r


def trace(world: str, preset: str, seed: int, throws: int) -> dict[str, float | int | None]:
    """One replayed run: the doubted account's log odds after each throw, summarised."""
    odds: list[float] = []
    first = None
    successes = 0
    for i, ctrl, _, r in replay(world, preset, seed, throws):
        if i == 0:
            if not hasattr(ctrl.model, "log_doubt_odds"):
                raise SystemExit(f"preset {preset!r} is not physics-informed: no doubted account")
            continue
        successes += int(r.code == 1)
        odds.append(float(getattr(ctrl.model, "log_doubt_odds")))  # noqa: B009 - typed as Any
        if first is None and getattr(ctrl.model, "doubted"):  # noqa: B009
            first = i
    top = int(np.argmax(odds))
    return {
        "max_odds": odds[top],
        "max_at": top + 1,
        "first_doubted": first,
        "final_odds": odds[-1],
        "successes": successes,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Print one line per (preset, seed)."""
    parser = argparse.ArgumentParser(prog="python -m studies.doubt_trace")
    parser.add_argument("--world", default="prior", help="prior, mismatch or rim")
    parser.add_argument("--presets", nargs="+", default=["gp-phys", "gp-phys-sides"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--throws", type=int, default=100)
    args = parser.parse_args(argv)
    if args.throws < 1:
        parser.error(f"--throws must be >= 1, got {args.throws}")
    print(
        "| world | preset | seed | largest log odds (throw) | first doubted | final | successes |"
    )
    print("|---|---|---|---|---|---|---|")
    for preset in args.presets:
        for seed in args.seeds:
            start = time.perf_counter()
            t = trace(args.world, preset, seed, args.throws)
            first = "-" if t["first_doubted"] is None else str(t["first_doubted"])
            print(
                f"| {args.world} | {preset} | {seed} | {t['max_odds']:.2f} ({t['max_at']}) | "
                f"{first} | {t['final_odds']:.2f} | {t['successes']}/{args.throws} |"
                f" <!-- {time.perf_counter() - start:.0f} s -->",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

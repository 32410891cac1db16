"""``bothrow demo``: learn to throw on the rim simulator, then show what was learnt.

The demo runs the online loop as on a real line (background refits, every throw committed to
the embedded SQLite log) on the rim simulator, with objects arriving at a conveyor's pace, and
ends with three figures in the output folder (``~/bothrow-demo`` unless ``--out`` says
otherwise):

- ``learning.png``: the success rate of the greedy policy (measured on fresh objects at
  checkpoints, with 90% intervals) and of the throws made while learning (over the same window
  as the console's progress line), against the number of throws;
- the same figure's second panel: the misses while learning (cumulative);
- ``uncertainty_map.png``: ``P(success)`` at the greedy action across the conveyor width, with
  its credible band for a GP (:mod:`bothrow.maps`).

``throws.db`` keeps every throw (``bothrow runs --store ~/bothrow-demo/throws.db``) and
``demo.json`` the figures. With no arguments it runs 150 throws of the ``gp-ucb`` preset in a
few minutes on two cores.

The same seed gives the same demo: each decision uses the model fitted on every throw before
it (the refit runs in the background while the next object travels, and the decision waits for
it if it is late) and optimises the throw directly. ``--realtime`` decides as ``bothrow learn``
does on a line instead (decision tables, a model up to a few throws behind), which is faster
per decision but makes the throws depend on the machine's speed as well as on the seed.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["register"]

log = logging.getLogger(__name__)


#: The output folder when ``--out`` is not given: in the home folder, never a source tree.
DEFAULT_OUT = "~/bothrow-demo"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    from bothrow.commands._common import add_preset_argument
    from bothrow.commands.learn import DEFAULT_PRESET

    p = sub.add_parser(
        "demo",
        help="learn to throw on the rim simulator and show the result (start here)",
        description="Learn online on the rim simulator with the embedded throw log; end with "
        "the learning curve, the misses while learning and an uncertainty map. The same seed "
        "gives the same demo.",
    )
    p.add_argument("--out", default=DEFAULT_OUT, help="output folder")
    p.add_argument("--throws", type=int, default=150, help="throws to learn from")
    add_preset_argument(p, DEFAULT_PRESET)
    p.add_argument("--cell", default="sim:rim", help="the world")
    p.add_argument("--seed", type=int, default=0, help="seed of everything")
    p.add_argument(
        "--pace", type=float, default=0.5, help="seconds between objects on the conveyor"
    )
    p.add_argument("--checkpoints", type=int, default=6, help="greedy-policy evaluations")
    p.add_argument(
        "--eval-throws", type=int, default=60, help="fresh objects per policy evaluation"
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="decide as a live line does (decision tables, a model up to a few throws behind): "
        "the throws then depend on the machine's speed, not only on the seed",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run, torch=True)


def _open_world(spec: str, seed: int) -> tuple[Any, str]:
    from bothrow.cell.registry import open_cell
    from bothrow.errors import InvalidInput

    try:
        return open_cell(spec, seed=seed), spec
    except (InvalidInput, ImportError) as exc:
        if spec == "sim:projectile":
            raise
        print(
            f"bothrow demo: {spec} is not available ({exc}); running on sim:projectile instead",
            file=sys.stderr,
        )
        return open_cell("sim:projectile", seed=seed), "sim:projectile"


def _wilson(k: int, n: int, z: float = 1.645) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def _evaluate(ctrl: Any, model: Any, spec: str, seed: int, n: int) -> tuple[int, int]:
    """Greedy throws of ``model`` at ``n`` fresh objects of a separate copy of the world."""
    import numpy as np
    import torch

    from bothrow.cell.registry import open_cell

    cell = open_cell(spec, seed=seed)
    S = np.array([cell.next_object() for _ in range(n)], dtype=np.float64)
    space = ctrl.space
    if model is None or not model.is_fitted:
        A = space.action.sample(np.random.default_rng(seed), n)
    else:
        U = torch.as_tensor(space.context.to_unit(S.reshape(n, -1)), dtype=torch.float64)
        A_u = ctrl.greedy.choose_many(model, U, space.action.dim, np.random.default_rng(seed))
        A = space.action.validate_batch(space.action.clip(space.action.from_unit(A_u.numpy())))
    wins = sum(int(cell.throw(s, a).succeeded) for s, a in zip(S, A, strict=True))
    return wins, n


def running_rate(outcomes: Any, window: int) -> Any:
    """Success rate over the last ``window`` known outcomes after each throw (NaN before any).

    The console's progress line (:attr:`bothrow.loop.LoopStats.running_success_rate`) counts
    the same window, so the figure and the console agree throw for throw.

    Args:
        outcomes: ``n`` outcome codes (1 success, 0 miss, -1 unknown), in throw order.
        window: Known outcomes in the window.

    Example:
        >>> running_rate([1, 0, -1, 1, 1], window=2).tolist()
        [1.0, 0.5, 0.5, 0.5, 1.0]
    """
    import numpy as np

    out = np.asarray(outcomes)
    rate = np.full(len(out), np.nan)
    known: list[int] = []
    for i, o in enumerate(out):
        if o != -1:
            known.append(int(o == 1))
        if known:
            rate[i] = float(np.mean(known[-window:]))
    return rate


def _plot_learning(
    path: Path, recs: list[Any], checkpoints: list[dict[str, Any]], title: str, window: int
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    seq = np.array([r.seq for r in recs])
    out = np.array([r.outcome for r in recs])
    rate = running_rate(out, window)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.6), sharex=True, layout="constrained")
    x = [c["throws"] for c in checkpoints]
    y = [c["esr"] for c in checkpoints]
    err = np.array([[c["esr"] - c["low"], c["high"] - c["esr"]] for c in checkpoints]).T
    ax1.errorbar(x, y, yerr=err, marker="o", capsize=3, label="greedy policy on fresh objects")
    ax1.plot(seq, rate, color="0.5", lw=1, label=f"throws while learning (last {window})")
    ax1.set_ylim(-0.02, 1.02)
    ax1.set_ylabel("success rate")
    ax1.legend(loc="lower right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(title, fontsize=10)
    ax2.plot(seq, np.cumsum(out == 0), color="C3", label="misses")
    ax2.plot(seq, np.cumsum(out == -1), color="C7", ls="--", label="unknown")
    ax2.set_xlabel("throws")
    ax2.set_ylabel("cumulative count")
    ax2.legend(loc="upper left", fontsize=8)
    ax2.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run(args: argparse.Namespace) -> int:
    import threading

    import numpy as np

    from bothrow.commands.learn import default_preset, status
    from bothrow.controller import Controller
    from bothrow.errors import InvalidInput, StoreError
    from bothrow.loop import DEFAULT_MAX_STALENESS, Paced, interrupt_after_throw, run
    from bothrow.progress import ProgressBar, wants_bar
    from bothrow.store import Store

    if args.throws < 1:
        raise InvalidInput(f"--throws {args.throws} must be >= 1")
    if args.checkpoints < 1 or args.eval_throws < 1:
        raise InvalidInput("--checkpoints and --eval-throws must be >= 1")
    if not args.pace >= 0:
        raise InvalidInput(f"--pace {args.pace} must be >= 0 seconds")
    start = time.monotonic()
    out = Path(args.out).expanduser()
    preset = args.preset or default_preset()
    cell, spec = _open_world(args.cell, args.seed)
    space = cell.space
    ctrl = Controller.preset(preset, seed=args.seed, space=space)
    # Made only now: a command that failed above leaves no folder behind.
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StoreError(f"cannot create the output folder {str(out)!r}: {exc}") from exc
    marks = sorted(
        {max(1, round(args.throws * (i + 1) / args.checkpoints)) for i in range(args.checkpoints)}
    )
    snapshots: dict[int, Any] = {0: None}
    bar = ProgressBar(args.throws, "learning", unit="throws", enabled=wants_bar(args.quiet))

    def progress(stats: Any, rec: Any) -> None:
        n = stats.throws
        bar.update(n, status=status(stats))
        if n in marks:
            snapshots[n] = ctrl.model  # models are immutable: keep a reference
            bar.print(stats.line(args.throws))

    config = {"cell": spec, "preset": preset, "seed": args.seed, "throws": args.throws}
    staleness = DEFAULT_MAX_STALENESS if args.realtime else 0
    config.update({"pace": args.pace, "demo": True, "refit_every": 1, "refit": "background"})
    config.update({"max_staleness": staleness, "table": bool(args.realtime)})
    stop = threading.Event()
    with Store(out / "throws.db", space=space) as store:
        print(
            f"bothrow demo: {preset} learning on {spec}, {args.throws} throws "
            f"(one object every {args.pace:g} s), log {out / 'throws.db'}",
            file=sys.stderr,
            flush=True,
        )
        with interrupt_after_throw(stop), bar:
            stats = run(
                Paced(cell, args.pace) if args.pace > 0 else cell,
                ctrl,
                store,
                args.throws,
                config=config,
                seed=args.seed,
                stop=stop,
                progress=progress,
                wait_at_end=True,
                table=bool(args.realtime),
                max_staleness=staleness,
            )
        recs = store.throws(stats.run_id)
    snapshots[stats.throws] = ctrl.model
    checkpoints = []
    with ProgressBar(
        len(snapshots), "evaluating the greedy policy", unit="checkpoints", enabled=bar.enabled
    ) as evaluating:
        if not evaluating.enabled:
            print("bothrow demo: evaluating the greedy policy at the checkpoints", file=sys.stderr)
        for n, model in sorted(snapshots.items()):
            wins, m = _evaluate(ctrl, model, spec, args.seed + 10_000, args.eval_throws)
            lo, hi = _wilson(wins, m)
            checkpoints.append({"throws": n, "esr": wins / m, "low": lo, "high": hi, "n": m})
            evaluating.advance(status=f"after {n} throws: {100 * wins / m:.0f}%")
    title = f"{preset} on {spec}: online learning, seed {args.seed}"
    _plot_learning(out / "learning.png", recs, checkpoints, title, stats.window)
    files = {"store": str(out / "throws.db"), "learning": str(out / "learning.png")}
    map_summary: dict[str, Any] = {}
    try:
        from bothrow.maps import plot_map, uncertainty_map

        with ProgressBar(2, "uncertainty map", unit="steps", enabled=bar.enabled) as mapping:
            mapping.update(status="greedy actions and bands across the belt")
            umap = uncertainty_map(
                ctrl,
                n_contexts=81,
                n_action=21,
                n_heat_contexts=11,
                seed=args.seed,
                meta={"cell": spec, "command": "bothrow demo"},
            )
            mapping.advance(status="drawing")
            plot_map(
                umap, out / "uncertainty_map.png", title=f"{preset} after {stats.throws} throws"
            )
            mapping.advance(status="done")
        files["uncertainty_map"] = str(out / "uncertainty_map.png")
        map_summary = {
            "p_best_mean": float(np.mean(umap.probability)),
            "p_best_min": float(np.min(umap.probability)),
            "band_width_mean": None
            if umap.lower is None or umap.upper is None
            else float(np.mean(umap.upper - umap.lower)),
        }
    except Exception as exc:  # noqa: BLE001 - the demo's other results still stand
        log.warning("uncertainty map failed: %r", exc)
        print(f"bothrow demo: no uncertainty map ({exc!r})", file=sys.stderr)
    final = checkpoints[-1]
    summary = {
        "cell": spec,
        "preset": preset,
        "seed": args.seed,
        "run": stats.run_id,
        "throws": stats.throws,
        "misses": stats.misses,
        "unknown": stats.unknown,
        "successes": stats.successes,
        "refits": stats.refits,
        "waits": stats.waits,
        "stopped": stats.stopped,
        "checkpoints": checkpoints,
        "final_esr": final["esr"],
        "decision_ms_p50": 1e3 * float(np.percentile(stats.decision_s, 50)),
        "decision_ms_p99": 1e3 * float(np.percentile(stats.decision_s, 99)),
        "map": map_summary,
        "files": files,
        "seconds": time.monotonic() - start,
        "command": "bothrow demo " + " ".join(sys.argv[2:]),
    }
    (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"\nbothrow demo: {stats.throws} throws on {spec} with {preset}: {stats.misses} misses "
        f"while learning; the greedy policy now succeeds {100 * final['esr']:.0f}% "
        f"(90% interval {100 * final['low']:.0f}-{100 * final['high']:.0f}%, "
        f"{final['n']} fresh objects)\n"
        f"  learning curve and misses: {files['learning']}\n"
        + (f"  uncertainty map: {files['uncertainty_map']}\n" if "uncertainty_map" in files else "")
        + f"  throw log: {files['store']}, run {stats.run_id} "
        f"(bothrow runs --store {files['store']})\n"
        f"  figures: {out / 'demo.json'}",
    )
    return 0 if stats.stopped != "interrupted" else 130

"""``bothrow map``: uncertainty maps of a controller along the conveyor width.

Examples::

    bothrow map --cell sim:projectile --throws 100 --preset gp-ucb --out maps/
    bothrow map --store throws.db --run 3 --out maps/      # a stored run, its preset and cell

A stored run is replayed into a fresh controller of the run's preset (``Store.warm_start``) and
fitted once; with ``--cell`` and ``--throws`` a quick run is made in memory first (the learning
loop, refits synchronous so it is reproducible). For a simulated cell the true success
probability is drawn beside the model's and the calibration numbers are written to
``summary.json``.
"""

from __future__ import annotations

import argparse
import inspect
import logging
from typing import Any

__all__ = ["register", "truth_of"]

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``map`` subcommand."""
    from bothrow.commands._common import add_preset_argument
    from bothrow.commands.learn import DEFAULT_PRESET

    p = sub.add_parser(
        "map",
        help="uncertainty maps of a controller along the conveyor width",
        description="Uncertainty maps of a controller along the conveyor width: of a stored "
        "run (--store) or of a fresh run made in memory (--cell, --throws).",
    )
    src = p.add_argument_group("what to map")
    src.add_argument(
        "--store",
        default=None,
        help="throw log (SQLite) holding the run to map (default none: a fresh run on --cell)",
    )
    src.add_argument("--run", type=int, default=None, help="run id in --store (default: latest)")
    src.add_argument(
        "--cell",
        default=None,
        help="cell for a fresh run, and the truth for a simulator (sim:projectile, sim:rim); "
        "with --store, the run's own cell by default",
    )
    src.add_argument(
        "--throws", type=int, default=None, help="throws of a fresh run (default none)"
    )
    add_preset_argument(src, f"the stored run's own, or {DEFAULT_PRESET}")
    src.add_argument("--seed", type=int, default=0, help="seed of the fresh run and the maps")
    src.add_argument("--refit-every", type=int, default=10, help="refit schedule of a fresh run")
    out = p.add_argument_group("the maps")
    out.add_argument("--out", default="maps", help="output folder (PNG, CSV, JSON)")
    out.add_argument("--contexts", type=int, default=201, help="points of the context grid")
    out.add_argument("--heat-contexts", type=int, default=51, help="context points of heat maps")
    out.add_argument("--heat-actions", type=int, default=41, help="action points of heat maps")
    out.add_argument("--level", type=float, default=0.9, help="credible band mass (0.9: 5-95%%)")
    out.add_argument(
        "--extend", type=float, default=0.1, help="Fig. 5 extrapolation beyond the belt, m"
    )
    out.add_argument("--no-truth", action="store_true", help="skip the simulator's truth")
    out.add_argument(
        "--truth-repeats", type=int, default=64, help="throws per point of a Monte Carlo truth"
    )
    out.add_argument(
        "--heat-truth",
        choices=("auto", "on", "off"),
        default="auto",
        help="truth on the heat maps too: auto = only for an exact truth (a Monte Carlo truth "
        "there costs heat-contexts x heat-actions x 3 x truth-repeats simulated throws)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run, _parser=p, torch=True)


def truth_of(cell: Any, repeats: int = 64, seed: int = 0) -> tuple[Any, float, bool] | None:
    """A simulated cell's true success probability, its coverage tolerance, and whether exact.

    An exact ``success_probability(S, A)`` (the projectile world) gets a tolerance of 0.01; a
    Monte Carlo one (``success_probability(S, A, repeats, seed)``, the rim world) is called with
    ``repeats`` and gets the largest standard error of a fraction of ``repeats`` throws,
    ``0.5 / sqrt(repeats)``.

    Args:
        cell: A cell; None is returned for one without ``success_probability``.
        repeats: Throws per point for a Monte Carlo truth.
        seed: Seed of its draws.

    Returns:
        ``(truth, tolerance, exact)`` or None.
    """
    fn = getattr(cell, "success_probability", None)
    if fn is None:
        return None
    params = inspect.signature(fn).parameters
    if "repeats" in params:

        def truth(S: Any, A: Any) -> Any:
            return fn(S, A, repeats=repeats, seed=seed)

        return truth, 0.5 / float(repeats) ** 0.5, False
    return fn, 0.01, True


def _fresh(args: argparse.Namespace, preset: str) -> tuple[Any, Any, dict[str, Any]]:
    from bothrow.cell.registry import open_cell
    from bothrow.commands.learn import status
    from bothrow.controller import Controller
    from bothrow.errors import InvalidInput
    from bothrow.loop import run
    from bothrow.progress import ProgressBar, wants_bar
    from bothrow.store import Store

    if args.throws is None or args.throws < 1:
        raise InvalidInput(f"a fresh run needs --throws N >= 1 (got {args.throws!r})")
    cell = open_cell(args.cell, seed=args.seed)
    space = getattr(cell, "space", None)
    ctrl = Controller.preset(preset, seed=args.seed, space=space, refit_every=args.refit_every)
    bar = ProgressBar(args.throws, "learning", unit="throws", enabled=wants_bar(args.quiet))
    with Store(":memory:", space=ctrl.space) as store, bar:
        config = {"cell": args.cell, "preset": preset, "seed": args.seed}
        run(
            cell,
            ctrl,
            store,
            args.throws,
            config=config,
            background=False,
            table=False,
            progress=lambda stats, rec: bar.update(stats.throws, status=status(stats)),
        )
    if ctrl.n_observations:
        ctrl.refit()  # the map shows the model of all the run's throws
    meta = {"cell": args.cell, "preset": preset, "seed": args.seed, "throws": args.throws}
    return cell, ctrl, meta


def _stored(args: argparse.Namespace) -> tuple[Any, Any, dict[str, Any]]:
    from bothrow.cell.registry import open_cell
    from bothrow.commands._common import existing_store
    from bothrow.commands.learn import default_preset
    from bothrow.controller import Controller

    with existing_store(args.store) as store:
        info = store.run(args.run)
        preset = args.preset or info.config.get("preset") or default_preset()
        seed = int(info.config.get("seed", args.seed) or 0)
        ctrl = Controller.preset(preset, seed=seed, space=info.space, refit_every=0)
        store.warm_start(ctrl, info.id)
    spec = args.cell or info.config.get("cell")
    cell = None
    if spec and str(spec).startswith("sim:") and not args.no_truth:
        cell = open_cell(str(spec), seed=seed)
    meta = {"store": args.store, "run": info.id, "preset": preset, "cell": spec}
    return cell, ctrl, meta


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bothrow import maps
    from bothrow.commands.learn import default_preset
    from bothrow.errors import InvalidInput, StoreError
    from bothrow.progress import ProgressBar, wants_bar

    if args.store:
        cell, ctrl, meta = _stored(args)
    elif args.cell:
        cell, ctrl, meta = _fresh(args, args.preset or default_preset())
    else:
        args._parser.print_usage()
        raise InvalidInput(
            "give --store PATH (a stored run) or --cell SPEC --throws N (a fresh run)"
        )
    if not ctrl.model.is_fitted:
        raise InvalidInput("the run has no known outcomes to fit a model on")
    truth, tol, exact = None, 0.01, False
    if cell is not None and not args.no_truth:
        found = truth_of(cell, args.truth_repeats, args.seed)
        if found is not None:
            truth, tol, exact = found
    heat_truth = args.heat_truth == "on" or (args.heat_truth == "auto" and exact)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StoreError(f"cannot create the output folder {str(out)!r}: {exc}") from exc
    near = getattr(getattr(cell, "config", None), "bucket_near", None)
    with_distance = near is not None and ctrl.space.context.dim == 1
    steps = 4 + 2 * with_distance
    with ProgressBar(
        steps, f"map of {ctrl.name}", unit="steps", enabled=wants_bar(args.quiet)
    ) as bar:
        bar.update(status=f"greedy actions and bands at {args.contexts} contexts, heat maps")
        m = maps.uncertainty_map(
            ctrl,
            n_contexts=args.contexts,
            level=args.level,
            truth=truth,
            truth_tolerance=tol,
            n_action=args.heat_actions,
            n_heat_contexts=args.heat_contexts,
            heat_truth=heat_truth,
            seed=args.seed,
            meta=meta,
            cycle_truth=None if cell is None or args.no_truth else _cycle_truth(cell),
        )
        dist = None
        if near is not None and with_distance:
            bar.advance(status="P(success) against the distance from the bucket")
            dist = maps.distance_map(
                ctrl, float(near), extend=args.extend, level=args.level, truth=truth, base=m
            )
        bar.advance(status="writing the CSV and JSON files")
        paths = maps.save_map(m, out, dist)
        bar.advance(status="drawing map.png")
        maps.plot_map(m, out / "map.png")
        bar.advance(status="drawing heat.png")
        if m.heat:
            maps.plot_heat(m, out / "heat.png")
        if dist is not None:
            bar.advance(status="drawing distance.png")
            maps.plot_distance(dist, out / "distance.png")
        bar.advance(status="done")
    summary = m.summary()
    line = (
        f"{m.controller}, {m.n_observations} throws: mean P(success) at the greedy action "
        f"{summary['mean_probability']:.3f}"
    )
    if "calibration" in summary:
        cal = summary["calibration"]["best_action"]
        line += f", true {summary['mean_true_probability']:.3f}, MAE {cal['mae']:.3f}"
        if cal["coverage"] is not None:
            line += (
                f", {maps.band_name(m.level)} band coverage {cal['coverage']:.2f} "
                f"({cal['coverage_tol']:.2f} within {cal['tolerance']:.2f})"
            )
    print(line)
    widest = summary.get("widest_band")
    if widest is not None:
        print(
            f"widest {maps.band_name(m.level)} band at {m.context_name} = "
            f"{widest['context']:.3f} {m.context_unit} (width {widest['width']:.2f}): "
            "throws there would teach the controller most"
        )
    print(f"wrote {', '.join(sorted(p.name for p in paths.values()))} and PNGs to {out}")
    return 0


def _cycle_truth(cell: Any) -> Any:
    """The simulator's mean cycle time of actions, where it has one."""
    return getattr(cell, "mean_cycle_time", None)

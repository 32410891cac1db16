"""Uncertainty maps of a GP controller after 100 and 300 throws, with calibration numbers.

One learning run (sequential protocol: the controller chooses every throw, refitted every
``refit_every`` known outcomes) on a simulator; at each checkpoint in ``throws`` the model is
refitted on every throw so far and mapped along the conveyor width (:mod:`bothrow.maps`): the
success probability at the greedy action with its 5-95% band, the latent standard deviation,
the greedy action, heat maps over the context and each action dimension, and the paper's
Fig. 5 (probability against the distance from the bucket). The simulator's true probability
(exact for the projectile world, a Monte Carlo estimate with ``truth_repeats`` throws per point
for the rim world) gives the calibration: mean absolute error and the band's coverage.

Example::

    bothrow study maps --cell rim --throws 100 300 --out runs
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from studies.common import add_dataclass_arguments, output_dir, write_json


@dataclass
class MapsConfig:
    """Configuration of the maps study.

    Args:
        cell: Simulator registered in bothrow.cells (rim or projectile).
        preset: Controller preset (a GP preset shows the band).
        throws: Checkpoints of the run at which maps are made (increasing).
        seed: Seed of the cell, the controller and the maps.
        refit_every: Refit after this many known outcomes during the run.
        contexts: Points of the context grid.
        heat_contexts: Context points of the heat maps.
        heat_actions: Action points of the heat maps.
        level: Mass of the credible band (0.9: from the 5th to the 95th percentile).
        truth_repeats: Throws per point of a Monte Carlo truth (rim world).
        extend: Extrapolation of the Fig. 5 map beyond each end of the belt, m.
        out: Root folder of the results.
        figures: Folder the PNG figures are written to (the docs' figures).
    """

    cell: str = "rim"
    preset: str = "gp-ucb"
    throws: tuple[int, ...] = (100, 300)
    seed: int = 0
    refit_every: int = 10
    contexts: int = 201
    heat_contexts: int = 31
    heat_actions: int = 25
    level: float = 0.9
    truth_repeats: int = 64
    extend: float = 0.1
    out: str = "runs"
    figures: str = "docs/figures/maps"


def run_study(cfg: MapsConfig) -> dict[str, Any]:
    """Run the study; returns the summary (also written to ``out/maps-CELL/summary.json``)."""
    from bothrow import Controller, maps
    from bothrow.cell.registry import open_cell
    from bothrow.commands.map import truth_of
    from bothrow.loop import run
    from bothrow.progress import ProgressBar
    from bothrow.store import Store

    checkpoints = sorted(int(n) for n in cfg.throws)
    if not checkpoints or checkpoints[0] < 1:
        raise SystemExit(f"--throws needs positive checkpoints, got {cfg.throws}")
    out = output_dir(cfg.out, "maps", cfg.cell)
    figures = Path(cfg.figures)
    figures.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", cfg)
    cell = open_cell(f"sim:{cfg.cell}", seed=cfg.seed)
    found = truth_of(cell, cfg.truth_repeats, cfg.seed)
    truth, tolerance, _ = found if found is not None else (None, 0.01, True)
    ctrl = Controller.preset(
        cfg.preset, seed=cfg.seed, space=cell.space, refit_every=cfg.refit_every
    )
    summary: dict[str, Any] = {"config": asdict(cfg), "checkpoints": []}
    bar = ProgressBar(checkpoints[-1], f"maps study, {cfg.preset} on {cfg.cell}", unit="throws")
    with Store(":memory:", space=ctrl.space) as store, bar:
        run_id = store.start_run({"cell": f"sim:{cfg.cell}", "preset": cfg.preset})
        done = 0
        for n in checkpoints:
            start = time.perf_counter()
            bar.update(status=f"learning to {n} throws")

            def progress(stats: Any, record: Any, done: int = done) -> None:
                bar.update(done + stats.throws)

            run(
                cell,
                ctrl,
                store,
                n - done,
                run_id=run_id,
                background=False,
                table=False,
                progress=progress,
            )
            done = n
            ctrl.refit()  # the map shows the model of all n throws
            learn_s = time.perf_counter() - start
            bar.update(status=f"mapping after {n} throws")
            start = time.perf_counter()
            meta = {"cell": f"sim:{cfg.cell}", "preset": cfg.preset, "seed": cfg.seed, "throws": n}
            m = maps.uncertainty_map(
                ctrl,
                n_contexts=cfg.contexts,
                level=cfg.level,
                truth=truth,
                truth_tolerance=tolerance,
                n_action=cfg.heat_actions,
                n_heat_contexts=cfg.heat_contexts,
                seed=cfg.seed,
                meta=meta,
            )
            near = getattr(getattr(cell, "config", None), "bucket_near", None)
            dist = None
            if near is not None:
                dist = maps.distance_map(
                    ctrl, float(near), extend=cfg.extend, level=cfg.level, truth=truth, base=m
                )
            map_s = time.perf_counter() - start
            name = f"{cfg.cell}-{n}"
            maps.save_map(m, out / name, dist)
            title = f"{cfg.preset} on sim:{cfg.cell} after {n} throws"
            maps.plot_map(m, figures / f"{name}-map.png", title=title)
            maps.plot_heat(m, figures / f"{name}-heat.png")
            if dist is not None:
                maps.plot_distance(dist, figures / f"{name}-distance.png", title=title)
            s = m.summary()
            s.update(learn_s=learn_s, map_s=map_s, successes=int(m.observed_outcomes.sum()))
            summary["checkpoints"].append(s)
            _report(s)
    write_json(out / "summary.json", summary)
    table = calibration_table(out)
    (out / "calibration.md").write_text(table + "\n")
    print(table)
    return summary


def _column(rows: list[dict[str, str]], name: str) -> Any:
    import numpy as np

    return np.asarray([float(r[name]) if r[name] != "" else np.nan for r in rows])


def calibration_table(folder: str | Path) -> str:
    """The calibration of every checkpoint in a study folder, as a Markdown table.

    Recomputed from the saved ``map.csv`` and ``heat.csv`` (so the table and the data agree),
    with the tolerance recorded in each checkpoint's ``summary.json``.
    """
    import csv
    import json

    import numpy as np

    from bothrow.maps import band_name, calibration

    rows_out = [
        "| throws | where | points | MAE | bias | band | coverage | coverage (tolerance) "
        "| coverage, truth in (0.05, 0.95) | mean band width |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sub in sorted(Path(folder).iterdir(), key=lambda p: (len(p.name), p.name)):
        if not (sub / "summary.json").exists():
            continue
        s = json.loads((sub / "summary.json").read_text())
        tol = s["calibration"]["best_action"]["tolerance"]
        for label, name in (("greedy action", "map.csv"), ("heat maps", "heat.csv")):
            with open(sub / name, newline="") as fh:
                rows = list(csv.DictReader(fh))
            truth = _column(rows, "true_probability")
            keep = np.isfinite(truth)
            if not keep.any():
                continue
            c = calibration(
                _column(rows, "probability")[keep],
                truth[keep],
                _column(rows, "lower")[keep] if rows[0]["lower"] != "" else None,
                _column(rows, "upper")[keep] if rows[0]["upper"] != "" else None,
                tol,
            )

            def pct(v: float | None) -> str:
                return "-" if v is None else f"{100 * v:.0f}%"

            rows_out.append(
                f"| {s['n_observations']} | {label} | {c['n']} | {c['mae']:.3f} | "
                f"{c['bias']:+.3f} | {band_name(s['level'])} | {pct(c['coverage'])} | "
                f"{pct(c['coverage_tol'])} (±{tol:.3f}) | {pct(c['coverage_interior'])} "
                f"(n = {c['n_interior']}) | {c.get('mean_band_width', float('nan')):.2f} |"
            )
    return "\n".join(rows_out)


def _report(s: dict[str, Any]) -> None:
    line = (
        f"{s['meta']['cell']} {s['n_observations']} throws ({s['successes']} successes): "
        f"mean P at greedy action {s['mean_probability']:.3f}"
    )
    cal = s.get("calibration")
    if cal:
        b = cal["best_action"]
        line += f", true {s['mean_true_probability']:.3f}, MAE {b['mae']:.3f}"
        if b["coverage"] is not None:
            line += (
                f", {s['band']} coverage {b['coverage']:.2f} "
                f"({b['coverage_tol']:.2f} within {b['tolerance']:.3f})"
            )
        if "heat" in cal:
            h = cal["heat"]
            line += f"; heat MAE {h['mae']:.3f}"
            if h["coverage"] is not None:
                line += f", coverage {h['coverage']:.2f} ({h['coverage_tol']:.2f})"
    line += f"  [learn {s['learn_s']:.0f} s, map {s['map_s']:.0f} s]"
    print(line, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="bothrow study maps", description=__doc__.split("\n\n")[0] if __doc__ else None
    )
    add_dataclass_arguments(parser, MapsConfig)
    parser.add_argument(
        "--table-only",
        action="store_true",
        help="only print the calibration table of an existing OUT/maps-CELL folder",
    )
    args = vars(parser.parse_args(argv))
    if args.pop("table_only"):
        print(calibration_table(Path(args["out"]) / f"maps-{args['cell']}"))
        return 0
    run_study(MapsConfig(**args))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

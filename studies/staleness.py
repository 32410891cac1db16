"""Staleness: does the default live loop learn as well as refitting before every decision?

``bothrow learn --cell sim:projectile --store l.db --throws 100`` refits in a background thread
and lets a decision use a model a few known outcomes behind the log (the staleness bound,
:data:`bothrow.loop.DEFAULT_MAX_STALENESS`); ``--refit sync`` refits after every throw and waits
for it. This study runs that command's loop, built from the command's own parser and defaults
(:func:`learn_run`), for each variant and seed, and reports per variant: the success rate over
the last ``last`` throws (exploration included), the greedy ESR at the end (the final model's
greedy policy scored exactly on the projectile world's truth at ``eval_contexts`` fixed
contexts, as in the sample-efficiency study) and that of the policy the loop's next decision
would use (with catch-up, the final model conditioned on the outcomes it lacks), the models
installed, the waits at the bound, the wall time and the process's CPU time (every thread's);
``staleness.png`` plots each variant's success rate over the run (a running window of 10
throws, mean over seeds).

Variants are the command's own options (:data:`VARIANTS`): ``default`` (no option: background
refits, the default bounds) and ``sync`` (``--refit sync``), and, to find where a gap between
them comes from, ``sync-every-8`` (synchronous refits after every 8 known outcomes: a model up
to 7 outcomes old, deterministic), ``relative`` (``--staleness-fraction 1/32``: the relative
bound too), ``default-no-table`` and ``no-catch-up`` (``--no-catch-up``: decisions use the
model as fitted while a refit runs, as the loop did before catch-up).

Each run's result is kept in the study's folder (``run-VARIANT-seedN.json``): the same
command run again in the same folder resumes where it stopped.

The synchronous variants are bit-reproducible by seed; the background ones depend on how fast
the machine refits (thread timing decides which model each decision sees), so they vary
between runs of the same seed. Runs go one after another by default (``workers 1``), so that
a background run's refit thread does not compete with another run.

Example::

    bothrow study staleness --seeds 20 --out runs
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from studies.common import (
    add_dataclass_arguments,
    bootstrap_ci,
    output_dir,
    run_all,
    true_esr,
    write_json,
)

#: Each variant's options of ``bothrow learn``, added to the 100-throw command.
VARIANTS: dict[str, tuple[str, ...]] = {
    "default": (),
    "sync": ("--refit", "sync"),
    "sync-every-8": ("--refit", "sync", "--refit-every", "8"),
    "relative": ("--staleness-fraction", "1/32"),
    "default-no-table": ("--no-table",),
    "no-catch-up": ("--no-catch-up",),
}


@dataclass
class StalenessStudyConfig:
    """Configuration of the staleness study.

    Args:
        variants: Variants run (names of VARIANTS).
        seeds: Seeds per variant.
        first_seed: First seed.
        throws: Throws per run (the command's --throws).
        last: Throws at the end the success rate is taken over.
        eval_contexts: Fixed contexts the final greedy policy is scored at.
        workers: Worker processes (1: one run after another, for comparable wall times).
        out: Output root.
        from_runs: Summarise the runs saved in this folder (its run-*.json) instead of running.
    """

    variants: tuple[str, ...] = ("default", "sync")
    seeds: int = 20
    first_seed: int = 0
    throws: int = 100
    last: int = 50
    eval_contexts: int = 200
    workers: int = 1
    out: str = "runs"
    from_runs: str = ""


def eval_contexts(cell: Any, seed: int, n: int) -> np.ndarray:
    """The fixed scoring contexts of a seed (those of the sample-efficiency study)."""
    return cell.space.context.sample(np.random.default_rng([seed, 7]), n)[:, 0]


def learn_run(argv: Sequence[str], observe: Any = None) -> tuple[Any, Any, Any]:
    """Run ``bothrow learn ARGV`` (a new run on a simulator) as the command builds it.

    The command's parser reads ``argv``, so every default is the command's; the cell, the
    controller and the loop get the seeds the command gives a new run.

    Args:
        argv: The command's arguments after ``learn`` (``--store`` included).
        observe: Called after each committed throw as ``observe(stats, record, controller)``.

    Returns:
        The loop's :class:`~bothrow.loop.LoopStats`, the controller and the cell.
    """
    from bothrow.commands import learn
    from bothrow.controller import Controller
    from bothrow.loop import run
    from bothrow.store import Store

    parser = argparse.ArgumentParser(prog="bothrow")
    learn.register(parser.add_subparsers())
    args = parser.parse_args(["learn", *argv])
    config = learn._config(args, args.preset or learn.default_preset())
    seed = int(config["seed"])
    cell = learn.open_cell(config["cell"], learn._derived_seed(seed, 0, 1, 2))
    ctrl = Controller.preset(
        config["preset"],
        seed=learn._derived_seed(seed, 0, 1, 1),
        space=cell.space,
        refit_every=int(config["refit_every"]),
    )
    with Store(args.store, space=cell.space) as store:
        run_id = store.start_run(config, ctrl.space)

        def progress(stats: Any, rec: Any) -> None:
            if observe is not None:
                observe(stats, rec, ctrl)

        stats = run(
            cell,
            ctrl,
            store,
            config["throws"],
            run_id=run_id,
            background=config["refit"] == "background",
            table=bool(config["table"]),
            table_size=int(config["table_size"]),
            seed=learn._derived_seed(seed, run_id, 1, 3),
            max_staleness=config["max_staleness"],
            staleness_fraction=config["staleness_fraction"],
            adapt=None if config["adapt"] == "off" else config["adapt"],
            catch_up=None if config["catch_up"] else False,
            progress=progress,
        )
    return stats, ctrl, cell


def run_variant(
    variant: str, seed: int, throws: int, last: int, n_eval: int, save: str = ""
) -> dict[str, Any]:
    """One run of the 100-throw command with ``variant``'s options, and its figures.

    With ``save``, the result is written there, and a result already there is returned as it
    is (the study resumes where it stopped).
    """
    if save and Path(save).exists():
        return dict(json.loads(Path(save).read_text()))
    models: list[tuple[int, int]] = []  # (throw, optimisation steps) of each new model seen
    seen: list[Any] = [None]

    def observe(stats: Any, rec: Any, ctrl: Any) -> None:
        if ctrl.model is not seen[0] and ctrl.model.is_fitted:
            seen[0] = ctrl.model
            info = getattr(ctrl.model, "fit_info", None) or {}
            models.append((int(rec.seq), int(info.get("steps", 0))))

    with tempfile.TemporaryDirectory() as tmp:
        argv = ["--cell", "sim:projectile", "--store", str(Path(tmp) / "l.db")]
        argv += ["--throws", str(throws), "--seed", str(seed), *VARIANTS[variant]]
        wall, cpu = time.perf_counter(), time.process_time()
        stats, ctrl, cell = learn_run(argv, observe)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        from bothrow.store import Store

        with Store(str(Path(tmp) / "l.db"), space=ctrl.space) as store:
            recs = store.throws(stats.run_id)
    S = eval_contexts(cell, seed, n_eval)
    A = ctrl.best_many(S, rng=np.random.default_rng([seed, 11]))
    # The greedy policy the loop's next decision would use: with catch-up (the loop's setting
    # in this run), the final model conditioned on the outcomes it was not fitted on.
    ctrl.catch_up = stats.catch_up
    A_next = ctrl.best_many(S, rng=np.random.default_rng([seed, 11])) if ctrl.catch_up else A
    ctrl.catch_up = False
    outcomes = [int(r.outcome) for r in recs]
    known = [o for o in outcomes if o != -1][-last:]
    result = {
        "variant": variant,
        "seed": seed,
        "outcomes": outcomes,
        "model_n": [int(r.model_n or 0) for r in recs],
        "backlog": [int(r.backlog or 0) for r in recs],
        "success_last": float(np.mean(known)) if known else float("nan"),
        "esr_end": true_esr(cell, S, A, seed),
        "esr_next": true_esr(cell, S, A_next, seed),
        "refits": int(stats.refits),
        "models_seen": models,
        "waits": int(stats.waits),
        "wait_s": float(stats.wait_s),
        "wall_s": wall,
        "cpu_s": cpu,
        "final_model_n": int(stats.model_n),
        "time_s": dict(stats.time_s),
        "decision_ms_median": 1e3 * float(np.median(stats.decision_s)),
        "background_fit_s": float(stats.background_fit_s),
        "background_table_s": float(stats.background_table_s),
    }
    if save:
        write_json(save, result)
    return result


def _mean_ci(values: np.ndarray) -> tuple[float, float, float]:
    lo, hi = bootstrap_ci(values, lambda v: float(np.mean(v)))
    return float(np.mean(values)), lo, hi


def summarise(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per variant: means over seeds with 95% bootstrap intervals, and the spreads."""
    out: dict[str, dict[str, Any]] = {}
    for variant in dict.fromkeys(r["variant"] for r in runs):
        rs = [r for r in runs if r["variant"] == variant]
        row: dict[str, Any] = {"seeds": len(rs)}
        for key in ("success_last", "esr_end", "esr_next", "wall_s", "cpu_s"):
            # Runs saved before esr_next existed scored one policy only: the final model's.
            row[key], row[f"{key}_lo"], row[f"{key}_hi"] = _mean_ci(
                np.asarray([r.get(key, r["esr_end"]) for r in rs], dtype=float)
            )
        for key in ("refits", "waits"):
            values = [r[key] for r in rs]
            row[key] = float(np.mean(values))
            row[f"{key}_range"] = (min(values), max(values))
        row["mean_backlog"] = float(np.mean([np.mean(r["backlog"]) for r in rs]))
        out[variant] = row
    return out


def table(summary: dict[str, dict[str, Any]], last: int) -> str:
    """The summary as a Markdown table (means over seeds, 95% bootstrap intervals)."""
    rows = [
        f"| variant | seeds | success, last {last} | greedy ESR at the end | greedy ESR, next "
        "decision | models installed | waits | mean backlog | wall time (s) | CPU time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def pct(s: dict[str, Any], key: str) -> str:
        return f"{100 * s[key]:.1f}% ({100 * s[key + '_lo']:.1f}-{100 * s[key + '_hi']:.1f})"

    def sec(s: dict[str, Any], key: str) -> str:
        return f"{s[key]:.1f} ({s[key + '_lo']:.1f}-{s[key + '_hi']:.1f})"

    for variant, s in summary.items():
        lo, hi = s["refits_range"]
        wlo, whi = s["waits_range"]
        rows.append(
            f"| {variant} | {s['seeds']} | {pct(s, 'success_last')} | {pct(s, 'esr_end')} "
            f"| {pct(s, 'esr_next')} | {s['refits']:.1f} ({lo}-{hi}) "
            f"| {s['waits']:.1f} ({wlo}-{whi}) "
            f"| {s['mean_backlog']:.2f} | {sec(s, 'wall_s')} | {sec(s, 'cpu_s')} |"
        )
    return "\n".join(rows) + "\n"


def plot(runs: list[dict[str, Any]], path: Path, smooth: int = 10) -> None:
    """Each variant's success rate over the run (mean over seeds of a running window)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for variant in dict.fromkeys(r["variant"] for r in runs):
        curves = []
        for r in (r for r in runs if r["variant"] == variant):
            known = np.asarray([o for o in r["outcomes"] if o != -1], dtype=float)
            kernel = np.ones(smooth) / smooth
            curves.append(np.convolve(known, kernel, mode="valid"))
        n = min(len(c) for c in curves)
        mean = np.mean([c[:n] for c in curves], axis=0)
        seeds = len(curves)
        ax.plot(np.arange(smooth, smooth + n), mean, label=f"{variant} ({seeds} seeds)")
    ax.set_xlabel("throw")
    ax.set_ylabel(f"success over the last {smooth} throws")
    ax.set_ylim(0.0, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="bothrow study staleness", description=__doc__)
    add_dataclass_arguments(parser, StalenessStudyConfig)
    cfg = StalenessStudyConfig(**vars(parser.parse_args(argv)))
    for v in cfg.variants:
        if v not in VARIANTS:
            raise SystemExit(f"unknown variant {v!r}: one of {', '.join(VARIANTS)}")
    if cfg.from_runs:
        out = Path(cfg.from_runs)
        runs = [json.loads(p.read_text()) for p in sorted(out.glob("run-*.json"))]
        runs.sort(key=lambda r: (r["seed"], list(VARIANTS).index(r["variant"])))
    else:
        out = output_dir(cfg.out, "staleness")
        write_json(out / "config.json", asdict(cfg))
        tasks = [
            {
                "variant": v,
                "seed": s,
                "throws": cfg.throws,
                "last": cfg.last,
                "n_eval": cfg.eval_contexts,
                "save": str(out / f"run-{v}-seed{s}.json"),
            }
            for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds)
            for v in cfg.variants
        ]
        runs = run_all(run_variant, tasks, workers=cfg.workers)
        write_json(out / "runs.json", runs)
    summary = summarise(runs)
    write_json(out / "summary.json", summary)
    text = table(summary, cfg.last)
    (out / "table.md").write_text(text)
    plot(runs, out / "staleness.png")
    print(text)
    print(f"results in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

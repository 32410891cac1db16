"""Sample efficiency: how many throws each controller needs, and how many stones it loses.

Two protocols, every preset, the same seeds and the same contexts for every method:

* **sequential** -- the fair comparison: the controller refits after every throw (the paper's
  MLP included). Every ``eval_every`` throws the greedy actions at ``eval_contexts`` fixed
  random contexts (``Controller.best_many``) are scored with the simulator's *exact* success
  probability, so the ESR curve carries no throw noise.
* **paper** -- the paper's protocol as published: 50 random throws, then repeat: measure the ESR
  with 50 greedy throws (not trained on), 50 exploratory throws, refit on all data. The exact
  ESR of the greedy policy at the same fixed contexts is recorded after every refit too.

Per method: throws until the mean ESR first reaches 90% and 99% (bootstrap 95% interval over
seeds) and 90% of the world's *ceiling* (the mean over the scoring contexts of the best true
success probability a dense search finds: about the best any policy can do), ESR at 30/50/100/300
training throws and the last ESR as a share of the ceiling, misses while learning (failed
throws among the first 100 and 300 stones thrown, whatever they were thrown for) and wall time.
Figures: ESR learning curves with 95% bands and misses against stones thrown; one Markdown
table.

Example::

    bothrow study sample-efficiency --seeds 10 --throws 300 --out runs
    bothrow study sample-efficiency --ceiling-only --seeds 20   # the ceilings alone
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bothrow.presets import PRESETS as REGISTERED
from studies.common import (
    add_dataclass_arguments,
    bootstrap_ci,
    ceiling,
    fill_ceilings,
    first_reach,
    make_cell,
    mean_ceiling,
    output_dir,
    parse_preset,
    reach_of_ceiling,
    run_all,
    seed_ceilings,
    true_esr,
    write_json,
)

#: Every registered preset but the physics-informed ones (the physics study compares those).
PRESETS = tuple(name for name, preset in REGISTERED.items() if preset.model != "physics")


@dataclass
class SampleEfficiencyConfig:
    """Configuration of the sample-efficiency study.

    Args:
        cell: Simulator registered in bothrow.cells (projectile, or rim when it exists).
        presets: Controller presets compared; NAME:KEY=VALUE,... passes options to the preset
            (e.g. gp-ucb:kappa=2).
        paper_presets: Presets run in the paper protocol (default: the same as presets).
        protocols: Protocols run: sequential and/or paper.
        seeds: Number of repetitions (seeds first_seed..first_seed+seeds-1), the same for every
            method.
        first_seed: First seed (more seeds for a study already run: --first-seed 10).
        throws: Training throws per run.
        eval_every: Sequential protocol: score the greedy policy every this many throws.
        eval_contexts: Fixed random contexts at which the greedy policy is scored.
        batch: Paper protocol: throws per dataset and per ESR measurement.
        paper_throws: Sequential protocol: training throws of the paper preset, whose
            200-epoch refit after every throw costs ~1 s (0: the same as throws).
        rim_repeats: Rim simulator: rollouts per (context, action) for the ESR and the ceiling.
        workers: Parallel worker processes (default: all cores).
        scheduler: Dask scheduler address; runs go to that cluster instead of local processes.
        out: Folder that receives the study's results.
        figures: Also copy the figures and the table to this folder (e.g. docs/figures/...).
        from_runs: Instead of running, summarise these run files (runs.json or runs/*.json);
            a run saved without a ceiling gets it computed from cell, eval_contexts and
            rim_repeats.
        ceiling_only: Only compute and print each seed's ceiling at its scoring contexts (no
            controller runs).
    """

    cell: str = "projectile"
    presets: tuple[str, ...] = PRESETS
    paper_presets: tuple[str, ...] = ()
    protocols: tuple[str, ...] = ("sequential", "paper")
    seeds: int = 10
    first_seed: int = 0
    throws: int = 300
    eval_every: int = 10
    eval_contexts: int = 200
    batch: int = 50
    paper_throws: int = 0
    rim_repeats: int = 16
    workers: int = 0
    scheduler: str = ""
    out: str = "runs"
    figures: str = ""
    from_runs: tuple[str, ...] = ()
    ceiling_only: bool = False


def eval_contexts(cell: Any, seed: int, n: int) -> np.ndarray:
    """The fixed scoring contexts of a seed (identical for every method)."""
    return cell.space.context.sample(np.random.default_rng([seed, 7]), n)[:, 0]


def seed_ceiling(cell_name: str, seed: int, n_eval: int, repeats: int) -> float:
    """The world's ceiling for ``seed``: the mean best success probability at its contexts."""
    cell = make_cell(cell_name, seed=seed)
    return float(np.mean(ceiling(cell, eval_contexts(cell, seed, n_eval), seed, repeats)))


def run_sequential(
    preset: str, cell_name: str, seed: int, throws: int, eval_every: int, n_eval: int, repeats: int
) -> dict[str, Any]:
    """One sequential run: refit after every throw, exact ESR every ``eval_every`` throws."""
    import torch

    from bothrow import Controller

    torch.set_num_threads(1)
    cell = make_cell(cell_name, seed=seed)
    S_eval = eval_contexts(cell, seed, n_eval)
    name, options = parse_preset(preset)
    ctrl = Controller.preset(name, seed=seed, refit_every=1, **options)
    ctx_rng = np.random.default_rng([seed, 1])
    # Scoring draws its optimiser starts from a generator of its own, so how often a run is
    # scored never changes what the controller throws.
    score_rng = np.random.default_rng([seed, 11])
    outcomes, n_train, esr = [], [], []
    decide = fit = score = 0.0
    start = time.perf_counter()
    for i in range(1, throws + 1):
        s = float(cell.space.context.sample(ctx_rng)[0])
        t0 = time.perf_counter()
        a = ctrl.act(s)
        t1 = time.perf_counter()
        r = cell.throw(s, a)
        t2 = time.perf_counter()
        ctrl.observe(s, a, r)
        t3 = time.perf_counter()
        decide += t1 - t0
        fit += t3 - t2
        outcomes.append(int(r.code))
        if i % eval_every == 0:
            A = ctrl.best_many(S_eval, rng=score_rng)
            esr.append(true_esr(cell, S_eval, A, seed, repeats))
            n_train.append(i)
            score += time.perf_counter() - t3
    return {
        "preset": preset,
        "protocol": "sequential",
        "seed": seed,
        "n_train": n_train,
        "esr": esr,
        "outcomes": outcomes,
        "seconds": time.perf_counter() - start,
        "decide_seconds": decide,
        "fit_seconds": fit,
        "score_seconds": score,
        "failed_refits": ctrl.failed_refits,
    }


def run_paper(
    preset: str, cell_name: str, seed: int, throws: int, batch: int, n_eval: int, repeats: int
) -> dict[str, Any]:
    """One run of the paper's protocol (batches of ``batch``; ESR from greedy throws)."""
    import torch

    from bothrow import Controller

    torch.set_num_threads(1)
    cell = make_cell(cell_name, seed=seed)
    S_eval = eval_contexts(cell, seed, n_eval)
    name, options = parse_preset(preset)
    ctrl = Controller.preset(name, seed=seed, refit_every=0, **options)
    ctx_rng = np.random.default_rng([seed, 1])
    score_rng = np.random.default_rng([seed, 11])
    outcomes: list[int] = []

    def throw_batch(A_fn: Any, learn: bool) -> float:
        S = cell.space.context.sample(ctx_rng, batch)[:, 0]
        A = A_fn(S)
        hits = 0
        for s, a in zip(S, A, strict=True):
            r = cell.throw(float(s), a)
            outcomes.append(int(r.code))
            hits += int(r.code == 1)
            if learn:
                ctrl.observe(float(s), a, r)
        return hits / batch

    start = time.perf_counter()
    n_train, esr_thrown, esr = [], [], []
    throw_batch(ctrl.act_many, learn=True)
    ctrl.refit()
    while True:
        n_train.append(ctrl.n_observations)
        esr.append(true_esr(cell, S_eval, ctrl.best_many(S_eval, rng=score_rng), seed, repeats))
        esr_thrown.append(throw_batch(ctrl.best_many, learn=False))
        if ctrl.n_observations >= throws:
            break
        throw_batch(ctrl.act_many, learn=True)
        ctrl.refit()
    return {
        "preset": preset,
        "protocol": "paper",
        "seed": seed,
        "n_train": n_train,
        "esr": esr,
        "esr_thrown": esr_thrown,
        "outcomes": outcomes,
        "seconds": time.perf_counter() - start,
        "failed_refits": ctrl.failed_refits,
    }


def esr_at(n_train: np.ndarray, curve: np.ndarray, n: int) -> float:
    """The curve's value at the last evaluation with at most ``n`` training throws."""
    idx = np.flatnonzero(n_train <= n)
    if not idx.size or n > n_train[-1]:
        return float("nan")
    return float(curve[idx[-1]])


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Curves, bands and the table's figures for one (preset, protocol)'s runs."""
    curves = np.asarray([r["esr"] for r in runs], dtype=float)
    n_train = np.asarray(runs[0]["n_train"], dtype=float)
    mean = curves.mean(axis=0)
    band = [bootstrap_ci(curves[:, j], np.mean, seed=j) for j in range(curves.shape[1])]
    stones = min(len(r["outcomes"]) for r in runs)
    misses = np.asarray([np.cumsum(1 - np.asarray(r["outcomes"][:stones])) for r in runs])
    out: dict[str, Any] = {
        "n_train": n_train,
        "mean": mean,
        "band": [[b[0] for b in band], [b[1] for b in band]],
        "misses_mean": misses.mean(axis=0),
        "seconds_mean": float(np.mean([r["seconds"] for r in runs])),
        "seeds": len(runs),
        "failed_refits": int(sum(r["failed_refits"] for r in runs)),
    }
    for level in (0.9, 0.99):
        key = f"to_{round(level * 100)}"

        def reach(c: np.ndarray, level: float = level) -> float:
            return first_reach(n_train, c.mean(axis=0), level)

        out[key] = reach(curves)
        out[key + "_ci"] = bootstrap_ci(curves, reach)
    # Against what the world allows (nan, shown "-", when a run has no ceiling).
    out["ceiling"] = mean_ceiling(runs)
    out["to_90c"], out["to_90c_ci"] = reach_of_ceiling(n_train, curves, out["ceiling"])
    for n in (30, 50, 100, 300):
        out[f"esr_{n}"] = esr_at(n_train, mean, n)
    out["esr_end"] = float(mean[-1])
    out["of_ceiling"] = out["esr_end"] / out["ceiling"]
    for n in (100, 300):
        out[f"misses_{n}"] = float(misses[:, n - 1].mean()) if stones >= n else float("nan")
        if stones >= n:
            out[f"misses_{n}_ci"] = bootstrap_ci(misses[:, n - 1], np.mean)
    if "decide_seconds" in runs[0]:
        throws = len(runs[0]["outcomes"])
        out["decide_ms"] = 1e3 * float(np.mean([r["decide_seconds"] for r in runs])) / throws
        out["fit_ms"] = 1e3 * float(np.mean([r["fit_seconds"] for r in runs])) / throws
    return out


def _fmt(
    x: float, ci: Sequence[float] | None = None, digits: int = 0, missing: str = "not reached"
) -> str:
    if not np.isfinite(x):
        return missing
    text = f"{x:.{digits}f}"
    if ci is not None and np.all(np.isfinite(ci)):
        text += f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
    elif ci is not None:
        text += " [-, -]"
    return text


def _esr(x: float) -> str:
    return f"{x:.3f}" if np.isfinite(x) else "-"


def table(summary: dict[str, dict[str, Any]]) -> str:
    """The study's Markdown table."""
    rows = [
        "| protocol | preset | seeds | ceiling | throws to 90% | to 90% of ceiling | throws to 99% "
        "| ESR@30 | ESR@50 | ESR@100 | ESR@300 | of ceiling | misses /100 | misses /300 "
        "| wall s/run |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, s in summary.items():
        protocol, preset = key.split("/")
        # Summaries written before ceilings existed have none: shown "-".
        ceil = s.get("ceiling", np.nan)
        to_90c = _fmt(s["to_90c"], s["to_90c_ci"]) if np.isfinite(ceil) else "-"
        rows.append(
            f"| {protocol} | {preset} | {s['seeds']} | {_esr(ceil)} "
            f"| {_fmt(s['to_90'], s['to_90_ci'])} | {to_90c} "
            f"| {_fmt(s['to_99'], s['to_99_ci'])} | {_esr(s['esr_30'])} | {_esr(s['esr_50'])} "
            f"| {_esr(s['esr_100'])} | {_esr(s['esr_300'])} | {_esr(s.get('of_ceiling', np.nan))} "
            f"| {_fmt(s['misses_100'], s.get('misses_100_ci'), 1, '-')} "
            f"| {_fmt(s['misses_300'], s.get('misses_300_ci'), 1, '-')} | {s['seconds_mean']:.0f} |"
        )
    return "\n".join(rows) + "\n"


def plot(summary: dict[str, dict[str, Any]], folder: Path, cell: str) -> list[Path]:
    """ESR learning curves (one panel per protocol) and misses against stones thrown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    protocols = sorted({k.split("/")[0] for k in summary}, reverse=True)
    fig, axes = plt.subplots(
        1, len(protocols), figsize=(5.2 * len(protocols), 3.8), dpi=110, squeeze=False
    )
    for ax, protocol in zip(axes[0], protocols, strict=True):
        ceil = np.nan
        for key, s in summary.items():
            if not key.startswith(protocol + "/"):
                continue
            (line,) = ax.plot(s["n_train"], s["mean"], lw=1.4, label=key.split("/")[1])
            ax.fill_between(s["n_train"], *s["band"], color=line.get_color(), alpha=0.15)
            ceil = s.get("ceiling", np.nan)
        for level in (0.9, 0.99):
            ax.axhline(level, color="grey", lw=0.7, ls="--")
        if np.isfinite(ceil):
            ax.axhline(ceil, color="black", lw=0.9, ls="--", label=f"ceiling {ceil:.3f}")
        ax.set_xlabel("training throws")
        # The rim world has no closed form: its ESR is estimated from rollouts (--rim-repeats).
        scored = "exact" if cell == "projectile" else "simulated"
        ax.set_ylabel(f"ESR of the greedy policy ({scored})")
        ax.set_ylim(0.0, 1.01)
        ax.set_title(f"{protocol} protocol, {cell} simulator")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    paths.append(folder / "esr.png")
    fig.savefig(paths[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.0, 3.8), dpi=110)
    for key, s in summary.items():
        x = np.arange(1, len(s["misses_mean"]) + 1)
        ls = "-" if key.startswith("sequential/") else ":"
        ax.plot(x, s["misses_mean"], ls=ls, lw=1.4, label=key)
    ax.set_xlabel("stones thrown")
    ax.set_ylabel("failed throws (mean over seeds)")
    ax.set_title(f"Misses while learning, {cell} simulator")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths.append(folder / "misses.png")
    fig.savefig(paths[-1])
    plt.close(fig)
    return paths


def tasks_for(
    cfg: SampleEfficiencyConfig, save: str = "", ceilings: dict[int, float] | None = None
) -> list[dict[str, Any]]:
    """One task per (protocol, preset, seed); each run is also saved to folder ``save``.

    ``ceilings`` (seed -> ceiling) go into the runs as they are saved.
    """
    tasks: list[dict[str, Any]] = []
    for protocol in cfg.protocols:
        if protocol not in ("sequential", "paper"):
            raise SystemExit(f"unknown protocol {protocol!r}: sequential or paper")
        presets = cfg.paper_presets if protocol == "paper" and cfg.paper_presets else cfg.presets
        for preset in presets:
            throws = cfg.throws
            if protocol == "sequential" and parse_preset(preset)[0] == "paper" and cfg.paper_throws:
                throws = cfg.paper_throws
            for seed in range(cfg.first_seed, cfg.first_seed + cfg.seeds):
                tasks.append(
                    {
                        "protocol": protocol,
                        "preset": preset,
                        "cell_name": cfg.cell,
                        "seed": seed,
                        "throws": throws,
                        "every": cfg.eval_every if protocol == "sequential" else cfg.batch,
                        "n_eval": cfg.eval_contexts,
                        "repeats": cfg.rim_repeats,
                        "save": save,
                        "ceiling": (ceilings or {}).get(seed),
                    }
                )
    return tasks


def run_task(
    protocol: str,
    preset: str,
    cell_name: str,
    seed: int,
    throws: int,
    every: int,
    n_eval: int,
    repeats: int,
    save: str = "",
    ceiling: float | None = None,
) -> dict[str, Any]:
    """Dispatch one task to its protocol (a picklable top-level function).

    With ``save``, the run is also written to ``save/PROTOCOL-PRESET-SEED.json`` as soon as it
    ends, so an interrupted study keeps its finished runs (``--from-runs`` reads them back).
    ``ceiling``, the seed's ceiling, is stored in the run as given.
    """
    if protocol == "sequential":
        run = run_sequential(preset, cell_name, seed, throws, every, n_eval, repeats)
    else:
        run = run_paper(preset, cell_name, seed, throws, every, n_eval, repeats)
    if ceiling is not None:
        run["ceiling"] = ceiling
    if save:
        write_json(Path(save) / f"{protocol}-{preset}-{seed}.json", run)
    return run


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``bothrow study sample-efficiency``)."""
    parser = argparse.ArgumentParser(prog="bothrow study sample-efficiency", description=__doc__)
    add_dataclass_arguments(parser, SampleEfficiencyConfig)
    cfg = SampleEfficiencyConfig(**vars(parser.parse_args(argv)))
    cfg.presets = tuple(cfg.presets)
    cfg.paper_presets = tuple(cfg.paper_presets)
    cfg.protocols = tuple(cfg.protocols)
    folder = output_dir(cfg.out, "sample-efficiency", cfg.cell)
    write_json(folder / "config.json", asdict(cfg))
    start = time.perf_counter()
    workers, scheduler = cfg.workers or None, cfg.scheduler or None

    def task_of(seed: int) -> dict[str, Any]:
        return {
            "cell_name": cfg.cell,
            "seed": seed,
            "n_eval": cfg.eval_contexts,
            "repeats": cfg.rim_repeats,
        }

    if cfg.from_runs and not cfg.ceiling_only:
        runs = []
        for path in cfg.from_runs:
            data = json.loads(Path(path).read_text())
            runs.extend(data if isinstance(data, list) else [data])
        fill_ceilings(runs, seed_ceiling, lambda r: task_of(r["seed"]), workers, scheduler)
    else:
        tasks_for(cfg)  # refuses a bad protocol or preset before any work
        seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
        ceilings, text = seed_ceilings(
            seed_ceiling,
            {s: task_of(s) for s in seeds},
            cfg.cell,
            folder,
            f"{cfg.eval_contexts} scoring contexts per seed",
            cfg.rim_repeats,
            workers,
            scheduler,
        )
        if cfg.ceiling_only:
            print(text)
            print(f"in {time.perf_counter() - start:.0f} s; results in {folder}")
            return 0
        save = folder / "runs"
        save.mkdir(exist_ok=True)
        runs = run_all(
            run_task, tasks_for(cfg, str(save), ceilings), workers=workers, scheduler=scheduler
        )
    write_json(folder / "runs.json", runs)
    summary: dict[str, dict[str, Any]] = {}
    for protocol in cfg.protocols:
        for preset in dict.fromkeys([*cfg.presets, *cfg.paper_presets]):
            group = [r for r in runs if r["protocol"] == protocol and r["preset"] == preset]
            if group:
                summary[f"{protocol}/{preset}"] = summarise(group)
    write_json(folder / "summary.json", summary)
    text = table(summary)
    (folder / "table.md").write_text(text)
    paths = plot(summary, folder, cfg.cell)
    if cfg.figures:
        dest = Path(cfg.figures)
        dest.mkdir(parents=True, exist_ok=True)
        # The table goes as .txt: a .md file under docs/ would be read as a page.
        for p in [*paths, folder / "command.txt"]:
            shutil.copy(p, dest / f"{cfg.cell}-{p.name}")
        shutil.copy(folder / "table.md", dest / f"{cfg.cell}-table.txt")
    print(text)
    print(f"{len(runs)} runs in {time.perf_counter() - start:.0f} s; results in {folder}")
    return 0

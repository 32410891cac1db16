"""The physics-informed model against ``gp`` and the paper's MLP, on cells it was not tuned to.

Worlds (each seed gets its own cell; the controllers are given only the cell description, the
paper's cell as drawn, ``bothrow/cells/paper.toml``):

* ``prior`` -- projectile cells drawn from the description's prior: bucket walls within
  +-5 cm of the drawing, release latency 40-120 ms, spread 0-20 ms, limits +-20%.
* ``mismatch`` -- projectile cells whose robot moves with another motion law (minimum jerk,
  where the model assumes a cycloidal move) and whose release latency is drawn from
  ``--mismatch-latency`` (by default the prior's upper tail and beyond): physics the model
  does not have, so the residual must carry it.
* ``rim`` -- the pymunk rim world (contact, rim bounces, stone shapes, release disturbance),
  its default cell.

Sequential protocol (refit after every throw). The greedy policy is scored at
``eval_contexts`` fixed contexts before the first throw, after every throw up to ``dense``
throws, then every ``eval_every``: exactly on the projectile worlds, from ``rim_repeats``
rollouts with common random numbers on the rim world. Beside every row: the world's
*ceiling*, the mean over the scoring contexts of the best true success probability a dense
search finds, so 90% and 99% are read against what is possible ("to 90% of ceiling": the
first scoring at which the mean ESR reaches 0.9 times the mean ceiling).

Example::

    bothrow study physics --worlds prior --seeds 10 --throws 100 --out runs
    bothrow study physics --ceiling-only --seeds 10   # the ceilings alone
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

from studies.common import (
    add_dataclass_arguments,
    bootstrap_ci,
    ceiling,
    fill_ceilings,
    first_reach,
    output_dir,
    parse_preset,
    reach_of_ceiling,
    run_all,
    save_ceilings,
    true_esr,
    write_json,
)
from studies.sample_efficiency import esr_at

WORLDS = ("prior", "mismatch", "rim")


@dataclass
class PhysicsStudyConfig:
    """Configuration of the physics-informed model's study.

    Args:
        worlds: Worlds run: prior, mismatch and/or rim.
        presets: Controller presets compared (NAME:KEY=VALUE,... passes options).
        seeds: Cells per world (seeds first_seed..first_seed+seeds-1), the same for every preset.
        first_seed: First seed.
        throws: Training throws per run.
        dense: Score the greedy policy after every throw up to this many throws.
        eval_every: After that, score every this many throws.
        eval_contexts: Fixed random contexts at which the greedy policy is scored.
        rim_repeats: Rim world: rollouts per (context, action) for the ESR and the ceiling.
        mismatch_latency: Mismatch world: range of the release latency, s.
        workers: Parallel worker processes (default: all cores).
        out: Folder that receives the study's results.
        figures: Also copy the figures and the table to this folder.
        from_runs: Instead of running, summarise these run files (runs/*.json); a run saved
            without a ceiling gets it computed from eval_contexts, rim_repeats and
            mismatch_latency.
        ceiling_only: Only compute and print each world's ceiling per seed at its scoring
            contexts (no controller runs).
        paired: Two presets, BASE OTHER: also print OTHER less BASE seed by seed (the same
            cells), misses and ESR, with bootstrap intervals over the seeds both ran.
    """

    worlds: tuple[str, ...] = WORLDS
    presets: tuple[str, ...] = ("gp-phys", "gp-phys-sides", "gp", "paper")
    seeds: int = 10
    first_seed: int = 0
    throws: int = 100
    dense: int = 50
    eval_every: int = 10
    eval_contexts: int = 100
    rim_repeats: int = 8
    mismatch_latency: tuple[float, ...] = (0.105, 0.135)
    workers: int = 0
    out: str = "runs"
    figures: str = ""
    from_runs: tuple[str, ...] = ()
    ceiling_only: bool = False
    paired: tuple[str, ...] = ()


def make_world(world: str, seed: int, mismatch_latency: Sequence[float] = (0.105, 0.135)) -> Any:
    """The cell of ``world`` for ``seed`` (drawn from its own generator ``[seed, 3]``)."""
    from bothrow.physics import paper_cell
    from sims.projectile import ProjectileCell, ProjectileConfig
    from sims.rim import RimCell

    rng = np.random.default_rng([seed, 3])
    if world == "prior":
        return ProjectileCell(seed=seed, config=ProjectileConfig.drawn(paper_cell(), rng))
    if world == "mismatch":
        lo, hi = (float(v) for v in mismatch_latency)
        config = ProjectileConfig.drawn(
            paper_cell(), rng, profile="minimum-jerk", release_latency=(lo, hi)
        )
        return ProjectileCell(seed=seed, config=config)
    if world == "rim":
        return RimCell(seed=seed)
    raise SystemExit(f"unknown world {world!r}: one of {', '.join(WORLDS)}")


def scoring_points(throws: int, dense: int, every: int) -> list[int]:
    """Training-set sizes at which the greedy policy is scored (0 = before the first throw)."""
    points = list(range(0, min(dense, throws) + 1))
    points += list(range(points[-1] + every - points[-1] % every, throws + 1, every))
    return sorted(set(points))


def world_ceiling(
    world: str, seed: int, n_eval: int, repeats: int, mismatch_latency: Sequence[float]
) -> float:
    """The ceiling of (``world``, ``seed``): the mean best success probability at its contexts."""
    cell = make_world(world, seed, mismatch_latency)
    S_eval = cell.space.context.sample(np.random.default_rng([seed, 7]), n_eval)[:, 0]
    return float(np.mean(ceiling(cell, S_eval, seed, repeats)))


def run_world(
    world: str,
    preset: str,
    seed: int,
    throws: int,
    dense: int,
    every: int,
    n_eval: int,
    repeats: int,
    mismatch_latency: Sequence[float],
    save: str = "",
) -> dict[str, Any]:
    """One sequential run of ``preset`` on the cell of (``world``, ``seed``)."""
    import torch

    from bothrow import Controller

    torch.set_num_threads(1)
    cell = make_world(world, seed, mismatch_latency)
    S_eval = cell.space.context.sample(np.random.default_rng([seed, 7]), n_eval)[:, 0]
    name, options = parse_preset(preset)
    ctrl = Controller.preset(name, seed=seed, refit_every=1, **options)
    ctx_rng = np.random.default_rng([seed, 1])
    score_rng = np.random.default_rng([seed, 11])
    points = set(scoring_points(throws, dense, every))
    outcomes: list[int] = []
    reasons: list[str] = []
    doubt: list[float] = []  # the doubted account's log odds after each throw (physics models)
    n_train: list[int] = []
    esr: list[float] = []
    decide = fit = 0.0
    start = time.perf_counter()

    def score(i: int) -> None:
        A = ctrl.best_many(S_eval, rng=score_rng)
        esr.append(true_esr(cell, S_eval, A, seed, repeats))
        n_train.append(i)

    score(0)
    for i in range(1, throws + 1):
        s = float(cell.space.context.sample(ctx_rng)[0])
        t0 = time.perf_counter()
        a = ctrl.act(s)
        t1 = time.perf_counter()
        r = cell.throw(s, a)
        t2 = time.perf_counter()
        ctrl.observe(s, a, r)
        decide += t1 - t0
        fit += time.perf_counter() - t2
        outcomes.append(int(r.code))
        reasons.append(r.reason)
        odds = getattr(ctrl.model, "log_doubt_odds", None)  # physics models only
        if odds is not None:
            doubt.append(round(float(odds), 3))
        if i in points:
            score(i)
    run = {
        "world": world,
        "preset": preset,
        "seed": seed,
        "n_train": n_train,
        "esr": esr,
        "outcomes": outcomes,
        "reasons": reasons,
        "seconds": time.perf_counter() - start,
        "decide_seconds": decide,
        "fit_seconds": fit,
        "failed_refits": ctrl.failed_refits,
        "log_doubt_odds": doubt,
        "ceiling": float(np.mean(ceiling(cell, S_eval, seed, repeats))),
    }
    if save:
        write_json(Path(save) / f"{world}-{preset}-{seed}.json", run)
    return run


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Curves, bands and the table's figures for one (world, preset)'s runs.

    Runs scored on different schedules (say, after every throw up to 20 in one study and up to
    25 in another) are summarised at the scoring points they all share.
    """
    shared = sorted(set.intersection(*(set(r["n_train"]) for r in runs)))
    curves = np.asarray(
        [[dict(zip(r["n_train"], r["esr"], strict=True))[n] for n in shared] for r in runs],
        dtype=float,
    )
    n_train = np.asarray(shared, dtype=float)
    mean = curves.mean(axis=0)
    stones = min(len(r["outcomes"]) for r in runs)
    misses = np.asarray([np.cumsum(1 - np.asarray(r["outcomes"][:stones])) for r in runs])
    ceilings = np.asarray([r["ceiling"] for r in runs])
    out: dict[str, Any] = {
        "seeds": len(runs),
        "n_train": n_train,
        "mean": mean,
        "band": [
            [bootstrap_ci(curves[:, j], np.mean, seed=j)[k] for j in range(curves.shape[1])]
            for k in (0, 1)
        ],
        "misses_mean": misses.mean(axis=0),
        "ceiling": float(ceilings.mean()),
        "seconds_mean": float(np.mean([r["seconds"] for r in runs])),
        "decide_ms": 1e3 * float(np.mean([r["decide_seconds"] for r in runs])) / stones,
        "fit_ms": 1e3 * float(np.mean([r["fit_seconds"] for r in runs])) / stones,
        "failed_refits": int(sum(r["failed_refits"] for r in runs)),
    }
    for level in (0.9, 0.99):
        key = f"to_{round(level * 100)}"

        def reach(c: np.ndarray, level: float = level) -> float:
            return first_reach(n_train, c.mean(axis=0), level)

        out[key] = reach(curves)
        out[key + "_ci"] = bootstrap_ci(curves, reach)
    # The same, against what the world allows: 90% of the mean ceiling.
    out["to_90c"], out["to_90c_ci"] = reach_of_ceiling(n_train, curves, out["ceiling"])
    for n in (0, 5, 10, 15, 30, 100, 300):
        # Only where every run was scored: a column never carries an earlier score forward.
        out[f"esr_{n}"] = esr_at(n_train, mean, n) if n in shared else float("nan")
    last = float(mean[-1])
    out["esr_end"] = last
    out["esr_end_ci"] = bootstrap_ci(curves[:, -1], np.mean)
    out["of_ceiling"] = last / out["ceiling"]
    for n in (30, 100):
        if stones >= n:
            out[f"misses_{n}"] = float(misses[:, n - 1].mean())
            out[f"misses_{n}_ci"] = bootstrap_ci(misses[:, n - 1], np.mean)
    return out


def _fmt(x: float, ci: Sequence[float] | None = None, digits: int = 0, missing: str = "-") -> str:
    if not np.isfinite(x):
        return missing
    text = f"{x:.{digits}f}"
    if ci is not None and np.all(np.isfinite(ci)):
        text += f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
    return text


def _at(s: dict[str, Any], throws: int) -> str:
    end = int(s["n_train"][-1])
    return "" if end == throws else f" (at {end})"


def table(summary: dict[str, dict[str, Any]], throws: int) -> str:
    """The study's Markdown table, one row per (world, preset).

    The ``ESR@throws`` column is each row's last scoring its runs share; a row whose runs end
    elsewhere (shorter runs among them) says where, ``(at N)``.
    """
    rows = [
        "| world | preset | seeds | ceiling | throws to 90% | to 90% of ceiling | ESR@0 | ESR@5 "
        f"| ESR@10 | ESR@15 | ESR@30 | ESR@{throws} | of ceiling | misses /30 | misses /100 "
        "| decide ms | fit ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, s in summary.items():
        world, preset = key.split("/", 1)
        rows.append(
            f"| {world} | {preset} | {s['seeds']} | {s['ceiling']:.3f} "
            f"| {_fmt(s['to_90'], s['to_90_ci'], missing='not reached')} "
            f"| {_fmt(s['to_90c'], s['to_90c_ci'], missing='not reached')} "
            + " ".join(f"| {_fmt(s[f'esr_{n}'], digits=3)}" for n in (0, 5, 10, 15, 30))
            + f" | {_fmt(s['esr_end'], s['esr_end_ci'], 3)}{_at(s, throws)} "
            f"| {s['of_ceiling']:.3f} "
            f"| {_fmt(s.get('misses_30', np.nan), s.get('misses_30_ci'), 1)} "
            f"| {_fmt(s.get('misses_100', np.nan), s.get('misses_100_ci'), 1)} "
            f"| {s['decide_ms']:.0f} | {s['fit_ms']:.0f} |"
        )
    return "\n".join(rows) + "\n"


def plot(summary: dict[str, dict[str, Any]], folder: Path) -> list[Path]:
    """ESR curves (one panel per world, the ceiling dashed) and misses per stone thrown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = list(dict.fromkeys(k.split("/", 1)[0] for k in summary))
    fig, axes = plt.subplots(
        2, len(worlds), figsize=(4.8 * len(worlds), 7.0), dpi=110, squeeze=False
    )
    for col, world in enumerate(worlds):
        ax, axm = axes[0][col], axes[1][col]
        ceil = None
        for key, s in summary.items():
            if not key.startswith(world + "/"):
                continue
            (line,) = ax.plot(s["n_train"], s["mean"], lw=1.4, label=key.split("/", 1)[1])
            ax.fill_between(s["n_train"], *s["band"], color=line.get_color(), alpha=0.15)
            x = np.arange(1, len(s["misses_mean"]) + 1)
            axm.plot(x, s["misses_mean"], lw=1.4, color=line.get_color(), label=line.get_label())
            ceil = s["ceiling"]
        if ceil is not None:
            ax.axhline(ceil, color="black", lw=0.9, ls="--", label=f"ceiling {ceil:.3f}")
        ax.axhline(0.9, color="grey", lw=0.7, ls=":")
        ax.set_ylim(0.0, 1.01)
        ax.set_xlabel("training throws")
        ax.set_ylabel("ESR of the greedy policy")
        ax.set_title(f"{world} world")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=7)
        axm.set_xlabel("stones thrown")
        axm.set_ylabel("failed throws (mean over seeds)")
        axm.grid(alpha=0.3)
        axm.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    path = folder / "physics.png"
    fig.savefig(path)
    plt.close(fig)
    return [path]


def paired(runs: list[dict[str, Any]], base: str, other: str) -> str:
    """``other`` less ``base`` on the seeds both ran, per world: a markdown table.

    Rows: misses in the first 30 and 100 throws, then the ESR at every scoring both runs of a
    seed share; each the mean over seeds of the paired difference with a 95% bootstrap
    interval (the cells are the same, so the spread between cells cancels).
    """
    lines = [f"paired by seed: {other} less {base}", ""]
    lines += [
        "| world | seeds | measure | base | other | difference |",
        "|---|---|---|---|---|---|",
    ]
    for world in dict.fromkeys(r["world"] for r in runs):
        by = {
            p: {r["seed"]: r for r in runs if r["world"] == world and r["preset"] == p}
            for p in (base, other)
        }
        seeds = sorted(set(by[base]) & set(by[other]))
        if not seeds:
            continue
        rows: list[tuple[str, np.ndarray]] = []
        for n in (30, 100):
            if all(len(by[p][s]["outcomes"]) >= n for p in (base, other) for s in seeds):
                rows.append(
                    (
                        f"misses /{n}",
                        np.array(
                            [
                                [n - sum(by[p][s]["outcomes"][:n]) for p in (base, other)]
                                for s in seeds
                            ]
                        ),
                    )
                )
        shared = set.intersection(*(set(by[p][s]["n_train"]) for p in (base, other) for s in seeds))
        for n in sorted(shared):
            esr = [
                [by[p][s]["esr"][by[p][s]["n_train"].index(n)] for p in (base, other)]
                for s in seeds
            ]
            rows.append((f"ESR@{n}", np.array(esr, dtype=float)))
        for name, v in rows:
            diff = v[:, 1] - v[:, 0]
            lo, hi = bootstrap_ci(diff, np.mean)
            lines.append(
                f"| {world} | {len(seeds)} | {name} | {v[:, 0].mean():.4f} | {v[:, 1].mean():.4f} "
                f"| {diff.mean():+.4f} [{lo:+.4f}, {hi:+.4f}] |"
            )
    return "\n".join(lines) + "\n"


def tasks_for(cfg: PhysicsStudyConfig, save: str = "") -> list[dict[str, Any]]:
    """One task per (seed, world, preset)."""
    for world in cfg.worlds:
        if world not in WORLDS:
            raise SystemExit(f"unknown world {world!r}: one of {', '.join(WORLDS)}")
    return [
        {
            "world": world,
            "preset": preset,
            "seed": seed,
            "throws": cfg.throws,
            "dense": cfg.dense,
            "every": cfg.eval_every,
            "n_eval": cfg.eval_contexts,
            "repeats": cfg.rim_repeats,
            "mismatch_latency": tuple(cfg.mismatch_latency),
            "save": save,
        }
        # Seed by seed, so the runs an interrupted study leaves cover every preset alike.
        for seed in range(cfg.first_seed, cfg.first_seed + cfg.seeds)
        for world in cfg.worlds
        for preset in cfg.presets
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``bothrow study physics``)."""
    parser = argparse.ArgumentParser(prog="bothrow study physics", description=__doc__)
    add_dataclass_arguments(parser, PhysicsStudyConfig)
    cfg = PhysicsStudyConfig(**vars(parser.parse_args(argv)))
    for name in ("worlds", "presets", "mismatch_latency", "from_runs", "paired"):
        setattr(cfg, name, tuple(getattr(cfg, name)))
    if cfg.paired and len(cfg.paired) != 2:
        parser.error(f"--paired takes two presets, BASE OTHER; given: {' '.join(cfg.paired)}")
    folder = output_dir(cfg.out, "physics")
    write_json(folder / "config.json", asdict(cfg))
    start = time.perf_counter()
    workers = cfg.workers or None

    def task_of(world: str, seed: int) -> dict[str, Any]:
        return {
            "world": world,
            "seed": seed,
            "n_eval": cfg.eval_contexts,
            "repeats": cfg.rim_repeats,
            "mismatch_latency": tuple(cfg.mismatch_latency),
        }

    if cfg.ceiling_only:
        tasks_for(cfg)  # refuses an unknown world
        seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
        pairs = [(w, s) for w in cfg.worlds for s in seeds]
        values = run_all(world_ceiling, [task_of(w, s) for w, s in pairs], workers=workers)
        per_world: dict[str, list[tuple[int, float]]] = {}
        for (w, s), v in zip(pairs, values, strict=True):
            per_world.setdefault(w, []).append((s, v))
        scored = f"{cfg.eval_contexts} scoring contexts per seed, rim: {cfg.rim_repeats} rollouts"
        print(save_ceilings(folder, per_world, scored))
        print(f"in {time.perf_counter() - start:.0f} s; results in {folder}")
        return 0
    if cfg.from_runs:
        runs = []
        for path in cfg.from_runs:
            data = json.loads(Path(path).read_text())
            runs.extend(data if isinstance(data, list) else [data])
        fill_ceilings(runs, world_ceiling, lambda r: task_of(r["world"], r["seed"]), workers)
    else:
        save = folder / "runs"
        save.mkdir(exist_ok=True)
        runs = run_all(run_world, tasks_for(cfg, str(save)), workers=workers)
    summary: dict[str, dict[str, Any]] = {}
    for world in dict.fromkeys(r["world"] for r in runs):
        for preset in dict.fromkeys(r["preset"] for r in runs):
            group = [r for r in runs if r["world"] == world and r["preset"] == preset]
            if group:
                summary[f"{world}/{preset}"] = summarise(group)
    write_json(folder / "summary.json", summary)
    throws = max(int(s["n_train"][-1]) for s in summary.values())
    text = table(summary, throws)
    (folder / "table.md").write_text(text)
    paths = plot(summary, folder)
    if cfg.figures:
        dest = Path(cfg.figures)
        dest.mkdir(parents=True, exist_ok=True)
        for p in [*paths, folder / "command.txt"]:
            shutil.copy(p, dest / p.name)
        shutil.copy(folder / "table.md", dest / "physics-table.txt")
    if cfg.paired:
        base, other = cfg.paired
        found = {r["preset"] for r in runs}
        for name in cfg.paired:
            if name not in found:
                raise SystemExit(f"--paired: no runs of preset {name!r} (runs of: {sorted(found)})")
        differences = paired(runs, base, other)
        (folder / "paired.md").write_text(differences)
        text += "\n" + differences
    print(text)
    print(f"{len(runs)} runs in {time.perf_counter() - start:.0f} s; results in {folder}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

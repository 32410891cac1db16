r"""How much faster a line gets by learning the fastest throw that lands, and what it costs.

Each objective (``success``, ``throughput``, ``fastest-above`` at a floor) drives the same
preset on the same simulated cells, in the wide action box (``bothrow.space.wide_space``:
moves may carry the object over the bucket and drop it, or throw it from a short, fast move),
against two scripted baselines:

* **pick-and-place**: carry the object to above the bucket's drawn centre (the cell
  description, ``bothrow/cells/paper.toml``) at the lowest height and open when the carry
  stops (its duration from the data sheet's limits): slow, near-certain;
* **mid-box**: one fixed throw, the centre of the action box, at every context.

Sequential protocol (refit every ``refit_every`` known outcomes). Figures per run: over the
first ``early`` throws, the success rate and the *sorted objects per minute*,
``60 * successes / sum(cycle times)`` (a miss costs its cycle and sorts nothing); at the end,
the greedy policy scored at ``eval_contexts`` fresh contexts: exactly on the projectile world
(the success probability integrated over the release delay, the cycle time averaged over it),
by throwing each once with a separate generator on the rim world. A line's rate is
``E[P] / E[T]`` over the object stream (renewal reward), so that is what *sorted/min* reports.

On the projectile world the study also finds the best line rate a dense search of the
simulator's truth reaches (:func:`dense_search`): ``max_policy E[P] / E[T]`` by Dinkelbach's
iteration (maximise ``E[P - lambda T]`` context by context over a dense action grid, then
``lambda <- E[P] / E[T]``), so ``throughput``'s rate is read against what is possible.

Example::

    bothrow study throughput --sims projectile --seeds 3 --throws 300 --out runs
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

from studies.common import add_dataclass_arguments, output_dir, run_all, write_json

OBJECTIVES = ("success", "throughput", "fastest-above")
BASELINES = ("pick-and-place", "mid-box")


@dataclass
class ThroughputStudyConfig:
    """Configuration of the throughput study.

    Args:
        sims: Simulators run (projectile, rim).
        objectives: Objectives run (success, throughput, fastest-above).
        preset: Preset spec every objective is added to.
        floor: fastest-above's success floor.
        quantile: fastest-above's credible bound (0: the mean success probability; else the
            lower quantile the floor constrains, e.g. 0.1). Its runs are labelled
            ``fastest-above q=0.1``, so runs of both kinds summarise side by side.
        space: The action box (a name of bothrow.space.SPACES).
        seeds: Seeds per simulator and objective.
        first_seed: First seed.
        throws: Throws per run.
        early: Throws of the early window (success and sorted/min over them).
        late: Throws of the late window (the last ones; exploration included).
        refit_every: Refit after this many known outcomes.
        eval_contexts: Fresh contexts the final greedy policy and the baselines are scored at.
        grid: Points per action dimension of the dense search (projectile; 0: no search).
        workers: Worker processes (0: one per core).
        out: Output root.
        figures: Also copy the figures and table here (the docs' folder).
        from_runs: Summarise and plot runs.json files written before instead of running (one or
            more, concatenated; a world, policy and seed given twice is taken once, the first).
    """

    sims: tuple[str, ...] = ("projectile", "rim")
    objectives: tuple[str, ...] = OBJECTIVES
    preset: str = "gp-ucb"
    floor: float = 0.95
    quantile: float = 0.0
    space: str = "wide"
    seeds: int = 10
    first_seed: int = 0
    throws: int = 400
    early: int = 300
    late: int = 100
    refit_every: int = 10
    eval_contexts: int = 200
    grid: int = 24
    workers: int = 0
    out: str = "runs"
    figures: str = ""
    from_runs: tuple[str, ...] = ()


def _cell(sim: str, seed: int, space_name: str) -> Any:
    from bothrow.cell.registry import open_cell
    from bothrow.space import named_space

    return open_cell(f"sim:{sim}", seed=seed, space=named_space(space_name))


def _rate(successes: float, seconds: float) -> float:
    return 60.0 * successes / seconds if seconds > 0 else float("nan")


def score(sim: str, S: np.ndarray, A: np.ndarray, space_name: str, seed: int) -> dict[str, float]:
    """Success rate, mean cycle time and sorted/min of actions ``A`` at contexts ``S``.

    Exact on the projectile world; one throw each (a generator of its own) on the rim world.
    """
    cell = _cell(sim, seed, space_name)
    if sim == "projectile":
        P = cell.success_probability(S, A)
        T = cell.mean_cycle_time(A)
    else:
        outs = [cell.throw(float(s), a) for s, a in zip(S, A, strict=True)]
        P = np.asarray([o.code for o in outs], dtype=float)
        T = np.asarray([o.cycle_time for o in outs], dtype=float)
    return {
        "success": float(P.mean()),
        "cycle_s": float(T.mean()),
        "sorted_per_min": _rate(float(P.mean()), float(T.mean())),
    }


def baseline_actions(name: str, S: np.ndarray, space_name: str) -> np.ndarray:
    """The scripted baselines' actions at contexts ``S`` (``m x 3``).

    ``pick-and-place`` reads only the cell as drawn (``paper.toml``: bucket centre, nominal
    limits and move latency), never a simulator's parameters.
    """
    import torch

    from bothrow.physics import move_duration, paper_cell
    from bothrow.space import named_space

    box = named_space(space_name).action
    if name == "mid-box":
        return np.repeat(((box.lower_array + box.upper_array) / 2)[None], S.shape[0], axis=0)
    if name != "pick-and-place":
        raise ValueError(f"unknown baseline {name!r}")
    cell = paper_cell()
    near = 0.5 * (cell.bucket_near.low + cell.bucket_near.high)
    far = 0.5 * (cell.bucket_far.low + cell.bucket_far.high)
    centre = 0.5 * (near + far)
    y = np.clip(centre - S, box.lower[1], box.upper[1])
    z = np.full_like(y, box.lower[2])
    v = 0.5 * (cell.max_speed.low + cell.max_speed.high)
    acc = 0.5 * (cell.max_acceleration.low + cell.max_acceleration.high)
    T = move_duration(torch.as_tensor(y), torch.as_tensor(z), v, acc, cell.motion).numpy()
    t = np.clip(cell.move_latency + T, box.lower[0], box.upper[0])
    return box.validate_batch(np.stack([t, y, z], axis=1))


def run_one(
    sim: str,
    objective: str,
    seed: int,
    preset: str,
    floor: float,
    space_name: str,
    throws: int,
    early: int,
    refit_every: int,
    eval_contexts: int,
    quantile: float = 0.0,
    late: int = 100,
) -> dict[str, Any]:
    """One learning run: every throw's outcome and cycle time, and the final greedy score.

    ``quantile`` (fastest-above only; 0: none) constrains that lower quantile of the success
    probability to the floor; the run's ``objective`` label then says so.
    """
    import torch

    from bothrow import Controller

    torch.set_num_threads(1)
    cell = _cell(sim, seed, space_name)
    spec = f"{preset}{',' if ':' in preset else ':'}objective={objective}"
    label = objective
    if objective == "fastest-above":
        spec += f",floor={floor}"
        if quantile:
            spec += f",quantile={quantile}"
            label = f"{objective} q={quantile:g}"
    ctrl = Controller.preset(spec, seed=seed, space=cell.space, refit_every=refit_every)
    codes, cycles = [], []
    start = time.perf_counter()
    for _ in range(throws):
        s = cell.next_object()
        a = ctrl.act(s)
        r = cell.throw(s, a)
        ctrl.observe(s, a, r)
        codes.append(r.code)
        cycles.append(r.cycle_time)
    seconds = time.perf_counter() - start
    rng = np.random.default_rng(10_000 + seed)
    S = rng.uniform(cell.space.context.lower[0], cell.space.context.upper[0], eval_contexts)
    A = ctrl.best_many(S, rng=np.random.default_rng(20_000 + seed))
    c, t = np.asarray(codes, dtype=float), np.asarray(cycles, dtype=float)
    return {
        "sim": sim,
        "objective": label,
        "seed": seed,
        "spec": spec,
        "codes": codes,
        "cycles": cycles,
        "early": {
            "success": float(c[:early].mean()),
            "sorted_per_min": _rate(c[:early].sum(), t[:early].sum()),
        },
        "late": {
            "throws": min(late, len(c)),
            "success": float(c[-late:].mean()),
            "sorted_per_min": _rate(c[-late:].sum(), t[-late:].sum()),
        },
        "greedy": score(sim, S, A, space_name, 30_000 + seed),
        "greedy_action_mean": A.mean(axis=0).tolist(),
        "seconds": seconds,
    }


def run_baseline(
    sim: str, name: str, seed: int, space_name: str, eval_contexts: int
) -> dict[str, Any]:
    """A scripted baseline scored like a learnt policy (it has no learning phase)."""
    rng = np.random.default_rng(10_000 + seed)
    S = rng.uniform(-0.2, 0.2, eval_contexts)
    return {
        "sim": sim,
        "objective": name,
        "seed": seed,
        "greedy": score(sim, S, baseline_actions(name, S, space_name), space_name, 30_000 + seed),
    }


def dense_search(space_name: str, grid: int, contexts: int = 41, seed: int = 0) -> dict[str, Any]:
    """The best line rate ``max E[P] / E[T]`` on the projectile world's truth (Dinkelbach).

    Args:
        space_name: The action box.
        grid: Points per action dimension.
        contexts: Contexts on a uniform grid over the belt.
        seed: The cell's seed (the truth does not depend on it).
    """
    cell = _cell("projectile", seed, space_name)
    box = cell.space.action
    axes = [np.linspace(lo, hi, grid) for lo, hi in zip(box.lower, box.upper, strict=True)]
    A = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    T = cell.mean_cycle_time(A)
    S = np.linspace(cell.space.context.lower[0], cell.space.context.upper[0], contexts)
    P = np.stack([cell.success_probability(np.full(len(A), s), A, nodes=33) for s in S])
    lam = 0.0
    for _ in range(50):
        j = np.argmax(P - lam * T[None, :], axis=1)
        p, t = P[np.arange(len(S)), j].mean(), T[j].mean()
        new = p / t
        if abs(new - lam) < 1e-9:
            break
        lam = new
    k = np.argmax(P / T[None, :], axis=1)
    return {
        "best_sorted_per_min": 60.0 * lam,
        "best_success": float(p),
        "best_cycle_s": float(t),
        "per_context_ratio_sorted_per_min": _rate(P[np.arange(len(S)), k].mean(), T[k].mean()),
        "grid": grid,
        "contexts": contexts,
    }


def _policy_order(label: str) -> tuple[int, str]:
    """The objectives in :data:`OBJECTIVES` order (their variants after each), then baselines."""
    names = (*OBJECTIVES, *BASELINES)
    base = label.split(" ")[0]
    return (names.index(base) if base in names else len(names), label)


def merged_runs(paths: Sequence[str]) -> list[dict[str, Any]]:
    """The runs of several ``runs.json`` files, each (world, policy, seed) once (the first).

    Learning runs come first, in file order, then the baselines, so the table lists the
    objectives before the scripted policies however the files were split.
    """
    seen: set[tuple[str, str, int]] = set()
    learnt: list[dict[str, Any]] = []
    scripted: list[dict[str, Any]] = []
    for path in paths:
        for run in json.loads(Path(path).read_text()):
            key = (run["sim"], run["objective"], int(run["seed"]))
            if key in seen:
                continue
            seen.add(key)
            (learnt if "codes" in run else scripted).append(run)
    return learnt + scripted


def summarise(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Mean and spread over seeds per simulator and objective (baselines included)."""
    out: dict[str, dict[str, Any]] = {}
    for sim in dict.fromkeys(r["sim"] for r in runs):
        for obj in sorted(dict.fromkeys(r["objective"] for r in runs), key=_policy_order):
            group = [r for r in runs if r["sim"] == sim and r["objective"] == obj]
            if not group:
                continue
            row: dict[str, Any] = {"seeds": len(group)}
            for part in ("early", "late", "greedy"):
                if part not in group[0]:
                    continue
                for key in ("success", "sorted_per_min"):
                    v = np.asarray([r[part][key] for r in group])
                    row[f"{part}_{key}"] = float(v.mean())
                    row[f"{part}_{key}_sd"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
            if "cycle_s" in group[0]["greedy"]:
                row["greedy_cycle_s"] = float(np.mean([r["greedy"]["cycle_s"] for r in group]))
            out[f"{sim}/{obj}"] = row
    return out


def table(
    summary: dict[str, dict[str, Any]], early: int, dense: dict[str, Any] | None, late: int = 100
) -> str:
    """The study's Markdown table."""
    head = (
        f"| world / policy | seeds | success, first {early} | sorted/min, first {early} "
        f"| success, last {late} | greedy success | greedy cycle ms | greedy sorted/min |"
    )
    lines = [head, "|" + "---|" * 8]

    def f(row: dict[str, Any], key: str, pct: bool = False) -> str:
        if key not in row:
            return "-"
        v, sd = row[key], row.get(f"{key}_sd", 0.0)
        return f"{100 * v:.1f}% ± {100 * sd:.1f}" if pct else f"{v:.1f} ± {sd:.1f}"

    for name, row in summary.items():
        lines.append(
            f"| {name} | {row['seeds']} | {f(row, 'early_success', True)} "
            f"| {f(row, 'early_sorted_per_min')} | {f(row, 'late_success', True)} "
            f"| {f(row, 'greedy_success', True)} | {1e3 * row.get('greedy_cycle_s', np.nan):.0f} "
            f"| {f(row, 'greedy_sorted_per_min')} |"
        )
    if dense is not None:
        lines.append("")
        lines.append(
            f"Dense search of the projectile world's truth ({dense['grid']}^3 actions x "
            f"{dense['contexts']} contexts): best line rate {dense['best_sorted_per_min']:.1f} "
            f"sorted/min (success {100 * dense['best_success']:.1f}%, cycle "
            f"{1e3 * dense['best_cycle_s']:.0f} ms)."
        )
    return "\n".join(lines) + "\n"


def plot(runs: list[dict[str, Any]], folder: Path, window: int = 50) -> list[Path]:
    """Running sorted/min and success rate over the throws, per simulator (PNG files).

    The running window is ``window`` throws, or a quarter of the runs' throws if shorter.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for sim in dict.fromkeys(r["sim"] for r in runs):
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        learnt = dict.fromkeys(r["objective"] for r in runs if "codes" in r)
        for obj in sorted(learnt, key=_policy_order):
            group = [r for r in runs if r["sim"] == sim and r["objective"] == obj]
            if not group:
                continue
            c = np.asarray([r["codes"] for r in group], dtype=float)
            t = np.asarray([r["cycles"] for r in group], dtype=float)
            # A quarter of a short run at most, so the curve shows the learning.
            window = min(window, max(1, c.shape[1] // 4))
            kernel = np.ones(window)
            succ = np.asarray([np.convolve(x, kernel, "valid") for x in c])
            secs = np.asarray([np.convolve(x, kernel, "valid") for x in t])
            x = np.arange(window, c.shape[1] + 1)
            axes[0].plot(x, (60 * succ / secs).mean(axis=0), label=obj)
            axes[1].plot(x, (succ / window).mean(axis=0), label=obj)
        for base in BASELINES:
            group = [r for r in runs if r["sim"] == sim and r["objective"] == base]
            if group:
                rate = np.mean([r["greedy"]["sorted_per_min"] for r in group])
                succ_b = np.mean([r["greedy"]["success"] for r in group])
                axes[0].axhline(rate, ls="--", lw=1, color="grey" if base == "mid-box" else "k")
                axes[1].axhline(succ_b, ls="--", lw=1, color="grey" if base == "mid-box" else "k")
                axes[0].annotate(base, (x[0], rate), fontsize=8, va="bottom")
        axes[0].set_ylabel(f"sorted objects / min (last {window} throws)")
        axes[1].set_ylabel(f"success rate (last {window} throws)")
        for ax in axes:
            ax.set_xlabel("throw")
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=8)
        fig.suptitle(f"{sim} world, wide action box: mean over seeds")
        fig.tight_layout()
        path = folder / f"throughput-{sim}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``bothrow study throughput``)."""
    parser = argparse.ArgumentParser(prog="bothrow study throughput", description=__doc__)
    add_dataclass_arguments(parser, ThroughputStudyConfig)
    cfg = ThroughputStudyConfig(**vars(parser.parse_args(argv)))
    cfg.sims, cfg.objectives = tuple(cfg.sims), tuple(cfg.objectives)
    cfg.from_runs = tuple(cfg.from_runs)
    for obj in cfg.objectives:
        if obj not in OBJECTIVES:
            raise SystemExit(f"unknown objective {obj!r}; known: {', '.join(OBJECTIVES)}")
    folder = output_dir(cfg.out, "throughput")
    write_json(folder / "config.json", asdict(cfg))
    start = time.perf_counter()
    seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
    common: dict[str, Any] = {"space_name": cfg.space, "eval_contexts": cfg.eval_contexts}
    tasks = [
        {
            "sim": sim,
            "objective": obj,
            "seed": seed,
            "preset": cfg.preset,
            "floor": cfg.floor,
            "quantile": cfg.quantile,
            "throws": cfg.throws,
            "early": cfg.early,
            "late": cfg.late,
            "refit_every": cfg.refit_every,
            **common,
        }
        for sim in cfg.sims
        for obj in cfg.objectives
        for seed in seeds
    ]
    if cfg.from_runs:
        runs = merged_runs(cfg.from_runs)
    else:
        runs = run_all(run_one, tasks, workers=cfg.workers or None)
        runs += [
            run_baseline(sim, base, seed, **common)
            for sim in cfg.sims
            for base in BASELINES
            for seed in seeds
        ]
        write_json(folder / "runs.json", runs)
    dense = dense_search(cfg.space, cfg.grid) if "projectile" in cfg.sims and cfg.grid else None
    summary = summarise(runs)
    write_json(folder / "summary.json", {"policies": summary, "dense_search": dense})
    text = table(summary, cfg.early, dense, cfg.late)
    (folder / "table.md").write_text(text)
    paths = plot(runs, folder)
    if cfg.figures:
        dest = Path(cfg.figures)
        dest.mkdir(parents=True, exist_ok=True)
        for p in [*paths, folder / "command.txt"]:
            shutil.copy(p, dest / (p.name if p.suffix == ".png" else "throughput-command.txt"))
        shutil.copy(folder / "table.md", dest / "throughput-table.txt")
    print(text)
    print(f"{len(tasks)} learning runs in {time.perf_counter() - start:.0f} s; results in {folder}")
    return 0

"""The paper's study: Fig. 2 (ESR vs datasets for four epsilons) and Table I (MLP architectures).

Protocol (Marlier et al., Sec. II-C), repeated for each seed and each epsilon:

1. 50 random throws form the initial dataset; the network is trained on it.
2. 50 greedy throws at fresh contexts measure the ESR (they are not trained on).
3. 50 epsilon-greedy throws, chosen with the current network, are added to the data.
4. The network is retrained on all the data so far; repeat 2-4 ``datasets`` times.

Contexts come from a stream of their own (``seed``), identical for every epsilon, so every
variant sees the same objects. The ESR is also scored as the mean *true* success probability of
the 50 greedy actions (exact on the projectile simulator, 16 common-random-number repeats per
action on the rim world), which removes the sampling noise of 50 throws. Beside both: the
world's *ceiling* at the same contexts, the mean best true success probability a dense search
finds (about the best any policy can do; the same rollouts on the rim world), and the first
dataset at which the mean ESR reaches 90% of it.

Table I: 5-fold cross-validated ROC-AUC of the paper's eight architectures on the throws
gathered by the epsilon = 0.1 runs.

Run ``bothrow study paper --help`` for the options. Example::

    bothrow study paper --seeds 10 --datasets 10 --out runs
    bothrow study paper --ceiling-only --seeds 10 --datasets 10   # the ceilings alone
"""

from __future__ import annotations

import argparse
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
    first_reach,
    make_cell,
    mean_ceiling,
    output_dir,
    reach_of_ceiling,
    run_all,
    seed_ceilings,
    true_esr,
    write_json,
)

#: The eight architectures of the paper's Table I, with its mean and std ROC-AUC.
PAPER_TABLE_I: list[tuple[tuple[int, ...], float, float]] = [
    ((10,), 0.892, 0.14),
    ((30,), 0.905, 0.12),
    ((50,), 0.904, 0.124),
    ((70,), 0.907, 0.118),
    ((100,), 0.903, 0.12),
    ((10, 10), 0.891, 0.13),
    ((40, 30), 0.9, 0.097),
    ((70, 80), 0.91, 0.081),
]


@dataclass
class PaperConfig:
    """Configuration of the paper study.

    Args:
        cell: Simulator registered in bothrow.cells (projectile or rim).
        seeds: Number of repetitions (seeds first_seed..first_seed+seeds-1).
        first_seed: First seed.
        datasets: Number of datasets D_i after the initial random one.
        batch: Throws per dataset and per ESR measurement.
        epsilons: Exploration probabilities compared in Fig. 2.
        table1: Also compute Table I (cross-validated ROC-AUC of eight architectures).
        folds: Cross-validation folds for Table I.
        workers: Parallel worker processes (default: all cores).
        scheduler: Dask scheduler address; runs go to that cluster instead of local processes.
        out: Folder that receives one subfolder per study run.
        ceiling_only: Only compute and print each seed's ceiling at its scoring contexts (no
            controller runs).
    """

    cell: str = "projectile"
    seeds: int = 10
    first_seed: int = 0
    datasets: int = 10
    batch: int = 50
    epsilons: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3)
    table1: bool = True
    folds: int = 5
    workers: int = 0
    scheduler: str = ""
    out: str = "runs"
    ceiling_only: bool = False


#: Repeats per action when a simulator can only estimate its success probability.
TRUE_ESR_REPEATS = 16


def context_batches(cell: Any, seed: int, datasets: int, batch: int) -> list[np.ndarray]:
    """A run's contexts, batch by batch in the order thrown, from the stream ``[seed, 1]``.

    The initial random dataset's, then for each dataset the greedy (scored) throws' and the
    training throws': the scoring contexts are ``[1::2]``, the same for every epsilon.
    """
    rng = np.random.default_rng([seed, 1])
    return [cell.space.context.sample(rng, batch)[:, 0] for _ in range(2 * datasets + 1)]


def seed_ceiling(cell_name: str, seed: int, datasets: int, batch: int) -> float:
    """The world's ceiling for ``seed``: the mean best success probability at its scoring contexts.

    On the rim world from ``TRUE_ESR_REPEATS`` rollouts per action, like its true ESR.
    """
    cell = make_cell(cell_name, seed=seed)
    S = np.concatenate(context_batches(cell, seed, datasets, batch)[1::2])
    return float(np.mean(ceiling(cell, S, seed, TRUE_ESR_REPEATS)))


def run_paper_protocol(
    cell_name: str, seed: int, epsilon: float, datasets: int, batch: int
) -> dict[str, Any]:
    """One repetition of the paper's protocol; returns ESRs and the gathered throws."""
    import torch

    from bothrow import Controller

    torch.set_num_threads(1)
    cell = make_cell(cell_name, seed=seed)
    ctrl = Controller.preset("paper", seed=seed, epsilon=epsilon, refit_every=0)
    batches = iter(context_batches(cell, seed, datasets, batch))

    def throw_batch(S: np.ndarray, A: np.ndarray, learn: bool) -> np.ndarray:
        outcomes = np.empty(len(S))
        for i, (s, a) in enumerate(zip(S, A, strict=True)):
            r = cell.throw(s, a)
            outcomes[i] = r.code
            if learn:
                ctrl.observe(s, a, r)
        return outcomes

    start = time.perf_counter()
    S0 = next(batches)
    throw_batch(S0, ctrl.act_many(S0), learn=True)
    ctrl.refit()
    esr, esr_true, n_train = [], [], []
    for _ in range(datasets):
        S = next(batches)
        A = ctrl.best_many(S)
        esr.append(float(np.mean(throw_batch(S, A, learn=False) == 1)))
        esr_true.append(true_esr(cell, S, A, seed=seed, repeats=TRUE_ESR_REPEATS))
        n_train.append(ctrl.n_observations)
        S = next(batches)
        throw_batch(S, ctrl.act_many(S), learn=True)
        ctrl.refit()
    X, y = ctrl.training_data()
    return {
        "seed": seed,
        "epsilon": epsilon,
        "n_train": n_train,
        "esr": esr,
        "esr_true": esr_true,
        "X": X.numpy().tolist(),
        "y": y.numpy().tolist(),
        "seconds": time.perf_counter() - start,
    }


def roc_auc(y: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve (the Mann-Whitney statistic, ties counted half)."""
    from scipy.stats import rankdata

    pos = y == 1
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def cv_auc(
    X: np.ndarray, y: np.ndarray, hidden: tuple[int, ...], folds: int, seed: int
) -> list[float]:
    """Stratified ``folds``-fold cross-validated ROC-AUC of an MLP with ``hidden`` layers."""
    import torch

    from bothrow.models import MLPModel

    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    fold_of = np.empty(len(y), dtype=int)
    for label in (0, 1):
        idx = rng.permutation(np.flatnonzero(y == label))
        fold_of[idx] = np.arange(len(idx)) % folds
    scores = []
    for k in range(folds):
        train, test = fold_of != k, fold_of == k
        model = MLPModel(X.shape[1], hidden).fitted(
            torch.as_tensor(X[train]), torch.as_tensor(y[train]), seed=seed + k
        )
        with torch.no_grad():
            p = model.probability(torch.as_tensor(X[test])).numpy()
        scores.append(roc_auc(y[test], p))
    return scores


def summarise(runs: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Mean curve, 95% band and threshold figures for one epsilon's runs."""
    curves = np.asarray([r[key] for r in runs], dtype=float)
    n_train = np.asarray(runs[0]["n_train"], dtype=float)
    mean = curves.mean(axis=0)
    lo, hi = zip(
        *(bootstrap_ci(curves[:, j], np.mean, seed=j) for j in range(curves.shape[1])),
        strict=True,
    )

    def reach(c: np.ndarray) -> float:
        return first_reach(n_train, c.mean(axis=0), 0.9)

    # Against what the world allows.
    ceil = mean_ceiling(runs)
    to_90c, to_90c_ci = reach_of_ceiling(n_train, curves, ceil)
    return {
        "n_train": n_train,
        "mean": mean,
        "band": [list(lo), list(hi)],
        "throws_to_90": reach(curves),
        "throws_to_90_ci": bootstrap_ci(curves, reach),
        "final_mean": float(mean[-1]),
        "final_std": float(curves[:, -1].std(ddof=1)) if len(runs) > 1 else 0.0,
        "per_seed_throws_to_90": [first_reach(n_train, c, 0.9) for c in curves],
        "ceiling": ceil,
        "throws_to_90c": to_90c,
        "throws_to_90c_ci": to_90c_ci,
        "of_ceiling": float(mean[-1]) / ceil,
    }


def plot_fig2(summary: dict[str, Any], key: str, path: Path, cell: str) -> None:
    """Fig. 2: ESR against the number of datasets, mean and 95% band, one line per epsilon."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for eps, s in summary.items():
        x = np.arange(1, len(s[key]["mean"]) + 1)
        ax.plot(x, s[key]["mean"], marker="o", ms=3, label=f"epsilon = {eps}")
        ax.fill_between(x, s[key]["band"][0], s[key]["band"][1], alpha=0.2)
    ax.axhline(0.9, color="grey", lw=0.8, ls="--")
    ceil = next(iter(summary.values()))[key]["ceiling"]
    if np.isfinite(ceil):
        ax.axhline(ceil, color="black", lw=0.9, ls="--", label=f"ceiling {ceil:.3f}")
    ax.set_xlabel("number of datasets (50 training throws each)")
    ax.set_ylabel(
        "true ESR of the greedy policy" if key == "esr_true" else "ESR (50 greedy throws)"
    )
    ax.set_ylim(0, 1.02)
    ax.set_title(f"Paper's MLP + epsilon-greedy on the {cell} simulator")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study from the command line."""
    parser = argparse.ArgumentParser(prog="bothrow study paper", description=__doc__.split("\n")[0])
    add_dataclass_arguments(parser, PaperConfig)
    cfg = PaperConfig(**vars(parser.parse_args(argv)))
    cfg.epsilons = tuple(cfg.epsilons)
    out = output_dir(cfg.out, "paper", cfg.cell)
    write_json(out / "config.json", asdict(cfg))
    workers = cfg.workers or None
    scheduler = cfg.scheduler or None
    seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
    ceilings, text = seed_ceilings(
        seed_ceiling,
        {
            s: {"cell_name": cfg.cell, "seed": s, "datasets": cfg.datasets, "batch": cfg.batch}
            for s in seeds
        },
        cfg.cell,
        out,
        f"{cfg.datasets} x {cfg.batch} scoring contexts per seed",
        TRUE_ESR_REPEATS,
        workers,
        scheduler,
    )
    if cfg.ceiling_only:
        print(text)
        print(f"results in {out}")
        return 0
    tasks = [
        {
            "cell_name": cfg.cell,
            "seed": seed,
            "epsilon": eps,
            "datasets": cfg.datasets,
            "batch": cfg.batch,
        }
        for eps in cfg.epsilons
        for seed in seeds
    ]
    print(f"paper study on {cfg.cell}: {len(tasks)} runs")
    results = run_all(run_paper_protocol, tasks, workers=workers, scheduler=scheduler)
    for r in results:
        r["ceiling"] = ceilings[r["seed"]]
    write_json(out / "runs.json", [{k: v for k, v in r.items() if k not in "Xy"} for r in results])
    keys = ["esr", "esr_true"]
    summary: dict[str, Any] = {}
    for eps in cfg.epsilons:
        runs = [r for r in results if r["epsilon"] == eps]
        summary[str(eps)] = {k: summarise(runs, k) for k in keys}
    write_json(out / "summary.json", summary)
    for k in keys:
        plot_fig2(summary, k, out / f"fig2_{k}.png", cfg.cell)

    print(f"\nESR of the greedy policy ({cfg.seeds} seeds; mean over seeds; +/- std at the end)")
    head = (
        f"{'epsilon':>8} {'metric':>10} {'to 90% (95% CI)':>22} {'after last':>16}"
        f" {'ceiling':>8} {'to 90% of ceiling':>22} {'of ceiling':>10}"
    )
    print(head)
    for label, row in summary.items():
        for k in keys:
            r = row[k]
            lo, hi = r["throws_to_90_ci"]
            clo, chi = r["throws_to_90c_ci"]
            print(
                f"{label:>8} {k:>10} {r['throws_to_90']:>8.0f} ({lo:>5.0f}-{hi:<5.0f})"
                f"    {r['final_mean']:.3f} +/- {r['final_std']:.3f}"
                f" {r['ceiling']:>8.3f} {r['throws_to_90c']:>8.0f} ({clo:>5.0f}-{chi:<5.0f})"
                f" {r['of_ceiling']:>10.3f}"
            )

    if cfg.table1:
        data_eps = 0.1 if 0.1 in cfg.epsilons else cfg.epsilons[0]
        runs = [r for r in results if r["epsilon"] == data_eps]
        X = np.concatenate([np.asarray(r["X"]) for r in runs])
        y = np.concatenate([np.asarray(r["y"]) for r in runs])
        tasks1 = [
            {"X": X, "y": y, "hidden": h, "folds": cfg.folds, "seed": 0}
            for h, _, _ in PAPER_TABLE_I
        ]
        print(
            f"\nTable I: {cfg.folds}-fold ROC-AUC on the {len(y)} throws of the epsilon = "
            f"{data_eps} runs ({y.mean():.0%} successes)"
        )
        scores = run_all(cv_auc, tasks1, workers=workers, scheduler=cfg.scheduler or None)
        rows = []
        lines = [
            "| neurons | ours: mean | ours: std | paper: mean | paper: std |",
            "|---|---|---|---|---|",
        ]
        for (h, pm, ps), sc in zip(PAPER_TABLE_I, scores, strict=True):
            arch = ", ".join(map(str, h))
            m, sd = float(np.mean(sc)), float(np.std(sc, ddof=1))
            rows.append({"neurons": arch, "mean": m, "std": sd, "paper_mean": pm, "paper_std": ps})
            lines.append(f"| {arch} | {m:.3f} | {sd:.3f} | {pm} | {ps} |")
        write_json(out / "table1.json", rows)
        (out / "table1.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
    print(f"\nresults and figures in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

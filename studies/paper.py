"""The paper's study: Fig. 2 (ESR vs datasets for four epsilons) and Table I (MLP architectures).

Protocol (Marlier et al., Sec. II-C), repeated for each seed and each epsilon:

1. 50 random throws form the initial dataset; the network is trained on it.
2. 50 greedy throws at fresh contexts measure the ESR (they are not trained on).
3. 50 epsilon-greedy throws, chosen with the current network, are added to the data.
4. The network is retrained on all the data so far; repeat 2-4 ``datasets`` times.

Contexts come from a stream of their own (``seed``), identical for every epsilon, so every
variant sees the same objects. The ESR is also scored as the mean *true* success probability of
the 50 greedy actions (exact on the projectile simulator, 16 common-random-number repeats per
action on the rim world), which removes the sampling noise of 50 throws.

Table I: 5-fold cross-validated ROC-AUC of the paper's eight architectures on the throws
gathered by the epsilon = 0.1 runs.

Run ``bothrow study paper --help`` for the options. Example::

    bothrow study paper --seeds 10 --datasets 10 --out runs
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
    make_cell,
    output_dir,
    run_all,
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
        seeds: Number of repetitions (seeds 0..seeds-1).
        datasets: Number of datasets D_i after the initial random one.
        batch: Throws per dataset and per ESR measurement.
        epsilons: Exploration probabilities compared in Fig. 2.
        table1: Also compute Table I (cross-validated ROC-AUC of eight architectures).
        folds: Cross-validation folds for Table I.
        workers: Parallel worker processes (default: all cores).
        scheduler: Dask scheduler address; runs go to that cluster instead of local processes.
        out: Folder that receives one subfolder per study run.
    """

    cell: str = "projectile"
    seeds: int = 10
    datasets: int = 10
    batch: int = 50
    epsilons: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3)
    table1: bool = True
    folds: int = 5
    workers: int = 0
    scheduler: str = ""
    out: str = "runs"


#: Repeats per action when a simulator can only estimate its success probability.
TRUE_ESR_REPEATS = 16


def run_paper_protocol(
    cell_name: str, seed: int, epsilon: float, datasets: int, batch: int
) -> dict[str, Any]:
    """One repetition of the paper's protocol; returns ESRs and the gathered throws."""
    import torch

    from bothrow import Controller

    torch.set_num_threads(1)
    cell = make_cell(cell_name, seed=seed)
    ctrl = Controller.preset("paper", seed=seed, epsilon=epsilon, refit_every=0)
    ctx_rng = np.random.default_rng([seed, 1])

    def contexts(n: int) -> np.ndarray:
        return cell.space.context.sample(ctx_rng, n)[:, 0]

    def throw_batch(S: np.ndarray, A: np.ndarray, learn: bool) -> np.ndarray:
        outcomes = np.empty(len(S))
        for i, (s, a) in enumerate(zip(S, A, strict=True)):
            r = cell.throw(s, a)
            outcomes[i] = r.code
            if learn:
                ctrl.observe(s, a, r)
        return outcomes

    start = time.perf_counter()
    S0 = contexts(batch)
    throw_batch(S0, ctrl.act_many(S0), learn=True)
    ctrl.refit()
    esr, esr_true, n_train = [], [], []
    for _ in range(datasets):
        S = contexts(batch)
        A = ctrl.best_many(S)
        esr.append(float(np.mean(throw_batch(S, A, learn=False) == 1)))
        esr_true.append(true_esr(cell, S, A, seed=seed, repeats=TRUE_ESR_REPEATS))
        n_train.append(ctrl.n_observations)
        S = contexts(batch)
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


def first_reach(n_train: np.ndarray, curve: np.ndarray, level: float) -> float:
    """First number of training throws at which ``curve`` reaches ``level`` (nan if never)."""
    hit = np.flatnonzero(curve >= level)
    return float(n_train[hit[0]]) if hit.size else float("nan")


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

    return {
        "n_train": n_train,
        "mean": mean,
        "band": [list(lo), list(hi)],
        "throws_to_90": reach(curves),
        "throws_to_90_ci": bootstrap_ci(curves, reach),
        "final_mean": float(mean[-1]),
        "final_std": float(curves[:, -1].std(ddof=1)) if len(runs) > 1 else 0.0,
        "per_seed_throws_to_90": [first_reach(n_train, c, 0.9) for c in curves],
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
    tasks = [
        {
            "cell_name": cfg.cell,
            "seed": seed,
            "epsilon": eps,
            "datasets": cfg.datasets,
            "batch": cfg.batch,
        }
        for eps in cfg.epsilons
        for seed in range(cfg.seeds)
    ]
    print(f"paper study on {cfg.cell}: {len(tasks)} runs")
    results = run_all(run_paper_protocol, tasks, workers=workers, scheduler=cfg.scheduler or None)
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
    head = f"{'epsilon':>8} {'metric':>10} {'to 90% (95% CI)':>22} {'after last':>16}"
    print(head)
    for eps, s in summary.items():
        for k in keys:
            r = s[k]
            lo, hi = r["throws_to_90_ci"]
            print(
                f"{eps:>8} {k:>10} {r['throws_to_90']:>8.0f} ({lo:>5.0f}-{hi:<5.0f})"
                f"    {r['final_mean']:.3f} +/- {r['final_std']:.3f}"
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

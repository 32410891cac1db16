"""Drift: how the online loop notices that the cell changed, and how fast it learns it again.

For each seed, a controller learns a stationary projectile cell for ``before`` throws through
:func:`bothrow.loop.run` (the change test running, adaptations off, so every alarm there is a
false one). Its state (controller, cell, generators) is then copied into one continuation per
(scenario, variant), each ``after`` throws long, in which the cell changes at the first throw:

Scenarios (``sims.drift``): ``step-delay`` (+8 ms release delay), ``ramp-delay`` (+10 ms over
2,000 throws, of which ``after`` are seen), ``bucket`` (the bucket 3 cm further away), and
``stationary`` (no change: the false-alarm check).

Variants: ``none`` (the loop tests and logs, and changes nothing), ``restart`` (a new
controller from the preset at the change, told when it happened: the from-scratch baseline),
``window`` and ``transfer`` (the loop's adaptations after a detected change, see
:meth:`bothrow.controller.Controller.adapt`).

Measured in each continuation: the greedy policy's true ESR at ``eval_contexts`` fixed
contexts every ``eval_every`` throws (exact on the projectile cell, in the changed world); the
misses from the change until the ESR is back at 90% (of 1, and of the changed world's
ceiling), the misses and the success rate over the ``after`` throws, and the detections.
False alarms: alarms on the stationary throws (the ``before`` throws and the ``stationary``
continuation), and alarms on outcomes redrawn from the model's own predictions of those throws,
replayed to at least ``false_alarm_throws`` throws.

The stationary state of each seed (``state-seedN.pkl`` and ``.json``) and each continuation's
result (``run-SCENARIO-VARIANT-seedN.json``) are kept in the study's folder: the same command
run again in the same folder resumes where it stopped.

Example::

    bothrow study drift --seeds 1 --before 300 --after 500 --out runs
"""

from __future__ import annotations

import argparse
import json
import pickle
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from studies.common import (
    add_dataclass_arguments,
    output_dir,
    parse_preset,
    run_all,
    true_esr,
    write_json,
)

SCENARIOS = ("step-delay", "ramp-delay", "bucket", "stationary")
VARIANTS = ("none", "restart", "window", "transfer")


@dataclass
class DriftStudyConfig:
    """Configuration of the drift study.

    Args:
        scenarios: Scenarios run: step-delay, ramp-delay, bucket and/or stationary.
        variants: What happens at a change: none, restart, window and/or transfer.
        ramp_variants: The variants run on the ramp-delay scenario (a subset of variants).
        preset: Controller preset (NAME:KEY=VALUE,... passes options).
        seeds: Seeds first_seed..first_seed+seeds-1, each with its own stationary phase.
        first_seed: First seed.
        before: Throws on the stationary cell before the change.
        after: Throws after the change.
        refit_every: Refit after this many known outcomes (synchronous refits).
        eval_every: Score the greedy policy every this many throws after the change.
        eval_contexts: Fixed random contexts at which the greedy policy is scored.
        false_alarm_throws: Replay the stationary predictions to at least this many throws.
        workers: Parallel worker processes (default: all cores).
        out: Folder that receives the study's results.
        figures: Also copy the figures and the table to this folder.
        from_runs: Instead of running, summarise this study folder's runs.
    """

    scenarios: tuple[str, ...] = SCENARIOS
    variants: tuple[str, ...] = VARIANTS
    ramp_variants: tuple[str, ...] = VARIANTS
    preset: str = "gp"
    seeds: int = 1
    first_seed: int = 0
    before: int = 300
    after: int = 500
    refit_every: int = 10
    eval_every: int = 10
    eval_contexts: int = 50
    false_alarm_throws: int = 10_000
    workers: int = 0
    out: str = "runs"
    figures: str = ""
    from_runs: str = ""


def _loop(cell: Any, ctrl: Any, throws: int, adapt: str | None, progress: Any) -> Any:
    from bothrow.loop import run
    from bothrow.store import Store

    with Store(":memory:", space=ctrl.space) as store:
        stats = run(
            cell,
            ctrl,
            store,
            throws,
            background=False,
            table=False,
            adapt=adapt,
            progress=progress,
        )
        recs = store.throws(stats.run_id)
        detections = store.detections(stats.run_id)
    return stats, recs, detections


def stationary_phase(seed: int, preset: str, before: int, refit_every: int, path: str) -> dict:
    """Learn the stationary cell for ``before`` throws; pickle the state to ``path``.

    A state already at ``path`` is reused (a study resumed in the same folder): its figures
    come from ``path``'s ``.json`` beside it when that exists, else from the controller's own
    training set (outcomes only: the predictions are not stored in the state).
    """
    import torch

    state, figures = Path(path), Path(path).with_suffix(".json")
    if state.exists():
        if figures.exists():
            return dict(json.loads(figures.read_text()))
        ctrl, _ = pickle.loads(state.read_bytes())
        _, y = ctrl.training_data()
        # Its alarms were not kept either: None leaves its throws out of the false-alarm count.
        return {"seed": seed, "outcomes": [int(v) for v in y], "p": [], "detections": None}

    from bothrow import Controller
    from sims.projectile import ProjectileCell

    torch.set_num_threads(1)
    name, options = parse_preset(preset)
    ctrl = Controller.preset(name, seed=seed, refit_every=refit_every, **options)
    cell = ProjectileCell(seed=seed)
    start = time.perf_counter()
    _, recs, detections = _loop(cell, ctrl, before, "none", None)
    state.write_bytes(pickle.dumps((ctrl, cell)))
    out = {
        "seed": seed,
        "outcomes": [r.outcome for r in recs],
        "p": [r.p_success for r in recs],
        "detections": detections,
        "seconds": time.perf_counter() - start,
    }
    figures.write_text(json.dumps(out))
    return out


def continuation(
    seed: int,
    scenario: str,
    variant: str,
    preset: str,
    after: int,
    refit_every: int,
    eval_every: int,
    eval_contexts: int,
    state: str,
    save: str = "",
) -> dict[str, Any]:
    """One continuation of a seed's stationary state: the change, then ``after`` throws.

    With ``save`` the result is also written there (JSON), and a result already there is
    returned as it is: an interrupted study resumes where it stopped.
    """
    import torch

    if save and Path(save).exists():
        return dict(json.loads(Path(save).read_text()))

    from bothrow import Controller
    from sims.drift import Drift
    from studies.physics import ceiling

    torch.set_num_threads(1)
    ctrl, cell = pickle.loads(Path(state).read_bytes())
    if scenario != "stationary":
        cell.drift = Drift(scenario, cell.throws_made + 1)
        cell.advance(0)
    if variant == "restart":
        name, options = parse_preset(preset)
        ctrl = Controller.preset(name, seed=seed + 1000, refit_every=refit_every, **options)
    S_eval = cell.space.context.sample(np.random.default_rng([seed, 7]), eval_contexts)[:, 0]
    score_rng = np.random.default_rng([seed, 11])
    k_eval: list[int] = []
    esr: list[float] = []
    t0 = time.perf_counter()
    best = ceiling(cell, S_eval, seed, 1)
    t_ceiling = time.perf_counter() - t0

    def score(k: int) -> None:
        A = ctrl.best_many(S_eval, rng=score_rng)
        esr.append(true_esr(cell, S_eval, A, seed))
        k_eval.append(k)

    def progress(stats: Any, rec: Any) -> None:
        if stats.throws % eval_every == 0:
            score(stats.throws)

    score(0)
    adapt = {"none": "none", "restart": None}.get(variant, variant)
    change_at = cell.throws_made + 1
    start = time.perf_counter()
    _, recs, detections = _loop(cell, ctrl, after, adapt, progress)
    result = {
        "seed": seed,
        "scenario": scenario,
        "variant": variant,
        "change_at": change_at,
        "outcomes": [r.outcome for r in recs],
        "p": [r.p_success for r in recs],
        "k_eval": k_eval,
        "esr": esr,
        "ceiling": float(np.mean(best)),
        "detections": detections,
        "seconds": time.perf_counter() - start,
        "ceiling_seconds": t_ceiling,
    }
    if save:
        Path(save).write_text(json.dumps(result))
    return result


def misses_until(run: dict[str, Any], level: float) -> tuple[int, bool]:
    """Misses from the change until the greedy ESR first reaches ``level``, and whether it did.

    A run that never gets there counts all its misses (and says so).
    """
    misses = np.cumsum([0] + [int(o == 0) for o in run["outcomes"]])
    for k, e in zip(run["k_eval"], run["esr"], strict=True):
        if e >= level:
            return int(misses[k]), True
    return int(misses[-1]), False


def summarise(stationary: list[dict], runs: list[dict], cfg: DriftStudyConfig) -> dict:
    """The table's figures per (scenario, variant), and the false-alarm counts."""
    from bothrow.drift import false_alarm_rate

    rows = []
    for scenario in cfg.scenarios:
        for variant in cfg.variants:
            group = [r for r in runs if r["scenario"] == scenario and r["variant"] == variant]
            if not group:
                continue
            to90 = [misses_until(r, 0.9) for r in group]
            to90c = [misses_until(r, 0.9 * r["ceiling"]) for r in group]
            # A continuation's throw k (from 1) is the k-th throw of the changed cell.
            first = [r["detections"][0]["seq"] for r in group if r["detections"]]
            rows.append(
                {
                    "scenario": scenario,
                    "variant": variant,
                    "seeds": len(group),
                    "misses_to_90": float(np.mean([m for m, _ in to90])),
                    "reached_90": sum(ok for _, ok in to90),
                    "misses_to_90_ceiling": float(np.mean([m for m, _ in to90c])),
                    "reached_90_ceiling": sum(ok for _, ok in to90c),
                    "misses_after": float(np.mean([r["outcomes"].count(0) for r in group])),
                    "success_after": float(
                        np.mean([r["outcomes"].count(1) / len(r["outcomes"]) for r in group])
                    ),
                    "greedy_esr_after": float(np.mean([np.mean(r["esr"][1:]) for r in group])),
                    "esr_at_change": float(np.mean([r["esr"][0] for r in group])),
                    "ceiling": float(np.mean([r["ceiling"] for r in group])),
                    "detections": float(np.mean([len(r["detections"]) for r in group])),
                    "detection_delay": float(np.mean(first)) if first else float("nan"),
                    "seconds": float(np.mean([r["seconds"] for r in group])),
                }
            )
    # False alarms: the stationary throws themselves, then redrawn outcomes of their predictions.
    counted = [s for s in stationary if s["detections"] is not None]
    real_throws = sum(len(s["outcomes"]) for s in counted)
    real_alarms = sum(len(s["detections"]) for s in counted)
    p_streams = [[p for p in s["p"] if p is not None] for s in stationary]
    for r in runs:
        if r["scenario"] == "stationary" and r["variant"] == "none":
            real_throws += len(r["outcomes"])
            real_alarms += len(r["detections"])
            p_streams.append([p for p in r["p"] if p is not None])
    rng = np.random.default_rng(12345)
    replay_alarms = replay_throws = 0
    for stream in p_streams:
        if not stream:
            continue
        repeats = -(-cfg.false_alarm_throws // (len(stream) * len(p_streams)))
        a, n = false_alarm_rate(np.asarray(stream), rng, repeats=max(repeats, 1))
        replay_alarms += a
        replay_throws += n
    return {
        "rows": rows,
        "false_alarms": {
            "stationary_throws": real_throws,
            "stationary_alarms": real_alarms,
            "replayed_throws": replay_throws,
            "replayed_alarms": replay_alarms,
        },
    }


def table_markdown(summary: dict, after: int) -> str:
    """The docs' table (``after``: the throws after the change)."""
    lines = [
        "| scenario | variant | seeds | misses to ESR 90% | misses to 90% of ceiling | "
        f"misses in {after} | success in {after} | greedy ESR in {after} | ESR at change | "
        "ceiling | "
        "detections | first detection (throws after change) |",
        "|" + "---|" * 12,
    ]
    for r in summary["rows"]:
        reached = "" if r["reached_90"] == r["seeds"] else f" ({r['reached_90']} reached)"
        reached_c = (
            "" if r["reached_90_ceiling"] == r["seeds"] else f" ({r['reached_90_ceiling']} reached)"
        )
        delay = "-" if np.isnan(r["detection_delay"]) else f"{r['detection_delay']:.0f}"
        lines.append(
            f"| {r['scenario']} | {r['variant']} | {r['seeds']} | {r['misses_to_90']:.0f}{reached} "
            f"| {r['misses_to_90_ceiling']:.0f}{reached_c} | {r['misses_after']:.0f} | "
            f"{100 * r['success_after']:.1f}% | {100 * r['greedy_esr_after']:.1f}% | "
            f"{100 * r['esr_at_change']:.1f}% | {100 * r['ceiling']:.1f}% | "
            f"{r['detections']:.1f} | {delay} |"
        )
    fa = summary["false_alarms"]
    lines.append("")
    lines.append(
        f"False alarms: {fa['stationary_alarms']} in {fa['stationary_throws']} stationary "
        f"throws of the loop; {fa['replayed_alarms']} in {fa['replayed_throws']} throws redrawn "
        "from the model's own predictions."
    )
    return "\n".join(lines) + "\n"


def figures(runs: list[dict], cfg: DriftStudyConfig, out: Path) -> list[Path]:
    """ESR after the change, one panel per scenario, one line per variant (mean over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = [s for s in cfg.scenarios if any(r["scenario"] == s for r in runs)]
    fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 3.4), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, scenario in zip(axes, scenarios, strict=True):
        for variant in cfg.variants:
            group = [r for r in runs if r["scenario"] == scenario and r["variant"] == variant]
            if not group:
                continue
            k = np.asarray(group[0]["k_eval"])
            esr = np.mean([r["esr"] for r in group], axis=0)
            ax.plot(k, esr, label=variant)
        ax.axhline(0.9, color="grey", lw=0.8, ls="--")
        ax.set_title(scenario)
        ax.set_xlabel("throws after the change")
        ax.set_ylim(0.0, 1.02)
    axes[0].set_ylabel("greedy ESR (true)")
    axes[-1].legend(loc="lower right")
    fig.tight_layout()
    path = out / "drift-esr.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="bothrow study drift", description=__doc__)
    add_dataclass_arguments(parser, DriftStudyConfig)
    cfg = DriftStudyConfig(**vars(parser.parse_args(argv)))
    for s in cfg.scenarios:
        if s not in SCENARIOS:
            raise SystemExit(f"unknown scenario {s!r}: one of {', '.join(SCENARIOS)}")
    for v in cfg.variants:
        if v not in VARIANTS:
            raise SystemExit(f"unknown variant {v!r}: one of {', '.join(VARIANTS)}")
    parse_preset(cfg.preset)
    out = Path(cfg.from_runs) if cfg.from_runs else output_dir(cfg.out, "drift")
    workers = cfg.workers or None
    seeds = list(range(cfg.first_seed, cfg.first_seed + cfg.seeds))
    if cfg.from_runs:
        data = json.loads((out / "runs.json").read_text())
        stationary, runs = data["stationary"], data["runs"]
    else:
        write_json(out / "config.json", asdict(cfg))
        states = {s: str(out / f"state-seed{s}.pkl") for s in seeds}
        stationary = run_all(
            stationary_phase,
            [
                {
                    "seed": s,
                    "preset": cfg.preset,
                    "before": cfg.before,
                    "refit_every": cfg.refit_every,
                    "path": states[s],
                }
                for s in seeds
            ],
            workers=workers,
        )
        tasks = [
            {
                "seed": s,
                "scenario": scenario,
                "variant": variant,
                "preset": cfg.preset,
                "after": cfg.after,
                "refit_every": cfg.refit_every,
                "eval_every": cfg.eval_every,
                "eval_contexts": cfg.eval_contexts,
                "state": states[s],
                "save": str(out / f"run-{scenario}-{variant}-seed{s}.json"),
            }
            for s in seeds
            for scenario in cfg.scenarios
            for variant in cfg.variants
            if (scenario != "stationary" or variant == "none")
            and (scenario != "ramp-delay" or variant in cfg.ramp_variants)
        ]
        runs = run_all(continuation, tasks, workers=workers)
        write_json(out / "runs.json", {"stationary": stationary, "runs": runs})
    summary = summarise(stationary, runs, cfg)
    write_json(out / "summary.json", summary)
    table = table_markdown(summary, cfg.after)
    (out / "table.md").write_text(table)
    paths = figures(runs, cfg, out)
    print(table)
    if cfg.figures:
        dest = Path(cfg.figures)
        dest.mkdir(parents=True, exist_ok=True)
        for p in [*paths, out / "table.md", out / "command.txt"]:
            if p.exists():
                shutil.copy(p, dest / p.name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

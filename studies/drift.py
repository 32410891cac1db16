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
:meth:`bothrow.controller.Controller.adapt`), and ``window-known`` and ``transfer-known`` (the
same adaptations made at the change itself, as if the detector had no delay: they separate
what the detector's delay costs from what the adaptation itself does).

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

from bothrow.drift import DEFAULT_WARMUP, false_alarm_bound
from studies.common import (
    add_dataclass_arguments,
    command_line,
    output_dir,
    parse_preset,
    run_all,
    true_esr,
    write_json,
)

SCENARIOS = ("step-delay", "ramp-delay", "bucket", "stationary")
VARIANTS = ("none", "restart", "window", "transfer", "window-known", "transfer-known")
#: The variants run by default (the ``-known`` ones are diagnostics).
DEFAULT_VARIANTS = VARIANTS[:4]


@dataclass
class DriftStudyConfig:
    """Configuration of the drift study.

    Args:
        scenarios: Scenarios run: step-delay, ramp-delay, bucket and/or stationary.
        variants: What happens at a change: none, restart, window, transfer, window-known
            and/or transfer-known.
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
        from_runs: Instead of running, summarise the results of the seeds stored in this folder.
        detectors: Also compare change tests ODDS:THRESHOLD (e.g. 0.5:9; a bank: 0.25,0.05:9)
            on the runs' streams.
        test: The loop's own change test in the continuations, ODDS[,ODDS]:THRESHOLD (empty:
            bothrow's default, 0.25:9); a folder's results all come from one test.
    """

    scenarios: tuple[str, ...] = SCENARIOS
    variants: tuple[str, ...] = DEFAULT_VARIANTS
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
    detectors: tuple[str, ...] = ()
    test: str = ""


def parse_detector(text: str) -> tuple[float | tuple[float, ...], float]:
    """``ODDS:THRESHOLD`` (``0.25:9``), or a bank ``ODDS,ODDS:THRESHOLD`` (``0.25,0.05:9``).

    Returns the odds ratio (a tuple for a bank) and the threshold, or SystemExit naming the
    bad value.
    """
    odds, sep, h = str(text).partition(":")
    try:
        if not sep:
            raise ValueError(text)
        ratios = tuple(float(o) for o in odds.split(","))
        return (ratios[0] if len(ratios) == 1 else ratios), float(h)
    except ValueError:
        raise SystemExit(
            f"detector {text!r} is not ODDS:THRESHOLD or ODDS,ODDS:THRESHOLD (e.g. 0.25,0.05:9)"
        ) from None


def _loop(
    cell: Any, ctrl: Any, throws: int, adapt: str | None, progress: Any, test: str = ""
) -> Any:
    from bothrow.drift import BernoulliCusum
    from bothrow.loop import run
    from bothrow.store import Store

    detector = None
    if test:
        odds, h = parse_detector(test)
        detector = BernoulliCusum(odds, h)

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
            detector=detector,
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
    test: str = "",
) -> dict[str, Any]:
    """One continuation of a seed's stationary state: the change, then ``after`` throws.

    ``test`` is the loop's change test, ``ODDS[,ODDS]:THRESHOLD`` (empty: the default).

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
    elif variant.endswith("-known"):
        # The adaptation at the change itself: the next fit is on the changed cell's throws.
        ctrl.adapt(ctrl.n_observations, variant.removesuffix("-known"))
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
    adapt = {"none": "none", "restart": None}.get(variant, variant.removesuffix("-known"))
    change_at = cell.throws_made + 1
    start = time.perf_counter()
    _, recs, detections = _loop(cell, ctrl, after, adapt, progress, test)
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
    streams = stationary_streams(stationary, runs, DEFAULT_WARMUP)
    counted = [s for s in streams if s["detections"] is not None]
    replayed, replay_throws = replay_false_alarms(streams, cfg.false_alarm_throws)
    return {
        "rows": rows,
        "false_alarms": {
            "stationary_throws": sum(len(s["outcomes"]) for s in counted),
            "stationary_alarms": sum(len(s["detections"]) for s in counted),
            "stationary_bound": sum(false_alarm_bound(s["p"]) for s in counted),
            "replayed_throws": replay_throws,
            "replayed_alarms": replayed,
            "replayed_bound": sum(false_alarm_bound(s["p"]) for s in streams)
            * replay_throws
            / max(sum(len(s["p"]) for s in streams), 1),
        },
    }


def stationary_streams(stationary: list[dict], runs: list[dict], warmup: int) -> list[dict]:
    """The throws the loop tested on an unchanged cell: predictions, outcomes, alarms.

    Each seed's stationary phase after its first ``warmup`` throws (the loop does not test a
    model fitted on fewer), and the ``stationary`` continuations. ``detections`` is None for a
    phase whose alarms were not kept (an old study folder).
    """
    streams = [
        {"p": s["p"][warmup:], "outcomes": s["outcomes"][warmup:], "detections": s["detections"]}
        for s in stationary
    ]
    streams += [r for r in runs if r["scenario"] == "stationary" and r["variant"] == "none"]
    return [s for s in streams if s["p"]]


def replay_false_alarms(streams: list[dict], throws: int, **cusum: Any) -> tuple[int, int]:
    """Alarms on outcomes redrawn from the streams' predictions, to at least ``throws`` throws."""
    from bothrow.drift import false_alarm_rate

    rng = np.random.default_rng(12345)
    total = sum(len(s["p"]) for s in streams)
    alarms = count = 0
    for s in streams:
        p = np.asarray([np.nan if v is None else v for v in s["p"]], dtype=np.float64)
        p = p[np.isfinite(p)]
        if not p.size:
            continue
        a, n = false_alarm_rate(p, rng, repeats=max(-(-throws // total), 1), **cusum)
        alarms, count = alarms + a, count + n
    return alarms, count


def first_alarm(run: dict[str, Any], **cusum: Any) -> int | None:
    """The throw (from 1) at which a change test first alarms on a stored run (None: never).

    The test is a :class:`~bothrow.drift.BernoulliCusum` with ``cusum``'s options, fed the
    run's own predictions and outcomes. On a ``none`` continuation (which never adapts) this is
    exactly the first detection an adapting run would make with that test: every variant
    throws the same until it adapts.
    """
    from bothrow.drift import BernoulliCusum

    test = BernoulliCusum(**{**cusum, "warmup": 0})
    for k, (p, r) in enumerate(zip(run["p"], run["outcomes"], strict=True), start=1):
        if r in (0, 1) and test.update(k, p, r) is not None:
            return k
    return None


def detector_table(
    stationary: list[dict],
    runs: list[dict],
    settings: Sequence[tuple[float | tuple[float, ...], float]],
    throws: int,
    warmup: int,
) -> list[dict[str, Any]]:
    """Change tests compared on the study's own streams: false alarms against detection delay.

    For each ``(odds_ratio, threshold)`` (a tuple of odds ratios: a bank): the alarms on the
    stationary streams' actual outcomes (each seed's stationary phase after its first
    ``warmup`` throws, and the ``stationary`` continuations), the alarms on outcomes redrawn
    from those streams' predictions (:func:`bothrow.drift.false_alarm_rate`, to at least
    ``throws`` throws), and the first alarm on each changing scenario's ``none``
    continuations.
    """
    streams = stationary_streams(stationary, runs, warmup)
    changed = [r for r in runs if r["scenario"] != "stationary" and r["variant"] == "none"]
    rows = []
    for odds, h in settings:
        cusum = {"odds_ratio": odds, "threshold": h}
        actual = 0
        for s in streams:
            k, rest = 0, s
            # Every alarm on the stream (the test restarts after each).
            while (a := first_alarm(rest, **cusum)) is not None:
                actual += 1
                k += a
                rest = {"p": s["p"][k:], "outcomes": s["outcomes"][k:]}
        alarms, total = replay_false_alarms(streams, throws, **cusum)
        delays = {}
        for scenario in dict.fromkeys(r["scenario"] for r in changed):
            delays[scenario] = [
                first_alarm(r, **cusum) for r in changed if r["scenario"] == scenario
            ]
        rows.append(
            {
                "odds_ratio": odds,
                "threshold": h,
                "stationary_throws": sum(len(s["outcomes"]) for s in streams),
                "stationary_alarms": actual,
                "replayed_throws": total,
                "replayed_alarms": alarms,
                "bound_per_10000": 1e4
                * sum(false_alarm_bound(s["p"], odds, h) for s in streams)
                / max(sum(len(s["p"]) for s in streams), 1),
                "first_alarm": delays,
            }
        )
    return rows


def detector_markdown(rows: list[dict[str, Any]]) -> str:
    """:func:`detector_table` as a markdown table."""
    scenarios = list(dict.fromkeys(s for r in rows for s in r["first_alarm"]))
    lines = [
        "| odds ratio | threshold | alarms on stationary throws | alarms on replayed throws | "
        "bound per 10,000 | "
        + " | ".join(f"first alarm, {s} (per seed)" for s in scenarios)
        + " |",
        "|" + "---|" * (5 + len(scenarios)),
    ]
    for r in rows:
        cells = [
            ", ".join("-" if d is None else str(d) for d in r["first_alarm"].get(s, []))
            for s in scenarios
        ]
        odds = r["odds_ratio"]
        odds = ", ".join(f"{o:g}" for o in odds) if isinstance(odds, (list, tuple)) else f"{odds:g}"
        lines.append(
            f"| {odds} | {r['threshold']:g} | "
            f"{r['stationary_alarms']} in {r['stationary_throws']} | "
            f"{r['replayed_alarms']} in {r['replayed_throws']} | {r['bound_per_10000']:.2f} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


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
        f"False alarms: {fa['stationary_alarms']} in {fa['stationary_throws']} tested "
        f"stationary throws of the loop (bound {fa['stationary_bound']:.3f}); "
        f"{fa['replayed_alarms']} in {fa['replayed_throws']} throws redrawn from the model's "
        f"own predictions (bound {fa['replayed_bound']:.3f}). The bound is the test's stated "
        "false-alarm rate, bothrow.drift.false_alarm_bound: the expected alarms at most."
    )
    targets = target_ratios(summary)
    if targets:
        lines.append("")
        lines.append(
            f"| scenario | variant | misses to ESR 90% / restart's (target <= 0.5) | "
            f"misses in {after} / no adaptation's (target <= 0.25) | "
            f"the unchanged cell's misses in {after} / no adaptation's (the floor) |"
        )
        lines.append("|---|---|---|---|---|")
        for t in targets:
            floor = "-" if t["floor_vs_none"] is None else f"{t['floor_vs_none']:.2f}"
            lines.append(
                f"| {t['scenario']} | {t['variant']} | {t['to_90_vs_restart']:.2f} | "
                f"{t['after_vs_none']:.2f} | {floor} |"
            )
    return "\n".join(lines) + "\n"


def target_ratios(summary: dict) -> list[dict[str, Any]]:
    """Each adaptation's misses against the baselines of its scenario (the issue's targets).

    ``to_90_vs_restart``: misses until the greedy ESR is back at 90%, over restarting from
    scratch's; ``after_vs_none``: misses over the throws after the change, over not adapting's.
    ``floor_vs_none`` (None without a ``stationary`` row): the unchanged cell's misses over the
    same number of throws, over not adapting's: the ratio an adaptation would reach if the
    change cost it nothing, so ``after_vs_none`` cannot be read below it.
    """
    by = {(r["scenario"], r["variant"]): r for r in summary["rows"]}
    stationary = by.get(("stationary", "none"))
    out = []
    for (scenario, variant), r in by.items():
        restart, none = by.get((scenario, "restart")), by.get((scenario, "none"))
        if variant in ("none", "restart") or restart is None or none is None:
            continue
        floor = None
        if stationary is not None and scenario != "stationary":
            floor = stationary["misses_after"] / max(none["misses_after"], 1e-9)
        out.append(
            {
                "scenario": scenario,
                "variant": variant,
                "to_90_vs_restart": r["misses_to_90"] / max(restart["misses_to_90"], 1e-9),
                "after_vs_none": r["misses_after"] / max(none["misses_after"], 1e-9),
                "floor_vs_none": floor,
            }
        )
    return out


def figures(runs: list[dict], cfg: DriftStudyConfig, out: Path) -> list[Path]:
    """ESR after the change, one panel per scenario, one line per variant (mean over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = [s for s in cfg.scenarios if any(r["scenario"] == s for r in runs)]
    fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 3.4), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, scenario in zip(axes, scenarios, strict=True):
        # One colour per variant across the panels, and each panel's own legend (a panel may
        # hold fewer variants: the stationary check runs without adapting).
        for i, variant in enumerate(cfg.variants):
            group = [r for r in runs if r["scenario"] == scenario and r["variant"] == variant]
            if not group:
                continue
            k = np.asarray(group[0]["k_eval"])
            esr = np.mean([r["esr"] for r in group], axis=0)
            ax.plot(k, esr, label=variant, color=f"C{i % 10}")
        ax.axhline(0.9, color="grey", lw=0.8, ls="--")
        ax.set_title(scenario)
        ax.set_xlabel("throws after the change")
        ax.set_ylim(0.0, 1.02)
        ax.legend(loc="lower right")
    axes[0].set_ylabel("greedy ESR (true)")
    fig.tight_layout()
    path = out / "drift-esr.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def stored_results(folder: Path, seeds: Sequence[int]) -> tuple[list[dict], list[dict]]:
    """The results of ``seeds`` stored in a study folder: stationary phases and continuations.

    Whichever commands made them (a study resumed with other seeds or variants adds to the
    same folder), in the order a single run makes them (seed, then scenario, then variant).

    Raises:
        SystemExit: When the folder holds no stationary phase of these seeds.
    """
    stationary = [json.loads(p.read_text()) for p in folder.glob("state-seed*.json")]
    stationary = [s for s in stationary if s["seed"] in seeds]
    if not stationary:
        raise SystemExit(f"{folder} holds no results of seeds {list(seeds)} (state-seedN.json)")
    runs = [json.loads(p.read_text()) for p in folder.glob("run-*.json")]
    runs = [r for r in runs if r["seed"] in seeds]
    stationary.sort(key=lambda s: s["seed"])
    runs.sort(
        key=lambda r: (r["seed"], SCENARIOS.index(r["scenario"]), VARIANTS.index(r["variant"]))
    )
    return stationary, runs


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
    if cfg.test:
        parse_detector(cfg.test)
    settings = [parse_detector(d) for d in cfg.detectors]
    out = Path(cfg.from_runs) if cfg.from_runs else output_dir(cfg.out, "drift")
    workers = cfg.workers or None
    seeds = list(range(cfg.first_seed, cfg.first_seed + cfg.seeds))
    if cfg.from_runs:
        stationary, runs = stored_results(out, seeds)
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
                "test": cfg.test,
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
    summary["targets"] = target_ratios(summary)
    write_json(out / "summary.json", summary)
    table = table_markdown(summary, cfg.after)
    (out / "table.md").write_text(table)
    paths = figures(runs, cfg, out)
    print(table)
    if settings:
        rows = detector_table(stationary, runs, settings, cfg.false_alarm_throws, DEFAULT_WARMUP)
        write_json(out / "detectors.json", rows)
        detectors = detector_markdown(rows)
        (out / "detectors.md").write_text(detectors)
        print(detectors)
    if cfg.figures:
        dest = Path(cfg.figures)
        dest.mkdir(parents=True, exist_ok=True)
        for p in paths:
            shutil.copy(p, dest / p.name)
        # The tables as text beside the figures (a .md there would be a page of the docs).
        shutil.copy(out / "table.md", dest / "drift-table.txt")
        if settings:
            shutil.copy(out / "detectors.md", dest / "drift-detectors.txt")
        # The command that made these figures (a summary of stored runs names its folder).
        (dest / "command.txt").write_text(command_line() + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark of the bucket detector: accuracy on rendered frames, and cost per frame.

Each trial renders a bucket holding 0-8 stones already at rest, takes ``frames`` reference
frames, then (in half the trials) drops one new stone and takes ``frames`` frames again, with
fresh sensor noise in every frame, random defocus, a random illumination level and a lighting
drift (gain change and a left-right gradient) between the two sets. The detector is calibrated
once, on static frames at the worst noise level, and then decides every trial. Printed: the
false-positive and false-negative rates (with 95% Wilson upper bounds) and the detector's cost
per 640x480 frame on one OpenCV thread.

The miss zones are measured the same way on the wider view that shows the floor beside the
bucket (``render_bucket(..., apron=...)``): each zone trial starts from a scene with stones in
the bucket and in both zones, and adds nothing, one stone in the bucket, one short (in front
of it) or one long (beyond it), a quarter of the trials each, under the same noise, blur and
lighting draws. A detector calibrated with the two zones decides each; printed: how often a
short or long stone was not reported with its side, how often a side was reported where there
was none, and the bucket's own false positives and negatives in this view.

Run: ``python -m studies.bench_detector --trials 2000 --zone-trials 2000``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bothrow.cell.camera import BucketDetector, DetectorConfig, calibrate
from sims.bucket_view import floor_rect, make_stone, render_bucket, zone_rects
from studies.common import add_dataclass_arguments, output_dir, write_json


@dataclass
class Config:
    """Benchmark settings.

    Args:
        trials: Decisions to make; half of them with a new stone.
        seed: Seed of every random draw.
        frames: Frames in each of the reference and after sets.
        max_old: Most stones already in the bucket.
        noise_min: Least sensor noise, grey levels.
        noise_max: Most sensor noise, grey levels.
        blur_max: Most defocus, px (Gaussian sigma).
        lighting_min: Dimmest illumination gain.
        lighting_max: Brightest illumination gain.
        drift_max: Largest relative gain change between reference and after frames.
        gradient_max: Largest left-right gain gradient appearing after the reference.
        zone_trials: Decisions on the view with the miss zones (0: none); a quarter each
            with nothing new, a stone in the bucket, one short and one long.
        apron: Floor shown in front of and beyond the bucket in the zone trials, m.
        max_old_missed: Most stones already lying in each zone.
        timing_repeats: Decisions timed for the cost figures.
        threads: OpenCV threads while timing (1: one core, as on the cell's small board).
        out: Folder for results.
    """

    trials: int = 2000
    seed: int = 0
    frames: int = 3
    max_old: int = 8
    noise_min: float = 1.0
    noise_max: float = 8.0
    blur_max: float = 2.0
    lighting_min: float = 0.6
    lighting_max: float = 1.4
    drift_max: float = 0.10
    gradient_max: float = 0.05
    zone_trials: int = 0
    apron: float = 0.08
    max_old_missed: int = 3
    timing_repeats: int = 300
    threads: int = 1
    out: str = "results"


def wilson_upper(k: int, n: int, z: float = 1.96) -> float:
    """Upper end of the 95% Wilson score interval of a rate ``k / n``."""
    if n == 0:
        return 1.0
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return min(1.0, (centre + half) / (1 + z * z / n))


#: Where new and old stones are drawn: inside the bucket, and where misses land on either side.
IN, SHORT, LONG = (0.27, 0.38), (0.10, 0.22), (0.43, 0.56)
KINDS = ("nothing", "in", "short", "long")


def _camera(rng: np.random.Generator, cfg: Config) -> dict:
    """One trial's draw of the camera effects (same order of draws in every trial kind)."""
    return {
        "noise": float(rng.uniform(cfg.noise_min, cfg.noise_max)),
        "blur": float(rng.uniform(0.0, cfg.blur_max)),
        "light": float(rng.uniform(cfg.lighting_min, cfg.lighting_max)),
        "drift": float(rng.uniform(-cfg.drift_max, cfg.drift_max)),
        "gradient": float(rng.uniform(-cfg.gradient_max, cfg.gradient_max)),
        "floor": int(rng.integers(0, 4)),
    }


def zone_trial(rng: np.random.Generator, cfg: Config, kind: str) -> tuple[list, list, dict]:
    """Render one zone trial's reference and after frames; ``kind`` is one of :data:`KINDS`."""
    old = [make_stone(x, rng) for x in rng.uniform(*IN, int(rng.integers(0, cfg.max_old + 1)))]
    missed = [
        make_stone(x, rng, side=side)
        for side, span in ((-1, SHORT), (1, LONG))
        for x in rng.uniform(*span, int(rng.integers(0, cfg.max_old_missed + 1)))
    ]
    cam = _camera(rng, cfg)
    common = {"noise_std": cam["noise"], "blur": cam["blur"], "floor_seed": cam["floor"]}
    common.update(apron=cfg.apron)
    before = [
        render_bucket(old, missed=missed, rng=rng, lighting=cam["light"], **common)
        for _ in range(cfg.frames)
    ]
    now, now_missed = list(old), list(missed)
    if kind == "in":
        now.append(make_stone(float(rng.uniform(*IN)), rng))
    elif kind in ("short", "long"):
        side = -1 if kind == "short" else 1
        now_missed.append(
            make_stone(float(rng.uniform(*(SHORT if side < 0 else LONG))), rng, side=side)
        )
    light = cam["light"] * (1 + cam["drift"])
    after = [
        render_bucket(
            now,
            missed=now_missed,
            rng=rng,
            lighting=light,
            lighting_gradient=cam["gradient"],
            **common,
        )
        for _ in range(cfg.frames)
    ]
    info = {"kind": kind, "old": len(old), "old_missed": len(missed), **cam}
    return before, after, info


def run_zones(cfg: Config, out: Path) -> dict:
    """Calibrate a detector with both zones and count its errors over ``zone_trials``."""
    rng = np.random.default_rng([cfg.seed, 0x20E])
    roi = floor_rect(apron=cfg.apron)
    short, long = zone_rects(apron=cfg.apron)
    static = [
        render_bucket(
            [make_stone(0.3)],
            missed=[make_stone(0.18, side=-1)],
            rng=rng,
            noise_std=cfg.noise_max,
            blur=0.0,
            apron=cfg.apron,
        )
        for _ in range(4 * cfg.frames)
    ]
    base = DetectorConfig(reference_frames=cfg.frames, after_frames=cfg.frames)
    det_cfg = calibrate(static, roi, base=base, short_zone=short, long_zone=long)
    det = BucketDetector(det_cfg)
    counts = {k: 0 for k in KINDS}
    errors = {"bucket_fp": 0, "bucket_fn": 0, "short_missed": 0, "long_missed": 0}
    errors.update(side_false=0, side_wrong=0)
    misses: list[dict] = []
    saved: set[str] = set()
    t0 = time.perf_counter()
    for i in range(cfg.zone_trials):
        kind = KINDS[i % 4]
        before, after, info = zone_trial(rng, cfg, kind)
        evidence = None if kind in saved else out / f"evidence-zones-{kind}.png"
        saved.add(kind)
        d = det.decide(before, after, evidence)
        counts[kind] += 1
        bad = []
        if kind == "in" and not d.present:
            bad.append("bucket_fn")
        if kind != "in" and d.present:
            bad.append("bucket_fp")
        truth = {"short": -1, "long": 1}.get(kind, 0)
        if truth and d.side != truth:
            bad.append(f"{kind}_missed")
            if d.side == -truth:
                bad.append("side_wrong")
        if not truth and d.side:
            bad.append("side_false")
        for b in bad:
            errors[b] += 1
        if bad:
            misses.append({"trial": i, "errors": bad, "zone_areas": d.zone_areas, **info})
            det.decide(before, after, out / f"miss-zones-{i:05d}.png")
    elapsed = time.perf_counter() - t0
    sided = counts["nothing"] + counts["in"]
    rates = {
        "short_missed": (errors["short_missed"], counts["short"]),
        "long_missed": (errors["long_missed"], counts["long"]),
        "side_false": (errors["side_false"], sided),
        "side_wrong": (errors["side_wrong"], counts["short"] + counts["long"]),
        "bucket_fp": (errors["bucket_fp"], cfg.zone_trials - counts["in"]),
        "bucket_fn": (errors["bucket_fn"], counts["in"]),
    }
    # Cost of one zoned decision (bucket and both zones) on the timing threads.
    cv2.setNumThreads(cfg.threads)
    before, after, _ = zone_trial(np.random.default_rng(cfg.seed + 2), cfg, "short")
    cpu = []
    for _ in range(cfg.timing_repeats):
        c = time.thread_time()
        det.decide(before, after)
        cpu.append(time.thread_time() - c)
    return {
        "detector": asdict(det_cfg),
        "trials": cfg.zone_trials,
        "counts": counts,
        "errors": errors,
        "rates": {
            k: {"errors": e, "of": n, "rate": e / max(n, 1), "upper95": wilson_upper(e, n)}
            for k, (e, n) in rates.items()
        },
        "decision_ms_median": 1e3 * float(np.median(cpu)),
        "misses": misses,
        "wall_seconds": elapsed,
    }


def print_zones(z: dict) -> None:
    """Print the zone trials' figures."""
    print(
        f"zones: {z['trials']} decisions on the view with the floor beside the bucket "
        f"({z['wall_seconds']:.0f} s); threshold {z['detector']['threshold']:.1f}"
    )
    labels = {
        "short_missed": "short stone not reported short",
        "long_missed": "long stone not reported long",
        "side_false": "side reported with no miss (nothing new, or in the bucket)",
        "side_wrong": "the opposite side reported",
        "bucket_fp": "bucket false positives in this view",
        "bucket_fn": "bucket false negatives in this view",
    }
    for key, label in labels.items():
        r = z["rates"][key]
        print(
            f"  {label}: {r['errors']}/{r['of']} = {100 * r['rate']:.2f}% "
            f"(95% upper {100 * r['upper95']:.2f}%)"
        )
    print(f"  decision with both zones, CPU median {z['decision_ms_median']:.2f} ms")


def trial(rng: np.random.Generator, cfg: Config, positive: bool) -> tuple[list, list, dict]:
    """Render one trial's reference and after frames."""
    lo, hi = 0.27, 0.38
    old = [make_stone(x, rng) for x in rng.uniform(lo, hi, int(rng.integers(0, cfg.max_old + 1)))]
    noise = float(rng.uniform(cfg.noise_min, cfg.noise_max))
    blur = float(rng.uniform(0.0, cfg.blur_max))
    light = float(rng.uniform(cfg.lighting_min, cfg.lighting_max))
    drift = float(rng.uniform(-cfg.drift_max, cfg.drift_max))
    gradient = float(rng.uniform(-cfg.gradient_max, cfg.gradient_max))
    floor = int(rng.integers(0, 4))
    common: dict[str, Any] = {"noise_std": noise, "blur": blur, "floor_seed": floor}
    before = [render_bucket(old, rng=rng, lighting=light, **common) for _ in range(cfg.frames)]
    now = old + [make_stone(float(rng.uniform(lo, hi)), rng)] if positive else old
    after = [
        render_bucket(
            now, rng=rng, lighting=light * (1 + drift), lighting_gradient=gradient, **common
        )
        for _ in range(cfg.frames)
    ]
    info = {"old": len(old), "noise": noise, "blur": blur, "light": light, "drift": drift}
    return before, after, info


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_detector", description=__doc__.split("\n")[0])
    add_dataclass_arguments(parser, Config)
    args = parser.parse_args(argv)
    cfg = Config(**{k: getattr(args, k) for k in Config.__dataclass_fields__})
    out = output_dir(cfg.out, "bench_detector")
    rng = np.random.default_rng(cfg.seed)
    roi = floor_rect()

    static = [
        render_bucket([make_stone(0.3)], rng=rng, noise_std=cfg.noise_max, blur=0.0)
        for _ in range(4 * cfg.frames)
    ]
    base = DetectorConfig(reference_frames=cfg.frames, after_frames=cfg.frames)
    det_cfg = calibrate(static, roi, base=base)
    det = BucketDetector(det_cfg)
    print(f"calibrated: threshold {det_cfg.threshold:.1f}, noise level {det_cfg.noise_level:.2f}")

    fp = fn = 0
    misses: list[dict] = []
    areas: dict[bool, list[float]] = {True: [], False: []}
    t0 = time.perf_counter()
    saved = {True: False, False: False}
    for i in range(cfg.trials):
        positive = i % 2 == 0
        before, after, info = trial(rng, cfg, positive)
        evidence = None
        if not saved[positive]:
            evidence = out / f"evidence-{'in' if positive else 'out'}.png"
            saved[positive] = True
        d = det.decide(before, after, evidence)
        areas[positive].append(d.area)
        if d.present != positive:
            fp += not positive
            fn += positive
            misses.append({"trial": i, "positive": positive, "area": d.area, **info})
            det.decide(before, after, out / f"miss-{i:05d}.png")
    elapsed = time.perf_counter() - t0
    n_pos, n_neg = (cfg.trials + 1) // 2, cfg.trials // 2

    # Cost: one decision over the reference and after sets, on `threads` OpenCV threads.
    cv2.setNumThreads(cfg.threads)
    before, after, _ = trial(np.random.default_rng(cfg.seed + 1), cfg, True)
    times = {}
    full = BucketDetector(replace(det_cfg, roi=None))  # the whole 640x480 frame, no ROI
    runs = (
        ("decision", det, before, after),
        ("pair", det, before[:1], after[:1]),
        ("full_decision", full, before, after),
        ("full_pair", full, before[:1], after[:1]),
    )
    for label, detector, b, a in runs:
        for _ in range(10):
            detector.decide(b, a)
        wall, cpu = [], []
        for _ in range(cfg.timing_repeats):
            t, c = time.perf_counter(), time.thread_time()
            detector.decide(b, a)
            cpu.append(time.thread_time() - c)
            wall.append(time.perf_counter() - t)
        # Thread CPU time is the cost on one core whatever else runs on the machine; wall time
        # also counts waiting for a core.
        times[label], times[label + "_wall"] = np.asarray(cpu), np.asarray(wall)
    # For comparison: decoding one JPEG frame of the camera stream (done by VideoCapture).
    jpeg = cv2.imencode(".jpg", after[0], [cv2.IMWRITE_JPEG_QUALITY, 92])[1]
    decode = []
    for _ in range(cfg.timing_repeats):
        c = time.thread_time()
        cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        decode.append(time.thread_time() - c)
    per_frame = times["decision"] / (2 * cfg.frames)
    rendered = 2 * cfg.frames * cfg.trials

    result: dict[str, Any] = {
        "config": asdict(cfg),
        "detector": asdict(det_cfg),
        "frames_rendered": rendered,
        "positives": n_pos,
        "negatives": n_neg,
        "false_positives": fp,
        "false_negatives": fn,
        "fp_rate": fp / max(n_neg, 1),
        "fn_rate": fn / max(n_pos, 1),
        "fp_rate_upper95": wilson_upper(fp, n_neg),
        "fn_rate_upper95": wilson_upper(fn, n_pos),
        "smallest_positive_area": float(min(areas[True])),
        "largest_negative_area": float(max(areas[False])),
        "timing_clock": "thread CPU time (wall-clock medians in *_wall_ms_median)",
        "decision_wall_ms_median": 1e3 * float(np.median(times["decision_wall"])),
        "pair_wall_ms_median": 1e3 * float(np.median(times["pair_wall"])),
        "decision_ms_median": 1e3 * float(np.median(times["decision"])),
        "decision_ms_p99": 1e3 * float(np.percentile(times["decision"], 99)),
        "per_frame_ms_median": 1e3 * float(np.median(per_frame)),
        "pair_ms_median": 1e3 * float(np.median(times["pair"])),
        "pair_ms_p99": 1e3 * float(np.percentile(times["pair"], 99)),
        "full_frame_decision_ms_median": 1e3 * float(np.median(times["full_decision"])),
        "full_frame_per_frame_ms_median": 1e3
        * float(np.median(times["full_decision"] / (2 * cfg.frames))),
        "full_frame_pair_ms_median": 1e3 * float(np.median(times["full_pair"])),
        "full_frame_pair_ms_p99": 1e3 * float(np.percentile(times["full_pair"], 99)),
        "jpeg_decode_ms_median": 1e3 * float(np.median(decode)),
        "opencv_threads": cfg.threads,
        "misses": misses,
        "wall_seconds": elapsed,
    }
    zones = run_zones(cfg, Path(out)) if cfg.zone_trials else None
    if zones is not None:
        result["zones"] = zones
    write_json(out / "results.json", result)
    print(f"{cfg.trials} decisions over {rendered} rendered 640x480 frames ({elapsed:.0f} s)")
    print(
        f"false positives {fp}/{n_neg} = {100 * result['fp_rate']:.2f}% "
        f"(95% upper {100 * result['fp_rate_upper95']:.2f}%)"
    )
    print(
        f"false negatives {fn}/{n_pos} = {100 * result['fn_rate']:.2f}% "
        f"(95% upper {100 * result['fn_rate_upper95']:.2f}%)"
    )
    print(
        f"smallest blob of a new stone {result['smallest_positive_area']:.0f} px^2, largest "
        f"blob without one {result['largest_negative_area']:.0f} px^2 "
        f"(min_area {det_cfg.min_area:.0f})"
    )
    print(
        f"CPU cost on {cfg.threads} OpenCV thread(s): decision over {2 * cfg.frames} frames "
        f"median {result['decision_ms_median']:.2f} ms (p99 {result['decision_ms_p99']:.2f}), "
        f"{result['per_frame_ms_median']:.2f} ms per frame; one frame pair median "
        f"{result['pair_ms_median']:.2f} ms (p99 {result['pair_ms_p99']:.2f})"
    )
    print(
        f"same on the whole 640x480 frame (no ROI): decision "
        f"{result['full_frame_decision_ms_median']:.2f} ms, "
        f"{result['full_frame_per_frame_ms_median']:.2f} ms per frame; one pair "
        f"{result['full_frame_pair_ms_median']:.2f} ms (p99 {result['full_frame_pair_ms_p99']:.2f})"
    )
    print(
        f"for comparison, decoding one 640x480 JPEG frame: {result['jpeg_decode_ms_median']:.2f} ms"
    )
    print(
        f"wall clock (machine load included): decision median "
        f"{result['decision_wall_ms_median']:.2f} ms, pair {result['pair_wall_ms_median']:.2f} ms"
    )
    if zones is not None:
        print_zones(zones)
    print(f"results in {Path(out) / 'results.json'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

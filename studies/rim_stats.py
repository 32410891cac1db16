"""Rim-world statistics: outcomes of uniformly random in-bound throws, and the docs' pictures.

Every throw ``i`` has its own generator, ``default_rng([seed, i])``, that draws its context, its
action (both uniform over the paper's boxes) and its stone, delay and release disturbance, so any
throw can be replayed alone. The study counts the outcomes by reason, the share of throws that
touch the rim and how those end, the share the gripper's palm touches, and how often the rim
world and the projectile model (same context, action and delay) agree.

With ``--figures DIR`` it also replays one throw of each kind (direct, rim-in, rim-out) with
recording on and writes strobe pictures (PNG) and a GIF of the rim bounce-in there.

Example::

    bothrow study rim-stats --throws 10000 --figures docs/figures/rim
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from studies.common import add_dataclass_arguments, output_dir, run_all, write_json


@dataclass
class RimStatsConfig:
    """Configuration of the rim statistics.

    Args:
        throws: Number of random throws.
        seed: Seed of the throws' generators.
        chunks: Number of tasks the throws are split into.
        workers: Parallel worker processes (default: all cores).
        scheduler: Dask scheduler address; runs go to that cluster instead of local processes.
        out: Folder that receives the study's subfolder.
        figures: Folder for the pictures of a direct hit, a rim bounce-in and out (empty: none).
    """

    throws: int = 10000
    seed: int = 0
    chunks: int = 20
    workers: int = 0
    scheduler: str = ""
    out: str = "runs"
    figures: str = ""


def sample_throw(cell: Any, seed: int, i: int) -> tuple[float, np.ndarray, Any]:
    """Context, action and draw of throw ``i`` (its own generator: replayable alone)."""
    rng = np.random.default_rng([seed, i])
    s = float(cell.space.context.sample(rng)[0])
    a = cell.space.action.sample(rng)
    return s, a, cell.draw(rng)


def run_chunk(seed: int, start: int, stop: int) -> list[dict[str, Any]]:
    """Throw ``start..stop-1`` in the rim world; one record per throw."""
    from sims.projectile import ProjectileCell, ProjectileConfig
    from sims.rim import RimCell

    cell = RimCell(seed=seed)
    proj = ProjectileCell(config=ProjectileConfig(move=cell.config.move))
    rows = []
    for i in range(start, stop):
        s, a, draw = sample_throw(cell, seed, i)
        r, _ = cell.run(s, a, draw)
        x = float(proj.landing(np.array(s), a, draw.delay))
        rows.append(
            {
                "i": i,
                "code": r.code,
                "reason": r.reason,
                "rim_contacts": r.details["rim_contacts"],
                "palm_contacts": r.details["palm_contacts"],
                "projectile": bool(proj._margin(np.array(x)) > 0.0),
                "sim_time": r.details["sim_time"],
            }
        )
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates with binomial standard errors."""
    n = len(rows)

    def rate(k: int, m: int) -> dict[str, float]:
        p = k / m if m else float("nan")
        return {"count": k, "of": m, "rate": p, "se": float(np.sqrt(p * (1 - p) / m)) if m else 0}

    success = sum(r["code"] for r in rows)
    rim = [r for r in rows if r["rim_contacts"] > 0]
    rim_in = sum(r["code"] for r in rim)
    agree = sum(int(bool(r["code"]) == r["projectile"]) for r in rows)
    return {
        "throws": n,
        "success": rate(success, n),
        "projectile_success": rate(sum(r["projectile"] for r in rows), n),
        "agree_with_projectile": rate(agree, n),
        "rim_contact": rate(len(rim), n),
        "rim_contact_in": rate(rim_in, len(rim)),
        "rim_contact_out": rate(len(rim) - rim_in, len(rim)),
        "palm_contact": rate(sum(r["palm_contacts"] > 0 for r in rows), n),
        "reasons": dict(Counter(r["reason"] for r in rows).most_common()),
        "mean_sim_time_s": float(np.mean([r["sim_time"] for r in rows])),
    }


def make_figures(rows: list[dict[str, Any]], seed: int, folder: Path) -> dict[str, int]:
    """Replay one throw per kind with recording on; write strobes and a GIF into ``folder``."""
    from sims import render
    from sims.rim import RimCell

    folder.mkdir(parents=True, exist_ok=True)
    cell = RimCell(seed=seed)
    picked: dict[str, int] = {}
    for kind in ("direct", "rim-in", "rim-out"):
        for row in rows:
            if row["reason"] != kind:
                continue
            s, a, draw = sample_throw(cell, seed, row["i"])
            r, trace = cell.run(s, a, draw, follow=True, record=True)
            # a clear example: one rim contact for the rim kinds, in the frame
            if kind != "direct" and r.details["rim_contacts"] != 1:
                continue
            if trace is None or not -0.2 < trace.stone[-1, 0] < 0.58:
                continue
            picked[kind] = row["i"]
            caption = (
                f"{kind}: s = {s:+.3f} m, t = {1e3 * a[0]:.0f} ms, y = {1e2 * a[1]:.1f} cm, "
                f"z = {1e2 * a[2]:.1f} cm, delay = {1e3 * draw.delay:.1f} ms"
            )
            view = render.SideView(x_max=0.6)
            img = render.render_strobe(trace, cell.config, every=0.015, view=view, caption=caption)
            import cv2

            cv2.imwrite(str(folder / f"{kind}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            if kind == "rim-in":
                view = render.SideView(x_max=0.6, scale=500.0)
                frames = render.render_frames(
                    trace, cell.config, fps=20, slow_motion=4.0, view=view, caption=kind
                )
                render.save_gif(frames, folder / "throw.gif", fps=20)
            break
    return picked


def main(argv: Sequence[str] | None = None) -> int:
    """Run the statistics (and pictures) and print a summary; writes ``rim_stats/``."""
    parser = argparse.ArgumentParser(
        prog="bothrow study rim-stats", description=__doc__.split("\n")[0]
    )
    add_dataclass_arguments(parser, RimStatsConfig)
    cfg = RimStatsConfig(**vars(parser.parse_args(argv)))
    out = output_dir(cfg.out, "rim_stats")
    edges = np.linspace(0, cfg.throws, max(1, cfg.chunks) + 1).astype(int)
    tasks = [
        {"seed": cfg.seed, "start": int(a), "stop": int(b)}
        for a, b in zip(edges[:-1], edges[1:], strict=True)
        if b > a
    ]
    t0 = time.perf_counter()
    parts = run_all(run_chunk, tasks, workers=cfg.workers or None, scheduler=cfg.scheduler or None)
    rows = [row for part in parts for row in part]
    summary = summarise(rows)
    summary["wall_s"] = time.perf_counter() - t0
    summary["config"] = asdict(cfg)
    if cfg.figures:
        summary["figures"] = make_figures(rows, cfg.seed, Path(cfg.figures))
    write_json(out / "summary.json", summary)
    write_json(out / "throws.json", rows)

    def pct(key: str) -> str:
        v = summary[key]
        return f"{100 * v['rate']:5.1f}% +- {100 * v['se']:.1f} ({v['count']}/{v['of']})"

    print(f"rim world, {summary['throws']} random in-bound throws (seed {cfg.seed}):")
    print(f"  success                  {pct('success')}")
    print(f"  projectile model         {pct('projectile_success')}")
    print(f"  same outcome as proj.    {pct('agree_with_projectile')}")
    print(f"  touch the rim            {pct('rim_contact')}")
    print(f"    of those, end in       {pct('rim_contact_in')}")
    print(f"    of those, end out      {pct('rim_contact_out')}")
    print(f"  touched by the palm      {pct('palm_contact')}")
    print(f"  reasons                  {summary['reasons']}")
    print(f"  results in {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

"""Rim-world statistics: outcomes of uniformly random in-bound throws, and the docs' pictures.

Every throw ``i`` has its own generator, ``default_rng([seed, i])``, that draws its context, its
action (both uniform over the paper's boxes) and its stone, delay and release disturbance, so any
throw can be replayed alone. The study counts the outcomes by reason, the share of throws that
touch the rim and how those end, the share the gripper's palm touches, and how often the rim
world and the projectile model (same context, action and delay) agree.

With ``--figures DIR`` it also replays one throw of each kind (direct, rim-in, rim-out) with
recording on and writes strobe pictures (PNG) and a GIF of the rim bounce-in there, the bucket
camera's view of the first dozen successes at their rest poses, and maps of
the success probability over ``(t, y)`` at a fixed ``z`` for a few contexts, in the rim world
(``success_probability`` with ``--repeats`` common draws) beside the projectile model (exact).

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
        repeats: Throws per action for the success maps.
        map_z: Vertical displacement of the success maps, m.
        map_contexts: Contexts of the success maps, m.
        map_points: Grid points of the success maps along t and along y.
    """

    throws: int = 10000
    seed: int = 0
    chunks: int = 20
    workers: int = 0
    scheduler: str = ""
    out: str = "runs"
    figures: str = ""
    repeats: int = 16
    map_z: float = 0.065
    map_contexts: tuple[float, ...] = (-0.2, 0.0, 0.2)
    map_points: tuple[int, ...] = (26, 31)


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
    # the bucket camera after the first dozen successes, each at its simulated rest pose
    for row in [r for r in rows if r["code"] == 1][:12]:
        s, a, draw = sample_throw(cell, seed, row["i"])
        r, _ = cell.run(s, a, draw, settle=True)
        cell.bucket.append(
            {
                "x": r.details["rest_x"],
                "seed": len(cell.bucket),
                "vertices": r.details["stone_vertices"],
                "angle": r.details["rest_angle"],
            }
        )
    try:
        import cv2

        bucket = cell.bucket_view(
            rng=np.random.default_rng(seed), width=400, height=300, noise_std=0.5
        )
        cv2.imwrite(str(folder / "bucket.png"), bucket, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    except ImportError:  # pragma: no cover - sims.bucket_view is optional here
        pass
    return picked


def map_grid(points: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The ``(t, y)`` grid of the success maps over the paper's bounds, s and m."""
    return np.linspace(0.060, 0.110, int(points[0])), np.linspace(0.04, 0.10, int(points[1]))


def map_row(seed: int, s: float, z: float, repeats: int, points: Sequence[int]) -> dict[str, Any]:
    """Success probability over the ``(t, y)`` grid at context ``s``: rim world and projectile."""
    from sims.projectile import ProjectileCell, ProjectileConfig
    from sims.rim import RimCell

    cell = RimCell(seed=seed)
    proj = ProjectileCell(config=ProjectileConfig(move=cell.config.move))
    t, y = map_grid(points)
    T, Y = np.meshgrid(t, y, indexing="ij")
    A = np.stack([T.ravel(), Y.ravel(), np.full(T.size, z)], axis=1)
    S = np.full(len(A), s)
    return {
        "s": s,
        "t": t,
        "y": y,
        "rim": cell.success_probability(S, A, repeats=repeats, seed=seed).reshape(T.shape),
        "projectile": proj.success_probability(S, A).reshape(T.shape),
    }


def plot_maps(maps: list[dict[str, Any]], z: float, repeats: int, path: Path) -> None:
    """Rim world above, projectile model below, one column per context."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(maps), figsize=(3.2 * len(maps), 5.6), sharex=True, sharey=True)
    axes = np.asarray(axes).reshape(2, -1)
    for j, m in enumerate(maps):
        for i, (key, title) in enumerate([("rim", "rim world"), ("projectile", "projectile")]):
            ax = axes[i, j]
            im = ax.pcolormesh(1e3 * m["t"], 1e2 * m["y"], m[key].T, vmin=0, vmax=1, cmap="viridis")
            ax.set_title(f"s = {m['s']:+.2f} m, {title}", fontsize=9)
            if i == 1:
                ax.set_xlabel("t (ms)")
            if j == 0:
                ax.set_ylabel("y (cm)")
    fig.colorbar(
        im,
        ax=axes,
        shrink=0.8,
        label=f"P(success) at z = {1e2 * z:.1f} cm (rim: {repeats} throws, projectile: exact)",
    )
    fig.savefig(path, dpi=90)
    plt.close(fig)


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
        map_tasks = [
            {
                "seed": cfg.seed,
                "s": float(s),
                "z": cfg.map_z,
                "repeats": cfg.repeats,
                "points": tuple(cfg.map_points),
            }
            for s in cfg.map_contexts
        ]
        maps = run_all(
            map_row, map_tasks, workers=cfg.workers or None, scheduler=cfg.scheduler or None
        )
        plot_maps(maps, cfg.map_z, cfg.repeats, Path(cfg.figures) / "success-maps.png")
        summary["maps"] = [
            {
                "s": m["s"],
                "rim_best": float(m["rim"].max()),
                "rim_area_above_0.9": float((m["rim"] > 0.9).mean()),
                "projectile_area_above_0.9": float((m["projectile"] > 0.9).mean()),
            }
            for m in maps
        ]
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

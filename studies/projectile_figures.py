"""Pictures of the projectile simulator for the docs: trajectories, the move, the success region.

Writes three PNGs to ``--out`` (default ``docs/figures/projectile``):

- ``trajectories.png``: the gripper's path and the object's flights for greedy-looking actions
  at five contexts across the belt, each released at the shortest and longest delay (80 and
  90 ms), with the bucket drawn to scale;
- ``move.png``: position and speed of the gripper along the move against time, with the open
  command ``t`` and the release window ``[t + 80, t + 90]`` ms;
- ``success.png``: the exact success probability over ``(t, y)`` at three contexts, ``z`` fixed.

Example::

    python -m studies.projectile_figures --out docs/figures/projectile
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sims.projectile import ProjectileCell


def _flight(cell: ProjectileCell, s: float, a: np.ndarray, delay: float) -> np.ndarray:
    """Points ``(x, h)`` of the object from its release to the rim plane, shape ``k x 2``."""
    c = cell.config
    x, h, vx, vh = (
        float(v) for v in c.move.release(np.array(s), a[1], a[2], a[0], np.array(delay))
    )
    T = (vh + np.sqrt(vh**2 + 2.0 * c.gravity * (h - c.rim_height))) / c.gravity
    tau = np.linspace(0.0, T, 60)
    return np.stack([x + vx * tau, h + vh * tau - 0.5 * c.gravity * tau**2], axis=1)


def _best_grid_action(cell: ProjectileCell, s: float, n: int = 21) -> np.ndarray:
    """The most central successful action of a coarse grid (a stand-in for a learnt one)."""
    box = cell.space.action
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(box.lower, box.upper, strict=True)]
    A = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = cell.success_probability(np.full(len(A), s), A)
    land = cell.landing(np.full(len(A), s), A, 0.5 * (cell.config.move.delay_low + 0.09))
    centre = 0.5 * (cell.config.bucket_near + cell.config.bucket_far)
    score = p - 1e-3 * np.abs(land - centre)
    return A[int(np.argmax(score))]


def trajectories(cell: ProjectileCell, path: Path) -> None:
    from matplotlib.figure import Figure

    c = cell.config
    fig = Figure(figsize=(7.5, 3.6), dpi=110, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.fill_between([-0.2, 0.2], [-0.012, -0.012], [0.0, 0.0], color="0.6", label="belt")
    wall: dict[str, Any] = {"color": "0.25", "lw": 3}
    ax.plot([c.bucket_near, c.bucket_near], [c.rim_height, c.rim_height - 0.12], **wall)
    ax.plot([c.bucket_far, c.bucket_far], [c.rim_height, c.rim_height - 0.12], **wall)
    ax.plot([c.bucket_near, c.bucket_far], [c.rim_height - 0.12] * 2, label="bucket", **wall)
    for i, s in enumerate(np.linspace(-0.2, 0.2, 5)):
        a = _best_grid_action(cell, float(s))
        taus = np.linspace(c.move.latency, c.move.latency + float(c.move.duration(a[1], a[2])), 40)
        x, h, _, _ = c.move.state(np.array(s), a[1], a[2], taus)
        color = f"C{i}"
        ax.plot(x, h, color=color, lw=3, alpha=0.5)
        ax.plot([s], [c.move.pick_height], "o", color=color, ms=5)
        for delay, ls in ((c.move.delay_low, "-"), (c.move.delay_high, "--")):
            f = _flight(cell, float(s), a, delay)
            ax.plot(f[:, 0], f[:, 1], color=color, ls=ls, lw=1.2)
        ax.plot(
            [],
            [],
            color=color,
            label=f"s={s:+.2f} m: t={a[0] * 1e3:.0f} ms, y={a[1]:.3f}, z={a[2]:.3f} m",
        )
    ax.set_aspect("equal")
    ax.set_xlabel("lateral position x [m] (bucket on the + side)")
    ax.set_ylabel("height above the belt [m]")
    ax.set_xlim(-0.25, 0.45)
    ax.set_ylim(-0.26, 0.22)
    ax.legend(fontsize=6.5, loc="lower left", ncol=1)
    ax.set_title(
        "thick: gripper path; thin: flight released 80 ms (solid) and 90 ms (dashed) after t",
        fontsize=8,
    )
    ax.grid(alpha=0.3)
    fig.savefig(path)


def move(cell: ProjectileCell, path: Path) -> None:
    from matplotlib.figure import Figure

    m = cell.config.move
    a = np.array([0.080, 0.07, 0.06])
    tau = np.linspace(0.0, 0.30, 600)
    x, h, vx, vh = m.state(np.array(0.0), a[1], a[2], tau)
    fig = Figure(figsize=(6.4, 3.2), dpi=110, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ms = tau * 1e3
    ax.plot(ms, np.hypot(x, h - m.pick_height) * 100, label="distance along the path [cm]")
    ax.plot(ms, np.hypot(vx, vh), label="speed [m/s]")
    ax.axvline(
        m.latency * 1e3, color="0.5", ls=":", label=f"move starts ({m.latency * 1e3:.0f} ms)"
    )
    ax.axvline(a[0] * 1e3, color="k", ls="--", label=f"open command t = {a[0] * 1e3:.0f} ms")
    ax.axvspan(
        (a[0] + m.delay_low) * 1e3,
        (a[0] + m.delay_high) * 1e3,
        color="C3",
        alpha=0.25,
        label="release window (t + 80..90 ms)",
    )
    ax.set_xlabel("time after the throw trigger [ms]")
    ax.set_title(f"the move for y = {a[1]} m, z = {a[2]} m", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.savefig(path)


def success(cell: ProjectileCell, path: Path) -> None:
    from matplotlib.figure import Figure

    box = cell.space.action
    t = np.linspace(box.lower[0], box.upper[0], 101)
    y = np.linspace(box.lower[1], box.upper[1], 101)
    T, Y = np.meshgrid(t, y)
    z = 0.06
    fig = Figure(figsize=(9.0, 3.0), dpi=110, layout="constrained")
    for i, s in enumerate((-0.2, 0.0, 0.2)):
        A = np.stack([T.ravel(), Y.ravel(), np.full(T.size, z)], axis=1)
        p = cell.success_probability(np.full(len(A), s), A).reshape(T.shape)
        ax = fig.add_subplot(1, 3, i + 1)
        im = ax.imshow(
            p,
            origin="lower",
            aspect="auto",
            cmap="viridis",
            vmin=0,
            vmax=1,
            extent=(t[0] * 1e3, t[-1] * 1e3, y[0], y[-1]),
        )
        ax.set_title(f"s = {s:+.1f} m, z = {z} m", fontsize=9)
        ax.set_xlabel("t [ms]")
        if i == 0:
            ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=fig.axes, shrink=0.9, label="P(success)")
    fig.savefig(path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--out", default="docs/figures/projectile", help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cell = ProjectileCell(seed=0)
    trajectories(cell, out / "trajectories.png")
    move(cell, out / "move.png")
    success(cell, out / "success.png")
    print(f"wrote trajectories.png, move.png, success.png to {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

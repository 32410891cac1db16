"""Side-view rendering of the rim world with OpenCV: frames, strobe pictures, GIF and MP4.

The view is the simulation's plane: lateral position ``x`` to the right (the bucket on the right),
height ``h`` up. A frame shows the belt with its guards, the bucket, the ground, the gripper (its
palm in the plane, its jaws, which close across the plane, drawn pale) and the stone.
Nothing here runs unless asked for: :class:`~sims.rim.RimCell` records a
:class:`~sims.rim.ThrowTrace` only when ``run(..., record=True)``.

Example:
    >>> from sims.rim import RimCell
    >>> cell = RimCell(seed=0)
    >>> _, trace = cell.run(0.1, (0.08, 0.07, 0.06), cell.draw(), record=True)
    >>> frames = render_frames(trace, cell.config, fps=25)
    >>> frames[0].shape[2], frames[0].dtype.name
    (3, 'uint8')
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from sims.rim import RimConfig, ThrowTrace

__all__ = ["SideView", "render_frame", "render_frames", "render_strobe", "save_gif", "save_mp4"]

_SHIFT = 4  # sub-pixel bits for OpenCV drawing
_BG = (250, 247, 242)
_GROUND = (200, 214, 226)
_BELT = (70, 70, 70)
_GUARD = (120, 120, 120)
_BUCKET = (150, 96, 40)
_STONE = (105, 120, 135)
_OUTLINE = (40, 40, 40)
_PALM = (60, 60, 190)
_JAW = (190, 190, 225)
_PATH = (60, 150, 60)
_TEXT = (30, 30, 30)


@dataclass(frozen=True)
class SideView:
    """The window of the world a side view shows, and its resolution.

    Args:
        x_min: Left edge, m.
        x_max: Right edge, m.
        h_min: Bottom edge, m.
        h_max: Top edge, m.
        scale: Pixels per metre.
    """

    x_min: float = -0.25
    x_max: float = 0.45
    h_min: float = -0.34
    h_max: float = 0.22
    scale: float = 1000.0

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of a frame, px."""
        return (
            int(round((self.x_max - self.x_min) * self.scale)),
            int(round((self.h_max - self.h_min) * self.scale)),
        )

    def px(self, points: np.ndarray) -> np.ndarray:
        """World points ``n x 2`` (m) to fixed-point pixel coordinates for OpenCV (``int32``)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        u = (p[:, 0] - self.x_min) * self.scale
        v = (self.h_max - p[:, 1]) * self.scale
        return np.round(np.stack([u, v], axis=1) * (1 << _SHIFT)).astype(np.int32)


def _capsule(
    img: np.ndarray, view: SideView, a: tuple[float, float], b: tuple[float, float], r: float, col
) -> None:
    pa, pb = view.px(np.array([a, b]))
    thick = max(1, int(round(2.0 * r * view.scale)))
    cv2.line(img, tuple(pa), tuple(pb), col, thick, cv2.LINE_AA, _SHIFT)
    for p in (pa, pb):
        cv2.circle(img, tuple(p), int(r * view.scale * (1 << _SHIFT)), col, -1, cv2.LINE_AA, _SHIFT)


def _scene(config: RimConfig, view: SideView) -> np.ndarray:
    """The fixed part of every frame: ground, belt, guards and bucket."""
    c = config
    w, h = view.size
    img = np.full((h, w, 3), _BG, np.uint8)
    g = view.px(
        np.array(
            [
                [view.x_min, c.ground_height],
                [view.x_max, c.ground_height],
                [view.x_max, view.h_min],
                [view.x_min, view.h_min],
            ]
        )
    )
    cv2.fillPoly(img, [g], _GROUND, cv2.LINE_AA, _SHIFT)
    rr = c.roller_radius
    _capsule(img, view, (-c.belt_half_width + rr, -rr), (c.belt_half_width - rr, -rr), rr, _BELT)
    rg = 0.5 * c.guard_thickness
    for side in (-1.0, 1.0):
        xg = side * (c.belt_half_width + rg)
        _capsule(img, view, (xg, -2.0 * rr), (xg, c.guard_height - rg), rg, _GUARD)
    r = 0.5 * c.wall_thickness
    near, far, floor = c.bucket_near - r, c.bucket_far + r, c.floor_height - r
    for xw in (near, far):
        _capsule(img, view, (xw, floor), (xw, c.rim_height - r), r, _BUCKET)
    _capsule(img, view, (near, floor), (far, floor), r, _BUCKET)
    return img


def _stone_polygon(trace: ThrowTrace, i: int) -> np.ndarray:
    ca, sa = np.cos(trace.angle[i]), np.sin(trace.angle[i])
    rot = np.array([[ca, -sa], [sa, ca]])
    return trace.vertices @ rot.T + trace.stone[i]


def _draw_gripper(
    img: np.ndarray, config: RimConfig, view: SideView, trace: ThrowTrace, i: int
) -> None:
    c = config
    gx, gh = trace.gripper[i]
    palm_h = gh + trace.palm_offset
    half = 0.5 * c.palm_width
    held = trace.time[i] < trace.release_time
    # the jaws close across the plane: pale, behind the stone; apart once open
    spread = 0.35 * c.palm_width if held else 0.45 * c.palm_width
    for side in (-1.0, 1.0):
        xj = gx + side * spread
        jaw = np.array(
            [[xj - 0.003, palm_h], [xj + 0.003, palm_h], [xj + 0.003, gh], [xj - 0.003, gh]]
        )
        cv2.fillPoly(img, [view.px(jaw)], _JAW, cv2.LINE_AA, _SHIFT)
    palm = np.array(
        [
            [gx - half, palm_h],
            [gx + half, palm_h],
            [gx + half, palm_h + c.palm_thickness],
            [gx - half, palm_h + c.palm_thickness],
        ]
    )
    cv2.fillPoly(img, [view.px(palm)], _PALM, cv2.LINE_AA, _SHIFT)
    arm = view.px(np.array([[gx, palm_h + c.palm_thickness], [gx, view.h_max]]))
    cv2.line(img, tuple(arm[0]), tuple(arm[1]), _PALM, 3, cv2.LINE_AA, _SHIFT)


def _draw_stone(img: np.ndarray, view: SideView, poly: np.ndarray, alpha: float = 1.0) -> None:
    pts = [view.px(poly)]
    if alpha >= 1.0:
        cv2.fillPoly(img, pts, _STONE, cv2.LINE_AA, _SHIFT)
        cv2.polylines(img, pts, True, _OUTLINE, 1, cv2.LINE_AA, _SHIFT)
        return
    layer = img.copy()
    cv2.fillPoly(layer, pts, _STONE, cv2.LINE_AA, _SHIFT)
    cv2.polylines(layer, pts, True, _OUTLINE, 1, cv2.LINE_AA, _SHIFT)
    cv2.addWeighted(layer, alpha, img, 1.0 - alpha, 0.0, dst=img)


def _label(img: np.ndarray, text: str, row: int = 0) -> None:
    size = float(np.clip(img.shape[1] / 1150.0, 0.35, 0.6))
    line = int(round(40 * size))
    cv2.putText(
        img, text, (8, line + line * row), cv2.FONT_HERSHEY_SIMPLEX, size, _TEXT, 1, cv2.LINE_AA
    )


def render_frame(
    trace: ThrowTrace,
    config: RimConfig,
    index: int,
    *,
    view: SideView | None = None,
    caption: str = "",
    background: np.ndarray | None = None,
) -> np.ndarray:
    """Draw the world at one recorded instant of a throw.

    Args:
        trace: The recorded throw.
        config: The world it ran in.
        index: Which recorded instant.
        view: The window and resolution (a default that holds the belt and the bucket).
        caption: A line of text drawn under the clock.
        background: A prepared scene (from an earlier frame of the same config) to draw on.

    Returns:
        A BGR ``uint8`` image.
    """
    view = view or SideView()
    img = (_scene(config, view) if background is None else background).copy()
    _draw_gripper(img, config, view, trace, index)
    _draw_stone(img, view, _stone_polygon(trace, index))
    t = trace.time[index]
    state = "held" if t < trace.release_time else "released"
    _label(img, f"t = {1e3 * t:6.1f} ms  ({state})")
    if caption:
        _label(img, caption, 1)
    return img


def render_frames(
    trace: ThrowTrace,
    config: RimConfig,
    *,
    fps: float = 50.0,
    slow_motion: float = 4.0,
    view: SideView | None = None,
    caption: str = "",
) -> list[np.ndarray]:
    """Frames of a throw at a steady frame rate (in slow motion by default).

    Args:
        trace: The recorded throw.
        config: The world it ran in.
        fps: Frames per second of the video.
        slow_motion: How many times slower than real time.
        view: The window and resolution.
        caption: A line of text on every frame.

    Returns:
        BGR ``uint8`` images, the last one showing the final pose.
    """
    view = view or SideView()
    scene = _scene(config, view)
    step = 1.0 / (fps * slow_motion)
    wanted = np.arange(trace.time[0], trace.time[-1], step)
    near = np.minimum(np.searchsorted(trace.time, wanted), len(trace.time) - 1)
    idx = [*dict.fromkeys(int(i) for i in near), len(trace.time) - 1]
    return [
        render_frame(trace, config, i, view=view, caption=caption, background=scene) for i in idx
    ]


def render_strobe(
    trace: ThrowTrace,
    config: RimConfig,
    *,
    every: float = 0.02,
    view: SideView | None = None,
    caption: str = "",
) -> np.ndarray:
    """One picture of a whole throw: the centre's path and the stone every ``every`` seconds.

    Args:
        trace: The recorded throw.
        config: The world it ran in.
        every: Time between two ghost images of the stone, s.
        view: The window and resolution.
        caption: A line of text (e.g. the outcome).

    Returns:
        A BGR ``uint8`` image.
    """
    view = view or SideView()
    img = _scene(config, view)
    release = int(np.searchsorted(trace.time, trace.release_time))
    _draw_gripper(img, config, view, trace, release)
    path = view.px(trace.stone)
    cv2.polylines(img, [path], False, _PATH, 1, cv2.LINE_AA, _SHIFT)
    ghosts = np.unique(
        np.searchsorted(trace.time, np.arange(trace.release_time, trace.time[-1], every))
    )
    for i in ghosts[ghosts < len(trace.time)]:
        _draw_stone(img, view, _stone_polygon(trace, int(i)), alpha=0.45)
    _draw_stone(img, view, _stone_polygon(trace, len(trace.time) - 1))
    if caption:
        _label(img, caption)
    return img


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 50.0) -> None:
    """Write BGR frames as a looping GIF (needs Pillow, which matplotlib brings).

    Args:
        frames: BGR ``uint8`` images of one size.
        path: Output file.
        fps: Frames per second.
    """
    from PIL import Image

    images = [Image.fromarray(cv2.cvtColor(f, cv2.COLOR_BGR2RGB)) for f in frames]
    palette = images[len(images) // 2].quantize(colors=64)
    quantized = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    quantized[0].save(
        path,
        save_all=True,
        append_images=quantized[1:],
        duration=int(round(1000.0 / fps)),
        loop=0,
        optimize=True,
    )


def save_mp4(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 50.0) -> None:
    """Write BGR frames as an MP4 (``mp4v``) with OpenCV.

    Args:
        frames: BGR ``uint8`` images of one size.
        path: Output file.
        fps: Frames per second.

    Raises:
        OSError: If OpenCV cannot open a writer for ``path``.
    """
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise OSError(f"OpenCV cannot write {path!s}")
    try:
        for f in frames:
            writer.write(f)
    finally:
        writer.release()

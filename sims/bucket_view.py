"""Render the bucket camera's view: a top-down BGR image of the bucket interior and its stones.

The camera looks straight down into the bucket. The image's horizontal axis is the lateral
position ``x`` (the bucket opening spans ``[near, far] = [0.25, 0.40]`` m, like
:class:`~sims.projectile.ProjectileConfig`); the vertical axis is ``v``, the position along the
belt direction, centred on the bucket (``[-length / 2, length / 2]``). Around the floor the
inner walls show as a shaded band.

A stone is a dict: ``x`` (m, required), and optionally ``v`` (m), ``vertices`` (a convex
polygon in the stone's body frame, m, ``k x 2``), ``angle`` (rad) and ``color`` (BGR).
Missing fields are filled by :func:`make_stone` from a generator seeded by the stone's own
``x`` (and its ``seed`` key if any), so every frame of the same bucket shows the same stone in
the same place; the ``rng`` passed to :func:`render_bucket` draws only the sensor noise.

The camera effects are explicit: ``lighting`` (global gain), ``lighting_gradient`` (relative
gain change from the left edge to the right), ``blur`` (Gaussian defocus, pixels) and
``noise_std`` (per-pixel Gaussian sensor noise, grey levels).

With ``apron > 0`` the camera sees more: a strip of the cell's floor that wide in front of the
bucket (towards the conveyor, ``x < near``) and beyond it (``x > far``), outside the bucket's
walls (:data:`WALL` thick). Stones that missed (the ``missed`` argument) rest there, in the
zones that :func:`zone_rects` gives, which a detector calibration can name.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Iterable, Mapping
from typing import Any

import cv2
import numpy as np

__all__ = [
    "BUCKET_FAR",
    "BUCKET_LENGTH",
    "BUCKET_NEAR",
    "MIN_APRON",
    "WALL",
    "floor_rect",
    "make_stone",
    "place_miss",
    "render_bucket",
    "zone_rects",
]

BUCKET_NEAR = 0.25
BUCKET_FAR = 0.40
BUCKET_LENGTH = 0.12
_FILL = 0.88  # fraction of the image the floor spans along its tighter axis
#: Thickness of the bucket's wall seen from above (rim and inner wall in perspective), m.
WALL = 0.015
_STONE_RADIUS = 0.02  # largest half-extent of a stone from make_stone, m
#: Narrowest apron, m: a wall and room for the largest stone beside it.
MIN_APRON = WALL + 2 * _STONE_RADIUS + 0.005


def make_stone(
    x: float, rng: np.random.Generator | None = None, *, v: float | None = None, **fields: Any
) -> dict[str, Any]:
    """A complete stone at lateral position ``x``: position, 2-4 cm convex polygon, colour.

    Args:
        x: Lateral position, m.
        rng: Generator for the missing fields; by default one seeded from ``x`` (and the
            ``seed`` field), so the same ``x`` always gives the same stone.
        v: Position along the belt direction, m (drawn when None).
        **fields: Fields to keep as given (``vertices``, ``angle``, ``color``, ``seed``).

    Returns:
        A dict with ``x``, ``v``, ``vertices`` (``k x 2`` array, m), ``angle`` and ``color``.

    Example:
        >>> a, b = make_stone(0.31), make_stone(0.31)
        >>> bool(np.array_equal(a["vertices"], b["vertices"]))
        True
    """
    x = float(x)
    if rng is None:
        key = struct.unpack("<Q", struct.pack("<d", x))[0]
        rng = np.random.default_rng([key, int(fields.get("seed", 0)) & 0xFFFFFFFF])
    size = rng.uniform(0.02, 0.04)  # longest extent, m
    k = int(rng.integers(5, 9))
    theta = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
    radii = rng.uniform(0.65, 1.0, k) * size / 2.0
    aspect = rng.uniform(0.55, 1.0)
    pts = np.stack([radii * np.cos(theta), aspect * radii * np.sin(theta)], axis=1)
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    grey = rng.uniform(40.0, 230.0)
    tint = rng.normal(0.0, 6.0, 3)
    stone: dict[str, Any] = {
        "x": x,
        "v": float(rng.uniform(-0.4, 0.4) * BUCKET_LENGTH) if v is None else float(v),
        "vertices": hull,
        "angle": float(rng.uniform(0.0, 2.0 * np.pi)),
        "color": tuple(float(np.clip(grey + t, 0, 255)) for t in tint),
    }
    stone.update(fields)
    stone["x"] = x
    return stone


@functools.lru_cache(maxsize=8)
def _floor(width: int, height: int, floor_seed: int) -> np.ndarray:
    """The empty bucket (floor texture and walls) before lighting, ``float32``, ``H x W x 3``."""
    rng = np.random.default_rng(floor_seed)
    x0, y0, scale = _layout(width, height)
    fw, fh = int(round((BUCKET_FAR - BUCKET_NEAR) * scale)), int(round(BUCKET_LENGTH * scale))
    img = np.empty((height, width, 3), np.float32)
    # Walls: lighter towards the rim, seen in perspective around the floor.
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    dx = np.maximum(np.maximum(x0 - xx, xx - (x0 + fw)), 0.0) / max(x0, 1)
    dy = np.maximum(np.maximum(y0 - yy, yy - (y0 + fh)), 0.0) / max(y0, 1)
    wall = np.clip(np.maximum(dx, dy), 0.0, 1.0)
    img[:] = np.array([70.0, 78.0, 84.0], np.float32)
    img += (60.0 * wall)[..., None]
    # Floor: worn, blotchy grey plastic with a few scratches.
    noise = rng.standard_normal((height // 8 + 1, width // 8 + 1)).astype(np.float32)
    blot = cv2.resize(cv2.GaussianBlur(noise, (0, 0), 2.0), (width, height))[:height, :width]
    fine = cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), 1.0)
    floor = np.array([98.0, 106.0, 112.0], np.float32) + (14.0 * blot + 4.0 * fine)[..., None]
    for _ in range(12):
        p = rng.uniform([x0, y0], [x0 + fw, y0 + fh])
        q = p + rng.normal(0.0, 40.0, 2)
        shade = float(rng.uniform(-18.0, 18.0))
        cv2.line(
            floor, tuple(map(int, p)), tuple(map(int, q)), (shade + 105.0,) * 3, 1, cv2.LINE_AA
        )
    inside = (wall == 0.0)[..., None]
    img = np.where(inside, floor, img)
    cv2.rectangle(img, (x0, y0), (x0 + fw, y0 + fh), (55.0, 60.0, 64.0), 2, cv2.LINE_AA)
    # A fixed, mild vignette of the camera's lens.
    r2 = ((xx - width / 2) / width) ** 2 + ((yy - height / 2) / height) ** 2
    img *= (1.0 - 0.35 * r2)[..., None]
    img.setflags(write=False)
    return img


@functools.lru_cache(maxsize=8)
def _floor_apron(width: int, height: int, floor_seed: int, apron: float) -> np.ndarray:
    """The empty bucket and the cell's floor around it, ``float32``, ``H x W x 3``."""
    bucket = _floor(width, height, floor_seed)
    rng = np.random.default_rng([floor_seed, 0xA9])
    x0, y0, scale = _layout(width, height, apron)
    fw, fh = int(round((BUCKET_FAR - BUCKET_NEAR) * scale)), int(round(BUCKET_LENGTH * scale))
    wall_px = max(WALL * scale, 1.0)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    dx = np.maximum(np.maximum(x0 - xx, xx - (x0 + fw)), 0.0) / wall_px
    dy = np.maximum(np.maximum(y0 - yy, yy - (y0 + fh)), 0.0) / wall_px
    out = np.maximum(dx, dy)
    # The cell's floor: pale, mottled concrete.
    coarse = rng.standard_normal((height // 12 + 1, width // 12 + 1)).astype(np.float32)
    blot = cv2.resize(cv2.GaussianBlur(coarse, (0, 0), 1.5), (width, height))[:height, :width]
    fine = cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), 0.8)
    ground = np.array([138.0, 146.0, 150.0], np.float32) + (10.0 * blot + 5.0 * fine)[..., None]
    wall = np.array([70.0, 78.0, 84.0], np.float32) + (60.0 * np.clip(out, 0.0, 1.0))[..., None]
    # Inside, the bucket floor is drawn at the new scale from the plain view's floor texture.
    bx, by, bw, bh = floor_rect(width, height)
    floor = np.zeros_like(bucket)
    floor[y0 : y0 + fh, x0 : x0 + fw] = cv2.resize(
        np.ascontiguousarray(bucket[by : by + bh, bx : bx + bw]), (fw, fh)
    )
    img = np.where((out > 1.0)[..., None], ground, np.where((out > 0.0)[..., None], wall, floor))
    r = int(round(wall_px))
    cv2.rectangle(img, (x0, y0), (x0 + fw, y0 + fh), (55.0, 60.0, 64.0), 2, cv2.LINE_AA)
    cv2.rectangle(img, (x0 - r, y0 - r), (x0 + fw + r, y0 + fh + r), (60.0, 66.0, 70.0), 2)
    r2 = ((xx - width / 2) / width) ** 2 + ((yy - height / 2) / height) ** 2
    img *= (1.0 - 0.35 * r2)[..., None]
    img.setflags(write=False)
    return img


def _layout(width: int, height: int, apron: float = 0.0) -> tuple[int, int, float]:
    """Top-left pixel of the floor and the scale in pixels per metre."""
    span = BUCKET_FAR - BUCKET_NEAR + 2.0 * apron
    scale = min(_FILL * width / span, _FILL * height / BUCKET_LENGTH)
    fw, fh = (BUCKET_FAR - BUCKET_NEAR) * scale, BUCKET_LENGTH * scale
    return int(round((width - fw) / 2)), int(round((height - fh) / 2)), scale


def _check_apron(apron: float) -> float:
    apron = float(apron)
    if not (apron == 0.0 or MIN_APRON <= apron <= 1.0):
        raise ValueError(f"apron={apron!r} m must be 0 or in [{MIN_APRON:g}, 1]")
    return apron


def floor_rect(
    width: int = 640, height: int = 480, apron: float = 0.0
) -> tuple[int, int, int, int]:
    """The bucket floor in pixels, ``(x, y, w, h)``: a natural ROI for the detector.

    Args:
        width: Image width, px.
        height: Image height, px.
        apron: The view's apron, m (see :func:`render_bucket`).
    """
    x0, y0, scale = _layout(width, height, _check_apron(apron))
    fw, fh = int(round((BUCKET_FAR - BUCKET_NEAR) * scale)), int(round(BUCKET_LENGTH * scale))
    return x0, y0, fw, fh


def zone_rects(
    width: int = 640, height: int = 480, apron: float = 0.08
) -> tuple[tuple[int, int, int, int], tuple[int, int, int, int]]:
    """The floor strips in front of and beyond the bucket, px: a detector's two zones.

    Args:
        width: Image width, px.
        height: Image height, px.
        apron: The view's apron, m (at least :data:`MIN_APRON`).

    Returns:
        ``(short_zone, long_zone)``, each ``(x, y, w, h)``, outside the bucket's walls and as
        tall as its floor.

    Example:
        >>> short, long = zone_rects()
        >>> x, _, w, _ = floor_rect(apron=0.08)
        >>> short[0] + short[2] < x < x + w < long[0]
        True
    """
    apron = _check_apron(apron)
    if apron == 0.0:
        raise ValueError("a view without an apron has no zones")
    x0, y0, scale = _layout(width, height, apron)
    fh = int(round(BUCKET_LENGTH * scale))

    def px(x: float) -> int:
        return x0 + int(round((x - BUCKET_NEAR) * scale))

    a, b = px(BUCKET_NEAR - apron), px(BUCKET_NEAR - WALL) - 2
    c, d = px(BUCKET_FAR + WALL) + 2, px(BUCKET_FAR + apron)
    return (max(a, 0), y0, b - max(a, 0), fh), (c, y0, min(d, width) - c, fh)


def place_miss(stone: Mapping[str, Any], apron: float) -> dict[str, Any]:
    """A missed stone moved to where it rests on the floor beside the bucket.

    A stone whose ``side`` is ``-1`` (or, without one, short of the bucket's centre) rests in
    the strip in front of the bucket, one with side ``+1`` (or beyond the centre) in the strip
    past it; its position is clipped so that it lies wholly in that strip (a stone that flew
    past the strip's far end is seen at its edge).

    Args:
        stone: The stone (``x``, m, where it landed; ``side``, optional; any other fields).
        apron: Width of the strips, m (at least :data:`MIN_APRON`).

    Returns:
        A complete stone (see :func:`make_stone`).
    """
    apron = _check_apron(apron)
    full = dict(stone) if _complete(stone) else make_stone(stone["x"], **_extra(stone))
    r = _STONE_RADIUS
    side = full.get("side", -1 if full["x"] < 0.5 * (BUCKET_NEAR + BUCKET_FAR) else 1)
    if side < 0:
        full["x"] = float(np.clip(full["x"], BUCKET_NEAR - apron + r, BUCKET_NEAR - WALL - r))
    else:
        full["x"] = float(np.clip(full["x"], BUCKET_FAR + WALL + r, BUCKET_FAR + apron - r))
    return full


def render_bucket(
    stones: Iterable[Mapping[str, Any]] = (),
    *,
    width: int = 640,
    height: int = 480,
    rng: np.random.Generator | int | None = None,
    lighting: float = 1.0,
    lighting_gradient: float = 0.0,
    noise_std: float = 2.0,
    blur: float = 0.8,
    floor_seed: int = 0,
    apron: float = 0.0,
    missed: Iterable[Mapping[str, Any]] = (),
) -> np.ndarray:
    """Render the bucket seen from above with ``stones`` at rest in it.

    Args:
        stones: Stones as dicts (see the module docstring); later ones lie on top.
        apron: Width of the cell's floor seen in front of and beyond the bucket, m: 0 (only
            the bucket, as by default) or at least :data:`MIN_APRON`.
        missed: Stones that missed the bucket, drawn (with an apron) on the floor beside it
            where :func:`place_miss` puts them; ignored without an apron.
        width: Image width, px.
        height: Image height, px.
        rng: Generator (or seed) for the sensor noise.
        lighting: Global illumination gain (1 is nominal).
        lighting_gradient: Relative gain change across the image, left to right.
        noise_std: Standard deviation of the per-pixel sensor noise, grey levels.
        blur: Standard deviation of the Gaussian defocus, px (0: sharp).
        floor_seed: Seed of the floor texture (one per bucket).

    Returns:
        The frame, ``uint8``, ``height x width x 3``, BGR.

    Raises:
        ValueError: For a non-positive size, negative noise or blur, or a bad apron.
    """
    if width < 16 or height < 16:
        raise ValueError(f"image size {width}x{height} is below 16x16 px")
    if not (noise_std >= 0 and blur >= 0 and lighting >= 0):
        raise ValueError(f"noise_std={noise_std}, blur={blur}, lighting={lighting} must be >= 0")
    apron = _check_apron(apron)
    rng = np.random.default_rng(rng)
    if apron:
        img = _floor_apron(int(width), int(height), int(floor_seed), apron).copy()
    else:
        img = _floor(int(width), int(height), int(floor_seed)).copy()
    x0, y0, scale = _layout(width, height, apron)
    full = [s if _complete(s) else make_stone(s["x"], **_extra(s)) for s in stones]
    if apron:
        full = [place_miss(s, apron) for s in missed] + full
    if full:
        polys = []
        for s in full:
            c, sn = np.cos(s["angle"]), np.sin(s["angle"])
            body = np.asarray(s["vertices"], np.float64) @ np.array([[c, sn], [-sn, c]])
            centre = np.array(
                [x0 + (s["x"] - BUCKET_NEAR) * scale, y0 + (s["v"] + BUCKET_LENGTH / 2) * scale]
            )
            polys.append(((body * scale + centre) * 16).round().astype(np.int32))
        # Soft shadows, offset away from the light; blurred only around the stones.
        allp = np.concatenate(polys) // 16
        ax0, ay0 = np.maximum(allp.min(axis=0) - 16, 0)
        ax1, ay1 = np.minimum(allp.max(axis=0) + 24, [width, height])
        if ax1 > ax0 and ay1 > ay0:
            shadow = np.zeros((ay1 - ay0, ax1 - ax0), np.float32)
            off = np.array([16 * (5 - ax0), 16 * (5 - ay0)], np.int32)
            for p in polys:
                cv2.fillPoly(shadow, [p + off], 1.0, cv2.LINE_AA, shift=4)
            shadow = cv2.GaussianBlur(shadow, (0, 0), 3.0)
            img[ay0:ay1, ax0:ax1] *= (1.0 - 0.45 * np.clip(shadow, 0.0, 1.0))[..., None]
        for s, p in zip(full, polys, strict=True):
            col = np.asarray(s["color"], np.float64)
            cv2.fillPoly(img, [p], tuple(col), cv2.LINE_AA, shift=4)
            centre = p.mean(axis=0)
            inner = ((p - centre) * 0.45 + centre - 16 * 3).round().astype(np.int32)
            cv2.fillPoly(img, [inner], tuple(np.minimum(col * 1.25 + 20, 255)), cv2.LINE_AA, 4)
            cv2.polylines(img, [p], True, tuple(col * 0.6), 2, cv2.LINE_AA, shift=4)
    if lighting != 1.0 or lighting_gradient != 0.0:
        ramp = lighting * (1.0 + lighting_gradient * (np.arange(width, dtype=np.float32) / width))
        img *= ramp[None, :, None]
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise_std > 0:
        img += _noise(height, width, rng) * np.float32(noise_std)
    return np.clip(img, 0, 255, out=img).astype(np.uint8)


_BANK_PAD = 97


@functools.lru_cache(maxsize=4)
def _noise_bank(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0x5EED)
    shape = (height + _BANK_PAD, width + _BANK_PAD, 3)
    bank = (
        rng.standard_normal(shape, dtype=np.float32),
        rng.standard_normal(shape, dtype=np.float32),
    )
    for b in bank:
        b.setflags(write=False)
    return bank


def _noise(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Unit Gaussian noise, ``H x W x 3``.

    Drawn as the normalised sum of two independently offset windows of a fixed bank of
    Gaussian noise: every pixel is N(0, 1) and independent of its neighbours, successive frames
    differ, and it costs a fraction of drawing 900k fresh normals per frame.
    """
    a, b = _noise_bank(height, width)
    oy, ox, py, px = (int(v) for v in rng.integers(0, _BANK_PAD, 4))
    out = a[oy : oy + height, ox : ox + width] + b[py : py + height, px : px + width]
    out *= np.float32(np.sqrt(0.5))
    return out


def _complete(stone: Mapping[str, Any]) -> bool:
    return all(k in stone for k in ("x", "v", "vertices", "angle", "color"))


def _extra(stone: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in stone.items() if k != "x"}

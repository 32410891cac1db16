"""``bothrow camera``: calibrate the bucket camera's detector, or save a snapshot."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["register"]


def _roi(text: str) -> tuple[int, int, int, int]:
    parts = text.split(",")
    if len(parts) != 4 or not all(p.strip().isdigit() for p in parts):
        raise argparse.ArgumentTypeError(f"region {text!r} is not X,Y,W,H (four integers)")
    x, y, w, h = (int(p) for p in parts)
    return x, y, w, h


def _margin(text: str) -> float:
    # Checked before the camera opens; calibrate() checks the same bound for library callers.
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 < v <= 100:  # NaN fails this too
        raise argparse.ArgumentTypeError(f"--margin {text!r} must be a number in (0, 100]")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``camera`` subcommand."""
    p = sub.add_parser("camera", help="calibrate the bucket camera or take a snapshot")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    cal = verbs.add_parser(
        "calibrate",
        help="measure the sensor noise on the empty, static bucket and save detector settings",
    )
    cal.add_argument("--source", required=True, help="device index, video file or stream URL")
    cal.add_argument("--out", required=True, help="settings file to write (JSON)")
    cal.add_argument(
        "--roi",
        type=_roi,
        default=None,
        help="bucket region X,Y,W,H in pixels (default: the whole frame)",
    )
    cal.add_argument(
        "--short-zone",
        type=_roi,
        default=None,
        help="region X,Y,W,H in front of the bucket where a short throw lands (needs --roi; "
        "default none)",
    )
    cal.add_argument(
        "--long-zone",
        type=_roi,
        default=None,
        help="region X,Y,W,H beyond the bucket where a long throw lands (needs --roi; "
        "default none)",
    )
    cal.add_argument("--frames", type=int, default=12, help="frames to measure (>= 6)")
    cal.add_argument(
        "--min-area", type=float, default=150.0, help="smallest object blob, square pixels"
    )
    cal.add_argument(
        "--margin", type=_margin, default=3.0, help="threshold / noise level, in (0, 100]"
    )
    cal.add_argument(
        "--snapshot", default=None, help="also save the first frame (PNG; default none)"
    )
    cal.set_defaults(func=_calibrate)
    snap = verbs.add_parser("snapshot", help="save one frame (to choose the ROI)")
    snap.add_argument("--source", required=True, help="device index, video file or stream URL")
    snap.add_argument("--out", required=True, help="image file to write (PNG)")
    snap.set_defaults(func=_snapshot)
    p.set_defaults(func=lambda args: p.print_help() or 2)


def _check_image_path(path: str) -> None:
    """Refuse, before any capture, an image path OpenCV has no writer for."""
    import cv2

    from bothrow.errors import InvalidInput

    if not cv2.haveImageWriter(path):
        raise InvalidInput(f"no image format for {path!r}: use .png or .jpg")


def _write_image(path: str, image: np.ndarray) -> None:
    import cv2

    from bothrow.errors import InvalidInput

    try:
        ok = cv2.imwrite(path, image)
    except cv2.error as exc:
        raise InvalidInput(f"cannot write {path!r}: {exc}") from exc
    if not ok:
        raise InvalidInput(f"cannot write {path!r} (does its folder exist?)")


def _calibrate(args: argparse.Namespace) -> int:
    from bothrow.cell.camera import BucketCamera, calibrate
    from bothrow.errors import InvalidInput

    with BucketCamera(args.source) as cam:
        frames = cam.frames(args.frames)
    if args.snapshot:
        _check_image_path(args.snapshot)
    cfg = calibrate(
        frames,
        args.roi,
        min_area=args.min_area,
        margin=args.margin,
        short_zone=args.short_zone,
        long_zone=args.long_zone,
    )
    try:
        path = cfg.save(args.out)
    except OSError as exc:
        raise InvalidInput(f"cannot write detector settings {args.out!r}: {exc}") from exc
    if args.snapshot:
        _write_image(args.snapshot, frames[0])
    print(
        f"noise level {cfg.noise_level:.1f}, threshold {cfg.threshold:.1f} grey levels, "
        f"min area {cfg.min_area:.0f} px^2, roi {cfg.roi}"
        + "".join(f", {side} zone {z}" for side, z in cfg.zones.items() if z is not None)
        + f": saved to {path}"
    )
    return 0


def _snapshot(args: argparse.Namespace) -> int:
    from bothrow.cell.camera import BucketCamera

    _check_image_path(args.out)
    with BucketCamera(args.source) as cam:
        (frame,) = cam.frames(1)
    _write_image(args.out, frame)
    print(f"{frame.shape[1]}x{frame.shape[0]} frame saved to {args.out}")
    return 0

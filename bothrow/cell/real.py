"""The real cell: robot, bucket camera and conveyor feed as one :class:`~bothrow.types.Cell`."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bothrow.cell.camera import BucketDetector, Camera, CameraError
from bothrow.cell.conveyor import Conveyor, ConveyorObject
from bothrow.cell.robot import Robot
from bothrow.errors import BothrowError, InvalidInput
from bothrow.space import Space, paper_space
from bothrow.types import Outcome

__all__ = ["RealCell"]

log = logging.getLogger(__name__)


class RealCell:
    """A cell made of a robot, a bucket camera and a conveyor feed.

    :meth:`throw` takes reference frames of the bucket, sends the throw, waits for the robot's
    ``ACK`` and ``DONE``, lets the stone settle, takes frames again and lets the detector decide.
    The outcome's reason is ``"camera"``, or ``"short"`` / ``"long"`` for a miss the detector
    saw land in one of its zones (:attr:`~bothrow.cell.camera.Detection.side`).
    A camera or detector failure gives :data:`Outcome.UNKNOWN` with the reason in its details
    (never a guess), so the thrown object is still recorded; a throw the
    robot refused, failed or did not confirm raises the robot's
    :class:`~bothrow.cell.robot.RobotError` (a :class:`~bothrow.errors.HardwareError`), so it is
    never recorded as thrown.

    Args:
        robot: The robot adapter (e.g. :class:`~bothrow.cell.robot.AbbRobot`).
        camera: The bucket camera (e.g. :class:`~bothrow.cell.camera.BucketCamera`).
        conveyor: The conveyor feed.
        detector: The success detector (default settings when None).
        space: Context and action spaces (paper preset).
        settle: Seconds from ``DONE`` until the stone has come to rest.
        object_timeout: Seconds :meth:`next_object` waits for the conveyor (None: forever).
        max_age: Skip objects measured longer ago than this, s (None: keep all).
        evidence_dir: Save each decision's evidence image there (``throw-<seq>.png``).
    """

    def __init__(
        self,
        robot: Robot,
        camera: Camera,
        conveyor: Conveyor,
        detector: BucketDetector | None = None,
        *,
        space: Space | None = None,
        settle: float = 0.5,
        object_timeout: float | None = 30.0,
        max_age: float | None = None,
        evidence_dir: str | Path | None = None,
    ) -> None:
        if not (isinstance(settle, (int, float)) and 0 <= settle <= 60):
            raise InvalidInput(f"settle={settle!r} must be in [0, 60] s")
        self.robot = robot
        self.camera = camera
        self.conveyor = conveyor
        self.detector = detector or BucketDetector()
        self.space = space or paper_space()
        self.settle = float(settle)
        self.object_timeout = object_timeout
        self.max_age = max_age
        self.evidence_dir = None if evidence_dir is None else Path(evidence_dir)
        self.current: ConveyorObject | None = None
        self.skipped = 0

    def next_object(self) -> Any:
        """Block for the next object on the conveyor; its context (a float for 1-D contexts).

        Raises:
            ConveyorTimeout: If none arrives within ``object_timeout``.
        """
        while True:
            obj = self.conveyor.next(self.object_timeout)
            if self.max_age is not None and time.time() - obj.time > self.max_age:
                self.skipped += 1
                log.info("object %s is %.2f s old: gone by", obj.id, time.time() - obj.time)
                continue
            self.current = obj
            s = self.space.context.validate(obj.context)
            return float(s[0]) if s.shape == (1,) else s

    def throw(self, context: Any, action: Any) -> Outcome:
        """Throw the object at ``context`` with ``action`` and decide the outcome by camera.

        Raises:
            InvalidInput: For an invalid context or action (nothing is sent).
            HardwareError: If the robot refused, failed or did not confirm the throw.
        """
        s = self.space.context.validate(context)
        a = self.space.action.validate(action)
        details: dict[str, Any] = {}
        if self.current is not None:
            details["object_id"] = self.current.id
        cfg = self.detector.config
        before: list[np.ndarray] | None
        try:
            before = self.camera.frames(cfg.reference_frames)
        except CameraError as exc:
            log.warning("no reference frames: %s", exc)
            before, details["camera_error"] = None, str(exc)
        report = self.robot.throw(s[0] if s.shape == (1,) else s, a)
        details.update(seq=report.seq, ack_s=report.ack_seconds, done_s=report.done_seconds)
        cycle = getattr(report, "cycle_seconds", None)
        time.sleep(self.settle)
        if before is None:
            return Outcome(-1, "camera", details, cycle_time=cycle)
        try:
            after = self.camera.frames(cfg.after_frames)
        except CameraError as exc:
            log.warning("no frames after throw %d: %s", report.seq, exc)
            details["camera_error"] = str(exc)
            return Outcome(-1, "camera", details, cycle_time=cycle)
        evidence = None
        if self.evidence_dir is not None:
            evidence = self.evidence_dir / f"throw-{report.seq:07d}.png"
        try:
            det = self.detector.decide(before, after, evidence)
        except (BothrowError, OSError, cv2.error) as exc:
            # The robot threw: the throw is recorded, with an outcome nobody saw. Frames that
            # changed resolution, a ROI that no longer fits them, an evidence folder that
            # cannot be written.
            log.warning("detector failed on throw %d: %s", report.seq, exc)
            details["detector_error"] = f"{type(exc).__name__}: {exc}"
            return Outcome(-1, "detector", details, cycle_time=cycle)
        details.update(area=det.area, blobs=det.blobs, evidence=det.evidence)
        if det.zone_areas:
            details["zone_areas"] = dict(det.zone_areas)
        return Outcome(1 if det.present else 0, det.reason or "camera", details, cycle_time=cycle)

    def close(self) -> None:
        """Close the robot link, the camera and the feed."""
        for part in (self.robot, self.camera, self.conveyor):
            try:
                part.close()
            except Exception as exc:  # closing must not mask what happened before
                log.warning("closing %s: %s", type(part).__name__, exc)

    def __enter__(self) -> RealCell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

r"""The throwing move shared by every simulator: a smooth point-to-point profile under limits.

Time ``0`` is the throw trigger. The move starts ``latency`` seconds later and carries the
gripper from the pick pose ``(s, h0)`` by the displacement ``(y, z)`` (towards the bucket, up)
along a straight line with the cycloidal (sine-acceleration) profile

.. math::

    u(\sigma) = \sigma - \frac{\sin 2\pi\sigma}{2\pi}, \quad \sigma = (\tau - L) / T,

whose peak speed is :math:`2D/T` and peak acceleration :math:`2\pi D/T^2` for a path of length
:math:`D = \sqrt{y^2 + z^2}`. The duration is the shortest one that respects both limits,
:math:`T = \max(2D / v_{max}, \sqrt{2\pi D / a_{max}})`. The gripper *open command* is sent
at the action's ``t``; the pneumatic gripper really lets go ``delay`` seconds later, and the
object leaves with the gripper's position and velocity at that instant. The robot is ready for
the next pick when it is back at the pick pose (:meth:`ThrowMove.cycle_time`, the law of
:func:`bothrow.physics.cycle_time`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import ArrayLike

from bothrow.physics import MOTION_LAWS, cycle_time

__all__ = ["ThrowMove"]


@dataclass(frozen=True)
class ThrowMove:
    """Parameters of the robot's throwing move and of the gripper release.

    Args:
        pick_height: Height of the held object above the belt at the start of the move, m.
        latency: Time from the trigger to the start of the move, s.
        max_speed: Speed limit of the tool centre point, m/s.
        max_acceleration: Acceleration limit of the tool centre point, m/s^2.
        delay_low: Shortest time from the open command to the real release, s.
        delay_high: Longest time from the open command to the real release, s.
        profile: The motion law: ``"cycloidal"`` (above) or ``"minimum-jerk"``
            (``u = 10 sigma^3 - 15 sigma^4 + 6 sigma^5``, peak speed ``15 D / 8 T``, peak
            acceleration ``10 D / (sqrt(3) T^2)``): a robot whose move the physics-informed
            model does not assume.
    """

    pick_height: float = 0.05
    latency: float = 0.075
    max_speed: float = 4.0
    max_acceleration: float = 40.0
    delay_low: float = 0.080
    delay_high: float = 0.090
    profile: str = "cycloidal"

    def __post_init__(self) -> None:
        if self.profile not in MOTION_LAWS:
            raise ValueError(
                f"profile={self.profile!r} is not one of {', '.join(sorted(MOTION_LAWS))}"
            )

    def duration(self, y: np.ndarray | float, z: np.ndarray | float) -> np.ndarray:
        """Duration of the move for displacements ``y``, ``z`` (m), s."""
        dist = np.hypot(y, z)
        k_v, k_a = MOTION_LAWS[self.profile]
        return np.maximum(k_v * dist / self.max_speed, np.sqrt(k_a * dist / self.max_acceleration))

    def cycle_time(self, y: ArrayLike, z: ArrayLike, t: ArrayLike, delay: ArrayLike) -> np.ndarray:
        """Time from the trigger to the gripper back at the pick pose, s (broadcasting).

        The shared law :func:`bothrow.physics.cycle_time`: the return move (as long as the
        outward one) starts when the move has ended and the object has left the gripper.

        Args:
            y: Horizontal displacement towards the bucket, m.
            z: Vertical displacement, m.
            t: Open-command time after the trigger, s.
            delay: Release delay after the open command, s.
        """
        t_, y_, z_, d_ = (
            torch.as_tensor(np.asarray(v, dtype=np.float64)) for v in (t, y, z, delay)
        )
        law = (self.max_speed, self.max_acceleration, self.profile, self.latency)
        return cycle_time(t_, y_, z_, d_, *law).numpy()

    def state(
        self,
        s: np.ndarray | float,
        y: np.ndarray | float,
        z: np.ndarray | float,
        tau: np.ndarray | float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Gripper position and velocity at time ``tau`` after the trigger (broadcasting).

        Args:
            s: Lateral start position, m.
            y: Horizontal displacement towards the bucket, m.
            z: Vertical displacement, m.
            tau: Time after the trigger, s.

        Returns:
            ``(x, h, vx, vh)``: lateral position and height (m), their rates (m/s).
        """
        T = self.duration(y, z)
        sigma = np.clip((tau - self.latency) / T, 0.0, 1.0)
        if self.profile == "cycloidal":
            u = sigma - np.sin(2.0 * np.pi * sigma) / (2.0 * np.pi)
            du = (1.0 - np.cos(2.0 * np.pi * sigma)) / T
        else:
            s2 = sigma * sigma
            u = s2 * sigma * (10.0 - 15.0 * sigma + 6.0 * s2)
            du = 30.0 * s2 * (1.0 - sigma) ** 2 / T
        return s + y * u, self.pick_height + z * u, y * du, z * du

    def release(
        self,
        s: np.ndarray | float,
        y: np.ndarray | float,
        z: np.ndarray | float,
        t: np.ndarray | float,
        delay: np.ndarray | float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position and velocity of the object when the gripper lets go at ``t + delay``."""
        return self.state(s, y, z, np.asarray(t) + np.asarray(delay))

    def sample_delay(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None):
        """Draw release delays, uniform on ``[delay_low, delay_high]``, s."""
        return rng.uniform(self.delay_low, self.delay_high, size)

"""Straight-line reference for the auto modes: a point that slides to the target.

PX4 flies jerk-limited trajectories between waypoints (MPC_JERK_AUTO, MPC_ACC_HOR);
this is the same idea along one line: the reference speed follows a braking curve
that stops it on the target, its acceleration changes at most at `jerk`, and the
position controller tracks its position with its velocity and acceleration as
feed-forward. Following the reference keeps the vehicle on the line, so the
cross-track error stays small. NED, metres, seconds.
"""

from __future__ import annotations

import math

from .trajectory_kernel import ARRIVE_SPEED_M_S, line_step
from .types import Vec3

__all__ = ["ARRIVE_SPEED_M_S", "LineReference"]

ZERO3: Vec3 = (0.0, 0.0, 0.0)


class LineReference:
    def __init__(self, start_ned: Vec3, velocity_ned: Vec3 = ZERO3):
        self.position: Vec3 = tuple(start_ned)  # type: ignore[assignment]
        self.velocity: Vec3 = tuple(velocity_ned)  # type: ignore[assignment]
        self.acceleration: Vec3 = ZERO3
        self._speed = math.sqrt(sum(v * v for v in velocity_ned))
        self._accel = 0.0

    def step(
        self,
        dt: float,
        target: Vec3,
        speed_xy: float,
        speed_up: float,
        speed_down: float,
        accel: float,
        jerk: float = 4.0,
    ) -> tuple[Vec3, Vec3]:
        """Advance dt toward target; returns (position, velocity) of the reference.

        One compiled call (trajectory_kernel.py: the same operations and results as the scalar
        Python it replaced; docs/speed.md §4).
        """
        arrived, pos, vel, acc, v, a = line_step(
            self.position, target, dt, speed_xy, speed_up, speed_down, accel, jerk, self._speed, self._accel
        )
        if arrived:
            return self._arrive(target)
        self._speed, self._accel = v, a
        self.position, self.velocity, self.acceleration = pos, vel, acc
        return pos, vel

    def _arrive(self, target: Vec3) -> tuple[Vec3, Vec3]:
        self.position, self.velocity, self.acceleration = tuple(target), ZERO3, ZERO3  # type: ignore[assignment]
        self._speed = self._accel = 0.0
        return self.position, self.velocity

    def at_target(self, target: Vec3) -> bool:
        return self.position == tuple(target)

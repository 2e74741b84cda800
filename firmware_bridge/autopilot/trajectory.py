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

from .types import Vec3

ZERO3: Vec3 = (0.0, 0.0, 0.0)
ARRIVE_SPEED_M_S = 0.2  # the slowest the reference moves before it is on the target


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
        """Advance dt toward target; returns (position, velocity) of the reference."""
        p = self.position
        d = (target[0] - p[0], target[1] - p[1], target[2] - p[2])
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if dist < 1e-6:
            return self._arrive(target)
        u = (d[0] / dist, d[1] / dist, d[2] / dist)
        # the speed along the line that keeps every axis within its limit
        hor = math.hypot(u[0], u[1])
        limit = speed_xy / hor if hor > 1e-9 else math.inf
        if abs(u[2]) > 1e-9:
            limit = min(limit, (speed_down if u[2] > 0 else speed_up) / abs(u[2]))
        v, a = self._speed, self._accel
        t_jerk = accel / jerk  # time to build up full acceleration
        v_brake = math.sqrt(2.0 * accel * max(dist - v * t_jerk, 0.0))
        # the braking curve alone approaches the target exponentially (seconds for the last
        # centimetres); a creep floor makes the reference arrive, as PX4's trajectories end
        v_des = min(limit, max(v_brake, ARRIVE_SPEED_M_S))
        a_des = max(-accel, min(accel, (v_des - v) / max(t_jerk, dt)))
        a += max(-jerk * dt, min(jerk * dt, a_des - a))
        v += a * dt
        if v <= 0.0:
            v, a = 0.0, max(a, 0.0)
        self._speed, self._accel = v, a
        step = v * dt
        if step >= dist:
            return self._arrive(target)
        self.position = (p[0] + u[0] * step, p[1] + u[1] * step, p[2] + u[2] * step)
        self.velocity = (u[0] * v, u[1] * v, u[2] * v)
        self.acceleration = (u[0] * a, u[1] * a, u[2] * a)
        return self.position, self.velocity

    def _arrive(self, target: Vec3) -> tuple[Vec3, Vec3]:
        self.position, self.velocity, self.acceleration = tuple(target), ZERO3, ZERO3  # type: ignore[assignment]
        self._speed = self._accel = 0.0
        return self.position, self.velocity

    def at_target(self, target: Vec3) -> bool:
        return self.position == tuple(target)

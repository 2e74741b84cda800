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
        """Advance dt toward target; returns (position, velocity) of the reference.

        Scalars and conditional expressions instead of small tuples and min/max calls (the
        same operations and results: each expression picks what min or max would; docs/speed.md §4).
        """
        px, py, pz = self.position
        tx, ty, tz = target
        dx, dy, dz = tx - px, ty - py, tz - pz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist < 1e-6:
            return self._arrive(target)
        ux, uy, uz = dx / dist, dy / dist, dz / dist
        # the speed along the line that keeps every axis within its limit
        hor = math.hypot(ux, uy)
        limit = speed_xy / hor if hor > 1e-9 else math.inf
        if abs(uz) > 1e-9:
            axis = (speed_down if uz > 0 else speed_up) / abs(uz)
            limit = axis if axis < limit else limit  # min(limit, axis)
        v, a = self._speed, self._accel
        t_jerk = accel / jerk  # time to build up full acceleration
        ahead = dist - v * t_jerk
        v_brake = math.sqrt(2.0 * accel * (0.0 if ahead < 0.0 else ahead))
        # the braking curve alone approaches the target exponentially (seconds for the last
        # centimetres); a creep floor makes the reference arrive, as PX4's trajectories end
        floor = ARRIVE_SPEED_M_S if v_brake < ARRIVE_SPEED_M_S else v_brake
        v_des = floor if floor < limit else limit
        ramp = (v_des - v) / (dt if dt > t_jerk else t_jerk)
        ramp = ramp if ramp < accel else accel
        a_des = ramp if ramp > -accel else -accel
        jdt = jerk * dt
        da = a_des - a
        da = da if da < jdt else jdt
        a += da if da > -jdt else -jdt
        v += a * dt
        if v <= 0.0:
            v, a = 0.0, (0.0 if a < 0.0 else a)
        self._speed, self._accel = v, a
        step = v * dt
        if step >= dist:
            return self._arrive(target)
        self.position = (px + ux * step, py + uy * step, pz + uz * step)
        self.velocity = (ux * v, uy * v, uz * v)
        self.acceleration = (ux * a, uy * a, uz * a)
        return self.position, self.velocity

    def _arrive(self, target: Vec3) -> tuple[Vec3, Vec3]:
        self.position, self.velocity, self.acceleration = tuple(target), ZERO3, ZERO3  # type: ignore[assignment]
        self._speed = self._accel = 0.0
        return self.position, self.velocity

    def at_target(self, target: Vec3) -> bool:
        return self.position == tuple(target)

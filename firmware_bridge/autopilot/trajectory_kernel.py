"""The line reference's step as one compiled function (docs/speed.md §4).

trajectory.py's `LineReference.step` runs every control tick of an auto mode; this is its
arithmetic, the same operations in the same order (Python's min/max as the comparisons they make,
and CPython's own hypot, sitl.physics_kernel.hypot, where the C library's would differ in the last
bit now and then), so a reference moves bit for bit as the plain Python did. NED, metres, seconds.
"""

from __future__ import annotations

import math
from typing import Any

from sitl import physics_kernel
from sitl.jit import ENABLED, jit

# compiled: CPython's algorithm compiled (the C library's hypot differs in the last bit at times);
# uncompiled: CPython's own
hypot = physics_kernel.hypot if ENABLED else math.hypot

ARRIVE_SPEED_M_S = 0.2  # the slowest the reference moves before it is on the target

V3 = "UniTuple(float64, 3)"
STEP_SIG = (
    f"Tuple((boolean, {V3}, {V3}, {V3}, float64, float64))({V3}, {V3}, float64, float64, float64, float64,"
    " float64, float64, float64, float64)"
)


@jit(STEP_SIG)
def line_step(
    position: tuple[float, float, float],
    target: tuple[float, float, float],
    dt: float,
    speed_xy: float,
    speed_up: float,
    speed_down: float,
    accel: float,
    jerk: float,
    v: float,
    a: float,
) -> tuple[Any, ...]:
    """Advance the reference at position (speed v along the line, acceleration a) dt s toward
    target under the speed, acceleration and jerk limits. Returns (arrived, position, velocity,
    acceleration, v, a); when arrived the reference is on the target at rest (the caller puts it
    there) and the rest of the result is meaningless."""
    px, py, pz = position
    tx, ty, tz = target
    dx = tx - px
    dy = ty - py
    dz = tz - pz
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist < 1e-6:
        return (True, position, position, position, 0.0, 0.0)
    ux = dx / dist
    uy = dy / dist
    uz = dz / dist
    # the speed along the line that keeps every axis within its limit
    hor = hypot(ux, uy)
    limit = speed_xy / hor if hor > 1e-9 else math.inf
    if abs(uz) > 1e-9:
        axis = (speed_down if uz > 0 else speed_up) / abs(uz)
        limit = axis if axis < limit else limit  # min(limit, axis)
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
        v = 0.0
        a = 0.0 if a < 0.0 else a
    step = v * dt
    if step >= dist:
        return (True, position, position, position, 0.0, 0.0)
    return (
        False,
        (px + ux * step, py + uy * step, pz + uz * step),
        (ux * v, uy * v, uz * v),
        (ux * a, uy * a, uz * a),
        v,
        a,
    )

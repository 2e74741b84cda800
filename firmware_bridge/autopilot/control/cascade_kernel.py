"""The whole control cascade's step as one compiled call (docs/speed.md §4).

controller.py's MulticopterControl calls `cascade` once per control step: position control (for
a trajectory setpoint), attitude control (for a trajectory or attitude setpoint), rate control,
allocation and the thrust curve, on the state and configuration vectors its four controllers
keep (position_kernel.py, inner_kernel.py, allocation_kernel.py). The steps are the very
functions those controllers call on their own, so the cascade computes what they compute, in the
same order. Inputs are plain floats (a call with floats costs less than one with tuples).
"""

from __future__ import annotations

import math
from typing import Any

from sitl.jit import jit

from . import allocation_kernel as ak
from . import inner_kernel as ik
from . import position_kernel as pk

TRAJECTORY, ATTITUDE, RATE = 0, 1, 2  # the level a setpoint enters the cascade at
FAILSAFE_ENTERED = 1.0  # bits of the result's last entry: the position failsafe was just entered,
NONFINITE_CONTROL = 2.0  # the allocator just replaced a non-finite control by 0 (the caller logs both)

V3 = "UniTuple(float64, 3)"
CASCADE_SIG = (
    "UniTuple(float64, 9)(int64, float64[:], float64[:], float64[:], float64[:], float64[:], float64[:],"
    f" float64[:], float64, {V3}, {V3}, float64, UniTuple(float64, 4), {V3}, {V3}, {V3}, {V3}, float64, float64,"
    " boolean, float64, float64)"
)


@jit("float64(float64[:], int64, int64, float64, float64)")
def _command(alloc_s: Any, i: int, n: int, a: float, b: float) -> float:
    """Motor i's normalized command from its thrust fraction (allocation.py's ThrustCurve): the
    exact inverse of the simulated motor, NaN (stopped) kept, 0.0 beyond the n motors."""
    if i >= n:
        return 0.0
    t = alloc_s[ak.MOTORS + i]
    if t > 0.0:
        u = a * math.sqrt(t) - b
        return 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
    return 0.0 if t == t else t  # idle, or NaN (stopped) kept


@jit(CASCADE_SIG)
def cascade(
    level: int,
    pos_s: Any,
    pos_c: Any,
    att_c: Any,
    rate_s: Any,
    rate_c: Any,
    alloc_m: Any,
    alloc_s: Any,
    dt: float,
    pos: tuple[float, float, float],
    vel: tuple[float, float, float],
    yaw_now: float,
    q: tuple[float, float, float, float],
    rate: tuple[float, float, float],
    sp_a: tuple[float, float, float],
    sp_b: tuple[float, float, float],
    sp_c: tuple[float, float, float],
    sp_d: float,
    sp_e: float,
    landed: bool,
    curve_a: float,
    curve_b: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """One control step for dt s. The estimate: position and velocity NED (NaN where invalid),
    yaw (used when the setpoint's is NaN), attitude quaternion, body rates (FRD). The setpoint
    (sp_a, sp_b, sp_c, sp_d, sp_e) by level: TRAJECTORY position, velocity, acceleration NED,
    yaw, yaw rate; ATTITUDE quaternion (w, x, y in sp_a, z in sp_b[0]), thrust sp_b[1], yaw-rate
    feed-forward sp_b[2]; RATE body rates sp_a, thrust sp_b[0]. Returns eight motor commands (the
    first CA_ROTOR_COUNT meaningful) and the flag bits above."""
    flags = 0.0
    p0, p1, p2 = pos
    v0, v1, v2 = vel
    qw, qx, qy, qz = q
    wx, wy, wz = rate
    s0, s1, s2 = sp_a
    s3, s4, s5 = sp_b
    s6, s7, s8 = sp_c
    s9, s10 = sp_d, sp_e
    if level == TRAJECTORY:
        dw, dx, dy, dz, thrust, yaw_ff, entered = pk.position_target(
            pos_s, pos_c, dt, p0, p1, p2, v0, v1, v2, yaw_now, s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, landed
        )
        flags += entered * FAILSAFE_ENTERED
        r0, r1, r2 = ik.attitude_rates(att_c, qw, qx, qy, qz, dw, dx, dy, dz, yaw_ff)
    elif level == ATTITUDE:
        r0, r1, r2 = ik.attitude_rates(att_c, qw, qx, qy, qz, s0, s1, s2, s3, s5)
        thrust = s4
    else:
        r0, r1, r2, thrust = s0, s1, s2, s3
    sp, sn = ak.SAT_POS, ak.SAT_NEG
    tx, ty, tz = ik.rate_torque(
        rate_s,
        rate_c,
        dt,
        wx,
        wy,
        wz,
        r0,
        r1,
        r2,
        landed,
        alloc_s[sp] != 0.0,
        alloc_s[sp + 1] != 0.0,
        alloc_s[sp + 2] != 0.0,
        alloc_s[sn] != 0.0,
        alloc_s[sn + 1] != 0.0,
        alloc_s[sn + 2] != 0.0,
    )
    if ak.allocate(alloc_m, alloc_s, tx, ty, tz, thrust) != 0.0:
        flags += NONFINITE_CONTROL
    rate_s[ik.RATE_SP], rate_s[ik.RATE_SP + 1], rate_s[ik.RATE_SP + 2] = r0, r1, r2
    rate_s[ik.THRUST_SP] = thrust
    rate_s[ik.TORQUE], rate_s[ik.TORQUE + 1], rate_s[ik.TORQUE + 2] = tx, ty, tz
    n = int(alloc_m[ak.COUNT])
    a, b = curve_a, curve_b
    return (
        _command(alloc_s, 0, n, a, b),
        _command(alloc_s, 1, n, a, b),
        _command(alloc_s, 2, n, a, b),
        _command(alloc_s, 3, n, a, b),
        _command(alloc_s, 4, n, a, b),
        _command(alloc_s, 5, n, a, b),
        _command(alloc_s, 6, n, a, b),
        _command(alloc_s, 7, n, a, b),
        flags,
    )

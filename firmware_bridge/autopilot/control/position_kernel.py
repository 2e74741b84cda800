"""The position controller's step as one compiled function (docs/speed.md §4).

position.py's PositionControl keeps its state and configuration in two flat float vectors
(layouts below) and calls `position_target` once per step; the control cascade
(cascade_kernel.py) calls the same function from its own compiled step. The arithmetic is
position.py's (PX4's PositionControl), in the same order, so a flight is the same to the bit
compiled or not (SITL_JIT=0: the same code as plain Python on lists).

Frames and units as position.py: NED world, m, m/s, m/s^2, thrust in fractions of full thrust,
NaN where a component is not controlled.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.jit import jit

GRAVITY_M_S2 = 9.80665  # PX4's CONSTANTS_ONE_G
MIN_THRUST = 10e-4  # PX4: keeps the thrust vector long enough to infer an attitude
FAILSAFE_DESCENT_ACC_M_S2 = 0.3  # PX4: blind descent a bit below hover thrust
NAN = math.nan

# ---- state vector (PositionControl.s) ----
VEL_INT = 0  # velocity integrator, m/s^2 (3)
HAS_PREV = 3  # 1.0 once a velocity was seen since the last restart
VEL_PREV = 4  # that velocity (3)
VEL_DOT = 7  # low-passed velocity derivative (3)
VEL_SP = 10  # the last velocity setpoint (3)
ACC_SP = 13  # the last acceleration setpoint (3)
THRUST_NED = 16  # the last thrust vector (3)
FAILSAFE = 19  # 1.0 while PX4's failsafe setpoint is flown
DT = 20  # the step the derivative filter's alpha is for (0: none yet)
ALPHA = 21
Q_SP = 22  # the attitude setpoint of the last step (4), FRD -> NED
THRUST_SP = 26  # its collective thrust
YAW_FF = 27  # its yaw-rate feed-forward, rad/s
STATE_SIZE = 28

# ---- configuration vector (PositionControl.c): PositionControlConfig's fields in order ----
POS_P_XY, POS_P_Z, VEL_P_XY, VEL_I_XY, VEL_D_XY, VEL_P_Z, VEL_I_Z, VEL_D_Z = range(8)
VEL_MAX_XY, VEL_MAX_UP, VEL_MAX_DN, HOVER, THR_MIN, THR_MAX, THR_XY_MARGIN, TILT_MAX = range(8, 16)
CUTOFF_HZ, LAND_SPEED, SIN_TILT_MAX, COS_TILT_MAX = range(16, 20)
CONFIG_SIZE = 20

TARGET_SIG = "UniTuple(float64, 7)(float64[:], float64[:], float64" + ", float64" * 18 + ", boolean)"


@jit("UniTuple(float64, 2)(float64, float64, float64, float64, float64)")
def constrain_xy(v0x: float, v0y: float, v1x: float, v1y: float, vmax: float) -> tuple[float, float]:
    """PX4's ControlMath::constrainXY: v0 + v1 limited to vmax, v0 (the priority) kept as far as possible."""
    sx, sy = v0x + v1x, v0y + v1y
    if sx * sx + sy * sy <= vmax * vmax:
        return sx, sy
    n0 = math.sqrt(v0x * v0x + v0y * v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    dx, dy = v1x - v0x, v1y - v0y
    if dx * dx + dy * dy < 1e-6:
        return v0x / n0 * vmax, v0y / n0 * vmax
    n1 = math.sqrt(v1x * v1x + v1y * v1y)
    ux, uy = v1x / n1, v1y / n1
    if n0 < 0.001:
        return ux * vmax, uy * vmax
    m = ux * v0x + uy * v0y
    c = v0x * v0x + v0y * v0y - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return v0x + ux * s, v0y + uy * s


@jit("UniTuple(float64, 4)(float64, float64, float64, float64)")
def thrust_to_attitude(tx: float, ty: float, tz: float, yaw: float) -> tuple[float, float, float, float]:
    """PX4's bodyzToAttitude: quaternion (FRD -> NED) with body z opposite the NED thrust, at the given yaw."""
    bx, by, bz = -tx, -ty, -tz
    n2 = bx * bx + by * by + bz * bz
    if n2 < 1.1920929e-07:
        bx, by, bz = 0.0, 0.0, 1.0
    else:
        n = 1.0 / math.sqrt(n2)
        bx, by, bz = bx * n, by * n, bz * n
    cy, sy = math.cos(yaw), math.sin(yaw)
    # body x = y_C x body_z with y_C = (-sin yaw, cos yaw, 0)
    xx, xy, xz = cy * bz, sy * bz, -sy * by - cy * bx
    if bz < 0.0:  # keep the nose forward upside down
        xx, xy, xz = -xx, -xy, -xz
    if abs(bz) < 1e-6:
        xx, xy, xz = 0.0, 0.0, 1.0
    n = 1.0 / math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx * n, xy * n, xz * n
    yx, yy, yz = by * xz - bz * xy, bz * xx - bx * xz, bx * xy - by * xx
    # the rotation matrix with columns body x, y, z as a unit quaternion (w >= 0): Shepperd's
    # method and the normalization of sitl.rotation.matrix_to_quat, the same operations
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = xx, yx, bx, xy, yy, by, xz, yz, bz
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        qw, qx, qy, qz = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        qw, qx, qy, qz = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        qw, qx, qy, qz = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        qw, qx, qy, qz = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if qw < 0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw / n, qx / n, qy / n, qz / n


@jit("boolean(float64, float64, float64, float64, float64, float64" + ", float64" * 9 + ")")
def input_valid(
    p0: float,
    p1: float,
    p2: float,
    v0: float,
    v1: float,
    v2: float,
    psx: float,
    psy: float,
    psz: float,
    vsx: float,
    vsy: float,
    vsz: float,
    asx: float,
    asy: float,
    asz: float,
) -> bool:
    """PX4's PositionControl::_inputValid (the velocity derivative is finite whenever the velocity is)."""
    px, py, pz = psx == psx, psy == psy, psz == psz  # which components are set (not NaN)
    vx, vy, vz = vsx == vsx, vsy == vsy, vsz == vsz
    ax, ay, az = asx == asx, asy == asy, asz == asz
    if not ((px or vx or ax) and (py or vy or ay) and (pz or vz or az)):
        return False  # an axis with nothing to follow
    if px != py or vx != vy or ax != ay:
        return False  # x and y come in pairs
    if (px and p0 != p0) or (py and p1 != p1) or (pz and p2 != p2):
        return False  # a position to hold that is not known
    return not ((vx and v0 != v0) or (vy and v1 != v1) or (vz and v2 != v2))


@jit(TARGET_SIG)
def position_target(
    s: Any,
    c: Any,
    dt: float,
    p0: float,
    p1: float,
    p2: float,
    v0: float,
    v1: float,
    v2: float,
    yaw_now: float,
    psx: float,
    psy: float,
    psz: float,
    vfx: float,
    vfy: float,
    vfz: float,
    afx: float,
    afy: float,
    afz: float,
    yaw_sp: float,
    yaw_rate_sp: float,
    landed: bool,
) -> tuple[float, float, float, float, float, float, float]:
    """One position-control step (position.py's attitude_target): state s and configuration c
    (layouts above), the estimate (NaN where invalid), the current yaw, the trajectory setpoint.
    Returns (q_sp w, x, y, z, thrust, yaw-rate feed-forward, 1.0 if the failsafe setpoint was
    just entered else 0.0); the step's setpoints are also left in s."""
    # ---- PX4's BlockDerivative: finite difference of the velocity, first-order low pass ----
    if s[DT] != dt:
        fc = c[CUTOFF_HZ]
        b = 2.0 * math.pi * fc * dt
        s[DT] = dt
        s[ALPHA] = b / (1.0 + b) if fc > 0.0 else 1.0
    ddx, ddy, ddz = s[VEL_DOT], s[VEL_DOT + 1], s[VEL_DOT + 2]
    had_prev = s[HAS_PREV] != 0.0
    qx0, qy0, qz0 = s[VEL_PREV], s[VEL_PREV + 1], s[VEL_PREV + 2]
    s[HAS_PREV] = 1.0
    s[VEL_PREV], s[VEL_PREV + 1], s[VEL_PREV + 2] = v0, v1, v2
    if had_prev:
        a = s[ALPHA]
        k = 1.0 / dt
        rx, ry, rz = (v0 - qx0) * k, (v1 - qy0) * k, (v2 - qz0) * k
        # a NaN difference: the state (re)appears, its derivative starts from rest
        ddx = ddx + a * (rx - ddx) if rx == rx else 0.0
        ddy = ddy + a * (ry - ddy) if ry == ry else 0.0
        ddz = ddz + a * (rz - ddz) if rz == rz else 0.0
        s[VEL_DOT], s[VEL_DOT + 1], s[VEL_DOT + 2] = ddx, ddy, ddz

    entered = 0.0
    if not input_valid(p0, p1, p2, v0, v1, v2, psx, psy, psz, vfx, vfy, vfz, afx, afy, afz):
        if s[FAILSAFE] == 0.0:
            entered = 1.0
        s[FAILSAFE] = 1.0
        # PX4's MulticopterPositionControl::failsafe
        psx, psy, psz = NAN, NAN, NAN
        vfx, vfy, vfz = NAN, NAN, NAN
        afx, afy, afz = NAN, NAN, NAN
        if v0 == v0 and v1 == v1:
            vfx = vfy = 0.0
        else:
            afx = afy = 0.0
            vfz = c[LAND_SPEED]
        if v2 == v2:
            if vfz != vfz:
                vfz = 0.0
        else:
            vfz = NAN
            afz = FAILSAFE_DESCENT_ACC_M_S2
    else:
        s[FAILSAFE] = 0.0
    if landed:
        s[VEL_INT], s[VEL_INT + 1], s[VEL_INT + 2] = 0.0, 0.0, 0.0

    # ---- position P -> velocity setpoint (PX4 _positionControl) ----
    kxy, kz = c[POS_P_XY], c[POS_P_Z]
    pvx = (psx - p0) * kxy
    pvy = (psy - p1) * kxy
    pvz = (psz - p2) * kz
    # PX4's addIfNotNan(sp, add): sp + add if both are numbers, add if sp is NaN, else sp
    vsx = (vfx + pvx if pvx == pvx else vfx) if vfx == vfx else pvx
    vsy = (vfy + pvy if pvy == pvy else vfy) if vfy == vfy else pvy
    vsz = (vfz + pvz if pvz == pvz else vfz) if vfz == vfz else pvz
    if pvx != pvx:
        pvx = 0.0
    if pvy != pvy:
        pvy = 0.0
    if vsx == vsx and vsy == vsy:
        vsx, vsy = constrain_xy(pvx, pvy, vsx - pvx, vsy - pvy, c[VEL_MAX_XY])
    if vsz == vsz:
        up, dn = c[VEL_MAX_UP], c[VEL_MAX_DN]
        vsz = -up if vsz < -up else dn if vsz > dn else vsz
    s[VEL_SP], s[VEL_SP + 1], s[VEL_SP + 2] = vsx, vsy, vsz

    # ---- velocity PID -> acceleration (PX4 _velocityControl) ----
    ix, iy, iz = s[VEL_INT], s[VEL_INT + 1], s[VEL_INT + 2]
    pxy, pz, dxy, dz = c[VEL_P_XY], c[VEL_P_Z], c[VEL_D_XY], c[VEL_D_Z]
    ex, ey, ez = vsx - v0, vsy - v1, vsz - v2  # NaN where not velocity-controlled
    ax, ay, az = ex * pxy + ix - ddx * dxy, ey * pxy + iy - ddy * dxy, ez * pz + iz - ddz * dz
    asx = (afx + ax if ax == ax else afx) if afx == afx else ax  # addIfNotNan again
    asy = (afy + ay if ay == ay else afy) if afy == afy else ay
    asz = (afz + az if az == az else afz) if afz == afz else az
    s[ACC_SP], s[ACC_SP + 1], s[ACC_SP + 2] = asx, asy, asz

    # ---- acceleration -> thrust (PX4 _accelerationControl) ----
    hover = c[HOVER]
    thr_min = c[THR_MIN]
    if landed or thr_min < MIN_THRUST:  # max(MPC_THR_MIN, MIN_THRUST) in the air, as Python's max
        thr_min = MIN_THRUST
    thr_max = c[THR_MAX]
    bx, by, bz = -asx, -asy, GRAVITY_M_S2
    n = 1.0 / math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx * n, by * n, bz * n
    # limit the tilt of body z from NED up... (PX4 limitTilt against (0, 0, 1))
    tilt = math.acos(bz if bz < 1.0 else 1.0)
    if tilt > c[TILT_MAX]:
        rx, ry = bx, by
        rn2 = rx * rx + ry * ry
        if rn2 < 1.1920929e-07:
            rx, ry, rn2 = 1.0, 0.0, 1.0
        rn = 1.0 / math.sqrt(rn2)
        st = c[SIN_TILT_MAX]
        bx, by, bz = st * rx * rn, st * ry * rn, c[COS_TILT_MAX]
    collective = (asz * (hover / GRAVITY_M_S2) - hover) / bz
    if collective > -thr_min:
        collective = -thr_min
    tx, ty, tz = bx * collective, by * collective, bz * collective

    # vertical anti-windup: stop integrating into a thrust limit
    if (tz >= -thr_min and ez >= 0.0) or (tz <= -thr_max and ez <= 0.0):
        ez = 0.0

    # vertical priority with a horizontal margin
    txy = math.sqrt(tx * tx + ty * ty)
    tmax2 = thr_max * thr_max
    margin = txy if txy < c[THR_XY_MARGIN] else c[THR_XY_MARGIN]
    tz_max2 = tmax2 - margin * margin
    tz_lim = -math.sqrt(tz_max2) if tz_max2 > 0.0 else 0.0
    if tz < tz_lim:
        tz = tz_lim
    txy_max2 = tmax2 - tz * tz
    txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
    if txy > txy_max:
        k = txy_max / txy
        tx, ty = tx * k, ty * k
    s[THRUST_NED], s[THRUST_NED + 1], s[THRUST_NED + 2] = tx, ty, tz

    # horizontal tracking anti-windup (Rundqwist): feed back what the saturation removed
    g_per_thrust = GRAVITY_M_S2 / hover
    prx, pry = tx * g_per_thrust, ty * g_per_thrust
    if asx == asx and asy == asy and asx * asx + asy * asy > prx * prx + pry * pry:
        arw = 2.0 / pxy if pxy > 0.0 else 0.0
        ex -= arw * (asx - prx)
        ey -= arw * (asy - pry)
    if ex != ex:
        ex = 0.0
    if ey != ey:
        ey = 0.0
    if ez != ez:
        ez = 0.0
    if not landed:
        iz += ez * c[VEL_I_Z] * dt
        g = GRAVITY_M_S2
        s[VEL_INT] = ix + ex * c[VEL_I_XY] * dt
        s[VEL_INT + 1] = iy + ey * c[VEL_I_XY] * dt
        s[VEL_INT + 2] = -g if iz < -g else g if iz > g else iz

    # ---- attitude: body z opposite the thrust, body x towards the yaw setpoint ----
    yaw = yaw_sp if yaw_sp == yaw_sp else yaw_now
    yaw_rate = yaw_rate_sp if yaw_rate_sp == yaw_rate_sp else 0.0
    qw, qx, qy, qz = thrust_to_attitude(tx, ty, tz, yaw)
    thrust = math.sqrt(tx * tx + ty * ty + tz * tz)
    s[Q_SP], s[Q_SP + 1], s[Q_SP + 2], s[Q_SP + 3] = qw, qx, qy, qz
    s[THRUST_SP], s[YAW_FF] = thrust, yaw_rate
    return qw, qx, qy, qz, thrust, yaw_rate, entered

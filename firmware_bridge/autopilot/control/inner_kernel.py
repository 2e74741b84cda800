"""The attitude and rate controllers' steps as compiled functions (docs/speed.md §4).

attitude.py's AttitudeControl and rate.py's RateControl keep their configuration (and the rate
controller its state) in flat float vectors (layouts below) and call these functions; the
cascade (cascade_kernel.py) calls them from its own compiled step. The arithmetic is theirs
(PX4's AttitudeControl and RateControl), in the same order, so compiled and plain Python
(SITL_JIT=0) fly the same bits. Quaternions (w, x, y, z) FRD -> NED, rates FRD rad/s, torque
normalized.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.jit import jit

I_FACTOR_RATE_RAD_S = math.radians(400.0)  # PX4: the I gain fades with the rate error over this

# ---- attitude configuration vector (AttitudeControl.c) ----
YAW_WEIGHT = 0  # MC_YAW_WEIGHT clamped to [0, 1]
GAINS = 1  # roll, pitch, yaw P (yaw divided by the weight) (3)
RATE_LIMITS = 4  # rad/s (3)
ATT_CONFIG_SIZE = 7

# ---- rate state vector (RateControl.s) ----
INTEGRAL = 0  # (3)
HAS_PREV = 3  # 1.0 once a rate was seen since the last restart
PREV_RATE = 4  # (3)
BIQUAD = 7  # direct-form-II delay elements, two per axis (6)
HAS_YAW_OUT = 13
YAW_OUT = 14  # the low-passed yaw torque
ANGULAR_ACCEL = 15  # the filtered rate derivative of the last step, rad/s^2 (3)
RATE_SP = 18  # the rate setpoint of the last cascade step (3), and its thrust
THRUST_SP = 21
TORQUE = 22  # the torque of the last cascade step (3)
RATE_STATE_SIZE = 25

# ---- rate configuration vector (RateControl.c) ----
KP, KI, KD, KFF, INT_LIM = 0, 3, 6, 9, 12  # per axis (3 each), K folded into P, I and D
HAS_LPF = 15  # 1.0 when the rate-derivative low pass is on
LPF = 16  # its b0, b1, b2, a1, a2
YAW_ALPHA = 21  # the yaw-torque low pass
RATE_CONFIG_SIZE = 22


@jit(
    "UniTuple(float64, 3)(float64[:], float64, float64, float64, float64, float64, float64, float64, float64, float64)"
)
def attitude_rates(
    c: Any, qw: float, qx: float, qy: float, qz: float, dw: float, dx: float, dy: float, dz: float, yaw_ff: float
) -> tuple[float, float, float]:
    """Body-rate setpoint (FRD, rad/s) from the attitude q and its setpoint q_sp (attitude.py's update)."""
    n = dw * dw + dx * dx + dy * dy + dz * dz
    if n != 1.0:
        n = 1.0 / math.sqrt(n)
        dw, dx, dy, dz = dw * n, dx * n, dy * n, dz * n
    # thrust axes (body z in NED) of the attitude and of its setpoint
    ex, ey, ez = 2.0 * (qw * qy + qx * qz), 2.0 * (qy * qz - qw * qx), qw * qw - qx * qx - qy * qy + qz * qz
    fx, fy, fz = 2.0 * (dw * dy + dx * dz), 2.0 * (dy * dz - dw * dx), dw * dw - dx * dx - dy * dy + dz * dz
    # qd_red: the shortest rotation from e to f (PX4's Quaternion(src, dst))
    cx, cy, cz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
    dot = ex * fx + ey * fy + ez * fz
    if cx * cx + cy * cy + cz * cz < 1e-10 and dot < 0.0:
        ax, ay, az = abs(ex), abs(ey), abs(ez)
        if ax < ay:
            if ax < az:
                cx, cy, cz = 0.0, ez, -ey
            else:
                cx, cy, cz = ey, -ex, 0.0
        elif ay < az:
            cx, cy, cz = -ez, 0.0, ex
        else:
            cx, cy, cz = ey, -ex, 0.0
        rw = 0.0
    else:
        rw = dot + math.sqrt((ex * ex + ey * ey + ez * ez) * (fx * fx + fy * fy + fz * fz))
    n = 1.0 / math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
    rw, rx, ry, rz = rw * n, cx * n, cy * n, cz * n
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        rw, rx, ry, rz = dw, dx, dy, dz  # opposite thrust axes: full attitude control
    else:  # qd_red *= q: a world-frame tilt correction applied to the current attitude
        rw, rx, ry, rz = (
            rw * qw - rx * qx - ry * qy - rz * qz,
            rw * qx + rx * qw + ry * qz - rz * qy,
            rw * qy - rx * qz + ry * qw + rz * qx,
            rw * qz + rx * qy - ry * qx + rz * qw,
        )
    # the yaw rest q_mix = qd_red^-1 * qd, a rotation about body z, scaled by the yaw weight
    mw = rw * dw + rx * dx + ry * dy + rz * dz
    mz = rw * dz - rx * dy + ry * dx - rz * dw
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = 1.0 if mw > 1.0 else mw
    mz = -1.0 if mz < -1.0 else 1.0 if mz > 1.0 else mz
    yw = c[YAW_WEIGHT]
    sw, sz = math.cos(yw * math.acos(mw)), math.sin(yw * math.asin(mz))
    # qd = qd_red * (sw, 0, 0, sz)
    tw, tx, ty, tz = rw * sw - rz * sz, rx * sw + ry * sz, ry * sw - rx * sz, rz * sw + rw * sz
    # qe = q^-1 * qd; error vector 2 sign(qe_w) qe_xyz
    ew = qw * tw + qx * tx + qy * ty + qz * tz
    e1 = qw * tx - qx * tw - qy * tz + qz * ty
    e2 = qw * ty + qx * tz - qy * tw - qz * tx
    e3 = qw * tz - qx * ty + qy * tx - qz * tw
    s = 2.0 if ew >= 0.0 else -2.0
    r0, r1, r2 = s * e1 * c[GAINS], s * e2 * c[GAINS + 1], s * e3 * c[GAINS + 2]
    if yaw_ff == yaw_ff and yaw_ff != 0.0:
        # NED down in FRD (third row of R) times the yaw rate
        y = yaw_ff
        r0 += 2.0 * (qx * qz - qw * qy) * y
        r1 += 2.0 * (qy * qz + qw * qx) * y
        r2 += (qw * qw - qx * qx - qy * qy + qz * qz) * y
    lr, lp, ly = c[RATE_LIMITS], c[RATE_LIMITS + 1], c[RATE_LIMITS + 2]
    return (
        -lr if r0 < -lr else lr if r0 > lr else r0,
        -lp if r1 < -lp else lp if r1 > lp else r1,
        -ly if r2 < -ly else ly if r2 > ly else r2,
    )


@jit("float64(float64, float64, float64, float64, float64, boolean, boolean)")
def integrate(integ: float, e: float, dt: float, ki: float, lim: float, sat_pos: bool, sat_neg: bool) -> float:
    """One axis of the rate integrator: frozen towards a saturated side, faded for large errors, clamped."""
    if sat_pos and e > 0.0:
        e = 0.0
    if sat_neg and e < 0.0:
        e = 0.0
    f = e / I_FACTOR_RATE_RAD_S
    f = 1.0 - f * f
    if f < 0.0:
        f = 0.0
    v = integ + f * ki * e * dt
    if v != v:  # PX4 keeps the old value on NaN
        return integ
    return -lim if v < -lim else lim if v > lim else v


@jit(
    "UniTuple(float64, 3)(float64[:], float64[:], float64, float64, float64, float64, float64, float64, float64,"
    " boolean, boolean, boolean, boolean, boolean, boolean, boolean)"
)
def rate_torque(
    s: Any,
    c: Any,
    dt: float,
    wx: float,
    wy: float,
    wz: float,
    sx: float,
    sy: float,
    sz: float,
    landed: bool,
    px: bool,
    py: bool,
    pz: bool,
    nx: bool,
    ny: bool,
    nz: bool,
) -> tuple[float, float, float]:
    """Normalized torque (FRD) for the measured and desired body rates (rate.py's update), with
    the allocator's saturation flags (p: positive side, n: negative) of the previous step."""
    if s[HAS_PREV] == 0.0:
        ax = ay = az = 0.0
    else:
        k = 1.0 / dt
        ax, ay, az = (wx - s[PREV_RATE]) * k, (wy - s[PREV_RATE + 1]) * k, (wz - s[PREV_RATE + 2]) * k
        if c[HAS_LPF] != 0.0:  # direct form II, as PX4's LowPassFilter2p
            b0, b1, b2, a1, a2 = c[LPF], c[LPF + 1], c[LPF + 2], c[LPF + 3], c[LPF + 4]
            z0, z1 = s[BIQUAD], s[BIQUAD + 1]
            d0 = ax - z0 * a1 - z1 * a2
            ax = d0 * b0 + z0 * b1 + z1 * b2
            s[BIQUAD], s[BIQUAD + 1] = d0, z0
            z0, z1 = s[BIQUAD + 2], s[BIQUAD + 3]
            d0 = ay - z0 * a1 - z1 * a2
            ay = d0 * b0 + z0 * b1 + z1 * b2
            s[BIQUAD + 2], s[BIQUAD + 3] = d0, z0
            z0, z1 = s[BIQUAD + 4], s[BIQUAD + 5]
            d0 = az - z0 * a1 - z1 * a2
            az = d0 * b0 + z0 * b1 + z1 * b2
            s[BIQUAD + 4], s[BIQUAD + 5] = d0, z0
    s[HAS_PREV] = 1.0
    s[PREV_RATE], s[PREV_RATE + 1], s[PREV_RATE + 2] = wx, wy, wz
    s[ANGULAR_ACCEL], s[ANGULAR_ACCEL + 1], s[ANGULAR_ACCEL + 2] = ax, ay, az
    ex, ey, ez = sx - wx, sy - wy, sz - wz
    ix, iy, iz = s[INTEGRAL], s[INTEGRAL + 1], s[INTEGRAL + 2]
    tx = c[KP] * ex + ix - c[KD] * ax + c[KFF] * sx
    ty = c[KP + 1] * ey + iy - c[KD + 1] * ay + c[KFF + 1] * sy
    tz = c[KP + 2] * ez + iz - c[KD + 2] * az + c[KFF + 2] * sz
    if not landed:
        s[INTEGRAL] = integrate(ix, ex, dt, c[KI], c[INT_LIM], px, nx)
        s[INTEGRAL + 1] = integrate(iy, ey, dt, c[KI + 1], c[INT_LIM + 1], py, ny)
        s[INTEGRAL + 2] = integrate(iz, ez, dt, c[KI + 2], c[INT_LIM + 2], pz, nz)
    if s[HAS_YAW_OUT] != 0.0:
        y = s[YAW_OUT]
        tz = y + c[YAW_ALPHA] * (tz - y)
    s[HAS_YAW_OUT] = 1.0
    s[YAW_OUT] = tz
    return tx, ty, tz

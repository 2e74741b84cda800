"""The estimator's IMU step as one compiled function (docs/speed.md §4).

estimator.py's `_imu` calls `imu_step` for the usual sample (attitude initialised, gyro and
accelerometer both present): the gyro propagates the quaternion, the specific force rotated to
NED predicts the per-axis position and velocity and the IMU history's next increments, and
without GPS tilt aiding the gravity reference gives the next tilt correction and the gyro-bias
step. It is estimator.py's and estimator_math.py's arithmetic in the same order (so the estimate
is the same to the bit compiled or with SITL_JIT=0); the state stays in the estimator, passed in
and handed back as floats. Frames and units as estimator.py: FRD body, NED, m, m/s, rad, rad/s.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.jit import jit

V3 = "UniTuple(float64, 3)"
V6 = "UniTuple(float64, 6)"
IMU_SIG = (
    f"Tuple((UniTuple(float64, 4), {V3}, {V3}, float64, {V3}, {V6}, {V6}))(float64, {V3}, {V3}, boolean, boolean,"
    f" UniTuple(float64, 4), {V3}, {V3}, {V6}, {V6}, boolean, boolean, boolean, UniTuple(float64, 7))"
)

# the result, tuples the estimator keeps as they come: q (4), rate (3), correction (3), accel
# weight, bias (3), nav (6), history increments (6)
Q, RATE, CORR, WEIGHT, BIAS, NAV, HIST = 0, 1, 2, 3, 4, 5, 6


@jit(IMU_SIG)
def imu_step(
    dt: float,
    gyr: tuple[float, float, float],
    f: tuple[float, float, float],
    has_gyro: bool,
    has_accel: bool,
    q: tuple[float, float, float, float],
    bias: tuple[float, float, float],
    corr: tuple[float, float, float],
    nav: tuple[float, float, float, float, float, float],
    last: tuple[float, float, float, float, float, float],
    has_last: bool,
    tilt_from_gravity: bool,
    aligning: bool,
    cfg: tuple[float, float, float, float, float, float, float],
) -> tuple[Any, ...]:
    """One IMU sample dt s after the last: gyro (rad/s) and specific force (m/s^2) FRD, and
    whether the sample has each (without the gyro the attitude stays, without the accelerometer
    the prediction has no acceleration and there is no tilt correction); the
    quaternion, gyro bias and pending tilt correction; nav = (pos, vel) north, east, down; the
    newest history increments (VN, VE, VD, PN, PE, PD), if any; whether gravity is the tilt
    reference and whether the alignment gains apply; cfg = (g, accel gate full, accel gate zero
    (m/s^2), tilt gain, bias gain, align gain, bias limit). Returns the result layout above (nested
    tuples: numba builds them, so the caller keeps them without unpacking)."""
    g, gate_lo, gate_hi, tilt_kp, bias_ki, align_gain, bias_lim = cfg
    w, x, y, z = q
    bx, by, bz = bias
    gx, gy, gz = gyr
    wx, wy, wz = gx - bx, gy - by, gz - bz
    if has_gyro and dt > 0.0:
        cx, cy, cz = corr
        ax, ay, az = (wx + cx) * dt, (wy + cy) * dt, (wz + cz) * dt
        th2 = ax * ax + ay * ay + az * az
        if th2 > 1e-12:
            th = math.sqrt(th2)
            s = math.sin(0.5 * th) / th
            c = math.cos(0.5 * th)
        else:
            s, c = 0.5, 1.0 - th2 * 0.125
        dx, dy, dz = ax * s, ay * s, az * s
        w, x, y, z = (
            w * c - x * dx - y * dy - z * dz,
            w * dx + x * c + y * dz - z * dy,
            w * dy - x * dz + y * c + z * dx,
            w * dz + x * dy - y * dx + z * c,
        )
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * n, x * n, y * n, z * n
    fx, fy, fz = f
    # R (FRD -> NED) of the propagated quaternion
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx_, wy_, wz_ = x * y, x * z, y * z, w * x, w * y, w * z
    r20, r21, r22 = 2.0 * (xz - wy_), 2.0 * (yz + wx_), 1.0 - 2.0 * (xx + yy)
    an = (1.0 - 2.0 * (yy + zz)) * fx + 2.0 * (xy - wz_) * fy + 2.0 * (xz + wy_) * fz
    ae = 2.0 * (xy + wz_) * fx + (1.0 - 2.0 * (xx + zz)) * fy + 2.0 * (yz - wx_) * fz
    ad = r20 * fx + r21 * fy + r22 * fz + g
    if not has_accel:
        an = ae = ad = 0.0
    # predict (estimator_math.predict): per-axis position and velocity, and the history entry
    pn, vn, pe, ve, pd, vd = nav
    hdt2 = 0.5 * dt * dt
    pn += vn * dt + an * hdt2
    vn += an * dt
    pe += ve * dt + ae * hdt2
    ve += ae * dt
    pd += vd * dt + ad * hdt2
    vd += ad * dt
    h0 = h1 = h2 = h3 = h4 = h5 = 0.0
    if has_last:
        lvn, lve, lvd, lpn, lpe, lpd = last
        h0, h1, h2 = lvn + an * dt, lve + ae * dt, lvd + ad * dt
        h3, h4, h5 = lpn + lvn * dt + an * hdt2, lpe + lve * dt + ae * hdt2, lpd + lvd * dt + ad * hdt2
    # tilt from gravity, only without GPS aiding and while |f| is close to g
    cx, cy, cz = 0.0, 0.0, 0.0
    wgt = 0.0
    if tilt_from_gravity and has_gyro and has_accel:
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        dev = abs(fn - g)
        wgt = 1.0 if dev <= gate_lo else (gate_hi - dev) / (gate_hi - gate_lo) if dev < gate_hi else 0.0
        if wgt > 0.0:
            k = -1.0 / fn  # measured down direction in FRD: -f / |f|
            mx, my, mz = fx * k, fy * k, fz * k
            # e = measured x estimated down (r20, r21, r22): the body rotation that aligns them
            ex, ey, ez = my * r22 - mz * r21, mz * r20 - mx * r22, mx * r21 - my * r20
            kp, ki = tilt_kp, bias_ki
            if aligning:
                kp, ki = kp * align_gain, 0.0
            kp *= wgt
            cx, cy, cz = kp * ex, kp * ey, kp * ez
            if ki > 0.0:  # estimator_math.integrate_bias: b -= k e, clamped per axis
                kb = ki * wgt * dt
                v = bx - kb * ex
                bx = bias_lim if v > bias_lim else -bias_lim if v < -bias_lim else v
                v = by - kb * ey
                by = bias_lim if v > bias_lim else -bias_lim if v < -bias_lim else v
                v = bz - kb * ez
                bz = bias_lim if v > bias_lim else -bias_lim if v < -bias_lim else v
    return (
        (w, x, y, z),
        (wx, wy, wz),
        (cx, cy, cz),
        wgt,
        (bx, by, bz),
        (pn, vn, pe, ve, pd, vd),
        (h0, h1, h2, h3, h4, h5),
    )

"""The estimator's arithmetic: scalar Kalman steps on a (position, velocity, offset) axis and quaternion helpers.

Plain functions on floats and lists (no numpy: the estimator runs at IMU rate in pure Python);
quaternions are (w, x, y, z) rotating body FRD into NED, angles in radians.
"""

from __future__ import annotations

import math
from collections import deque

from .types import Quat, Vec3

_TWO_PI = 2.0 * math.pi

# (t_us, VN, VE, VD, PN, PE, PD): IMU-integrated velocity (m/s) and position (m) increments, NED
HistoryEntry = tuple[int, float, float, float, float, float, float]
History = deque[HistoryEntry]


def propagate(p: list[float], dt: float, qa: float, qo: float) -> None:
    """P <- F P F^T + Q for state (pos, vel, offset), F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]].

    p is the symmetric 3x3 as [pp, pv, po, vv, vo, oo]; qa (m^2/s^3) is the white
    acceleration noise density, qo (m^2/s) the offset random walk; exact for any dt.
    """
    pp, pv, po, vv, vo, oo = p
    p[0] = min(pp + dt * (2.0 * pv + dt * vv) + qa * dt * dt * dt / 3.0, 1e8)
    p[1] = pv + dt * vv + 0.5 * qa * dt * dt
    p[2] = po + dt * vo
    p[3] = min(vv + qa * dt, 1e4)
    p[5] = oo + qo * dt


def fuse(p: list[float], x: list[float], h0: float, h1: float, h2: float, y: float, r: float, gate: float) -> bool:
    """Scalar Kalman update of x = (pos, vel, offset) with row H = (h0, h1, h2).

    y is the innovation, r the measurement variance; rejected (False, nothing changed)
    when y^2 > gate^2 S. gate <= 0 disables the check.
    """
    pp, pv, po, vv, vo, oo = p
    a0 = pp * h0 + pv * h1 + po * h2
    a1 = pv * h0 + vv * h1 + vo * h2
    a2 = po * h0 + vo * h1 + oo * h2
    s = h0 * a0 + h1 * a1 + h2 * a2 + r
    if gate > 0.0 and y * y > gate * gate * s:
        return False
    k0, k1, k2 = a0 / s, a1 / s, a2 / s
    x[0] += k0 * y
    x[1] += k1 * y
    x[2] += k2 * y
    p[0] = pp - k0 * a0
    p[1] = pv - k0 * a1
    p[2] = po - k0 * a2
    p[3] = vv - k1 * a1
    p[4] = vo - k1 * a2
    p[5] = oo - k2 * a2
    return True


def rotate_world(q: Quat, ax: float, ay: float, az: float) -> Quat:
    """q rotated by the small NED rotation vector (ax, ay, az) rad: exp(a) * q, normalised."""
    dx, dy, dz = 0.5 * ax, 0.5 * ay, 0.5 * az
    w, x, y, z = q
    nw = w - dx * x - dy * y - dz * z
    nx = dx * w + x + dy * z - dz * y
    ny = dy * w - dx * z + y + dz * x
    nz = dz * w + dx * y - dy * x + z
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (nw * n, nx * n, ny * n, nz * n)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % _TWO_PI - math.pi


def predict(
    xn: list[float],
    xe: list[float],
    xd: list[float],
    hist: History,
    t: int,
    dt: float,
    an: float,
    ae: float,
    ad: float,
) -> None:
    """Predict the per-axis (position, velocity) over dt with NED acceleration a; log the increments in hist."""
    hdt2 = 0.5 * dt * dt
    xn[0] += xn[1] * dt + an * hdt2
    xn[1] += an * dt
    xe[0] += xe[1] * dt + ae * hdt2
    xe[1] += ae * dt
    xd[0] += xd[1] * dt + ad * hdt2
    xd[1] += ad * dt
    if hist:
        _, vn, ve, vd, pn, pe, pd = hist[-1]
        hist.append(
            (
                t,
                vn + an * dt,
                ve + ae * dt,
                vd + ad * dt,
                pn + vn * dt + an * hdt2,
                pe + ve * dt + ae * hdt2,
                pd + vd * dt + ad * hdt2,
            )
        )
    else:
        hist.append((t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def integrate_bias(b: Vec3, lim: float, ex: float, ey: float, ez: float, k: float) -> Vec3:
    """Gyro bias b -= k e (e an FRD correction in rad), clamped to +-lim rad/s per axis: the new bias."""
    v = b[0] - k * ex
    bx = lim if v > lim else -lim if v < -lim else v
    v = b[1] - k * ey
    by = lim if v > lim else -lim if v < -lim else v
    v = b[2] - k * ez
    bz = lim if v > lim else -lim if v < -lim else v
    return (bx, by, bz)


def field_ne(q: Quat, m: Vec3) -> tuple[float, float]:
    """North and east components (T) of the FRD field m rotated to NED by q."""
    w, x, y, z = q
    mx, my, mz = m
    mn = (1.0 - 2.0 * (y * y + z * z)) * mx + 2.0 * (x * y - w * z) * my + 2.0 * (x * z + w * y) * mz
    me = 2.0 * (x * y + w * z) * mx + (1.0 - 2.0 * (x * x + z * z)) * my + 2.0 * (y * z - w * x) * mz
    return mn, me


def history_at(hist: History, t_m: int) -> HistoryEntry | None:
    """The newest history entry at or before t_m (None if t_m is older than the history)."""
    i = len(hist) - 1
    while i >= 0 and hist[i][0] > t_m:
        i -= 1
    return hist[i] if i >= 0 else None

"""Frames and rotations: world NED, body FRD, Z-Y-X (yaw, pitch, roll) Euler angles.

Every matrix here maps body FRD vectors into NED: v_ned = R v_frd, with
R = R3(psi) R2(theta) R1(phi) as in 000 eq 3-4 (001 eq 10 and eq 34 print the same
product matrix, although 001 eq 34 writes the elemental factors transposed).
Quaternions are Hamilton, scalar first (w, x, y, z), and rotate FRD into NED.
Angles are radians. Plain float tuples keep these cheap on the hot path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


class GimbalLockError(ValueError):
    """The Euler-rate map T^-1 does not exist at |theta| = pi/2."""


def euler_to_matrix(roll: float, pitch: float, yaw: float) -> Mat3:
    """R = R3(yaw) R2(pitch) R1(roll), the closed form of 000 eq 4."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return (
        (ct * cp, sf * st * cp - cf * sp, sf * sp + cf * st * cp),
        (ct * sp, cf * cp + sf * st * sp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


def matrix_to_euler_both(m: Mat3) -> tuple[Vec3, Vec3]:
    """Both (roll, pitch, yaw) solutions of a rotation matrix, as 001 section 3.

    For |R31| < 1 (001 case 1.1, eqs 12-20) the two solutions are returned, the one
    with |pitch| <= pi/2 first. At gimbal lock (R31 = -1 or +1, 001 cases 2.1/2.2)
    roll and yaw are coupled; both entries are the one solution with yaw = 0.
    """
    r31 = m[2][0]
    if abs(r31) < 1.0:
        t1 = -math.asin(r31)
        t2 = math.pi - t1
        sols = []
        for t in (t1, t2):
            c = math.cos(t)
            roll = math.atan2(m[2][1] / c, m[2][2] / c)
            yaw = math.atan2(m[1][0] / c, m[0][0] / c)
            sols.append((roll, _wrap_pi(t), yaw))
        return sols[0], sols[1]
    if r31 <= -1.0:  # pitch = +pi/2: R12 = sin(roll - yaw), R13 = cos(roll - yaw)
        sol = (math.atan2(m[0][1], m[0][2]), math.pi / 2, 0.0)
    else:  # pitch = -pi/2: R12 = -sin(roll + yaw), R13 = -cos(roll + yaw)
        sol = (math.atan2(-m[0][1], -m[0][2]), -math.pi / 2, 0.0)
    return sol, sol


def matrix_to_euler(m: Mat3) -> Vec3:
    """The (roll, pitch, yaw) with |pitch| <= pi/2 (yaw = 0 at gimbal lock)."""
    return matrix_to_euler_both(m)[0]


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def euler_rates_from_body_rates(roll: float, pitch: float, rate_frd: Vec3) -> Vec3:
    """d(roll, pitch, yaw)/dt = T^-1 (p, q, r), 000 eq 10 / 001 eq 33.

    p, q, r are body rates, not Euler-angle rates (001 section 4.2.2 equates them; it
    is a slip). T^-1 is singular at |pitch| = pi/2: raise rather than return inf.
    """
    ct = math.cos(pitch)
    if abs(ct) < 1e-9:
        raise GimbalLockError(f"Euler rates undefined at pitch = {pitch:.6f} rad (|pitch| = pi/2)")
    p, q, r = rate_frd
    sf, cf = math.sin(roll), math.cos(roll)
    tt = math.sin(pitch) / ct
    return (
        p + sf * tt * q + cf * tt * r,
        cf * q - sf * r,
        (sf * q + cf * r) / ct,
    )


def body_rates_from_euler_rates(roll: float, pitch: float, euler_rates: Vec3) -> Vec3:
    """(p, q, r) = T d(roll, pitch, yaw)/dt, 000 eq 9 (which prints gamma for theta)."""
    dr, dp, dy = euler_rates
    sf, cf = math.sin(roll), math.cos(roll)
    st, ct = math.sin(pitch), math.cos(pitch)
    return (dr - st * dy, cf * dp + sf * ct * dy, -sf * dp + cf * ct * dy)


def quat_to_matrix(q: Quat) -> Mat3:
    """Rotation matrix of a unit quaternion (w, x, y, z), FRD -> NED."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def matrix_to_quat(m: Mat3) -> Quat:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable everywhere)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    if q[0] < 0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return quat_normalize(q)


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion of R3(yaw) R2(pitch) R1(roll): q = qz(yaw) * qy(pitch) * qx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(q: Quat) -> Vec3:
    """(roll, pitch, yaw) of a unit quaternion, |pitch| <= pi/2, yaw = 0 at gimbal lock."""
    return matrix_to_euler(quat_to_matrix(q))


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """R(q) v: an FRD vector expressed in NED."""
    m = quat_to_matrix(q)
    return mat_vec(m, v)


def quat_rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """R(q)^T v: an NED vector expressed in FRD."""
    m = quat_to_matrix(q)
    return mat_t_vec(m, v)


def mat_vec(m: Mat3, v: Vec3) -> Vec3:
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )


def mat_t_vec(m: Mat3, v: Vec3) -> Vec3:
    return (
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    )


def mat_mul(a: Mat3, b: Mat3) -> Mat3:
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))  # type: ignore[return-value]


def transpose(m: Mat3) -> Mat3:
    return ((m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]), (m[0][2], m[1][2], m[2][2]))


def ned_to_frd(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """An NED vector in body FRD, R(q)^T v: quat_rotate_inverse's value, written out (no
    matrix built) for the sensors' per-sample use (docs/speed.md §5)."""
    w, x, y, z = q
    vn, ve, vd = v
    return (
        (1.0 - 2.0 * (y * y + z * z)) * vn + 2.0 * (x * y + w * z) * ve + 2.0 * (x * z - w * y) * vd,
        2.0 * (x * y - w * z) * vn + (1.0 - 2.0 * (x * x + z * z)) * ve + 2.0 * (y * z + w * x) * vd,
        2.0 * (x * z + w * y) * vn + 2.0 * (y * z - w * x) * ve + (1.0 - 2.0 * (x * x + y * y)) * vd,
    )

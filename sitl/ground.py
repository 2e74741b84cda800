"""Flat ground at the home altitude (down = 0), applied as a constraint after each step.

A constraint rather than a spring: a vehicle resting on the ground is put back exactly
where it was each step, so it neither jitters nor drifts, and a stiff spring would
force a tiny time step. The vehicle is 'supported' when the step would push it into
the ground: the contact then absorbs the vertical speed (inelastic touchdown), settles roll and
pitch onto its landing gear within a few tens of ms (with the body rates of that motion,
which the gyro measures), and applies Coulomb friction
to the horizontal velocity. When the rotors push it upwards it lifts off by itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .rotation import Quat, Vec3, quat_conjugate, quat_multiply, quat_normalize

GROUND_DOWN_M = 0.0
SETTLE_TIME_S = 0.05  # time constant of a tilted vehicle settling onto its gear
SETTLED_RAD = 1e-4  # below this tilt it is level


class ContactResult(NamedTuple):
    state: tuple[float, ...]  # the packed state (dynamics.py's layout)
    in_contact: bool
    supported: bool
    impact_speed_m_s: float  # vertical speed into the ground absorbed this step


def resolve_ground(
    x_prev: tuple[float, ...], x: tuple[float, ...], dt_s: float, friction: float, gravity_m_s2: float
) -> ContactResult:
    """Apply ground contact to the packed state x that a free step produced from x_prev."""
    if x[2] < GROUND_DOWN_M:
        return ContactResult(x, False, False, 0.0)
    vn, ve, vd = x[3], x[4], x[5]
    impact = vd if vd > 0.0 else 0.0
    if vd < 0.0:  # lifting off out of the ground plane: free apart from the height
        return ContactResult((x[0], x[1], GROUND_DOWN_M) + x[3:], True, False, impact)
    pn, pe = x[0], x[1]
    speed = math.hypot(vn, ve)
    slowdown = friction * gravity_m_s2 * dt_s
    if speed <= slowdown:  # static friction holds it where it stood
        pn, pe, vn, ve = x_prev[0], x_prev[1], 0.0, 0.0
    else:
        k = (speed - slowdown) / speed
        vn, ve = vn * k, ve * k
    q, rate_frd = _settle((x[6], x[7], x[8], x[9]), dt_s)
    state = (pn, pe, GROUND_DOWN_M, vn, ve, 0.0, *q, *rate_frd) + x[13:]
    return ContactResult(state, True, True, impact)


def _settle(q: Quat, dt_s: float) -> tuple[Quat, Vec3]:
    """Rotate the attitude q (w, x, y, z, body to NED) toward level on its gear, keeping the
    heading; returns (q, body rates FRD rad/s of that rotation).

    The tilt decays with SETTLE_TIME_S rather than vanishing in one step, and the body rates
    are the rotation's rates, so a gyro sees the vehicle settle and an attitude estimator
    follows it (an instant level with zero rates would leave the estimate at the touchdown tilt).
    """
    qw, qx, qy, qz = q
    if qx == 0.0 and qy == 0.0:
        return q, (0.0, 0.0, 0.0)
    n = math.sqrt(qw * qw + qz * qz)
    level = (qw / n, 0.0, 0.0, qz / n) if n > 1e-9 else (1.0, 0.0, 0.0, 0.0)
    ew, ex, ey, ez = quat_multiply(quat_conjugate(q), level)  # level = q * err, err in body axes
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    angle = 2.0 * math.atan2(s, ew)
    if angle < SETTLED_RAD:
        return level, (0.0, 0.0, 0.0)
    turn = angle * min(1.0, dt_s / SETTLE_TIME_S)
    ax, ay, az = ex / s, ey / s, ez / s
    h = math.sin(0.5 * turn)
    q = quat_normalize(quat_multiply(q, (math.cos(0.5 * turn), ax * h, ay * h, az * h)))
    w = turn / dt_s
    return q, (ax * w, ay * w, az * w)

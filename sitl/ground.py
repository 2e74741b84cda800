"""Flat ground at the home altitude (down = 0), applied as a constraint after each step.

A constraint rather than a spring: a vehicle resting on the ground is put back exactly
where it was each step, so it neither jitters nor drifts, and a stiff spring would
force a tiny time step. The vehicle is 'supported' when the step would push it into
the ground: the contact then absorbs the vertical speed (inelastic touchdown), levels
roll and pitch onto its landing gear, stops the body rates and applies Coulomb friction
to the horizontal velocity. When the rotors push it upwards it lifts off by itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

GROUND_DOWN_M = 0.0


class ContactResult(NamedTuple):
    state: tuple
    in_contact: bool
    supported: bool
    impact_speed_m_s: float  # vertical speed into the ground absorbed this step


def resolve_ground(x_prev: tuple, x: tuple, dt_s: float, friction: float, gravity_m_s2: float) -> ContactResult:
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
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    if qx != 0.0 or qy != 0.0:  # keep the heading (twist about down), drop the tilt
        n = math.sqrt(qw * qw + qz * qz)
        qw, qx, qy, qz = (qw / n, 0.0, 0.0, qz / n) if n > 1e-9 else (1.0, 0.0, 0.0, 0.0)
    state = (pn, pe, GROUND_DOWN_M, vn, ve, 0.0, qw, qx, qy, qz, 0.0, 0.0, 0.0) + x[13:]
    return ContactResult(state, True, True, impact)

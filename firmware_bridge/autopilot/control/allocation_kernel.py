"""The allocator's step as one compiled function (docs/speed.md §4): normalized torque and
thrust -> per-motor thrust fractions, PX4's sequential desaturation (allocation.py §3).

allocation.py's ControlAllocator builds its matrices once per configuration into a flat float
vector `m` (layout below) and keeps what a step reports in a state vector `s`; `allocate` does
allocation.py's arithmetic in the same order, so compiled and plain Python (SITL_JIT=0) give the
same bits. The state's motor slots double as the working vector of the desaturation.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.jit import jit

MAX_ROTORS = 8  # sitl.airframe allows 3..8 rotors
FLT_EPSILON = 1.1920929e-07
MIN_DESATURATION_ENTRY = 0.2  # PX4: weak actuators are not used to desaturate
MINIMUM_YAW_MARGIN = 0.15  # PX4 mixYaw: yaw may push motors 15 % above full before thrust drops
TORQUE_ACHIEVED_TOL_SQ = 1e-6  # PX4 torque_setpoint_achieved: |unallocated torque|^2 below this

# ---- matrix vector (ControlAllocator.m): a header, then ROTOR_STRIDE entries per rotor ----
COUNT, AIRMODE, FAST = 0, 1, 2  # rotors; PX4's MC_AIRMODE; 1.0: four rotors, airmode 0, none failed
HEADER = 3
MR, MP, MY, MT = 0, 1, 2, 3  # the normalized mix's roll, pitch, yaw and thrust-z columns
BR, BP, BY, BT = 4, 5, 6, 7  # the normalized effectiveness rows (control made by a motor)
ALIVE = 8  # 0.0 for a motor removed from the allocation
ROTOR_STRIDE = 9

# ---- state vector (ControlAllocator.s) ----
MOTORS = 0  # motor thrust fractions (MAX_ROTORS; NaN for a failed motor)
ALLOCATED = 8  # the torque the clipped outputs make (3), then their thrust
ALLOCATED_THRUST = 11
UNALLOCATED = 12  # requested minus allocated torque (3)
SAT_POS = 15  # the torque axes saturated on their positive side (3), then the negative (3)
SAT_NEG = 18
ACHIEVED = 21  # PX4's torque_setpoint_achieved
MOTOR_SATURATED = 22
WARNED = 23  # 1.0 once a non-finite control was replaced by 0
STATE_SIZE = 24

NONFINITE_WARNING = 1.0  # allocate's result when it just replaced a non-finite control


@jit("float64(float64[:], float64[:], int64, int64, float64, float64)")
def _gain(m: Any, u: Any, n: int, col: int, lo: float, hi: float) -> float:
    """PX4 computeDesaturationGain: the scale of column col that best brings u inside [lo, hi]."""
    k_min = 0.0
    k_max = 0.0
    for i in range(n):
        vi = m[HEADER + i * ROTOR_STRIDE + col]
        ui = u[MOTORS + i]
        if -MIN_DESATURATION_ENTRY < vi < MIN_DESATURATION_ENTRY:
            continue
        if ui < lo:
            k = (lo - ui) / vi
        elif ui > hi:
            k = (hi - ui) / vi
        else:
            continue
        if k < k_min:
            k_min = k
        if k > k_max:
            k_max = k
    return k_min + k_max


@jit("boolean(float64[:], int64, float64)")
def _inside(u: Any, n: int, hi: float) -> bool:
    """Every output within [0, hi] (the outputs are finite here)."""
    for i in range(n):
        ui = u[MOTORS + i]
        if ui < 0.0 or ui > hi:
            return False
    return True


@jit("void(float64[:], float64[:], int64, int64, boolean, float64)")
def _desaturate(m: Any, u: Any, n: int, col: int, increase_only: bool, hi: float) -> None:
    """PX4 desaturateActuators: move u along column col by the gain, then by half the residual gain."""
    if n == 0 or _inside(u, n, hi):
        return  # nothing saturated: the gain would be 0
    g = _gain(m, u, n, col, 0.0, hi)
    if g == 0.0 or (increase_only and g < 0.0):
        return
    for i in range(n):
        u[MOTORS + i] += g * m[HEADER + i * ROTOR_STRIDE + col]
    g = 0.5 * _gain(m, u, n, col, 0.0, hi)
    if g != 0.0:
        for i in range(n):
            u[MOTORS + i] += g * m[HEADER + i * ROTOR_STRIDE + col]


@jit("void(float64[:], float64, float64, float64, float64, float64, float64, float64, boolean)")
def _report(s: Any, r: float, p: float, y: float, ar: float, ap: float, ay: float, at: float, sat: bool) -> None:
    """Record the control the outputs make (allocated, unallocated, saturation flags)."""
    s[MOTOR_SATURATED] = 1.0 if sat else 0.0
    s[ALLOCATED], s[ALLOCATED + 1], s[ALLOCATED + 2] = ar, ap, ay
    s[ALLOCATED_THRUST] = -at
    dr, dp, dy = r - ar, p - ap, y - ay
    s[UNALLOCATED], s[UNALLOCATED + 1], s[UNALLOCATED + 2] = dr, dp, dy
    achieved = dr * dr + dp * dp + dy * dy < TORQUE_ACHIEVED_TOL_SQ
    s[ACHIEVED] = 1.0 if achieved else 0.0
    if achieved:
        for j in range(6):
            s[SAT_POS + j] = 0.0
    else:
        s[SAT_POS] = 1.0 if dr > FLT_EPSILON else 0.0
        s[SAT_POS + 1] = 1.0 if dp > FLT_EPSILON else 0.0
        s[SAT_POS + 2] = 1.0 if dy > FLT_EPSILON else 0.0
        s[SAT_NEG] = 1.0 if dr < -FLT_EPSILON else 0.0
        s[SAT_NEG + 1] = 1.0 if dp < -FLT_EPSILON else 0.0
        s[SAT_NEG + 2] = 1.0 if dy < -FLT_EPSILON else 0.0


@jit("boolean(float64[:], float64[:], float64, float64, float64, float64)")
def _allocate_unsaturated(m: Any, s: Any, r: float, p: float, y: float, tz: float) -> bool:
    """allocate() for four rotors in airmode 0 while no motor reaches 0 or 1 (the usual case), as
    straight-line code; False (nothing changed) as soon as one would: then the desaturation
    steps run. The same arithmetic in the same order as the general path."""
    h, k = HEADER, ROTOR_STRIDE
    u0 = m[h + MR] * r + m[h + MP] * p + m[h + MT] * tz
    u1 = m[h + k + MR] * r + m[h + k + MP] * p + m[h + k + MT] * tz
    u2 = m[h + 2 * k + MR] * r + m[h + 2 * k + MP] * p + m[h + 2 * k + MT] * tz
    u3 = m[h + 3 * k + MR] * r + m[h + 3 * k + MP] * p + m[h + 3 * k + MT] * tz
    if not (min(u0, u1, u2, u3) >= 0.0 and max(u0, u1, u2, u3) <= 1.0):
        return False  # roll / pitch / thrust desaturation needed
    u0, u1, u2, u3 = u0 + m[h + MY] * y, u1 + m[h + k + MY] * y, u2 + m[h + 2 * k + MY] * y, u3 + m[h + 3 * k + MY] * y
    if not (min(u0, u1, u2, u3) > FLT_EPSILON and max(u0, u1, u2, u3) < 1.0 - FLT_EPSILON):
        return False  # yaw desaturation, or an output at a limit
    ar = 0.0 + m[h + BR] * u0 + m[h + k + BR] * u1 + m[h + 2 * k + BR] * u2 + m[h + 3 * k + BR] * u3
    ap = 0.0 + m[h + BP] * u0 + m[h + k + BP] * u1 + m[h + 2 * k + BP] * u2 + m[h + 3 * k + BP] * u3
    ay = 0.0 + m[h + BY] * u0 + m[h + k + BY] * u1 + m[h + 2 * k + BY] * u2 + m[h + 3 * k + BY] * u3
    at = 0.0 + m[h + BT] * u0 + m[h + k + BT] * u1 + m[h + 2 * k + BT] * u2 + m[h + 3 * k + BT] * u3
    s[MOTORS], s[MOTORS + 1], s[MOTORS + 2], s[MOTORS + 3] = u0, u1, u2, u3
    _report(s, r, p, y, ar, ap, ay, at, False)
    return True


@jit("float64(float64[:], float64[:], float64, float64, float64, float64)")
def allocate(m: Any, s: Any, r: float, p: float, y: float, thrust: float) -> float:
    """Per-motor thrust fractions [0, 1] (left in s, NaN for a failed motor) for normalized torque
    (FRD) and collective thrust [0, 1]. Returns NONFINITE_WARNING when a non-finite control was
    replaced by 0 for the first time (the caller logs it), else 0.0."""
    warn = 0.0
    total = r + p + y + thrust
    if total - total != 0.0:  # a NaN or an infinity somewhere
        if s[WARNED] == 0.0:
            s[WARNED] = 1.0
            warn = NONFINITE_WARNING
        r = r if math.isfinite(r) else 0.0
        p = p if math.isfinite(p) else 0.0
        y = y if math.isfinite(y) else 0.0
        thrust = thrust if math.isfinite(thrust) else 0.0
    tz = -thrust
    n = int(m[COUNT])
    airmode = int(m[AIRMODE])
    if m[FAST] != 0.0 and _allocate_unsaturated(m, s, r, p, y, tz):  # the quadrotor's fast path
        return warn
    h, k = HEADER, ROTOR_STRIDE
    if airmode == 2:
        for i in range(n):
            o = h + i * k
            s[MOTORS + i] = m[o + MR] * r + m[o + MP] * p + m[o + MY] * y + m[o + MT] * tz
        _desaturate(m, s, n, MT, False, 1.0)
        _desaturate(m, s, n, MY, False, 1.0)
    else:
        for i in range(n):
            o = h + i * k
            s[MOTORS + i] = m[o + MR] * r + m[o + MP] * p + m[o + MT] * tz
        if airmode == 1:
            _desaturate(m, s, n, MT, False, 1.0)
        elif n > 0 and not _inside(s, n, 1.0):  # else nothing to desaturate
            _desaturate(m, s, n, MT, True, 1.0)  # only reduce thrust
            _desaturate(m, s, n, MR, False, 1.0)
            _desaturate(m, s, n, MP, False, 1.0)
        # PX4 mixYaw: yaw last, with a margin above full, and thrust lowered to make room
        for i in range(n):
            s[MOTORS + i] = s[MOTORS + i] + m[h + i * k + MY] * y
        if n > 0 and not _inside(s, n, 1.0):  # else neither step below has work
            _desaturate(m, s, n, MY, False, 1.0 + MINIMUM_YAW_MARGIN)
            _desaturate(m, s, n, MT, True, 1.0)
    # clip to [0, 1], and the control the clipped outputs make
    sat = False
    ar = ap = ay = at = 0.0
    for i in range(n):
        o = h + i * k
        if m[o + ALIVE] == 0.0:  # a failed motor: stopped (its column is zero, so it makes nothing)
            s[MOTORS + i] = math.nan
            continue
        ui = s[MOTORS + i]
        if ui <= FLT_EPSILON:
            if ui < 0.0:
                ui = 0.0
            sat = True
        elif ui >= 1.0 - FLT_EPSILON:
            if ui > 1.0:
                ui = 1.0
            sat = True
        s[MOTORS + i] = ui
        ar += m[o + BR] * ui
        ap += m[o + BP] * ui
        ay += m[o + BY] * ui
        at += m[o + BT] * ui
    _report(s, r, p, y, ar, ap, ay, at, sat)
    return warn

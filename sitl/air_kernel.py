"""The compiled 100 Hz air update: turbulence, gusts and density (docs/speed.md §3).

wind.py's WindModel keeps its state (steady wind, turbulence state, pre-drawn normals, gusts) in
one float64 array laid out as W_* below; `turbulent_wind` is its sample step, the one
implementation of it (WindModel.sample calls it, SITL_JIT=0 runs it uncompiled). `air_update`
is Vehicle._update_air's arithmetic on the vehicle's kernel buffer (physics_kernel.layout): the
airspeed through the air mass, the wind sampled, the density ratio, written into the held inputs
when they changed bit for bit. flight_kernel.run calls it every 100 Hz tick inside its batch, so
a stretch of physics is not cut at each wind update.

Everything is written as the Python it replaced, the same IEEE operations in the same order.
Python's `a ** 2` is the C library's pow(a, 2.0), which differs from a * a in the last bit about
once in a thousand; LLVM rewrites a literal pow(a, 2.0) into a * a, so the exponent is read from
the array (W_TWO) and the library's pow is called, as Python calls it.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .atmosphere import _EXPONENT as ISA_EXPONENT
from .atmosphere import (
    GAS_CONSTANT_J_KG_K,
    LAPSE_RATE_K_M,
    MAX_ALT_M,
    MIN_ALT_M,
    SEA_LEVEL_PRESSURE_PA,
    SEA_LEVEL_TEMPERATURE_K,
)
from .dynamics import SEA_LEVEL_DENSITY_KG_M3
from .jit import jit
from .physics_kernel import I_RHO, I_WIND, N_INPUTS, N_STATUS, S_FIXED
from .stretch_layout import (
    GUST_FIELDS,
    W_COS,
    W_COUNT,
    W_GUSTS,
    W_HOME_ALT,
    W_INDEX,
    W_NEXT_US,
    W_NGUSTS,
    W_OUT,
    W_PERIOD_US,
    W_SIGMA,
    W_SIN,
    W_STEADY,
    W_TWO,
    W_Z,
)
from .wind import FT_PER_M, MAX_ALTITUDE_FT, MIN_AIRSPEED_M_S, MIN_ALTITUDE_FT

Arr = npt.NDArray[np.float64]

# numba caches these functions by this file's text (sitl.jit), not stretch_layout.py's or wind.py's:
# the layout and constants they are compiled for are pinned here too (see flight_kernel.py).
_LAYOUT = (W_NEXT_US, W_PERIOD_US, W_HOME_ALT, W_STEADY, W_SIGMA, W_COS, W_SIN, W_Z, W_INDEX, W_COUNT, W_TWO)
_MORE = (W_OUT, W_NGUSTS, W_GUSTS, GUST_FIELDS, FT_PER_M, MIN_ALTITUDE_FT, MAX_ALTITUDE_FT, MIN_AIRSPEED_M_S)
if _LAYOUT != (0, 1, 2, 4, 7, 8, 9, 10, 13, 14, 15) or _MORE != (16, 19, 20, 6, 1.0 / 0.3048, 10.0, 1000.0, 1.0):
    raise ImportError("sitl/stretch_layout.py or wind.py changed: update what air_kernel.py pins")

AIR_OK, AIR_REFILL, AIR_INVALID = 0, 1, 2  # air_update: done; the normals ran out; Python must raise


@jit("void(float64[::1], float64, float64, float64, float64)")
def turbulent_wind(w: Arr, t_s: float, dt_s: float, altitude_agl_m: float, airspeed_m_s: float) -> None:
    """WindModel.sample's step: the total wind NED (m/s) at t_s into w[W_OUT:W_OUT + 3], the
    turbulence advanced by dt_s. The caller has checked the arguments and refilled the normals."""
    n = w[W_STEADY]
    e = w[W_STEADY + 1]
    d = w[W_STEADY + 2]
    sigma_w = w[W_SIGMA]
    if sigma_w > 0.0:
        h_ft = altitude_agl_m * FT_PER_M
        if h_ft < MIN_ALTITUDE_FT:
            h_ft = MIN_ALTITUDE_FT
        elif h_ft > MAX_ALTITUDE_FT:
            h_ft = MAX_ALTITUDE_FT
        k04 = (0.177 + 0.000823 * h_ft) ** 0.4
        zu = w[W_Z]
        zv = w[W_Z + 1]
        zw = w[W_Z + 2]
        if dt_s > 0.0:
            v = airspeed_m_s if airspeed_m_s > MIN_AIRSPEED_M_S else MIN_AIRSPEED_M_S
            x_w = -v * dt_s * FT_PER_M / h_ft  # -V dt / L_w (L_w = h)
            x_u = x_w * (k04 * k04 * k04)  # -V dt / L_u (L_u = h / k^1.2)
            a_u = math.exp(x_u)
            b_u = math.sqrt(-math.expm1(2.0 * x_u))  # sqrt(1 - a^2), accurate for a ~ 1
            a_w = math.exp(x_w)
            b_w = math.sqrt(-math.expm1(2.0 * x_w))
            i = int(w[W_INDEX])
            r = W_GUSTS + GUST_FIELDS * int(w[W_NGUSTS]) + i
            zu = a_u * zu + b_u * w[r]
            zv = a_u * zv + b_u * w[r + 1]
            zw = a_w * zw + b_w * w[r + 2]
            w[W_INDEX] = i + 3
            w[W_Z] = zu
            w[W_Z + 1] = zv
            w[W_Z + 2] = zw
        sigma_uv = sigma_w / k04
        tu = sigma_uv * zu
        tv = sigma_uv * zv
        c = w[W_COS]
        s = w[W_SIN]
        n += tu * c - tv * s
        e += tu * s + tv * c
        d += sigma_w * zw
    for j in range(int(w[W_NGUSTS])):
        g = W_GUSTS + GUST_FIELDS * j
        start = w[g]
        if start <= t_s <= w[g + 1]:
            f = 1.0 - math.cos(w[g + 2] * (t_s - start))
            n += w[g + 3] * f
            e += w[g + 4] * f
            d += w[g + 5] * f
    w[W_OUT] = n
    w[W_OUT + 1] = e
    w[W_OUT + 2] = d


@jit("boolean(float64, float64)")
def same_bits(a: float, b: float) -> bool:
    """a and b are the same double (as their bytes compare; any two NaNs count as the same)."""
    if a != a or b != b:
        return a != a and b != b
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@jit("int64(float64[::1], int64, int64, float64[::1])")
def air_update(buf: Arr, n: int, t_us: int, w: Arr) -> int:
    """Vehicle._update_air at t_us on an n-rotor vehicle's buffer: the airspeed through the air
    the last update held, the wind sampled for the next W_PERIOD_US, the density ratio at the
    altitude, written into the inputs (clearing S_FIXED) where they changed; W_NEXT_US moves on.
    Returns AIR_OK, or, having changed nothing, AIR_REFILL (the normals ran out) or AIR_INVALID
    (the state is outside the models: Python raises what they raise)."""
    inp0 = 26 + 3 * n  # physics_kernel.layout(n)'s inp, written out
    inp = buf[inp0 : inp0 + N_INPUTS]
    st = buf[inp0 + N_INPUTS : inp0 + N_INPUTS + N_STATUS]
    two = w[W_TWO]
    airspeed = math.sqrt(
        (buf[3] - inp[I_WIND]) ** two + (buf[4] - inp[I_WIND + 1]) ** two + (buf[5] - inp[I_WIND + 2]) ** two
    )
    altitude = -buf[2]
    alt_amsl = w[W_HOME_ALT] - buf[2]
    if not (airspeed >= 0.0 and altitude == altitude and MIN_ALT_M <= alt_amsl <= MAX_ALT_M):
        return AIR_INVALID
    if w[W_SIGMA] > 0.0 and w[W_INDEX] >= w[W_COUNT]:
        return AIR_REFILL
    turbulent_wind(w, t_us * 1e-6, w[W_PERIOD_US] * 1e-6, altitude, airspeed)
    temp = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_amsl  # atmosphere.isa, its density
    p = SEA_LEVEL_PRESSURE_PA * (temp / SEA_LEVEL_TEMPERATURE_K) ** ISA_EXPONENT
    rho = p / (GAS_CONSTANT_J_KG_K * temp) / SEA_LEVEL_DENSITY_KG_M3
    w[W_NEXT_US] = t_us + w[W_PERIOD_US]
    changed = not same_bits(rho, inp[I_RHO])
    inp[I_RHO] = rho
    for i in range(3):
        v = w[W_OUT + i]
        if not same_bits(v, inp[I_WIND + i]):
            changed = True
        inp[I_WIND + i] = v
    if changed:
        st[S_FIXED] = 0.0
    return AIR_OK

"""The compiled stretch of flight between two Python events: physics, air and sensors in one call.

`run` advances a vehicle's kernel buffer (physics_kernel.layout) by k physics ticks as
physics_kernel.advance does, and inside the same call does what Python did between the ticks:
the 100 Hz air update (air_kernel.air_update, when its owner allows it: no battery to drain) and
the samples of the IMU, the magnetometer and the barometer (the truth they measure plus the bias
and white noise of each sensor's pre-drawn block, sensor_errors.py), written as rows into the
sensor suite's kernel array (K_* below, SensorSuite.kernel) for Python to make into records
(docs/speed.md §3, §5). A Python call costs about a microsecond, several physics steps' worth, so
one call for a stretch beats one per tick; the GPS, the ESC telemetry and the firmware stay
Python and end a stretch.

The samples due at the stretch's last tick are measured too but not taken: they are held (each
sensor's held values) for the sensor suite to report at that tick, before the firmware's control
tick there; if anything else samples first, a held value is dropped and the sample is made afresh
from the same state and the same noise row, the same numbers. Whatever the kernel cannot do (a
noise block or the air's normals ran out, a state outside the atmosphere model, a touchdown to
book, no room for rows) ends the call there (K_LEFT says a sensor was left), and Python does it
as it always did.

Every value is the arithmetic the Python code (sensors.py, vehicle.py, atmosphere.py) does, the
same IEEE operations in the same order (docs/speed.md §2), so readings are the same bit for bit.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .air_kernel import AIR_OK, air_update
from .atmosphere import (
    _EXPONENT,
    KELVIN_AT_0_C,
    LAPSE_RATE_K_M,
    MAX_ALT_M,
    MIN_ALT_M,
    SEA_LEVEL_PRESSURE_PA,
    SEA_LEVEL_TEMPERATURE_K,
    isa,
)
from .jit import jit
from .physics_kernel import I_DT, N_INPUTS, N_STATUS, P_G, S_SUPPORTED, S_TOUCHDOWN, advance
from .stretch_layout import (
    C_EXTRA,
    C_HELD,
    C_HELD_T,
    C_INDEX,
    C_NEXT,
    C_NOISE,
    C_PERIOD,
    C_WIDTH,
    K_BLOCK,
    K_CAP,
    K_COUNT,
    K_HOME_ALT,
    K_LEFT,
    ROW,
    ROWS,
    S_BARO,
    S_IMU,
    S_MAG,
    SECTION,
    W_IN_KERNEL,
    W_NEXT_US,
)

Arr = npt.NDArray[np.float64]

# numba caches these functions by this file's text (sitl.jit), not stretch_layout.py's: the layout
# they are compiled for is pinned here too, so an edit of one without the other fails at import
# instead of running stale machine code.
_LAYOUT = (K_COUNT, K_CAP, K_LEFT, K_HOME_ALT, K_BLOCK, S_IMU, S_MAG, S_BARO, SECTION, ROWS, ROW)
_FIELDS = (C_NEXT, C_PERIOD, C_INDEX, C_HELD_T, C_HELD, C_NOISE, C_WIDTH, C_EXTRA, W_IN_KERNEL, W_NEXT_US)
if _LAYOUT != (0, 1, 2, 3, 4, 5, 21, 37, 16, 53, 9) or _FIELDS != (0, 1, 2, 3, 4, 11, 12, 13, 3, 0):
    raise ImportError("sitl/stretch_layout.py changed: update the layout pinned in flight_kernel.py")
_MIN_PRESSURE_PA = isa(MAX_ALT_M)[0]  # atmosphere.pressure_altitude_m's range
_MAX_PRESSURE_PA = isa(MIN_ALT_M)[0]


@jit("void(float64[::1], float64, float64, float64, float64[::1], int64)")
def to_frd(buf: Arr, vn: float, ve: float, vd: float, out: Arr, at: int) -> None:
    """out[at:at + 3] = the NED vector (vn, ve, vd) in the vehicle's body FRD (rotation.ned_to_frd)."""
    w = buf[6]
    x = buf[7]
    y = buf[8]
    z = buf[9]
    out[at] = (1.0 - 2.0 * (y * y + z * z)) * vn + 2.0 * (x * y + w * z) * ve + 2.0 * (x * z - w * y) * vd
    out[at + 1] = 2.0 * (x * y - w * z) * vn + (1.0 - 2.0 * (x * x + z * z)) * ve + 2.0 * (y * z + w * x) * vd
    out[at + 2] = 2.0 * (x * z + w * y) * vn + 2.0 * (y * z - w * x) * ve + (1.0 - 2.0 * (x * x + y * y)) * vd


@jit("boolean(float64[::1], int64, float64[::1], int64, int64, int64)")
def sample(buf: Arr, n: int, ks: Arr, s: int, t_us: int, at: int) -> bool:
    """Sensor s's (S_IMU, S_MAG, S_BARO) sample at the vehicle's present state, at t_us, into
    ks[at:at + 7], with its next noise row (not taken: the caller moves C_INDEX on). False, with
    nothing written, when its block has no row left or the state is outside the atmosphere model
    (Python raises what atmosphere.py raises).

    IMU: accel = Vehicle.specific_force_frd for a vehicle that has stepped (-g along NED down when
    the ground carries it, else the last step's mean acceleration minus gravity) + bias + white,
    gyro = rate + bias + white, ISA temperature; magnetometer: the field in FRD + bias + white;
    barometer: ISA pressure + bias + drift + white, ISA temperature, the pressure's altitude."""
    row = int(ks[s + C_INDEX])
    if row >= ks[K_BLOCK]:
        return False
    alt_m = ks[K_HOME_ALT] - buf[2]
    if not MIN_ALT_M <= alt_m <= MAX_ALT_M:
        return False
    r = int(ks[s + C_NOISE]) + int(ks[s + C_WIDTH]) * row  # the noise row: biases, then white noise
    if s == S_IMU:
        xp0 = 13 + n  # physics_kernel.layout(n), written out
        inp0 = 26 + 3 * n
        st0 = inp0 + N_INPUTS
        g = buf[st0 + N_STATUS + 86 + 2 * n + P_G]  # the par block
        if buf[st0 + S_SUPPORTED] != 0.0:
            to_frd(buf, 0.0, 0.0, -g, ks, at)
        else:
            k = 1.0 / buf[inp0 + I_DT]
            to_frd(
                buf, (buf[3] - buf[xp0 + 3]) * k, (buf[4] - buf[xp0 + 4]) * k, (buf[5] - buf[xp0 + 5]) * k - g, ks, at
            )
        ks[at] = ks[at] + ks[r] + ks[r + 6]
        ks[at + 1] = ks[at + 1] + ks[r + 1] + ks[r + 7]
        ks[at + 2] = ks[at + 2] + ks[r + 2] + ks[r + 8]
        ks[at + 3] = buf[10] + ks[r + 3] + ks[r + 9]
        ks[at + 4] = buf[11] + ks[r + 4] + ks[r + 10]
        ks[at + 5] = buf[12] + ks[r + 5] + ks[r + 11]
        ks[at + 6] = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_m - KELVIN_AT_0_C  # isa_temperature_k
    elif s == S_MAG:
        f = s + C_EXTRA
        to_frd(buf, ks[f], ks[f + 1], ks[f + 2], ks, at)
        ks[at] = ks[at] + ks[r] + ks[r + 3]
        ks[at + 1] = ks[at + 1] + ks[r + 1] + ks[r + 4]
        ks[at + 2] = ks[at + 2] + ks[r + 2] + ks[r + 5]
    else:  # atmosphere.isa, then pressure_altitude_m of the measured pressure
        temp_k = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_m
        p = SEA_LEVEL_PRESSURE_PA * (temp_k / SEA_LEVEL_TEMPERATURE_K) ** _EXPONENT
        p_meas = p + ks[r] + ks[s + C_EXTRA] * (t_us * 1e-6) + ks[r + 1]
        if not _MIN_PRESSURE_PA <= p_meas <= _MAX_PRESSURE_PA:
            return False
        ks[at] = p_meas
        ks[at + 1] = temp_k - KELVIN_AT_0_C
        ks[at + 2] = (
            SEA_LEVEL_TEMPERATURE_K / LAPSE_RATE_K_M * (1.0 - (p_meas / SEA_LEVEL_PRESSURE_PA) ** (1.0 / _EXPONENT))
        )
    return True


@jit("int64(float64[::1], int64, int64, int64, int64, float64[::1])")
def _run_physics(buf: Arr, n: int, k: int, t_us: int, dt_us: int, wind: Arr) -> int:
    """run without the sensors: the physics and the air, for a caller that samples them itself."""
    st0 = 26 + 3 * n + N_INPUTS
    done = 0
    t = t_us
    while done < k:
        if t >= wind[W_NEXT_US] and (wind[W_IN_KERNEL] == 0.0 or air_update(buf, n, t, wind) != AIR_OK):
            return done
        m = k - done
        to_air = -((t - int(wind[W_NEXT_US])) // dt_us)
        if to_air < m:
            m = to_air
        taken = advance(buf, n, m)
        done += taken
        t += taken * dt_us
        if buf[st0 + S_TOUCHDOWN] != 0.0:
            return done
    return done


@jit("int64(float64[::1], int64, int64, int64, int64, float64[::1], float64[::1])")
def run(buf: Arr, n: int, k: int, t_us: int, dt_us: int, wind: Arr, ks: Arr) -> int:
    """Advance an n-rotor vehicle at t_us by up to k ticks of dt_us as physics_kernel.advance does,
    updating the air at its ticks (wind's W_NEXT_US, when W_IN_KERNEL) and sampling the IMU,
    magnetometer and barometer at their ticks after t_us: rows for the ticks inside, samples held
    for the last tick. Returns the ticks taken: fewer than k when Python must act at the tick
    reached (the air or a sensor it could not do there, K_LEFT; a touchdown to book)."""
    st0 = 26 + 3 * n + N_INPUTS  # physics_kernel.layout(n), written out
    done = 0
    t = t_us
    end = t_us + k * dt_us
    ks[K_LEFT] = 0.0
    for s in range(S_IMU, ROWS, SECTION):
        if ks[s + C_NEXT] <= t:  # the caller has not sampled this tick: leave the sensors to it
            return 0 if k == 0 else _run_physics(buf, n, k, t_us, dt_us, wind)
    while done < k:
        if t >= wind[W_NEXT_US] and (wind[W_IN_KERNEL] == 0.0 or air_update(buf, n, t, wind) != AIR_OK):
            return done  # the air update is Python's here
        m = k - done
        to_air = -((t - int(wind[W_NEXT_US])) // dt_us)  # ticks to the next air update (ceil)
        if to_air < m:
            m = to_air
        for s in range(S_IMU, ROWS, SECTION):
            to_s = -((t - int(ks[s + C_NEXT])) // dt_us)
            if to_s < m:
                m = to_s
        taken = advance(buf, n, m)
        done += taken
        t += taken * dt_us
        if buf[st0 + S_TOUCHDOWN] != 0.0:
            for s in range(S_IMU, ROWS, SECTION):
                if ks[s + C_NEXT] <= t:
                    ks[K_LEFT] = 1.0  # a sample of this tick, for Python after the booking
            return done
        for s in range(S_IMU, ROWS, SECTION):
            if t < ks[s + C_NEXT]:
                continue
            if t < end:  # a tick inside: its row, taken
                count = int(ks[K_COUNT])
                at = ROWS + ROW * count
                if count >= ks[K_CAP] or not sample(buf, n, ks, s, t, at + 2):
                    ks[K_LEFT] = 1.0
                    return done
                ks[at] = s
                ks[at + 1] = t
                ks[K_COUNT] = count + 1
                ks[s + C_INDEX] += 1.0
                ks[s + C_NEXT] += ks[s + C_PERIOD]
            elif sample(buf, n, ks, s, t, s + C_HELD):  # the last tick's: held, for the suite to report
                ks[s + C_HELD_T] = t
    return done

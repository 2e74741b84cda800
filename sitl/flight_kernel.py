"""The compiled stretch of flight between two Python events: physics, air and IMU in one call.

`run` advances a vehicle's kernel buffer (physics_kernel.layout) by k physics ticks as
physics_kernel.advance does, and inside the same call does what Python did between the ticks:
the 100 Hz air update (air_kernel.air_update, when its owner allows it: no battery to drain) and
the IMU's samples (`imu_sample`: the specific force, the gyro's rate, the bias and white noise of
the sensor's pre-drawn block, the ISA temperature), written as rows into the sensor suite's IMU
array (M_* below) for Python to make into records (docs/speed.md §3, §5). A Python call costs
about a microsecond, several physics steps' worth, so one call for a stretch beats one per tick.

The IMU's tick at the end of the stretch is measured too but not taken: it is held (M_HELD) for
the sensor suite to report at that tick, before the firmware's control tick there; if anything
else samples first, the held row is dropped and the sample is made afresh from the same state
and the same noise row, the same numbers. Whatever the kernel cannot do (the noise block or the
air's normals ran out, a state outside the atmosphere model, a touchdown to book) ends the call
there, and Python does it as it always did.

Every value is the arithmetic the Python code (sensors.py, vehicle.py) does, the same IEEE
operations in the same order (docs/speed.md §2), so readings are the same bit for bit.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .air_kernel import AIR_OK, W_IN_KERNEL, W_NEXT_US, air_update
from .atmosphere import KELVIN_AT_0_C, LAPSE_RATE_K_M, MAX_ALT_M, MIN_ALT_M, SEA_LEVEL_TEMPERATURE_K
from .jit import jit
from .physics_kernel import I_DT, N_INPUTS, N_STATUS, P_G, S_SUPPORTED, S_TOUCHDOWN, advance

Arr = npt.NDArray[np.float64]

# the IMU array (sensors.SensorSuite.imu_kernel): the next tick (us), the next noise row, the rows
# written since Python last took them, the held row's tick (-1: none), the period (us), the rows of
# the noise block, the home altitude (m AMSL), the room for rows; the held row (7 values); the rows
# (8 values: t_us, accel FRD m/s^2, gyro FRD rad/s, temperature deg C); the noise block (12 per
# row: accel and gyro bias, then their white noise, sensor_errors.py)
M_NEXT, M_INDEX, M_COUNT, M_HELD_T, M_PERIOD, M_ROWS, M_HOME_ALT, M_CAP = 0, 1, 2, 3, 4, 5, 6, 7
M_HELD = 8
M_OUT = 15
ROW = 8
NOISE = 12


def imu_layout(capacity: int, block: int) -> tuple[int, int]:
    """(offset of the noise block, length) of an IMU array with room for capacity rows and a block of
    `block` noise rows."""
    noise0 = M_OUT + ROW * capacity
    return noise0, noise0 + NOISE * block


@jit("boolean(float64[::1], int64, float64[::1], int64)")
def imu_sample(buf: Arr, n: int, imu: Arr, at: int) -> bool:
    """The IMU's accel, gyro and temperature at the vehicle's present state into imu[at:at + 7], with
    the next noise row (not taken: the caller moves M_INDEX on). False, with nothing written, when
    the block has no row left or the altitude is outside the atmosphere model (Python raises).

    The specific force is Vehicle.specific_force_frd's for a vehicle that has stepped: -g along
    NED down when the ground carries it, else the last step's mean acceleration minus gravity,
    both turned into FRD as dynamics.ned_to_frd does."""
    row = int(imu[M_INDEX])
    if row >= imu[M_ROWS]:
        return False
    alt_m = imu[M_HOME_ALT] - buf[2]
    if not MIN_ALT_M <= alt_m <= MAX_ALT_M:
        return False
    xp0 = 13 + n  # physics_kernel.layout(n), written out
    inp0 = 26 + 3 * n
    st0 = inp0 + N_INPUTS
    g = buf[st0 + N_STATUS + 86 + 2 * n + P_G]  # the par block
    if buf[st0 + S_SUPPORTED] != 0.0:
        vn = 0.0
        ve = 0.0
        vd = -g
    else:
        k = 1.0 / buf[inp0 + I_DT]
        vn = (buf[3] - buf[xp0 + 3]) * k
        ve = (buf[4] - buf[xp0 + 4]) * k
        vd = (buf[5] - buf[xp0 + 5]) * k - g
    w = buf[6]
    x = buf[7]
    y = buf[8]
    z = buf[9]
    fx = (1.0 - 2.0 * (y * y + z * z)) * vn + 2.0 * (x * y + w * z) * ve + 2.0 * (x * z - w * y) * vd
    fy = 2.0 * (x * y - w * z) * vn + (1.0 - 2.0 * (x * x + z * z)) * ve + 2.0 * (y * z + w * x) * vd
    fz = 2.0 * (x * z + w * y) * vn + 2.0 * (y * z - w * x) * ve + (1.0 - 2.0 * (x * x + y * y)) * vd
    e = int(imu[M_CAP])
    r = M_OUT + ROW * e + NOISE * row  # the noise row: biases, then white noise
    imu[at] = fx + imu[r] + imu[r + 6]
    imu[at + 1] = fy + imu[r + 1] + imu[r + 7]
    imu[at + 2] = fz + imu[r + 2] + imu[r + 8]
    imu[at + 3] = buf[10] + imu[r + 3] + imu[r + 9]
    imu[at + 4] = buf[11] + imu[r + 4] + imu[r + 10]
    imu[at + 5] = buf[12] + imu[r + 5] + imu[r + 11]
    imu[at + 6] = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_m - KELVIN_AT_0_C  # isa_temperature_k
    return True


@jit("int64(float64[::1], int64, int64, int64, int64, float64[::1], float64[::1])")
def run(buf: Arr, n: int, k: int, t_us: int, dt_us: int, wind: Arr, imu: Arr) -> int:
    """Advance an n-rotor vehicle at t_us by up to k ticks of dt_us as physics_kernel.advance does,
    updating the air at its ticks (wind's W_NEXT_US, when W_IN_KERNEL) and sampling the IMU at
    its ticks after t_us (imu's M_NEXT): rows for the ticks inside, the row held for the last
    tick. Returns the ticks taken: fewer than k when Python must act at the tick reached (the air
    or the IMU it could not do there, a touchdown to book, no room for rows)."""
    st0 = 26 + 3 * n + N_INPUTS  # physics_kernel.layout(n), written out
    done = 0
    t = t_us
    end = t_us + k * dt_us
    if imu[M_NEXT] <= t:  # the caller has not sampled this tick: leave the IMU to it
        imu_next = end + 1
    else:
        imu_next = int(imu[M_NEXT])
    while done < k:
        if t >= wind[W_NEXT_US] and (wind[W_IN_KERNEL] == 0.0 or air_update(buf, n, t, wind) != AIR_OK):
            return done  # the air update is Python's here
        m = k - done
        to_air = -((t - int(wind[W_NEXT_US])) // dt_us)  # ticks to the next air update (ceil)
        if to_air < m:
            m = to_air
        to_imu = -((t - imu_next) // dt_us)
        if to_imu < m:
            m = to_imu
        taken = advance(buf, n, m)
        done += taken
        t += taken * dt_us
        if buf[st0 + S_TOUCHDOWN] != 0.0:
            return done
        if t >= imu_next:
            if t < end:  # a tick inside: its row, taken
                count = int(imu[M_COUNT])
                if count >= imu[M_CAP]:
                    return done
                at = M_OUT + ROW * count
                if not imu_sample(buf, n, imu, at + 1):
                    return done
                imu[at] = t
                imu[M_COUNT] = count + 1
                imu[M_INDEX] += 1.0
                imu_next += int(imu[M_PERIOD])
                imu[M_NEXT] = imu_next
            elif imu_sample(buf, n, imu, M_HELD):  # the last tick's: held, for the suite to report
                imu[M_HELD_T] = t
    return done

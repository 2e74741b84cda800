"""The layouts of the arrays the compiled stretch (flight_kernel.py, air_kernel.py) shares with
Python: the wind model's state (W_*, wind.WindModel.state) and the sensor suite's (K_*, S_*, C_*,
sensors.SensorSuite.kernel). Plain constants, so the modules that build the arrays import no numba
(docs/speed.md §1: `from sitl import Airframe` stays light)."""

from __future__ import annotations

# WindModel's array: what its owner schedules (the next update, its period, the home altitude
# for the density, whether flight_kernel.run may update the air itself), then the model
W_NEXT_US, W_PERIOD_US, W_HOME_ALT, W_IN_KERNEL = 0, 1, 2, 3
W_STEADY, W_SIGMA, W_COS, W_SIN, W_Z = 4, 7, 8, 9, 10  # steady NED (3), sigma_w, mean-wind direction, z (3)
W_INDEX, W_COUNT, W_TWO, W_OUT, W_NGUSTS = 13, 14, 15, 16, 19  # next normal, normals held, 2.0, a sample (3)
W_GUSTS = 20  # 6 per gust: start, end, omega, half peak NED; then the normals
GUST_FIELDS = 6

# The suite's kernel array. Header: rows written since Python took them, room for rows, a sensor
# tick left to Python (1.0), the home altitude (m AMSL), the rows of each noise block.
K_COUNT, K_CAP, K_LEFT, K_HOME_ALT, K_BLOCK = 0, 1, 2, 3, 4
# Then a section per sensor, in the order a tick samples them: the next tick (us), the period (us),
# the next noise row, the held sample's tick (-1: none), its values (HELD_N), where its noise
# block starts, its row width; the magnetometer's field NED (T), the barometer's drift (Pa/s).
S_IMU, S_MAG, S_BARO = 5, 21, 37
SECTION = 16
C_NEXT, C_PERIOD, C_INDEX, C_HELD_T, C_HELD, C_NOISE, C_WIDTH, C_EXTRA = 0, 1, 2, 3, 4, 11, 12, 13
HELD_N = 7
ROWS = S_BARO + SECTION
# Each row: its sensor's section offset, the tick (us), then the values: accel FRD (m/s^2), gyro
# FRD (rad/s), temperature (deg C); field FRD (T); pressure (Pa), temperature (deg C), altitude (m).
ROW = 2 + HELD_N
WIDTH = (12, 6, 2)  # noise per sample: bias, then white noise (sensor_errors.py)


def layout(capacity: int, block: int) -> tuple[tuple[int, int, int], int]:
    """(where the IMU's, magnetometer's and barometer's noise blocks start, the array's length) for
    room for capacity rows and noise blocks of `block` samples."""
    at = ROWS + ROW * capacity
    starts = []
    for w in WIDTH:
        starts.append(at)
        at += w * block
    return (starts[0], starts[1], starts[2]), at

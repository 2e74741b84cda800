"""Sensor models: IMU, magnetometer, barometer, GPS, and ESC telemetry, sampled from the physics truth.

Each sensor ticks on its own grid t_us = 0, P, 2P, ... (P = 1e6 / rate_hz, an integer
number of physics steps). A measurement is truth + bias + white noise; biases follow a
random walk integrated per sample (b += sigma_rw sqrt(P) n), except GPS position, whose
slowly varying error is a first-order Gauss-Markov process (bounded, as real GPS
error is) started from its stationary distribution. GPS is measured at its tick and
delivered latency_s later. Each sensor draws from one NormalStream named after it
("imu", "mag", "baro", "gps") in a fixed order, so its noise depends only on the seed
and its sample index: faults do not change the noise that follows them.

The records (ImuReading, MagReading, ...) are defined in readings.py, the configurations
(ImuConfig, ..., SensorConfig) in sensor_config.py, and both are importable from here;
how a sample is kept cheap without changing a value is in docs/speed.md §5.

ESC telemetry (EscReading, 50 Hz by default) reports each rotor's speed in rad/s, as a real
ESC's RPM telemetry does (PX4's esc_status), from a source the owner of the vehicle attaches
(SensorSuite.attach_esc; Simulation.attach does it for the firmware it attaches); it is noise-free and draws
no random numbers, so attaching it changes no other sensor's noise. Without a source there is
no ESC telemetry (a vehicle without telemetry-capable ESCs).

Frames and units: accelerations m/s^2 and rates rad/s in body FRD, magnetic field in
tesla FRD, pressure Pa, temperature deg C, GPS lat/lon degrees (WGS-84 via the PX4 map
projection, see geodesy), altitude metres AMSL, velocity m/s NED.

Default noise levels and why: sensor_config.py.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from . import stretch_layout as sl
from .atmosphere import (
    KELVIN_AT_0_C,
    LAPSE_RATE_K_M,
    MAX_ALT_M,
    MIN_ALT_M,
    SEA_LEVEL_TEMPERATURE_K,
    isa,
    isa_temperature_k,
    pressure_altitude_m,
)
from .geodesy import Home, ned_to_geodetic
from .magnetic import MagneticField, field_ned_tesla
from .noise import RunRandom
from .readings import BaroReading as BaroReading
from .readings import BatteryReading as BatteryReading
from .readings import CrashReading as CrashReading
from .readings import EscReading as EscReading
from .readings import GpsReading as GpsReading
from .readings import ImuReading as ImuReading
from .readings import MagReading as MagReading
from .readings import Reading as Reading
from .readings import baro_reading, imu_reading, mag_reading
from .rotation import Quat, Vec3, ned_to_frd
from .sensor_config import BaroConfig as BaroConfig
from .sensor_config import EscConfig as EscConfig
from .sensor_config import GpsConfig as GpsConfig
from .sensor_config import ImuConfig as ImuConfig
from .sensor_config import MagConfig as MagConfig
from .sensor_config import SensorConfig as SensorConfig
from .sensor_errors import BLOCK_SAMPLES, bias_and_white_blocks

log = logging.getLogger(__name__)

SENSORS = ("imu", "accel", "gyro", "mag", "baro", "gps")
FAULTS = (None, "off", "stuck")
_CHANNELS = ("accel", "gyro", "mag", "baro", "gps")


# --------------------------------------------------------------------------- truth


@dataclass(frozen=True, slots=True)
class Truth:
    """The physics state a sensor measures, at t_us.

    specific_force_frd is the non-gravitational acceleration in FRD (m/s^2), what an
    accelerometer reads: (0, 0, -9.80665) for a level vehicle at rest.
    """

    t_us: int
    position_ned: Vec3  # m from home
    velocity_ned: Vec3  # m/s
    quaternion: Quat  # body FRD -> NED
    rate_frd: Vec3  # rad/s
    specific_force_frd: Vec3  # m/s^2


# --------------------------------------------------------------------------- suite


def _period_us(sensor: str, rate_hz: float, physics_dt_us: int) -> int:
    exact = 1e6 / rate_hz
    p = round(exact)
    if p <= 0 or abs(p - exact) > 1e-6 or p % physics_dt_us:
        raise ValueError(
            f"{sensor}: period {exact:g} us (rate {rate_hz:g} Hz) is not an integer number "
            f"of physics steps of {physics_dt_us} us"
        )
    return p


def _latency_us(latency_s: float, physics_dt_us: int) -> int:
    exact = latency_s * 1e6
    lat = round(exact)
    if abs(lat - exact) > 1e-3 or lat % physics_dt_us:
        raise ValueError(f"gps: latency {exact:g} us is not an integer number of physics steps of {physics_dt_us} us")
    return lat


_NEVER_US = 1 << 62


def _floats(values: Sequence[float]) -> Sequence[float]:
    """values as Python floats (a numpy array's would put numpy scalars in the readings)."""
    tolist = getattr(values, "tolist", None)
    return tolist() if tolist is not None else tuple(map(float, values))


KERNEL_ROWS = 128  # samples flight_kernel.run writes before Python takes them
_ORIGIN: Vec3 = (0.0, 0.0, 0.0)  # stands in for a truth no sensor reads at this tick
_NO_STATE = (0.0,) * 13  # a packed state no sensor reads (only a GPS delivery or ESC is due)


class SensorSuite:
    """All sensors of one vehicle, driven by the physics loop.

    Every physics step the caller does ``if t_us >= suite.next_due_us:
    readings = suite.sample(t_us, truth_fn)``; sample() calls truth_fn() at most once,
    and only when some sensor measures at t_us. sample_state() is the same without a
    Truth record, for a caller that holds the packed state (docs/speed.md §5).
    """

    def __init__(
        self, config: SensorConfig, home: Home, magnetic: MagneticField, rng: RunRandom, physics_dt_us: int
    ) -> None:
        if isinstance(physics_dt_us, bool) or not isinstance(physics_dt_us, int) or physics_dt_us <= 0:
            raise ValueError(f"physics_dt_us must be a positive int, got {physics_dt_us!r}")
        self.config = config
        self.home = home
        self.magnetic = magnetic
        self.physics_dt_us = physics_dt_us
        self._field_ned = field_ned_tesla(magnetic)
        self._home_alt_m = home.alt_m

        self._imu_period = _period_us("imu", config.imu.rate_hz, physics_dt_us)
        self._mag_period = _period_us("mag", config.mag.rate_hz, physics_dt_us)
        self._baro_period = _period_us("baro", config.baro.rate_hz, physics_dt_us)
        self._gps_period = _period_us("gps", config.gps.rate_hz, physics_dt_us)
        self._gps_latency = _latency_us(config.gps.latency_s, physics_dt_us)
        self._imu_next = self._mag_next = self._baro_next = self._gps_next = 0
        self.next_due_us: int = 0
        self._esc_period = _period_us("esc", config.esc.rate_hz, physics_dt_us)
        self._esc_next = _NEVER_US  # no ESC telemetry until a source is attached
        self._esc_source: Callable[[], Sequence[float]] | None = None
        # due times of everything but the IMU, and of the sensors that read the truth
        self._slow_next = self._measure_slow_next = 0
        self._measure_next = 0
        self._python_next = 0  # the next GPS measurement or delivery or ESC telemetry

        imu, mag, baro, gps = config.imu, config.mag, config.baro, config.gps
        accel_rw = imu.accel_bias_rw_m_s2_sqrt_s * math.sqrt(self._imu_period * 1e-6)
        gyro_rw = imu.gyro_bias_rw_rad_s_sqrt_s * math.sqrt(self._imu_period * 1e-6)
        mag_rw = mag.bias_rw_tesla_sqrt_s * math.sqrt(self._mag_period * 1e-6)
        baro_rw = baro.bias_rw_pa_sqrt_s * math.sqrt(self._baro_period * 1e-6)
        # per sample: the white noise of accel and gyro, then their bias random walks (12 draws);
        # the magnetometer's white noise, then its walk (6); the barometer's noise, then its walk (2)
        sa, sg, sm = imu.accel_noise_m_s2, imu.gyro_noise_rad_s, mag.noise_tesla
        self._blocks = {
            sl.S_IMU: bias_and_white_blocks(
                rng.normal_stream("imu"), (sa, sa, sa, sg, sg, sg), (accel_rw,) * 3 + (gyro_rw,) * 3
            ),
            sl.S_MAG: bias_and_white_blocks(rng.normal_stream("mag"), (sm, sm, sm), (mag_rw,) * 3),
            sl.S_BARO: bias_and_white_blocks(rng.normal_stream("baro"), (baro.noise_pa,), (baro_rw,)),
        }
        # What the compiled stretch reads and writes (flight_kernel.py's K_* layout): each sensor's
        # next tick, its noise block and row, the rows measured, the samples held.
        noise_at, size = sl.layout(KERNEL_ROWS, BLOCK_SAMPLES)
        self.kernel = k = np.zeros(size, dtype=np.float64)
        k[sl.K_CAP], k[sl.K_HOME_ALT], k[sl.K_BLOCK] = KERNEL_ROWS, self._home_alt_m, BLOCK_SAMPLES
        periods = (self._imu_period, self._mag_period, self._baro_period)
        for sec, period, at, width in zip((sl.S_IMU, sl.S_MAG, sl.S_BARO), periods, noise_at, sl.WIDTH):
            k[sec + sl.C_PERIOD], k[sec + sl.C_NOISE], k[sec + sl.C_WIDTH] = period, at, width
            k[sec + sl.C_INDEX] = BLOCK_SAMPLES  # no block drawn yet
            k[sec + sl.C_HELD_T] = -1.0
        k[sl.S_MAG + sl.C_EXTRA : sl.S_MAG + sl.C_EXTRA + 3] = self._field_ned
        k[sl.S_BARO + sl.C_EXTRA] = baro.drift_pa_s
        self._gps_n = rng.normal_stream("gps")
        self._baro_drift_pa_s = baro.drift_pa_s

        a = math.exp(-self._gps_period * 1e-6 / gps.bias_time_constant_s)
        self._gps_a = a
        self._gps_kh = gps.horizontal_bias_m * math.sqrt(1.0 - a * a)
        self._gps_kv = gps.vertical_bias_m * math.sqrt(1.0 - a * a)
        g = self._gps_n
        self._gps_bias: Vec3 = (gps.horizontal_bias_m * g(), gps.horizontal_bias_m * g(), gps.vertical_bias_m * g())
        # (deliver_us, measured_us, lat, lon, alt, velocity)
        self._gps_pending: deque[tuple[int, int, float, float, float, Vec3]] = deque()

        self._fault: dict[str, str | None] = dict.fromkeys(_CHANNELS)
        self._imu_faulty = False  # accel or gyro has a fault (the IMU's fast path checks only this)
        self._last_accel: Vec3 | None = None
        self._last_gyro: Vec3 | None = None
        self._last_mag: Vec3 | None = None
        self._last_baro: tuple[float, float, float] | None = None
        self._last_gps: tuple[float, float, float, Vec3] | None = None

    # ---------------------------------------------------------------- ESC telemetry

    def attach_esc(self, rotor_speeds: Callable[[], Sequence[float]] | None) -> None:
        """Report rotor_speeds() (rad/s per rotor) as an EscReading on the ESC grid from now on
        (the next grid tick, or the very next sample when none was attached); None stops it."""
        self._esc_source = rotor_speeds
        if rotor_speeds is None:
            self._esc_next = _NEVER_US
        elif self._esc_next == _NEVER_US:
            self._esc_next = 0  # sample() puts it on its grid
            self.next_due_us = self._slow_next = self._python_next = 0

    # ---------------------------------------------------------------- faults

    def set_fault(self, sensor: str, fault: str | None) -> None:
        """Inject a fault: None (healthy), "off" (no readings), "stuck" (repeat last value).

        sensor is one of "imu" (accel and gyro), "accel", "gyro", "mag", "baro", "gps".
        GPS faults apply at delivery, so readings already in flight are affected too.
        """
        if sensor not in SENSORS:
            raise ValueError(f"unknown sensor {sensor!r}; expected one of {SENSORS}")
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; expected one of {FAULTS}")
        for ch in ("accel", "gyro") if sensor == "imu" else (sensor,):
            self._fault[ch] = fault
        self._imu_faulty = self._fault["accel"] is not None or self._fault["gyro"] is not None
        log.info("sensor fault: %s -> %s", sensor, fault)

    @property
    def faults(self) -> dict[str, str | None]:
        """The fault of each channel ("accel", "gyro", "mag", "baro", "gps")."""
        return dict(self._fault)

    # ---------------------------------------------------------------- sampling

    @property
    def next_python_us(self) -> int:
        """When a GPS measurement or delivery or ESC telemetry is next due (us): what the compiled
        stretch (flight_kernel.run) leaves to Python."""
        return self._python_next

    def sample(self, t_us: int, truth_fn: Callable[[], Truth]) -> list[Reading]:
        """The readings due at t_us (IMU, mag, baro, delivered GPS, then ESC), in that order.

        Called with t_us >= next_due_us (earlier calls return [] and do nothing). If
        ticks were skipped, one reading per sensor is produced now and the sensor
        resumes on its grid. Updates next_due_us.
        """
        if t_us < self.next_due_us:
            return []
        if t_us < self._measure_next:  # only a GPS delivery or ESC telemetry: no truth needed
            return self._due(t_us, _NO_STATE, _ORIGIN)
        tr = truth_fn()
        x = (*tr.position_ned, *tr.velocity_ned, *tr.quaternion, *tr.rate_frd)
        return self._due(t_us, x, tr.specific_force_frd)

    def sample_state(self, t_us: int, state: Sequence[float], specific_force_fn: Callable[[], Vec3]) -> list[Reading]:
        """sample() from the packed state (position m NED, velocity m/s NED, quaternion FRD -> NED,
        rate rad/s FRD: entries 0..12 of dynamics.py's layout) and the specific force (m/s^2 FRD,
        called only when the IMU is due), with no Truth record built (docs/speed.md §5): the same
        readings as sample() of the same truth."""
        if t_us < self.next_due_us:
            return []
        x = state if type(state) is tuple else _floats(state)
        if t_us < self._imu_next:
            return self._due(t_us, x, _ORIGIN)
        sf = specific_force_fn()
        return self._due(t_us, x, sf if type(sf) is tuple else _floats(sf))

    def sample_vehicle(self, t_us: int, state: Sequence[float], specific_force_fn: Callable[[], Vec3]) -> list[Reading]:
        """sample_state() for the simulation whose compiled stretch (flight_kernel.run) reached
        t_us: the samples it held for t_us are reported (the values sample_state() would compute
        from this state: the kernel measured it, nothing has stepped since)."""
        if t_us < self.next_due_us:
            return []
        x = state if type(state) is tuple else _floats(state)
        if t_us < self._imu_next or self.kernel[sl.S_IMU + sl.C_HELD_T] == t_us:
            return self._due(t_us, x, _ORIGIN, True)
        sf = specific_force_fn()
        return self._due(t_us, x, sf if type(sf) is tuple else _floats(sf), True)

    def take_kernel(self, t_us: int) -> list[Reading]:
        """After a compiled stretch (Vehicle.step_many with `kernel`) that reached t_us: the readings
        of its ticks before t_us, in order, and the suite's schedule brought up to date (what it
        measured at t_us itself is held for sample_vehicle)."""
        k = self.kernel
        imu, mag, baro = map(int, k[sl.S_IMU : sl.ROWS : sl.SECTION].tolist())
        self._imu_next, self._mag_next, self._baro_next = imu, mag, baro
        gps = self._gps_next
        measure = mag if mag < baro else baro
        measure = measure if measure < gps else gps
        self._measure_slow_next = measure
        other = self._python_next
        self._slow_next = slow = measure if measure < other else other
        self.next_due_us = imu if imu < slow else slow
        self._measure_next = imu if imu < measure else measure
        out: list[Reading] = []
        count = int(k[sl.K_COUNT])
        if not count:
            return out
        k[sl.K_COUNT] = 0.0
        s_imu, s_mag = sl.S_IMU, sl.S_MAG
        fault = self._fault
        if self._imu_faulty or fault["mag"] is not None or fault["baro"] is not None:  # row by row
            rows = iter(k[sl.ROWS : sl.ROWS + sl.ROW * count].tolist())
            for sec, t, a, b, c, d, e, f, g in zip(rows, rows, rows, rows, rows, rows, rows, rows, rows):
                if sec == s_imu:
                    accel, gyro = self._imu_faults((a, b, c), (d, e, f))
                    if accel is not None or gyro is not None:
                        out.append(imu_reading(int(t), accel, gyro, g))
                elif sec == s_mag:
                    self._mag_out(int(t), (a, b, c), out)
                else:
                    self._baro_out(int(t), (a, b, c), out)
            return out
        # no fault: each value is the reading's and the last healthy one (_imu_faults, _mag_out, _baro_out)
        rows = iter(k[sl.ROWS : sl.ROWS + sl.ROW * count].tolist())
        append, make_imu = out.append, imu_reading
        accel = gyro = mag_value = baro_value = None
        for sec, t, a, b, c, d, e, f, g in zip(rows, rows, rows, rows, rows, rows, rows, rows, rows):
            if sec == s_imu:
                accel = (a, b, c)
                gyro = (d, e, f)
                append(make_imu(int(t), accel, gyro, g))
            elif sec == s_mag:
                mag_value = (a, b, c)
                append(mag_reading(int(t), mag_value))
            else:
                baro_value = (a, b, c)
                append(baro_reading(int(t), a, b, c))
        if accel is not None:
            self._last_accel, self._last_gyro = accel, gyro
        if mag_value is not None:
            self._last_mag = mag_value
        if baro_value is not None:
            self._last_baro = baro_value
        return out

    def _noise_row(self, sec: int) -> list[float]:
        """Sensor sec's (flight_kernel.S_*) next noise row (biases, then white noise), taken; a
        value it held for the kernel is dropped (the sample is made afresh)."""
        k = self.kernel
        row = int(k[sec + sl.C_INDEX])
        at = int(k[sec + sl.C_NOISE])
        width = int(k[sec + sl.C_WIDTH])
        if row >= BLOCK_SAMPLES:
            k[at : at + width * BLOCK_SAMPLES] = next(self._blocks[sec]).ravel()
            row = 0
        k[sec + sl.C_INDEX] = row + 1
        k[sec + sl.C_HELD_T] = -1.0
        values: list[float] = k[at + width * row : at + width * row + width].tolist()
        return values

    def _held(self, sec: int, t_us: int) -> list[float] | None:
        """What sensor sec measured at t_us in the compiled stretch, its noise row taken; or None."""
        k = self.kernel
        if k[sec + sl.C_HELD_T] != t_us:
            return None
        k[sec + sl.C_HELD_T] = -1.0
        k[sec + sl.C_INDEX] += 1.0
        values: list[float] = k[sec + sl.C_HELD : sec + sl.C_HELD + sl.HELD_N].tolist()
        return values

    def _due(self, t_us: int, x: Sequence[float], sf: Sequence[float], kernel: bool = False) -> list[Reading]:
        """The readings of every sensor due at t_us, from the packed truth x and the specific force
        (kernel: or what flight_kernel measured and held at t_us, for sample_vehicle)."""
        out: list[Reading] = []
        if t_us >= self._imu_next:
            accel: Vec3 | None
            gyro: Vec3 | None
            held = self._held(sl.S_IMU, t_us) if kernel else None
            if held is not None:
                ax, ay, az, gx, gy, gz, temperature_c = held
                accel, gyro = (ax, ay, az), (gx, gy, gz)
            else:
                # truth + bias + white noise; the biases have taken their walk step (sensor_errors.py)
                bax, bay, baz, bgx, bgy, bgz, wax, way, waz, wgx, wgy, wgz = self._noise_row(sl.S_IMU)
                fx, fy, fz = sf
                accel = (fx + bax + wax, fy + bay + way, fz + baz + waz)
                gyro = (x[10] + bgx + wgx, x[11] + bgy + wgy, x[12] + bgz + wgz)
            if self._imu_faulty:
                accel, gyro = self._imu_faults(accel, gyro)
            else:
                self._last_accel, self._last_gyro = accel, gyro
            if held is None and (accel is not None or gyro is not None):
                alt_m = self._home_alt_m - x[2]
                if not MIN_ALT_M <= alt_m <= MAX_ALT_M:
                    isa_temperature_k(alt_m)  # raises: outside the atmosphere model
                temperature_c = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_m - KELVIN_AT_0_C  # isa_temperature_k
            if accel is not None or gyro is not None:
                out.append(imu_reading(t_us, accel, gyro, temperature_c))
            nxt = self._imu_next + self._imu_period
            self._imu_next = nxt if nxt > t_us else self._advance(t_us, self._imu_next, self._imu_period, "imu")
            self.kernel[sl.S_IMU + sl.C_NEXT] = self._imu_next
        if t_us >= self._slow_next:
            self._due_slow(t_us, x, out, kernel)
        imu_next, slow, measure = self._imu_next, self._slow_next, self._measure_slow_next
        self.next_due_us = imu_next if imu_next < slow else slow
        self._measure_next = imu_next if imu_next < measure else measure
        return out

    def _due_slow(self, t_us: int, x: Sequence[float], out: list[Reading], kernel: bool = False) -> None:
        """Magnetometer, barometer, GPS (measure and deliver) and ESC telemetry, when due."""
        if t_us >= self._mag_next:
            held = self._held(sl.S_MAG, t_us) if kernel else None
            if held is not None:
                self._mag_out(t_us, (held[0], held[1], held[2]), out)
            else:
                self._sample_mag(t_us, x[6:10], out)
            nxt = self._mag_next + self._mag_period
            self._mag_next = nxt if nxt > t_us else self._advance(t_us, self._mag_next, self._mag_period, "mag")
            self.kernel[sl.S_MAG + sl.C_NEXT] = self._mag_next
        if t_us >= self._baro_next:
            held = self._held(sl.S_BARO, t_us) if kernel else None
            if held is not None:
                self._baro_out(t_us, (held[0], held[1], held[2]), out)
            else:
                self._sample_baro(t_us, x[2], out)
            nxt = self._baro_next + self._baro_period
            self._baro_next = nxt if nxt > t_us else self._advance(t_us, self._baro_next, self._baro_period, "baro")
            self.kernel[sl.S_BARO + sl.C_NEXT] = self._baro_next
        if t_us >= self._gps_next:
            self._measure_gps(t_us, x)
            nxt = self._gps_next + self._gps_period
            self._gps_next = nxt if nxt > t_us else self._advance(t_us, self._gps_next, self._gps_period, "gps")
        pending = self._gps_pending
        if pending and pending[0][0] <= t_us:
            self._deliver_gps(t_us, out)
        if t_us >= self._esc_next:
            source = self._esc_source
            if source is not None:
                out.append(EscReading(t_us, tuple([max(0.0, float(w)) for w in source()])))
                self._esc_next = self._advance(t_us, self._esc_next, self._esc_period, "esc")
        measure = min(self._mag_next, self._baro_next, self._gps_next)
        self._measure_slow_next = measure
        other = min(pending[0][0] if pending else _NEVER_US, self._esc_next)
        self._python_next = min(self._gps_next, other)
        self._slow_next = min(measure, other)

    @staticmethod
    def _advance(t_us: int, due_us: int, period_us: int, name: str) -> int:
        nxt = due_us + period_us
        if nxt <= t_us:  # called late: skip to the grid tick after t_us
            log.debug("%s: missed ticks %d..%d us", name, due_us, t_us)
            nxt = (t_us // period_us + 1) * period_us
        return nxt

    def _imu_faults(self, accel: Vec3, gyro: Vec3) -> tuple[Vec3 | None, Vec3 | None]:
        """accel and gyro as their faults make them: None when "off", the last healthy value when "stuck"."""
        fault = self._fault
        fa, fg = fault["accel"], fault["gyro"]
        out_a: Vec3 | None = accel
        out_g: Vec3 | None = gyro
        if fa is None:
            self._last_accel = accel
        elif fa == "stuck":
            if self._last_accel is None:
                self._last_accel = accel
            out_a = self._last_accel
        else:
            out_a = None
        if fg is None:
            self._last_gyro = gyro
        elif fg == "stuck":
            if self._last_gyro is None:
                self._last_gyro = gyro
            out_g = self._last_gyro
        else:
            out_g = None
        return out_a, out_g

    def _sample_mag(self, t_us: int, q: Sequence[float], out: list[Reading]) -> None:
        b0, b1, b2, w0, w1, w2 = self._noise_row(sl.S_MAG)  # bias, then white noise (sensor_errors.py)
        f0, f1, f2 = ned_to_frd(q, self._field_ned)
        self._mag_out(t_us, (f0 + b0 + w0, f1 + b1 + w1, f2 + b2 + w2), out)

    def _mag_out(self, t_us: int, value: Vec3, out: list[Reading]) -> None:
        """The magnetometer's reading of value (T FRD) as its fault makes it."""
        fault = self._fault["mag"]
        if fault is None:
            self._last_mag = value
        elif fault == "stuck":
            if self._last_mag is None:
                self._last_mag = value
            value = self._last_mag
        else:
            return
        out.append(mag_reading(t_us, value))

    def _sample_baro(self, t_us: int, down_m: float, out: list[Reading]) -> None:
        bias, white = self._noise_row(sl.S_BARO)  # bias, then white noise (sensor_errors.py)
        p, temp_k, _ = isa(self._home_alt_m - down_m)
        p_meas = p + bias + self._baro_drift_pa_s * (t_us * 1e-6) + white
        if self._fault["baro"] == "off":
            return
        last = self._last_baro
        if self._fault["baro"] is None or last is None:  # else stuck: the last healthy value
            last = (p_meas, temp_k - KELVIN_AT_0_C, pressure_altitude_m(p_meas))
        self._baro_out(t_us, last, out)

    def _baro_out(self, t_us: int, value: tuple[float, float, float], out: list[Reading]) -> None:
        """The barometer's reading of value (pressure Pa, temperature deg C, pressure altitude m)
        as its fault makes it."""
        fault = self._fault["baro"]
        if fault is None:
            self._last_baro = value
        elif fault == "stuck":
            if self._last_baro is None:
                self._last_baro = value
            value = self._last_baro
        else:
            return
        out.append(baro_reading(t_us, *value))

    def _measure_gps(self, t_us: int, x: Sequence[float]) -> None:
        cfg = self.config.gps
        # position noise, velocity noise, then the slow error's Gauss-Markov step: 9 draws
        n0, n1, n2, n3, n4, n5, n6, n7, n8 = self._gps_n.take(9)
        b = self._gps_bias
        sh, sv = cfg.horizontal_noise_m, cfg.vertical_noise_m
        lat, lon, alt = ned_to_geodetic(self.home, x[0] + b[0] + sh * n0, x[1] + b[1] + sh * n1, x[2] + b[2] + sv * n2)
        svh, svv = cfg.velocity_horizontal_noise_m_s, cfg.velocity_vertical_noise_m_s
        v = (x[3] + svh * n3, x[4] + svh * n4, x[5] + svv * n5)
        a, kh, kv = self._gps_a, self._gps_kh, self._gps_kv
        self._gps_bias = (a * b[0] + kh * n6, a * b[1] + kh * n7, a * b[2] + kv * n8)
        self._gps_pending.append((t_us + self._gps_latency, t_us, lat, lon, alt, v))

    def _deliver_gps(self, t_us: int, out: list[Reading]) -> None:
        cfg = self.config.gps
        pending = self._gps_pending
        while pending and pending[0][0] <= t_us:
            _, measured_us, lat, lon, alt, v = pending.popleft()
            fault = self._fault["gps"]
            if fault == "off":
                continue
            if fault == "stuck":
                if self._last_gps is None:
                    self._last_gps = (lat, lon, alt, v)
                lat, lon, alt, v = self._last_gps
            else:
                self._last_gps = (lat, lon, alt, v)
            out.append(
                GpsReading(t_us, lat, lon, alt, v, cfg.fix_type, cfg.satellites, cfg.eph_m, cfg.epv_m, measured_us)
            )

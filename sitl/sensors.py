"""Sensor models: IMU, magnetometer, barometer, GPS, and ESC telemetry, sampled from the physics truth.

Each sensor ticks on its own grid t_us = 0, P, 2P, ... (P = 1e6 / rate_hz, an integer
number of physics steps). A measurement is truth + bias + white noise; biases follow a
random walk integrated per sample (b += sigma_rw sqrt(P) n), except GPS position, whose
slowly varying error is a first-order Gauss-Markov process (bounded, as real GPS
error is) started from its stationary distribution. GPS is measured at its tick and
delivered latency_s later. Each sensor draws from one NormalStream named after it
("imu", "mag", "baro", "gps") in a fixed order, so its noise depends only on the seed
and its sample index: faults do not change the noise that follows them.

ESC telemetry (EscReading, 50 Hz by default) reports each rotor's speed in rad/s, as a real
ESC's RPM telemetry does (PX4's esc_status), from a source the owner of the vehicle attaches
(SensorSuite.attach_esc; Simulation.attach does it for the firmware it attaches); it is noise-free and draws
no random numbers, so attaching it changes no other sensor's noise. Without a source there is
no ESC telemetry (a vehicle without telemetry-capable ESCs).

Frames and units: accelerations m/s^2 and rates rad/s in body FRD, magnetic field in
tesla FRD, pressure Pa, temperature deg C, GPS lat/lon degrees (WGS-84 via the PX4 map
projection, see geodesy), altitude metres AMSL, velocity m/s NED.

Default noise levels (1-sigma per sample, per axis) are those of PX4's Gazebo Classic
models at these rates, rounded: IMU white noise = noise density x sqrt(rate) (iris:
accel 0.00186 m/s^2/sqrt(Hz), gyro 0.000187 rad/s/sqrt(Hz) at 250 Hz -> 0.03, 0.003;
accel rounded up to 0.05 for vibration), magnetometer ~0.5 mGauss, barometer 1 Pa
(gazebo_barometer_plugin), GPS delay 0.1 s (Gazebo uses 0.12 s; 0.1 s keeps it a
multiple of common physics steps). GPS errors are kept small by default (5 cm slow error,
2 cm/s velocity noise), as quiet as PX4's own SITL GPS, so a hover holds within a few
centimetres as users of PX4 SITL expect; raise them in GpsConfig for a realistic receiver.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, TypeVar

from .atmosphere import KELVIN_AT_0_C, isa, isa_temperature_k, pressure_altitude_m
from .dynamics import ned_to_frd
from .geodesy import Home, ned_to_geodetic
from .magnetic import MagneticField, field_ned_tesla
from .noise import RunRandom
from .rotation import Quat, Vec3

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


# --------------------------------------------------------------------------- configs


def _check_config(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be a finite number, got {v!r}")
        if f.name == "rate_hz" or f.name.endswith("time_constant_s"):
            if v <= 0:
                raise ValueError(f"{type(obj).__name__}.{f.name} must be > 0, got {v!r}")
        elif f.name != "drift_pa_s" and v < 0:
            raise ValueError(f"{type(obj).__name__}.{f.name} must be >= 0, got {v!r}")


def _noise_fields(obj: object) -> list[str]:
    return [f.name for f in fields(obj) if f.metadata.get("noise")]  # type: ignore[arg-type]


def _noise(default: float) -> float:
    """A field that SensorConfig.noise_free() sets to zero."""
    return field(default=default, metadata={"noise": True})


@dataclass(frozen=True)
class ImuConfig:
    """Accelerometer + gyroscope: white noise per sample and bias random walk per sqrt(s)."""

    rate_hz: float = 250.0
    accel_noise_m_s2: float = _noise(0.05)
    accel_bias_rw_m_s2_sqrt_s: float = _noise(0.001)
    gyro_noise_rad_s: float = _noise(0.003)
    gyro_bias_rw_rad_s_sqrt_s: float = _noise(1e-4)

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class MagConfig:
    """Magnetometer: white noise (T) and bias random walk (T/sqrt(s); Gazebo 6.4e-6 G)."""

    rate_hz: float = 50.0
    noise_tesla: float = _noise(5e-8)
    bias_rw_tesla_sqrt_s: float = _noise(6.4e-10)

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class BaroConfig:
    """Barometer: white noise (Pa), bias random walk (Pa/sqrt(s)), linear drift (Pa/s).

    1 Pa is about 8.5 cm of altitude near sea level; 0.1 Pa/sqrt(s) wanders ~0.5 m/h.
    """

    rate_hz: float = 50.0
    noise_pa: float = _noise(1.0)
    bias_rw_pa_sqrt_s: float = _noise(0.1)
    drift_pa_s: float = _noise(0.0)

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class GpsConfig:
    """GPS: position = truth + Gauss-Markov error + white noise, velocity = truth + white noise.

    *_bias_m are the stationary 1-sigma of the slowly varying error per axis, with
    correlation time bias_time_constant_s (Gazebo gps_corellation_time 60 s).
    eph_m / epv_m are the reported accuracies (constant), about the modelled errors.
    """

    rate_hz: float = 10.0
    latency_s: float = 0.1
    horizontal_noise_m: float = _noise(0.1)
    horizontal_bias_m: float = _noise(0.05)
    vertical_noise_m: float = _noise(0.2)
    vertical_bias_m: float = _noise(0.1)
    bias_time_constant_s: float = 60.0
    velocity_horizontal_noise_m_s: float = _noise(0.02)
    velocity_vertical_noise_m_s: float = _noise(0.04)
    fix_type: int = 3  # MAVLink GPS_FIX_TYPE_3D_FIX
    satellites: int = 10
    eph_m: float = 0.8
    epv_m: float = 1.0

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class EscConfig:
    """ESC telemetry: how often every rotor's speed is reported (PX4's esc_status rate is of this order)."""

    rate_hz: float = 50.0

    def __post_init__(self) -> None:
        _check_config(self)


_C = TypeVar("_C", ImuConfig, MagConfig, BaroConfig, GpsConfig)  # a sensor config without_noise can zero


@dataclass(frozen=True)
class SensorConfig:
    imu: ImuConfig = ImuConfig()
    mag: MagConfig = MagConfig()
    baro: BaroConfig = BaroConfig()
    gps: GpsConfig = GpsConfig()
    esc: EscConfig = EscConfig()

    @classmethod
    def noise_free(cls) -> SensorConfig:
        """The default config with every noise, bias and drift term zero (rates, latency kept)."""
        return cls().without_noise()

    def without_noise(self) -> SensorConfig:
        """This config with every noise, bias and drift term zero."""

        def zero(c: _C) -> _C:
            zeros: dict[str, Any] = {name: 0.0 for name in _noise_fields(c)}
            return replace(c, **zeros)

        return SensorConfig(zero(self.imu), zero(self.mag), zero(self.baro), zero(self.gps), self.esc)


# --------------------------------------------------------------------------- readings


@dataclass(frozen=True, slots=True)
class ImuReading:
    """One IMU sample. A channel whose fault is "off" is None (the other still reports)."""

    t_us: int
    accel_frd_m_s2: Vec3 | None
    gyro_frd_rad_s: Vec3 | None
    temperature_c: float


@dataclass(frozen=True, slots=True)
class MagReading:
    t_us: int
    field_frd_tesla: Vec3


@dataclass(frozen=True, slots=True)
class BaroReading:
    t_us: int
    pressure_pa: float
    temperature_c: float
    pressure_alt_m: float  # ISA altitude AMSL of pressure_pa


@dataclass(frozen=True, slots=True)
class GpsReading:
    """A GPS fix; t_us is when it is delivered, measured_t_us when the truth was sampled."""

    t_us: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    velocity_ned_m_s: Vec3
    fix_type: int
    satellites: int
    eph_m: float
    epv_m: float
    measured_t_us: int


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """The power module: pack voltage (V), current (A) and charge drawn so far (mAh)."""

    t_us: int
    voltage_v: float
    current_a: float
    consumed_mah: float


@dataclass(frozen=True, slots=True)
class EscReading:
    """ESC telemetry: each rotor's measured speed (rad/s, >= 0), in the motor order."""

    t_us: int
    rotor_speeds_rad_s: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class CrashReading:
    """The world's report of a crash: a touchdown faster than CRASH_IMPACT_SPEED_M_S or tilted
    past CRASH_TILT_COS (vehicle.py). No real sensor: it is how the firmware learns that the
    vehicle hit the ground, to tell its operator (docs/battery.md §3)."""

    t_us: int  # the touchdown
    impact_speed_m_s: float  # vertical speed into the ground
    tilt_rad: float  # from level at the touchdown
    position_ned: Vec3  # where it hit (m)


Reading = ImuReading | MagReading | BaroReading | GpsReading | BatteryReading | EscReading | CrashReading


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


class SensorSuite:
    """All sensors of one vehicle, driven by the physics loop.

    Every physics step the caller does ``if t_us >= suite.next_due_us:
    readings = suite.sample(t_us, truth_fn)``; sample() calls truth_fn() at most once,
    and only when some sensor measures at t_us.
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

        self._imu_n = rng.normal_stream("imu")
        self._mag_n = rng.normal_stream("mag")
        self._baro_n = rng.normal_stream("baro")
        self._gps_n = rng.normal_stream("gps")

        imu, mag, baro, gps = config.imu, config.mag, config.baro, config.gps
        self._accel_rw = imu.accel_bias_rw_m_s2_sqrt_s * math.sqrt(self._imu_period * 1e-6)
        self._gyro_rw = imu.gyro_bias_rw_rad_s_sqrt_s * math.sqrt(self._imu_period * 1e-6)
        self._mag_rw = mag.bias_rw_tesla_sqrt_s * math.sqrt(self._mag_period * 1e-6)
        self._baro_rw = baro.bias_rw_pa_sqrt_s * math.sqrt(self._baro_period * 1e-6)
        a = math.exp(-self._gps_period * 1e-6 / gps.bias_time_constant_s)
        self._gps_a = a
        self._gps_kh = gps.horizontal_bias_m * math.sqrt(1.0 - a * a)
        self._gps_kv = gps.vertical_bias_m * math.sqrt(1.0 - a * a)

        self._accel_bias: Vec3 = (0.0, 0.0, 0.0)
        self._gyro_bias: Vec3 = (0.0, 0.0, 0.0)
        self._mag_bias: Vec3 = (0.0, 0.0, 0.0)
        self._baro_bias = 0.0
        g = self._gps_n
        self._gps_bias: Vec3 = (gps.horizontal_bias_m * g(), gps.horizontal_bias_m * g(), gps.vertical_bias_m * g())
        # (deliver_us, measured_us, lat, lon, alt, velocity)
        self._gps_pending: deque[tuple[int, int, float, float, float, Vec3]] = deque()

        self._fault: dict[str, str | None] = dict.fromkeys(_CHANNELS)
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
            self.next_due_us = 0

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
        log.info("sensor fault: %s -> %s", sensor, fault)

    @property
    def faults(self) -> dict[str, str | None]:
        """The fault of each channel ("accel", "gyro", "mag", "baro", "gps")."""
        return dict(self._fault)

    # ---------------------------------------------------------------- sampling

    def sample(self, t_us: int, truth_fn: Callable[[], Truth]) -> list[Reading]:
        """The readings due at t_us (IMU, mag, baro, delivered GPS, then ESC), in that order.

        Called with t_us >= next_due_us (earlier calls return [] and do nothing). If
        ticks were skipped, one reading per sensor is produced now and the sensor
        resumes on its grid. Updates next_due_us.
        """
        if t_us < self.next_due_us:
            return []
        out: list[Reading] = []
        truth: Truth | None = None
        if t_us >= self._imu_next:
            truth = truth_fn()
            r: Reading | None = self._sample_imu(t_us, truth)
            if r is not None:
                out.append(r)
            self._imu_next = self._advance(t_us, self._imu_next, self._imu_period, "imu")
        if t_us >= self._mag_next:
            if truth is None:
                truth = truth_fn()
            r = self._sample_mag(t_us, truth)
            if r is not None:
                out.append(r)
            self._mag_next = self._advance(t_us, self._mag_next, self._mag_period, "mag")
        if t_us >= self._baro_next:
            if truth is None:
                truth = truth_fn()
            r = self._sample_baro(t_us, truth)
            if r is not None:
                out.append(r)
            self._baro_next = self._advance(t_us, self._baro_next, self._baro_period, "baro")
        if t_us >= self._gps_next:
            if truth is None:
                truth = truth_fn()
            self._measure_gps(t_us, truth)
            self._gps_next = self._advance(t_us, self._gps_next, self._gps_period, "gps")
        pending = self._gps_pending
        if pending and pending[0][0] <= t_us:
            self._deliver_gps(t_us, out)
        if t_us >= self._esc_next:
            source = self._esc_source
            if source is not None:
                out.append(EscReading(t_us, tuple(max(0.0, float(w)) for w in source())))
                self._esc_next = self._advance(t_us, self._esc_next, self._esc_period, "esc")
        self.next_due_us = min(
            self._imu_next,
            self._mag_next,
            self._baro_next,
            self._gps_next,
            pending[0][0] if pending else _NEVER_US,
            self._esc_next,
        )
        return out

    @staticmethod
    def _advance(t_us: int, due_us: int, period_us: int, name: str) -> int:
        nxt = due_us + period_us
        if nxt <= t_us:  # called late: skip to the grid tick after t_us
            log.debug("%s: missed ticks %d..%d us", name, due_us, t_us)
            nxt = (t_us // period_us + 1) * period_us
        return nxt

    def _sample_imu(self, t_us: int, truth: Truth) -> ImuReading | None:
        cfg = self.config.imu
        fx, fy, fz = truth.specific_force_frd
        wx, wy, wz = truth.rate_frd
        bax, bay, baz = self._accel_bias
        bgx, bgy, bgz = self._gyro_bias
        sa = cfg.accel_noise_m_s2
        sg = cfg.gyro_noise_rad_s
        # white noise of accel and gyro, then the bias random walks: 12 draws in that order
        nax, nay, naz, ngx, ngy, ngz, nbax, nbay, nbaz, nbgx, nbgy, nbgz = self._imu_n.take(12)
        accel: Vec3 | None = (fx + bax + sa * nax, fy + bay + sa * nay, fz + baz + sa * naz)
        gyro: Vec3 | None = (wx + bgx + sg * ngx, wy + bgy + sg * ngy, wz + bgz + sg * ngz)
        ka, kg = self._accel_rw, self._gyro_rw
        self._accel_bias = (bax + ka * nbax, bay + ka * nbay, baz + ka * nbaz)
        self._gyro_bias = (bgx + kg * nbgx, bgy + kg * nbgy, bgz + kg * nbgz)

        fault = self._fault
        fa, fg = fault["accel"], fault["gyro"]
        if fa is None:
            self._last_accel = accel
        elif fa == "stuck":
            if self._last_accel is None:
                self._last_accel = accel
            accel = self._last_accel
        else:
            accel = None
        if fg is None:
            self._last_gyro = gyro
        elif fg == "stuck":
            if self._last_gyro is None:
                self._last_gyro = gyro
            gyro = self._last_gyro
        else:
            gyro = None
        if accel is None and gyro is None:
            return None
        temperature_c = isa_temperature_k(self.home.alt_m - truth.position_ned[2]) - KELVIN_AT_0_C
        return ImuReading(t_us, accel, gyro, temperature_c)

    def _sample_mag(self, t_us: int, truth: Truth) -> MagReading | None:
        s = self.config.mag.noise_tesla
        f0, f1, f2 = ned_to_frd(truth.quaternion, self._field_ned)
        b0, b1, b2 = self._mag_bias
        nw0, nw1, nw2, nb0, nb1, nb2 = self._mag_n.take(6)  # white noise, then the bias walk
        value = (f0 + b0 + s * nw0, f1 + b1 + s * nw1, f2 + b2 + s * nw2)
        k = self._mag_rw
        self._mag_bias = (b0 + k * nb0, b1 + k * nb1, b2 + k * nb2)
        fault = self._fault["mag"]
        if fault is None:
            self._last_mag = value
        elif fault == "stuck":
            if self._last_mag is None:
                self._last_mag = value
            value = self._last_mag
        else:
            return None
        return MagReading(t_us, value)

    def _sample_baro(self, t_us: int, truth: Truth) -> BaroReading | None:
        cfg = self.config.baro
        n = self._baro_n
        p, temp_k, _ = isa(self.home.alt_m - truth.position_ned[2])
        p_meas = p + self._baro_bias + cfg.drift_pa_s * (t_us * 1e-6) + cfg.noise_pa * n()
        self._baro_bias += self._baro_rw * n()
        fault = self._fault["baro"]
        if fault is None:
            value = (p_meas, temp_k - KELVIN_AT_0_C, pressure_altitude_m(p_meas))
            self._last_baro = value
        elif fault == "stuck":
            if self._last_baro is None:
                self._last_baro = (p_meas, temp_k - KELVIN_AT_0_C, pressure_altitude_m(p_meas))
            value = self._last_baro
        else:
            return None
        return BaroReading(t_us, *value)

    def _measure_gps(self, t_us: int, truth: Truth) -> None:
        cfg = self.config.gps
        n = self._gps_n
        pos = truth.position_ned
        vel = truth.velocity_ned
        b = self._gps_bias
        sh, sv = cfg.horizontal_noise_m, cfg.vertical_noise_m
        lat, lon, alt = ned_to_geodetic(
            self.home, pos[0] + b[0] + sh * n(), pos[1] + b[1] + sh * n(), pos[2] + b[2] + sv * n()
        )
        svh, svv = cfg.velocity_horizontal_noise_m_s, cfg.velocity_vertical_noise_m_s
        v = (vel[0] + svh * n(), vel[1] + svh * n(), vel[2] + svv * n())
        a, kh, kv = self._gps_a, self._gps_kh, self._gps_kv
        self._gps_bias = (a * b[0] + kh * n(), a * b[1] + kh * n(), a * b[2] + kv * n())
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

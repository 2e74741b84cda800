"""The records the sensors (sensors.py) and the world (vehicle.py) hand to the firmware.

Frames and units as sensors.py says: body FRD, NED, SI units, degrees only for GPS lat/lon.
Every record is a frozen slots dataclass; imu_reading and baro_reading build the two a sensor
suite makes most often at half the cost of their __init__ (docs/speed.md §5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, TypeVar

from .rotation import Vec3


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


_R = TypeVar("_R", ImuReading, BaroReading)  # the records with four fields

Reading = ImuReading | MagReading | BaroReading | GpsReading | BatteryReading | EscReading | CrashReading


def _slot_constructor(cls: type[_R]) -> Callable[[Any, Any, Any, Any], _R]:
    """A constructor of a frozen slots dataclass with four fields and no __post_init__ that sets
    the slots directly: the object cls(a, b, c, d) builds (equal, as frozen), at about half the
    cost of the generated __init__'s object.__setattr__ calls (docs/speed.md §5)."""
    s0, s1, s2, s3 = (cls.__dict__[f.name].__set__ for f in fields(cls))
    new = object.__new__

    def make(a: Any, b: Any, c: Any, d: Any) -> _R:
        r = new(cls)
        s0(r, a)
        s1(r, b)
        s2(r, c)
        s3(r, d)
        return r

    return make


def mag_reading(t_us: int, field_frd_tesla: Vec3) -> MagReading:
    """MagReading(t_us, field_frd_tesla), its two slots set directly as _slot_constructor's are."""
    r = _new(MagReading)
    _set_mag_t(r, t_us)
    _set_mag_field(r, field_frd_tesla)
    return r


_new = object.__new__
_set_mag_t = MagReading.__dict__["t_us"].__set__
_set_mag_field = MagReading.__dict__["field_frd_tesla"].__set__
imu_reading = _slot_constructor(ImuReading)
baro_reading = _slot_constructor(BaroReading)

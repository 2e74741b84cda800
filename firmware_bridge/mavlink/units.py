"""MAVLink unit scaling: the one place where SI values become wire integers and back.

Inside the code everything is SI (m, m/s, rad, V, A, Pa, T, fractions 0..1); MAVLink
packs many fields as scaled integers. Each function here converts one SI quantity to the
scaled integer of the field type it is used for (named in its docstring), rounding to
the nearest integer and clamping to that type's range, so a message always packs. An
input that is not a finite number (NaN, None) becomes the field's documented "unknown"
value where MAVLink has one, else 0; +-inf clamps. The inverse functions (`from_...`)
map the unknown value back to NaN.

Conventions: degE7 = 1e-7 degree (lat/lon), mm, cm, cm/s, cdeg = 0.01 degree, mV,
cA = 10 mA, mAh, percent (0..100), hPa (= mbar), gauss. Headings are wrapped to
[0, 360) degrees; signed angles are not wrapped.
"""

from __future__ import annotations

import math

INT8 = (-(1 << 7), (1 << 7) - 1)
UINT8 = (0, (1 << 8) - 1)
INT16 = (-(1 << 15), (1 << 15) - 1)
UINT16 = (0, (1 << 16) - 1)
INT32 = (-(1 << 31), (1 << 31) - 1)
UINT32 = (0, (1 << 32) - 1)

UINT16_UNKNOWN = 65535  # UINT16_MAX: "unknown" in eph/epv, vel, cog, hdg, voltage_battery, voltages[]
INT16_UNKNOWN = 32767  # INT16_MAX: "unknown" in BATTERY_STATUS.temperature
MINUS_ONE = -1  # "unknown" in current_battery, current_consumed, energy_consumed, battery_remaining

DEG_PER_RAD = 180.0 / math.pi
TESLA_PER_GAUSS = 1e-4
PA_PER_HPA = 100.0
STANDARD_GRAVITY = 9.80665


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and x == x and x not in (math.inf, -math.inf)


def scaled(x: float | None, scale: float, limits: tuple[int, int], unknown: int = 0) -> int:
    """round(x * scale) clamped to limits; `unknown` for NaN / None; +-inf clamps."""
    if x is None or x != x:
        return unknown
    lo, hi = limits
    v = x * scale
    if v >= hi:
        return hi
    if v <= lo:
        return lo
    return int(round(v))


# ---------------------------------------------------------------- position and altitude


def deg_e7(deg: float) -> int:
    """Latitude / longitude in degrees -> degE7 (int32)."""
    return scaled(deg, 1e7, INT32)


def from_deg_e7(v: int) -> float:
    return v * 1e-7


def mm(m: float) -> int:
    """Metres -> millimetres (int32: GLOBAL_POSITION_INT.alt/relative_alt, GPS_RAW_INT.alt, HOME_POSITION.altitude)."""
    return scaled(m, 1000.0, INT32)


def from_mm(v: int) -> float:
    return v * 1e-3


def mm_u32(m: float) -> int:
    """Metres -> millimetres (uint32, 0 = unknown: GPS_RAW_INT.h_acc / v_acc)."""
    return scaled(m, 1000.0, UINT32, 0)


def cm(m: float) -> int:
    """Metres -> centimetres (uint16, 65535 = unknown: GPS_RAW_INT.eph / epv)."""
    return scaled(m, 100.0, (0, UINT16_UNKNOWN - 1), UINT16_UNKNOWN)


def from_cm(v: int) -> float:
    return math.nan if v == UINT16_UNKNOWN else v * 1e-2


# ---------------------------------------------------------------- velocity


def cm_s(v: float) -> int:
    """m/s -> cm/s (int16: GLOBAL_POSITION_INT.vx/vy/vz)."""
    return scaled(v, 100.0, INT16)


def from_cm_s(v: int) -> float:
    return v * 1e-2


def cm_s_u16(v: float) -> int:
    """Speed m/s -> cm/s (uint16, 65535 = unknown: GPS_RAW_INT.vel)."""
    return scaled(v, 100.0, (0, UINT16_UNKNOWN - 1), UINT16_UNKNOWN)


def from_cm_s_u16(v: int) -> float:
    return math.nan if v == UINT16_UNKNOWN else v * 1e-2


def mm_s_u32(v: float) -> int:
    """Speed accuracy m/s -> mm/s (uint32, 0 = unknown: GPS_RAW_INT.vel_acc)."""
    return scaled(v, 1000.0, UINT32, 0)


# ---------------------------------------------------------------- angles


def cdeg(rad: float) -> int:
    """Signed angle in radians -> centidegrees (int16, not wrapped)."""
    return scaled(rad, 100.0 * DEG_PER_RAD, INT16)


def from_cdeg(v: int) -> float:
    """Centidegrees -> radians."""
    return math.radians(v * 1e-2)


def heading_cdeg(rad: float) -> int:
    """Heading in radians -> centidegrees wrapped to 0..35999 (uint16, 65535 = unknown:
    GLOBAL_POSITION_INT.hdg, GPS_RAW_INT.cog)."""
    if not _finite(rad):
        return UINT16_UNKNOWN
    v = int(round(math.degrees(rad) * 100.0)) % 36000
    return v


def from_heading_cdeg(v: int) -> float:
    """Centidegrees 0..35999 -> radians in [0, 2 pi); NaN for 65535."""
    return math.nan if v == UINT16_UNKNOWN else math.radians(v * 1e-2)


def heading_deg(rad: float) -> int:
    """Heading in radians -> whole degrees 0..359 (int16: VFR_HUD.heading; 0 if unknown)."""
    if not _finite(rad):
        return 0
    return int(round(math.degrees(rad))) % 360


def from_heading_deg(v: int) -> float:
    return math.radians(v)


# ---------------------------------------------------------------- power


def mv(volts: float) -> int:
    """Volts -> millivolts (uint16, 65535 = unknown: SYS_STATUS.voltage_battery, BATTERY_STATUS.voltages[])."""
    return scaled(volts, 1000.0, (0, UINT16_UNKNOWN - 1), UINT16_UNKNOWN)


def from_mv(v: int) -> float:
    return math.nan if v == UINT16_UNKNOWN else v * 1e-3


def ca(amps: float) -> int:
    """Amperes -> centiamperes, 10 mA (int16, -1 = unknown: SYS_STATUS/BATTERY_STATUS.current_battery)."""
    return scaled(amps, 100.0, (0, INT16[1]), MINUS_ONE)


def from_ca(v: int) -> float:
    return math.nan if v == MINUS_ONE else v * 1e-2


def mah(charge_mah: float) -> int:
    """Charge in mAh (int32, -1 = unknown: BATTERY_STATUS.current_consumed)."""
    return scaled(charge_mah, 1.0, (0, INT32[1]), MINUS_ONE)


def from_mah(v: int) -> float:
    return math.nan if v == MINUS_ONE else float(v)


def percent(fraction: float) -> int:
    """Fraction 0..1 -> whole percent 0..100, rounded (int8, -1 = unknown: BATTERY_STATUS.battery_remaining)."""
    return scaled(fraction, 100.0, (0, 100), MINUS_ONE)


def percent_ceil(fraction: float) -> int:
    """Fraction 0..1 -> whole percent 0..100 rounded up, as PX4's SYS_STATUS.battery_remaining
    (so 0.4 % left reads 1 %, not empty); -1 = unknown."""
    if fraction is None or fraction != fraction:
        return MINUS_ONE
    return max(0, min(100, math.ceil(fraction * 100.0 - 1e-9)))


def from_percent(v: int) -> float:
    """Percent -> fraction 0..1; NaN for -1."""
    return math.nan if v == MINUS_ONE else v * 1e-2


def percent_u16(fraction: float) -> int:
    """Fraction -> whole percent (uint16, 0 if unknown: VFR_HUD.throttle)."""
    return scaled(fraction, 100.0, (0, 100), 0)


def cdegc(celsius: float) -> int:
    """deg C -> centidegrees C (int16, INT16_MAX = unknown: BATTERY_STATUS.temperature, SCALED_PRESSURE.temperature)."""
    return scaled(celsius, 100.0, (INT16[0], INT16_UNKNOWN - 1), INT16_UNKNOWN)


def from_cdegc(v: int) -> float:
    return math.nan if v == INT16_UNKNOWN else v * 1e-2


# ---------------------------------------------------------------- air data and IMU (float fields)


def hpa(pa: float) -> float:
    """Pascal -> hectopascal = mbar (float: HIGHRES_IMU.abs_pressure, SCALED_PRESSURE.press_abs)."""
    return pa / PA_PER_HPA


def from_hpa(v: float) -> float:
    return v * PA_PER_HPA


def gauss(tesla: float) -> float:
    """Tesla -> gauss (float: HIGHRES_IMU.xmag...)."""
    return tesla / TESLA_PER_GAUSS


def from_gauss(v: float) -> float:
    return v * TESLA_PER_GAUSS


def mgauss(tesla: float) -> int:
    """Tesla -> milligauss (int16: SCALED_IMU.xmag...)."""
    return scaled(tesla, 1e3 / TESLA_PER_GAUSS, INT16)


def from_mgauss(v: int) -> float:
    return v * 1e-3 * TESLA_PER_GAUSS


def mg(m_s2: float) -> int:
    """Acceleration m/s^2 -> milli-g (int16: SCALED_IMU.xacc...)."""
    return scaled(m_s2, 1000.0 / STANDARD_GRAVITY, INT16)


def from_mg(v: int) -> float:
    return v * STANDARD_GRAVITY / 1000.0


def mrad_s(rad_s: float) -> int:
    """Angular rate rad/s -> mrad/s (int16: SCALED_IMU.xgyro...)."""
    return scaled(rad_s, 1000.0, INT16)


def from_mrad_s(v: int) -> float:
    return v * 1e-3


# ---------------------------------------------------------------- time


def time_boot_ms(t_us: int) -> int:
    """Simulated time in us -> ms since boot (uint32, wraps as MAVLink's does after 49.7 days)."""
    return (int(t_us) // 1000) & 0xFFFFFFFF


def from_time_boot_ms(v: int) -> int:
    """ms since boot -> us."""
    return v * 1000

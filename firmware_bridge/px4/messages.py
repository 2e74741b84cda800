"""What we send PX4's simulator_mavlink, built with pymavlink from our readings and truth.

HIL_SENSOR (specific force and rates in body FRD, field in gauss, pressure in hPa) with
fields_updated naming what is fresh, HIL_GPS (degE7, mm, cm/s, eph/epv in cm, as PX4
reads them), HIL_STATE_QUATERNION (truth) and our HEARTBEAT. Field meanings and PX4's
conversions: docs/px4_bridge.md §4-§6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.mavlink import units
from sitl.geodesy import Home, ned_to_geodetic
from sitl.rotation import quat_rotate
from sitl.sensors import BaroReading, GpsReading, ImuReading, MagReading, Reading, Truth

# fields_updated groups as PX4 tests them (SimulatorMavlink.hpp SensorSource): whole masks
ACCEL_BITS = 0b111
GYRO_BITS = 0b111000
MAG_BITS = 0b111000000
BARO_BITS = 0b1101000000000  # abs_pressure (9), pressure_alt (11), temperature (12)
FULL_RESET_BIT = 1 << 31  # "full reset of the simulation", as jMAVSim sends after a reset

COG_MIN_SPEED_M_S = 0.1  # below this ground speed the course is unknown (cog 65535)
# Our identity on the simulator link: gazebo-classic's mavlink_interface sends as system 1,
# component 200; PX4 ignores both. We use system 1 + instance.
SIM_COMPONENT_ID = 200


@dataclass
class HilSensorState:
    """The last value of every HIL_SENSOR field (PX4 reads only the groups flagged fresh)."""

    accel_frd_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_frd_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pressure_hpa: float = 0.0
    pressure_alt_m: float = 0.0
    temperature_c: float = 15.0

    def update(self, readings: list[Reading]) -> int:
        """Take in the readings of one step; returns the fields_updated bits of what is fresh."""
        bits = 0
        for r in readings:
            if isinstance(r, ImuReading):
                if r.accel_frd_m_s2 is not None:
                    self.accel_frd_m_s2, bits = r.accel_frd_m_s2, bits | ACCEL_BITS
                if r.gyro_frd_rad_s is not None:
                    self.gyro_frd_rad_s, bits = r.gyro_frd_rad_s, bits | GYRO_BITS
            elif isinstance(r, MagReading):
                self.mag_frd_gauss = tuple(units.gauss(v) for v in r.field_frd_tesla)  # type: ignore[assignment]
                bits |= MAG_BITS
            elif isinstance(r, BaroReading):
                self.pressure_hpa = units.hpa(r.pressure_pa)
                self.pressure_alt_m = r.pressure_alt_m
                self.temperature_c = r.temperature_c
                bits |= BARO_BITS
        return bits


def hil_sensor(mav: mavlink.MAVLink, t_us: int, s: HilSensorState, fields_updated: int):
    """HIL_SENSOR of sensor id 0 (the one whose time_usec is PX4's clock); no airspeed sensor."""
    a, g, m = s.accel_frd_m_s2, s.gyro_frd_rad_s, s.mag_frd_gauss
    return mav.hil_sensor_encode(
        t_us,
        a[0],
        a[1],
        a[2],
        g[0],
        g[1],
        g[2],
        m[0],
        m[1],
        m[2],
        s.pressure_hpa,
        0.0,
        s.pressure_alt_m,
        s.temperature_c,
        fields_updated,
        0,
    )


def hil_gps(mav: mavlink.MAVLink, r: GpsReading):
    """HIL_GPS from a delivered fix. time_usec is our simulated time of delivery."""
    vn, ve, vd = r.velocity_ned_m_s
    ground = math.hypot(vn, ve)
    cog = units.heading_cdeg(math.atan2(ve, vn)) if ground >= COG_MIN_SPEED_M_S else units.UINT16_UNKNOWN
    return mav.hil_gps_encode(
        r.t_us,
        r.fix_type,
        units.deg_e7(r.lat_deg),
        units.deg_e7(r.lon_deg),
        units.mm(r.alt_m),
        units.cm(r.eph_m),
        units.cm(r.epv_m),  # PX4 reads eph/epv as cm
        units.cm_s_u16(ground),
        units.cm_s(vn),
        units.cm_s(ve),
        units.cm_s(vd),
        cog,
        r.satellites,
        0,
        0,
    )


def _milli(x: float) -> int:
    """x * 1000 as int16 (HIL_STATE_QUATERNION's accelerations, §6)."""
    return units.scaled(x, 1000.0, units.INT16)


def hil_state_quaternion(mav: mavlink.MAVLink, truth: Truth, home: Home, wind_ned_m_s, gravity_m_s2: float):
    """HIL_STATE_QUATERNION: the true state, for PX4's *_groundtruth topics.

    xacc..zacc: the NED acceleration times 1000, as PX4 reads it (it divides by 1000 into
    vehicle_local_position.ax) and gazebo-classic sends it; the MAVLink spec calls it mG.
    Sent at up to 250 Hz: written out flat (the same operations in the same order as the
    generator it replaced, so the same bytes).
    """
    n, e, d = truth.position_ned
    lat, lon, alt = ned_to_geodetic(home, n, e, d)
    vn, ve, vd = truth.velocity_ned
    air = math.sqrt(0 + (vn - wind_ned_m_s[0]) ** 2 + (ve - wind_ned_m_s[1]) ** 2 + (vd - wind_ned_m_s[2]) ** 2)
    q = truth.quaternion
    fn, fe, fd = quat_rotate(q, truth.specific_force_frd)  # FRD -> NED
    w = truth.rate_frd
    air_cm_s = units.cm_s_u16(air)
    return mav.hil_state_quaternion_encode(
        truth.t_us,
        [float(q[0]), float(q[1]), float(q[2]), float(q[3])],
        w[0],
        w[1],
        w[2],
        units.deg_e7(lat),
        units.deg_e7(lon),
        units.mm(alt),
        units.cm_s(vn),
        units.cm_s(ve),
        units.cm_s(vd),
        air_cm_s,
        air_cm_s,
        _milli(fn),
        _milli(fe),
        _milli(fd + gravity_m_s2),
    )


def heartbeat(mav: mavlink.MAVLink):
    """Our 1 Hz HEARTBEAT: optional in SITL (PX4 ignores it), sent as gazebo-classic does."""
    return mav.heartbeat_encode(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

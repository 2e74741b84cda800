"""The topics a flight log holds (docs/ulog.md §2): PX4's topic names, field names and types
(PX4-Autopilot msg/*.msg) for the fields the built-in autopilot can fill, and how each row is
built from the autopilot's state, records and latest sensor readings.

Frames and units as PX4's: NED metres from the local origin (ref_lat/ref_lon/ref_alt), body
FRD, rad, m/s, quaternion body FRD -> NED (w, x, y, z); times in us of the vehicle's clock.
Each topic has PX4's default logging interval (logger's logged_topics), at most 50 Hz.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from sitl.geodesy import ned_to_geodetic
from sitl.sensors import GpsReading, ImuReading

from ..autopilot.api import AutopilotApi
from ..autopilot.modes import NAV_STATE
from ..autopilot.types import NAN, Setpoint, TrajectorySetpoint
from ..mavlink.services.telemetry_messages import PWM_DISARMED_US, PWM_MAX_US, PWM_MIN_US
from .writer import Topic

NAN4 = (NAN, NAN, NAN, NAN)


class LoggedAutopilot(AutopilotApi, Protocol):
    """The autopilot as the logger reads it: its API plus the setpoint it flies now."""

    @property
    def setpoint(self) -> Setpoint: ...


Row = tuple[object, ...]
Builder = Callable[[LoggedAutopilot, int], Row | None]  # (autopilot, t_us) -> row, None: nothing yet


def _topic(name: str, spec: str) -> Topic:
    """A Topic from 'type name; type name; ...' (after the implicit uint64_t timestamp)."""
    fields = [("uint64_t", "timestamp")]
    for item in spec.split(";"):
        if item.strip():
            t, n = item.split()
            fields.append((t, n))
    return Topic(name, tuple(fields))


ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_ROTARY_WING = 1
MAV_TYPE_QUADROTOR, MAV_TYPE_HEXAROTOR, MAV_TYPE_OCTOROTOR = 2, 13, 14
BATTERY_WARNING = {"none": 0, "low": 1, "critical": 2, "emergency": 3}
ACTUATOR_OUTPUTS = 16  # actuator_outputs.output[16]

VEHICLE_LOCAL_POSITION = _topic(
    "vehicle_local_position",
    "uint64_t timestamp_sample; bool xy_valid; bool z_valid; bool v_xy_valid; bool v_z_valid;"
    "float x; float y; float z; float vx; float vy; float vz; float heading;"
    "bool xy_global; bool z_global; uint64_t ref_timestamp; double ref_lat; double ref_lon; float ref_alt",
)
VEHICLE_ATTITUDE = _topic("vehicle_attitude", "uint64_t timestamp_sample; float[4] q")
VEHICLE_ANGULAR_VELOCITY = _topic("vehicle_angular_velocity", "uint64_t timestamp_sample; float[3] xyz")
VEHICLE_GLOBAL_POSITION = _topic(
    "vehicle_global_position", "uint64_t timestamp_sample; double lat; double lon; float alt; bool dead_reckoning"
)
VEHICLE_STATUS = _topic(
    "vehicle_status",
    "uint8_t arming_state; uint8_t nav_state; uint8_t vehicle_type; bool failsafe;uint8_t system_type",
)
SENSOR_COMBINED = _topic("sensor_combined", "float[3] gyro_rad; float[3] accelerometer_m_s2")
ACTUATOR_OUTPUTS_TOPIC = _topic("actuator_outputs", f"uint32_t noutputs; float[{ACTUATOR_OUTPUTS}] output")
BATTERY_STATUS = _topic(
    "battery_status",
    "bool connected; float voltage_v; float current_a; float discharged_mah; float remaining;"
    "uint8_t cell_count; uint8_t warning",
)
TRAJECTORY_SETPOINT = _topic(
    "trajectory_setpoint", "float[3] position; float[3] velocity; float[3] acceleration; float yaw; float yawspeed"
)
ESTIMATOR_STATUS_FLAGS = _topic(
    "estimator_status_flags", "bool cs_tilt_align; bool cs_yaw_align; bool cs_gps; bool cs_baro_hgt; bool cs_in_air"
)
VEHICLE_GPS_POSITION = _topic(
    "vehicle_gps_position",
    "double latitude_deg; double longitude_deg; double altitude_msl_m; float eph; float epv;"
    "float vel_n_m_s; float vel_e_m_s; float vel_d_m_s; bool vel_ned_valid; uint8_t fix_type;"
    "uint8_t satellites_used",
)


def local_position(ap: LoggedAutopilot, t_us: int) -> Row | None:
    est = ap.est
    if est is None:
        return None
    o = ap.origin
    xy, z = est.local_position_valid, est.altitude_valid
    return (
        t_us,
        est.t_us,
        xy,
        z,
        xy,
        z,
        *est.position_ned,
        *est.velocity_ned,
        est.yaw_rad if est.attitude_valid else NAN,
        est.global_position_valid,
        est.global_position_valid,
        0,
        o.lat_deg,
        o.lon_deg,
        o.alt_m,
    )


def attitude(ap: LoggedAutopilot, t_us: int) -> Row | None:
    est = ap.est
    return None if est is None else (t_us, est.t_us, *est.quaternion)


def angular_velocity(ap: LoggedAutopilot, t_us: int) -> Row | None:
    est = ap.est
    return None if est is None else (t_us, est.t_us, *est.rate_frd)


def global_position(ap: LoggedAutopilot, t_us: int) -> Row | None:
    est = ap.est
    if est is None or not est.global_position_valid:
        return None
    lat, lon, alt = ned_to_geodetic(ap.origin, *est.position_ned)
    return (t_us, est.t_us, lat, lon, alt, False)


def vehicle_status(ap: LoggedAutopilot, t_us: int) -> Row | None:
    s = ap.vehicle_status()
    system_type = {6: MAV_TYPE_HEXAROTOR, 8: MAV_TYPE_OCTOROTOR}.get(s.num_motors, MAV_TYPE_QUADROTOR)
    failsafe = ap.commander_status()
    lost = failsafe.gcs_lost or failsafe.position_lost or failsafe.fence_breached
    arming = ARMING_STATE_ARMED if s.armed else ARMING_STATE_DISARMED
    return (t_us, arming, NAV_STATE.get(s.mode, 0), VEHICLE_TYPE_ROTARY_WING, lost, system_type)


def sensor_combined(ap: LoggedAutopilot, t_us: int) -> Row | None:
    r = ap.reading(ImuReading)
    if r is None or r.gyro_frd_rad_s is None or r.accel_frd_m_s2 is None:
        return None
    return (r.t_us, *r.gyro_frd_rad_s, *r.accel_frd_m_s2)


def actuator_outputs(ap: LoggedAutopilot, t_us: int) -> Row | None:
    """PWM us per motor as PX4's PWM outputs (900 stopped, 1000 idle .. 2000 full)."""
    out = []
    for c in ap.actuator_outputs().commands[:ACTUATOR_OUTPUTS]:
        out.append(PWM_DISARMED_US if c != c else PWM_MIN_US + min(max(c, 0.0), 1.0) * (PWM_MAX_US - PWM_MIN_US))
    n = len(out)
    return (t_us, n, *out, *([0.0] * (ACTUATOR_OUTPUTS - n)))


def battery_status(ap: LoggedAutopilot, t_us: int) -> Row | None:
    b = ap.battery_status()
    if not b.seen:
        return None
    return (
        t_us,
        True,
        b.voltage_v,
        b.current_a,
        b.consumed_mah,
        b.remaining,
        b.cells,
        BATTERY_WARNING.get(b.warning, 0),
    )


def trajectory_setpoint(ap: LoggedAutopilot, t_us: int) -> Row | None:
    sp = ap.setpoint
    if not isinstance(sp, TrajectorySetpoint):
        return None  # attitude, rate or actuator setpoints: PX4 publishes no trajectory_setpoint then
    return (t_us, *sp.position_ned, *sp.velocity_ned, *sp.acceleration_ned, sp.yaw_rad, sp.yaw_rate_rad_s)


def estimator_flags(ap: LoggedAutopilot, t_us: int) -> Row | None:
    est = ap.est
    if est is None:
        return None
    in_air = ap.vehicle_status().landed_state not in (0, 1)
    return (t_us, est.attitude_valid, est.attitude_valid, est.global_position_valid, est.altitude_valid, in_air)


def gps_position(ap: LoggedAutopilot, t_us: int) -> Row | None:
    g = ap.reading(GpsReading)
    if g is None:
        return None
    valid = not any(math.isnan(v) for v in g.velocity_ned_m_s)
    return (t_us, g.lat_deg, g.lon_deg, g.alt_m, g.eph_m, g.epv_m, *g.velocity_ned_m_s, valid, g.fix_type, g.satellites)


@dataclass(frozen=True)
class Logged:
    """One topic in the log: its format, interval (us of the vehicle's clock) and row builder."""

    topic: Topic
    interval_us: int
    build: Builder


LOGGED = (
    Logged(VEHICLE_ATTITUDE, 20_000, attitude),
    Logged(VEHICLE_ANGULAR_VELOCITY, 20_000, angular_velocity),
    Logged(SENSOR_COMBINED, 20_000, sensor_combined),
    Logged(VEHICLE_LOCAL_POSITION, 20_000, local_position),
    Logged(VEHICLE_GLOBAL_POSITION, 200_000, global_position),
    Logged(VEHICLE_STATUS, 200_000, vehicle_status),
    Logged(ACTUATOR_OUTPUTS_TOPIC, 100_000, actuator_outputs),
    Logged(BATTERY_STATUS, 200_000, battery_status),
    Logged(TRAJECTORY_SETPOINT, 100_000, trajectory_setpoint),
    Logged(ESTIMATOR_STATUS_FLAGS, 200_000, estimator_flags),
    Logged(VEHICLE_GPS_POSITION, 100_000, gps_position),
)

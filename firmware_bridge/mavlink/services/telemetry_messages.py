"""The telemetry messages of the built-in autopilot, built from its status records
(firmware_bridge/autopilot/status.py) and latest sensor readings: one method per message,
``build(t_us, forced) -> message or None`` (None: nothing to say now, see the gating rules
in telemetry.py). The identity a ground station sees (AUTOPILOT_VERSION, PROTOCOL_VERSION)
is here too.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import ned_to_geodetic
from sitl.sensors import BaroReading, BatteryReading, GpsReading, ImuReading, MagReading

from ...autopilot.modes import Mode
from ...autopilot.types import ActuatorSetpoint, RateSetpoint
from .. import units as u
from ..context import NodeContext

M = mavlink

PROTOCOL_VERSION = 300  # not in pymavlink's common dialect: see ProtocolVersionMessage

# Motor outputs as PX4's actuator_outputs for PWM motors: 1000 us (idle, command 0) to 2000 us
# (full, command 1), PWM_MAIN_DISn 900 us for a stopped motor (disarmed, NaN command).
PWM_MIN_US, PWM_MAX_US, PWM_DISARMED_US = 1000, 2000, 900
SERVO_OUTPUT_CHANNELS = 16  # SERVO_OUTPUT_RAW's servo1..16 (MAVLink 2)

# Identity: PX4 v1.15.0 as a development build (docs/qgc.md §3.2: type DEV avoids QGC's
# "not the latest stable firmware" check, which needs type OFFICIAL 255).
FIRMWARE_VERSION_TYPE = M.FIRMWARE_VERSION_TYPE_DEV  # 0; M.FIRMWARE_VERSION_TYPE_OFFICIAL = 255
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | FIRMWARE_VERSION_TYPE
VENDOR_ID = 0x26AC  # the USB vendor id PX4 flight controllers enumerate with (display only)
PRODUCT_ID = 0x0001  # chosen: no SITL board has one (display only)
UID_BASE = 0x5349544C00000000  # "SITL" << 32, | sysid: stable per vehicle
FLIGHT_CUSTOM_VERSION = (0,) * 8  # git hash bytes (none for this build)

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT  # PX4 sets it
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT  # PX4 sets it
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION  # PX4 main sets it; Autopilot.terminate exists
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)  # not FTP nor SET_ACTUATOR_TARGET, which PX4 sets: nothing here implements them

# MAV_SYS_STATUS_SENSOR bits
GYRO = M.MAV_SYS_STATUS_SENSOR_3D_GYRO
ACCEL = M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
MAG = M.MAV_SYS_STATUS_SENSOR_3D_MAG
BARO = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
GPS = M.MAV_SYS_STATUS_SENSOR_GPS
ATT_STAB = M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
XY_POS = M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
MOTORS = M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
RC = M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
AHRS = M.MAV_SYS_STATUS_AHRS
BATTERY = M.MAV_SYS_STATUS_SENSOR_BATTERY
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK

# A sensor is healthy while its last sample is at most this old (us).
SENSOR_TIMEOUT_US = {
    ImuReading: 500_000,
    MagReading: 500_000,
    BaroReading: 500_000,
    GpsReading: 1_000_000,
    BatteryReading: 1_000_000,
}

STATUSTEXT_CHUNK = 50  # bytes of text per STATUSTEXT
GPS_3D_FIX = M.GPS_FIX_TYPE_3D_FIX

_AUTO_FLAGS = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)
_WARNING_TO_CHARGE_STATE = {
    "none": M.MAV_BATTERY_CHARGE_STATE_OK,
    "low": M.MAV_BATTERY_CHARGE_STATE_LOW,
    "critical": M.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    "emergency": M.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
}
_NO_FAILSAFE_ACTIONS = ("none", "warn")


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (300), which pymavlink 2.4's common dialect lacks (crc_extra 217, 22 bytes).

    QGC 4.4/5.0 request it and fall back to MAVLink 1 for every link if it does not come.
    """

    id = PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        version: int = 200,
        min_version: int = 100,
        max_version: int = 200,
        spec_version_hash=(0,) * 8,
        library_version_hash=(0,) * 8,
    ):
        M.MAVLink_message.__init__(self, PROTOCOL_VERSION, "PROTOCOL_VERSION")
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(
            mav,
            self.crc_extra,
            self.unpacker.pack(
                self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash
            ),
            force_mavlink1=force_mavlink1,
        )


def _quat_to_euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class TelemetryMessages:
    """The message builders of one vehicle, with what they remember between messages: the
    sensors seen so far (SYS_STATUS present bits), the last GPS and IMU samples sent, and
    whether a failsafe is active (set by the telemetry service from the autopilot's events)."""

    def __init__(self, ctx: NodeContext):
        self.ctx = ctx
        self.mav = ctx.mav
        self.ap = ctx.autopilot
        self.failsafe = False
        self.present = 0  # sensors seen at least once (SYS_STATUS present bits)
        self.gps_sent_us = -1  # t_us of the last GpsReading sent in GPS_RAW_INT
        self.imu_sent = [-1, -1, -1]  # t_us of the IMU, mag, baro readings last in HIGHRES_IMU

    def autopilot_version(self, t_us: int = 0, forced: bool = True) -> Any:
        return self.mav.autopilot_version_encode(
            CAPABILITIES,
            FLIGHT_SW_VERSION,
            FLIGHT_SW_VERSION,
            0,
            0,
            list(FLIGHT_CUSTOM_VERSION),
            list(FLIGHT_CUSTOM_VERSION),
            [0] * 8,
            VENDOR_ID,
            PRODUCT_ID,
            UID_BASE | (self.ctx.sysid & 0xFF),
            [0] * 18,
        )

    def heartbeat(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        vs = ap.vehicle_status()
        mode = vs.mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if vs.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        terminated = vs.terminated
        if not terminated:
            base |= self._control_flags(mode)
        if terminated:
            status = M.MAV_STATE_FLIGHT_TERMINATION
        elif vs.armed:
            status = M.MAV_STATE_CRITICAL if self.failsafe else M.MAV_STATE_ACTIVE
        else:
            status = M.MAV_STATE_STANDBY
        # type: the MAV_TYPE parameter, which airframe_params derives from the rotor count
        # (2 quad, 13 hexa, 14 octo, 15 tricopter), as PX4's heartbeat reads it
        return self.mav.heartbeat_encode(int(ap.param("MAV_TYPE")), M.MAV_AUTOPILOT_PX4, base, mode.custom_mode, status)

    def _control_flags(self, mode: Mode) -> int:
        """base_mode bits from PX4's vehicle_control_mode for this mode (ModeUtil/control_mode.cpp)."""
        name = mode.name
        if name.startswith("AUTO_"):
            return _AUTO_FLAGS
        if name in ("MANUAL", "STABILIZED", "ALTCTL", "POSCTL"):
            return M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if name == "ACRO":
            return M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if name == "ORBIT":
            return M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if name == "OFFBOARD":  # attitude control unless rates or motors are commanded
            sp = self.ap.commander_status().offboard_setpoint
            if sp is None or isinstance(sp, (RateSetpoint, ActuatorSetpoint)):
                return 0
            return M.MAV_MODE_FLAG_STABILIZE_ENABLED
        return 0

    def sys_status(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        timeout = SENSOR_TIMEOUT_US
        readings = {kind: ap.reading(kind) for kind in timeout}

        def fresh(kind: type) -> Any:
            r = readings[kind]
            return r if r is not None and t_us - r.t_us <= timeout[kind] else None

        imu, mag, baro, gps, bat = (
            fresh(ImuReading),
            fresh(MagReading),
            fresh(BaroReading),
            fresh(GpsReading),
            fresh(BatteryReading),
        )
        ok = {
            GYRO: imu is not None and imu.gyro_frd_rad_s is not None,
            ACCEL: imu is not None and imu.accel_frd_m_s2 is not None,
            MAG: mag is not None,
            BARO: baro is not None,
            GPS: gps is not None and gps.fix_type >= GPS_3D_FIX and est is not None and est.global_position_valid,
        }
        seen = self.present
        for bit, good in ok.items():
            if good:
                seen |= bit
        if readings[GpsReading] is not None:
            seen |= GPS
        battery_seen = readings[BatteryReading] is not None
        if battery_seen:
            seen |= BATTERY
        self.present = seen
        att_ok = est is not None and est.attitude_valid
        cs = ap.commander_status()
        vs = ap.vehicle_status()
        b = ap.battery_status()
        if cs.sticks_seen_us is None:
            rc_present, rc_ok = False, not vs.mode.is_manual
        else:
            rc_present, rc_ok = True, (t_us - cs.sticks_seen_us) * 1e-6 <= ap.param("COM_RC_LOSS_T")
        components = (
            (GYRO, bool(seen & GYRO), ok[GYRO]),
            (ACCEL, bool(seen & ACCEL), ok[ACCEL]),
            (MAG, bool(seen & MAG), ok[MAG]),
            (BARO, bool(seen & BARO), ok[BARO]),
            (GPS, bool(seen & GPS), ok[GPS]),
            (RC, rc_present, rc_ok),
            (MOTORS, True, not vs.terminated),
            (BATTERY, battery_seen, not battery_seen or (bat is not None and b.warning == "none")),
            (ATT_STAB, True, att_ok),
            (XY_POS, True, est is not None and est.local_position_valid),
            (AHRS, True, att_ok),
        )
        present = enabled = health = 0
        for bit, is_present, healthy in components:  # PX4 SYS_STATUS.hpp fillOutComponent
            if is_present:
                present |= bit
            if healthy:
                health |= bit
            if is_present or not healthy:
                enabled |= bit
        present |= PREARM
        enabled |= PREARM
        if cs.prearm_failure is None:
            health |= PREARM
        if battery_seen and b.voltage_v == b.voltage_v:
            volt, amp, rem = u.mv(b.voltage_v), u.ca(b.current_a), u.percent_ceil(b.remaining)
        else:
            volt, amp, rem = u.UINT16_UNKNOWN, -1, -1
        return self.mav.sys_status_encode(present, enabled, health, 0, volt, amp, rem, 0, 0, 0, 0, 0, 0)

    def extended_sys_state(self, t_us: int, forced: bool) -> Any:
        return self.mav.extended_sys_state_encode(
            M.MAV_VTOL_STATE_UNDEFINED, int(self.ap.vehicle_status().landed_state)
        )

    def _home_down(self, down: float) -> float:
        """Height above home of a point `down` m below the origin."""
        return self.ap.home_status().position_ned[2] - down

    def global_position_int(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        if est is None or not est.global_position_valid:
            return None
        n, e, d = est.position_ned
        vn, ve, vd = est.velocity_ned
        lat, lon, alt = ned_to_geodetic(ap.origin, n, e, d)
        hdg = u.heading_cdeg(est.yaw_rad) if est.attitude_valid else u.UINT16_UNKNOWN
        return self.mav.global_position_int_encode(
            u.time_boot_ms(t_us),
            u.deg_e7(lat),
            u.deg_e7(lon),
            u.mm(alt),
            u.mm(self._home_down(d)),
            u.cm_s(vn),
            u.cm_s(ve),
            u.cm_s(vd),
            hdg,
        )

    def local_position_ned(self, t_us: int, forced: bool) -> Any:
        est = self.ap.est
        if est is None or not est.local_position_valid:
            return None
        x, y, z = est.position_ned
        vx, vy, vz = est.velocity_ned
        return self.mav.local_position_ned_encode(u.time_boot_ms(t_us), x, y, z, vx, vy, vz)

    def attitude(self, t_us: int, forced: bool) -> Any:
        est = self.ap.est
        if est is None or not est.attitude_valid:
            return None
        roll, pitch, yaw = _quat_to_euler(est.quaternion)
        p, q, r = est.rate_frd
        return self.mav.attitude_encode(u.time_boot_ms(t_us), roll, pitch, yaw, p, q, r)

    def attitude_quaternion(self, t_us: int, forced: bool) -> Any:
        est = self.ap.est
        if est is None or not est.attitude_valid:
            return None
        w, x, y, z = est.quaternion
        p, q, r = est.rate_frd
        return self.mav.attitude_quaternion_encode(u.time_boot_ms(t_us), w, x, y, z, p, q, r, _IDENTITY_Q)

    def gps_raw_int(self, t_us: int, forced: bool) -> Any:
        g = self.ap.reading(GpsReading)
        if g is None or (g.t_us == self.gps_sent_us and not forced):
            return None
        self.gps_sent_us = g.t_us
        vn, ve, _ = g.velocity_ned_m_s
        alt = u.mm(g.alt_m)
        return self.mav.gps_raw_int_encode(
            g.measured_t_us,
            int(g.fix_type),
            u.deg_e7(g.lat_deg),
            u.deg_e7(g.lon_deg),
            alt,
            u.cm(g.eph_m),
            u.cm(g.epv_m),
            u.cm_s_u16(math.hypot(vn, ve)),
            u.heading_cdeg(math.atan2(ve, vn)),
            max(0, min(254, int(g.satellites))),
            alt,
            u.mm_u32(g.eph_m),
            u.mm_u32(g.epv_m),
            0,
            0,
            0,
        )

    def gps_global_origin(self, t_us: int, forced: bool) -> Any:
        """The geodetic origin of the local NED frame, once the estimate is global (PX4)."""
        est = self.ap.est
        if est is None or not est.global_position_valid:
            return None
        o = self.ap.origin
        return self.mav.gps_global_origin_encode(u.deg_e7(o.lat_deg), u.deg_e7(o.lon_deg), u.mm(o.alt_m), t_us)

    def home_position(self, t_us: int, forced: bool) -> Any:
        home = self.ap.home_status()
        if not home.set:
            return None
        x, y, z = home.position_ned
        return self.mav.home_position_encode(
            u.deg_e7(home.lat_deg), u.deg_e7(home.lon_deg), u.mm(home.alt_m), x, y, z, _IDENTITY_Q, 0.0, 0.0, 0.0, t_us
        )

    def battery_status(self, t_us: int, forced: bool) -> Any:
        b = self.ap.battery_status()
        if not b.seen:
            return None
        cells = b.cells  # BAT1_N_CELLS, 0 (unknown) read as 4 as the autopilot does
        voltages = [u.UINT16_UNKNOWN] * 10
        ext = [0, 0, 0, 0]
        if b.voltage_v == b.voltage_v:
            cell_mv = u.mv(b.voltage_v / cells)
            for i in range(min(cells, 14)):
                if i < 10:
                    voltages[i] = cell_mv
                else:
                    ext[i - 10] = cell_mv
        return self.mav.battery_status_encode(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            u.INT16_UNKNOWN,
            voltages,
            u.ca(b.current_a),
            u.mah(b.consumed_mah),
            -1,
            u.percent(b.remaining),
            0,
            _WARNING_TO_CHARGE_STATE.get(b.warning, M.MAV_BATTERY_CHARGE_STATE_UNDEFINED),
            ext,
            M.MAV_BATTERY_MODE_UNKNOWN,
            0,
        )

    def vfr_hud(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        if est is None:
            return None
        vn, ve, vd = est.velocity_ned
        ground = math.hypot(vn, ve)
        thrust = ap.actuator_outputs().thrust
        return self.mav.vfr_hud_encode(
            ground,
            ground,
            u.heading_deg(est.yaw_rad),
            u.percent_u16(thrust),
            ap.origin.alt_m - est.position_ned[2],
            -vd,
        )

    def altitude(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        if est is None:
            return None
        d = est.position_ned[2]
        baro = ap.reading(BaroReading)
        monotonic = baro.pressure_alt_m if baro is not None else math.nan
        valid = est.altitude_valid
        nan = math.nan
        return self.mav.altitude_encode(
            t_us,
            monotonic,
            ap.origin.alt_m - d if valid else nan,
            -d if valid else nan,
            self._home_down(d) if valid else nan,
            nan,
            nan,
        )

    def highres_imu(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        imu = ap.reading(ImuReading)
        if imu is None:
            return None
        sent = self.imu_sent
        if imu.t_us == sent[0] and not forced:
            return None
        mag = ap.reading(MagReading)
        baro = ap.reading(BaroReading)
        bits = 0
        acc = imu.accel_frd_m_s2
        if acc is not None:
            bits |= 0b111
        else:
            acc = (0.0, 0.0, 0.0)
        gyro = imu.gyro_frd_rad_s
        if gyro is not None:
            bits |= 0b111 << 3
        else:
            gyro = (0.0, 0.0, 0.0)
        if mag is not None:
            field = tuple(u.gauss(v) for v in mag.field_frd_tesla)
            if mag.t_us != sent[1]:
                bits |= 0b111 << 6
        else:
            field = (0.0, 0.0, 0.0)
        if baro is not None:
            press, p_alt, temp = u.hpa(baro.pressure_pa), baro.pressure_alt_m, baro.temperature_c
            if baro.t_us != sent[2]:
                bits |= (1 << 9) | (1 << 11) | (1 << 12)
        else:
            press, p_alt, temp = 0.0, 0.0, imu.temperature_c
            bits |= 1 << 12
        sent[0] = imu.t_us
        sent[1] = mag.t_us if mag is not None else -1
        sent[2] = baro.t_us if baro is not None else -1
        return self.mav.highres_imu_encode(
            imu.t_us,
            acc[0],
            acc[1],
            acc[2],
            gyro[0],
            gyro[1],
            gyro[2],
            field[0],
            field[1],
            field[2],
            press,
            0.0,
            p_alt,
            temp,
            bits,
            0,
        )

    def _pwm_outputs(self) -> list[int]:
        """One PWM value (us) per motor, in PX4's motor order (see PWM_MIN_US)."""
        out = []
        for c in self.ap.actuator_outputs().commands:
            if c != c:
                out.append(PWM_DISARMED_US)
            else:
                c = 0.0 if c < 0.0 else 1.0 if c > 1.0 else c
                out.append(round(PWM_MIN_US + c * (PWM_MAX_US - PWM_MIN_US)))
        return out

    def servo_output_raw(self, t_us: int, forced: bool) -> Any:
        """SERVO_OUTPUT_RAW port 0: the n motor outputs, unused channels 0 (as PX4's stream)."""
        pwm = self._pwm_outputs()[:SERVO_OUTPUT_CHANNELS]
        pwm += [0] * (SERVO_OUTPUT_CHANNELS - len(pwm))
        return self.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm)

    def actuator_output_status(self, t_us: int, forced: bool) -> Any:
        """ACTUATOR_OUTPUT_STATUS: `active` is the number of outputs (as PX4 fills it), the n values."""
        pwm = [float(v) for v in self._pwm_outputs()[:32]]
        return self.mav.actuator_output_status_encode(t_us, len(pwm), pwm + [0.0] * (32 - len(pwm)))

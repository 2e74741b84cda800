"""Heartbeat and telemetry: what PX4's mavlink module streams, from the built-in autopilot.

A sans-I/O service (see ..context). Every stream runs on its own integer-microsecond
grid of simulated time: the k-th message after the stream was (re)configured at
``anchor`` is due at ``anchor + floor(k * period)``, the period kept as an exact
fraction, so 15 Hz gives exactly 150 messages in every 10 s and the count over any
window is exact to one message. A message is sent at the first tick at or after it is
due; a tick that comes late sends it once and the stream resumes on its grid (no
bursts). ``tick`` costs one comparison when nothing is due; a message is only built
when it is due (or requested).

Default rates (DEFAULT_RATES_HZ) are PX4's MAVLINK_MODE_NORMAL table, what QGroundControl
gets from PX4 SITL on its GCS link (UDP 14550, served from 18570 by a `mavlink start`
without -m in px4-rc.mavlink, so normal mode): `Mavlink::configure_streams_to_default` in
PX4-Autopilot src/modules/mavlink/mavlink_main.cpp (v1.15 and main agree on every rate
used here). They lie within every range qgc.md section 7.1 gives. Two exceptions, for
the MAVSDK scripts that PX4 serves on its onboard link (14540) and this one table must
serve too: LOCAL_POSITION_NED, which normal mode sends at 1 Hz, below mavsdk.md's 2 Hz
minimum, and HIGHRES_IMU, which normal mode does not send at all, take PX4's
onboard-mode rates (30 Hz, 50 Hz). One node serves every peer with this one table.

Streams gated on data, as PX4's are on their uORB topics: GLOBAL_POSITION_INT needs a
valid global position estimate, LOCAL_POSITION_NED a valid horizontal one, ATTITUDE and
ATTITUDE_QUATERNION a valid attitude, HOME_POSITION a home, BATTERY_STATUS a battery,
GPS_RAW_INT and HIGHRES_IMU a new GPS or IMU sample since they were last sent (so GPS
off stops GPS_RAW_INT). A gated message that is due is skipped, not delayed.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import ned_to_geodetic

from .. import units as u
from ..context import NodeContext, Peer

log = logging.getLogger(__name__)

M = mavlink

# --------------------------------------------------------------------------- message ids

HEARTBEAT = M.MAVLINK_MSG_ID_HEARTBEAT  # 0
SYS_STATUS = M.MAVLINK_MSG_ID_SYS_STATUS  # 1
GPS_RAW_INT = M.MAVLINK_MSG_ID_GPS_RAW_INT  # 24
GPS_GLOBAL_ORIGIN = M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN  # 49 (on request: MAVSDK get_gps_global_origin)
ATTITUDE = M.MAVLINK_MSG_ID_ATTITUDE  # 30
ATTITUDE_QUATERNION = M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION  # 31
LOCAL_POSITION_NED = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED  # 32
SERVO_OUTPUT_RAW = M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW  # 36
ACTUATOR_OUTPUT_STATUS = M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS  # 375 (on request, as PX4's normal mode)
GLOBAL_POSITION_INT = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT  # 33
VFR_HUD = M.MAVLINK_MSG_ID_VFR_HUD  # 74
HIGHRES_IMU = M.MAVLINK_MSG_ID_HIGHRES_IMU  # 105
ALTITUDE = M.MAVLINK_MSG_ID_ALTITUDE  # 141
BATTERY_STATUS = M.MAVLINK_MSG_ID_BATTERY_STATUS  # 147
AUTOPILOT_VERSION = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION  # 148
HOME_POSITION = M.MAVLINK_MSG_ID_HOME_POSITION  # 242
MESSAGE_INTERVAL = M.MAVLINK_MSG_ID_MESSAGE_INTERVAL  # 244
EXTENDED_SYS_STATE = M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE  # 245
STATUSTEXT = M.MAVLINK_MSG_ID_STATUSTEXT  # 253
PROTOCOL_VERSION = 300  # not in pymavlink's common dialect: see ProtocolVersionMessage

# PX4 MAVLINK_MODE_NORMAL rates (mavlink_main.cpp configure_streams_to_default), Hz; 0 = on request only;
# two from MAVLINK_MODE_ONBOARD (see the module docstring).
DEFAULT_RATES_HZ: Mapping[int, float] = {
    HEARTBEAT: 1.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    GLOBAL_POSITION_INT: 5.0,
    LOCAL_POSITION_NED: 30.0,  # onboard rate (normal: 1 Hz, below mavsdk.md's 2 Hz minimum)
    ATTITUDE: 15.0,
    ATTITUDE_QUATERNION: 10.0,
    GPS_RAW_INT: 5.0,
    HOME_POSITION: 0.5,
    BATTERY_STATUS: 0.5,
    VFR_HUD: 4.0,
    ALTITUDE: 1.0,
    HIGHRES_IMU: 50.0,  # onboard rate (normal mode does not send it)
    SERVO_OUTPUT_RAW: 1.0,  # SERVO_OUTPUT_RAW_0
    ACTUATOR_OUTPUT_STATUS: 0.0,
    AUTOPILOT_VERSION: 0.0,
}

# Motor outputs as PX4's actuator_outputs for PWM motors: 1000 us (idle, command 0) to 2000 us
# (full, command 1), PWM_MAIN_DISn 900 us for a stopped motor (disarmed, NaN command).
PWM_MIN_US, PWM_MAX_US, PWM_DISARMED_US = 1000, 2000, 900
SERVO_OUTPUT_CHANNELS = 16  # SERVO_OUTPUT_RAW's servo1..16 (MAVLink 2)

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

# Identity: PX4 v1.15.0 as a development build (qgc.md 3.2: type DEV avoids QGC's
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
SENSOR_TIMEOUT_US = {"ImuReading": 500_000, "MagReading": 500_000, "BaroReading": 500_000,
                     "GpsReading": 1_000_000, "BatteryReading": 1_000_000}

STATUSTEXT_CHUNK = 50  # bytes of text per STATUSTEXT
GPS_3D_FIX = M.GPS_FIX_TYPE_3D_FIX

_AUTO_FLAGS = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)
_WARNING_TO_CHARGE_STATE = {"none": M.MAV_BATTERY_CHARGE_STATE_OK, "low": M.MAV_BATTERY_CHARGE_STATE_LOW,
                            "critical": M.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                            "emergency": M.MAV_BATTERY_CHARGE_STATE_EMERGENCY}
_NO_FAILSAFE_ACTIONS = ("none", "warn")


class ProtocolVersionMessage(M.MAVLink_message):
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

    def __init__(self, version: int = 200, min_version: int = 100, max_version: int = 200,
                 spec_version_hash=(0,) * 8, library_version_hash=(0,) * 8):
        M.MAVLink_message.__init__(self, PROTOCOL_VERSION, "PROTOCOL_VERSION")
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra,
                          self.unpacker.pack(self.version, self.min_version, self.max_version,
                                             *self.spec_version_hash, *self.library_version_hash),
                          force_mavlink1=force_mavlink1)


@dataclass
class _Stream:
    """One message's schedule: due at anchor + floor(k * num / den) us; num None = stopped."""

    msg_id: int
    build: Callable[[int, bool], Any]
    default: Fraction | None
    num: int | None = None
    den: int = 1
    anchor: int = 0
    k: int = 0
    due: int | None = None
    reanchor: bool = False  # the grid starts at the tick that sends the first message

    def configure(self, period_us: Fraction | None, t_us: int, reanchor: bool = False) -> None:
        if period_us is None or period_us <= 0:
            self.num, self.due = None, None
            return
        self.num, self.den = period_us.numerator, period_us.denominator
        self.anchor, self.k, self.due, self.reanchor = t_us, 0, t_us, reanchor

    def advance(self, t_us: int) -> None:
        """Next grid point strictly after t_us (the tick that just sent)."""
        if self.reanchor:
            self.anchor, self.k, self.reanchor = t_us, 0, False
        num, den, anchor = self.num, self.den, self.anchor
        k = self.k + 1
        due = anchor + (k * num) // den
        if due <= t_us:  # late: skip to the first grid point after t_us
            k = -((-(t_us - anchor + 1) * den) // num)  # ceil((t - anchor + 1) den / num)
            due = anchor + (k * num) // den
        self.k, self.due = k, due

    @property
    def interval_us(self) -> int:
        """MESSAGE_INTERVAL semantics: -1 stopped, else the period rounded to us."""
        return -1 if self.num is None else max(1, round(Fraction(self.num, self.den)))


def _period(rate_hz: float) -> Fraction | None:
    if not rate_hz or rate_hz != rate_hz or rate_hz < 0:
        return None
    return Fraction(1_000_000) / Fraction(rate_hz).limit_denominator(1000)


def _quat_to_euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class TelemetryService:
    """HEARTBEAT, the telemetry streams, STATUSTEXT, and on-demand messages of one vehicle.

    rates_hz overrides entries of DEFAULT_RATES_HZ (msg id -> Hz, 0 = on request only).
    """

    def __init__(self, ctx: NodeContext, rates_hz: Mapping[int, float] | None = None):
        self.ctx = ctx
        self.mav = ctx.mav
        self.ap = ctx.autopilot
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {"HEARTBEAT": self._on_heartbeat}
        builders: dict[int, Callable[[int, bool], Any]] = {
            HEARTBEAT: self._heartbeat,
            SYS_STATUS: self._sys_status,
            EXTENDED_SYS_STATE: self._extended_sys_state,
            GLOBAL_POSITION_INT: self._global_position_int,
            LOCAL_POSITION_NED: self._local_position_ned,
            ATTITUDE: self._attitude,
            ATTITUDE_QUATERNION: self._attitude_quaternion,
            GPS_RAW_INT: self._gps_raw_int,
            HOME_POSITION: self._home_position,
            GPS_GLOBAL_ORIGIN: self._gps_global_origin,
            BATTERY_STATUS: self._battery_status,
            VFR_HUD: self._vfr_hud,
            ALTITUDE: self._altitude,
            HIGHRES_IMU: self._highres_imu,
            SERVO_OUTPUT_RAW: self._servo_output_raw,
            ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            AUTOPILOT_VERSION: lambda t_us, forced: self.autopilot_version(),
        }
        rates = dict(DEFAULT_RATES_HZ)
        rates.update(rates_hz or {})
        self._streams: dict[int, _Stream] = {}
        for msg_id, build in builders.items():
            s = _Stream(msg_id, build, _period(rates.get(msg_id, 0.0)))
            s.configure(s.default, 0)
            self._streams[msg_id] = s
        self._order = tuple(self._streams.values())
        self._next_due = self._earliest()
        self._statustext_id = 0
        self._failsafe = False
        self._present = 0  # sensors seen at least once (SYS_STATUS present bits)
        self._gps_sent_us = -1  # t_us of the last GpsReading sent in GPS_RAW_INT
        self._imu_sent = [-1, -1, -1]  # t_us of the IMU, mag, baro readings last in HIGHRES_IMU

    # ------------------------------------------------------------------ Service protocol
    def tick(self, t_us: int) -> None:
        if t_us < self._next_due:
            return
        send = self.ctx.send
        for s in self._order:
            due = s.due
            if due is not None and due <= t_us:
                msg = self._build(s.build, t_us, False)
                if msg is not None:
                    send(msg, None)
                s.advance(t_us)
        self._next_due = self._earliest()

    def on_event(self, kind: str, data: dict, t_us: int) -> None:
        try:
            if kind == "statustext":
                self.send_statustext(int(data.get("severity", M.MAV_SEVERITY_INFO)), str(data.get("text", "")))
            elif kind in ("mode", "armed"):
                if kind == "armed" and not data.get("armed", True):
                    self._failsafe = False
                self._send_now(self._heartbeat, t_us)
            elif kind == "landed_state":
                self._send_now(self._extended_sys_state, t_us)
            elif kind == "home_changed":
                self._send_now(self._home_position, t_us)
            elif kind == "failsafe":
                if data.get("action") not in _NO_FAILSAFE_ACTIONS:
                    self._failsafe = True
        except Exception:  # a handler never raises
            log.exception("telemetry: event %s %r", kind, data)

    # ------------------------------------------------------------------ API for the command service
    def request_message(self, msg_id: int, peer: Peer | None, t_us: int, params: tuple = ()) -> int:
        """MAV_CMD_REQUEST_MESSAGE: send msg_id once now; returns the MAV_RESULT to ACK with.

        params are the command's param2..param7 (a 7-tuple param1..param7 is accepted too);
        param7 = 2 broadcasts the answer, else it goes to the requester. ACCEPTED once sent;
        DENIED for a message this vehicle has but cannot fill now (no home yet, no GPS
        sample, ...), as PX4; UNSUPPORTED for any other id (qgc.md 2 and 9).
        """
        try:
            p = tuple(params)
            if len(p) == 7:
                p = p[1:]
            to = None if len(p) >= 6 and p[5] == 2 else peer
            if msg_id == AUTOPILOT_VERSION:
                msg = self.autopilot_version()
            elif msg_id == PROTOCOL_VERSION:
                msg = ProtocolVersionMessage()
            elif msg_id == MESSAGE_INTERVAL:
                if not p or p[0] != p[0]:
                    return DENIED
                wanted = int(round(p[0]))
                msg = self.mav.message_interval_encode(wanted, self.message_interval_us(wanted))
            else:
                s = self._streams.get(msg_id)
                if s is None:
                    return UNSUPPORTED
                msg = self._build(s.build, t_us, True)
                if msg is None:
                    return DENIED
            self.ctx.send(msg, to)
            return ACCEPTED
        except Exception:
            log.exception("telemetry: request_message %s", msg_id)
            return FAILED

    def set_interval(self, msg_id: int, interval_us: float, peer: Peer | None, t_us: int) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: interval_us > 0 that period (rounded to whole us),
        0 (or NaN) the default rate, < 0 stop. The new schedule starts now: the first
        message goes at the next tick and the grid runs from that tick. HEARTBEAT is refused with FAILED, as PX4 does;
        an id this vehicle cannot send is UNSUPPORTED. Applies to every peer."""
        if msg_id == HEARTBEAT:
            return FAILED
        s = self._streams.get(msg_id)
        if s is None:
            return UNSUPPORTED
        try:
            x = float(interval_us)
        except (TypeError, ValueError):
            return DENIED
        if x < -1e-5:
            period = None
        elif x > 1e-5:
            period = Fraction(max(1, round(x)))
        else:  # 0 and NaN: default, as PX4
            period = s.default
        s.configure(period, t_us, reanchor=True)
        self._next_due = self._earliest()
        return ACCEPTED

    def message_interval_us(self, msg_id: int) -> int:
        """For MESSAGE_INTERVAL: the interval in us, -1 if stopped, 0 for an id not sent here."""
        s = self._streams.get(msg_id)
        return 0 if s is None else s.interval_us

    def autopilot_version(self) -> Any:
        return self.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0,
            list(FLIGHT_CUSTOM_VERSION), list(FLIGHT_CUSTOM_VERSION), [0] * 8,
            VENDOR_ID, PRODUCT_ID, UID_BASE | (self.ctx.sysid & 0xFF), [0] * 18)

    def send_statustext(self, severity: int, text: str, to: Peer | None = None) -> None:
        """STATUSTEXT; a text over 50 bytes (UTF-8) goes in 50-byte chunks sharing a nonzero
        id with chunk_seq 0, 1, ...; the last chunk is shorter than 50 bytes (an empty one is
        added when the text fills its chunks), so a receiver knows the text is complete."""
        raw = text.encode("utf-8", "replace")
        severity = max(0, min(7, severity))
        if len(raw) <= STATUSTEXT_CHUNK:
            self.ctx.send(self.mav.statustext_encode(severity, raw, 0, 0), to)
            return
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        chunks = [raw[i:i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks[:256]):
            self.ctx.send(self.mav.statustext_encode(severity, chunk, self._statustext_id, seq), to)

    # ------------------------------------------------------------------ scheduling
    def _earliest(self) -> int:
        dues = [s.due for s in self._order if s.due is not None]
        return min(dues) if dues else 1 << 62

    def _build(self, build: Callable[[int, bool], Any], t_us: int, forced: bool) -> Any:
        try:
            return build(t_us, forced)
        except Exception:  # never let one bad value stop the link
            log.exception("telemetry: building %s", getattr(build, "__name__", build))
            return None

    def _send_now(self, build: Callable[[int, bool], Any], t_us: int) -> None:
        msg = self._build(build, t_us, True)
        if msg is not None:
            self.ctx.send(msg, None)

    # ------------------------------------------------------------------ incoming
    def _on_heartbeat(self, msg: Any, peer: Peer, t_us: int) -> None:
        """A ground station's (or own companion's) HEARTBEAT keeps the data link alive (PX4's rule)."""
        try:
            mtype, src = msg.type, msg.get_srcSystem()
            if (mtype == M.MAV_TYPE_GCS and src != self.ctx.sysid) or \
                    (mtype == M.MAV_TYPE_ONBOARD_CONTROLLER and src == self.ctx.sysid):
                self.ap.gcs_heartbeat()
        except Exception:
            log.exception("telemetry: heartbeat from %s", peer)

    # ------------------------------------------------------------------ builders
    # Each returns the message, or None when there is nothing to say (see the module docstring).

    def _heartbeat(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        mode = ap.mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        terminated = ap.terminated
        if not terminated:
            base |= self._control_flags(mode)
        if terminated:
            status = M.MAV_STATE_FLIGHT_TERMINATION
        elif ap.armed:
            status = M.MAV_STATE_CRITICAL if self._failsafe_active() else M.MAV_STATE_ACTIVE
        else:
            status = M.MAV_STATE_STANDBY
        # type: the MAV_TYPE parameter, which airframe_params derives from the rotor count
        # (2 quad, 13 hexa, 14 octo, 15 tricopter), as PX4's heartbeat reads it
        return self.mav.heartbeat_encode(int(ap.param("MAV_TYPE")), M.MAV_AUTOPILOT_PX4, base, mode.custom_mode,
                                         status)

    def _control_flags(self, mode) -> int:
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
            sp = self.ap.health.offboard_sp
            kind = type(sp).__name__
            if sp is None or kind in ("RateSetpoint", "ActuatorSetpoint"):
                return 0
            return M.MAV_MODE_FLAG_STABILIZE_ENABLED
        return 0

    def _failsafe_active(self) -> bool:
        v = getattr(self.ap, "failsafe_active", None)
        return bool(v) if isinstance(v, bool) else self._failsafe

    def _sys_status(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        last = ap.last_readings
        est = ap.est
        timeout = SENSOR_TIMEOUT_US

        def fresh(name: str):
            r = last.get(name)
            return r if r is not None and t_us - r.t_us <= timeout[name] else None

        imu, mag, baro, gps, bat = (fresh("ImuReading"), fresh("MagReading"), fresh("BaroReading"),
                                    fresh("GpsReading"), fresh("BatteryReading"))
        ok = {
            GYRO: imu is not None and imu.gyro_frd_rad_s is not None,
            ACCEL: imu is not None and imu.accel_frd_m_s2 is not None,
            MAG: mag is not None,
            BARO: baro is not None,
            GPS: gps is not None and gps.fix_type >= GPS_3D_FIX and est is not None and est.global_position_valid,
        }
        seen = self._present
        for bit, good in ok.items():
            if good:
                seen |= bit
        if "GpsReading" in last:
            seen |= GPS
        battery_seen = "BatteryReading" in last
        if battery_seen:
            seen |= BATTERY
        self._present = seen
        att_ok = est is not None and est.attitude_valid
        h = ap.health
        if h.sticks_us is None:
            rc_present, rc_ok = False, not ap.mode.is_manual
        else:
            rc_present, rc_ok = True, (t_us - h.sticks_us) * 1e-6 <= ap.param("COM_RC_LOSS_T")
        components = (
            (GYRO, bool(seen & GYRO), ok[GYRO]),
            (ACCEL, bool(seen & ACCEL), ok[ACCEL]),
            (MAG, bool(seen & MAG), ok[MAG]),
            (BARO, bool(seen & BARO), ok[BARO]),
            (GPS, bool(seen & GPS), ok[GPS]),
            (RC, rc_present, rc_ok),
            (MOTORS, True, not ap.terminated),
            (BATTERY, battery_seen, not battery_seen or (bat is not None and ap.battery.warning == "none")),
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
        if self._prearm_failure() is None:
            health |= PREARM
        b = ap.battery
        if battery_seen and b.voltage_v == b.voltage_v:
            volt, amp, rem = u.mv(b.voltage_v), u.ca(b.current_a), u.percent_ceil(b.remaining)
        else:
            volt, amp, rem = u.UINT16_UNKNOWN, -1, -1
        return self.mav.sys_status_encode(present, enabled, health, 0, volt, amp, rem, 0, 0, 0, 0, 0, 0)

    def _prearm_failure(self) -> str | None:
        check = getattr(self.ap, "prearm_failure", None) or self.ap._prearm_failure
        return check()

    def _extended_sys_state(self, t_us: int, forced: bool) -> Any:
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, int(self.ap.landed_state))

    def _home_down(self, down: float) -> float:
        """Height above home of a point `down` m below the origin."""
        return self.ap.nav.home_ned[2] - down

    def _global_position_int(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        if est is None or not est.global_position_valid:
            return None
        n, e, d = est.position_ned
        vn, ve, vd = est.velocity_ned
        lat, lon, alt = ned_to_geodetic(ap.origin, n, e, d)
        hdg = u.heading_cdeg(est.yaw_rad) if est.attitude_valid else u.UINT16_UNKNOWN
        return self.mav.global_position_int_encode(
            u.time_boot_ms(t_us), u.deg_e7(lat), u.deg_e7(lon), u.mm(alt), u.mm(self._home_down(d)),
            u.cm_s(vn), u.cm_s(ve), u.cm_s(vd), hdg)

    def _local_position_ned(self, t_us: int, forced: bool) -> Any:
        est = self.ap.est
        if est is None or not est.local_position_valid:
            return None
        x, y, z = est.position_ned
        vx, vy, vz = est.velocity_ned
        return self.mav.local_position_ned_encode(u.time_boot_ms(t_us), x, y, z, vx, vy, vz)

    def _attitude(self, t_us: int, forced: bool) -> Any:
        est = self.ap.est
        if est is None or not est.attitude_valid:
            return None
        roll, pitch, yaw = _quat_to_euler(est.quaternion)
        p, q, r = est.rate_frd
        return self.mav.attitude_encode(u.time_boot_ms(t_us), roll, pitch, yaw, p, q, r)

    def _attitude_quaternion(self, t_us: int, forced: bool) -> Any:
        est = self.ap.est
        if est is None or not est.attitude_valid:
            return None
        w, x, y, z = est.quaternion
        p, q, r = est.rate_frd
        return self.mav.attitude_quaternion_encode(u.time_boot_ms(t_us), w, x, y, z, p, q, r, _IDENTITY_Q)

    def _gps_raw_int(self, t_us: int, forced: bool) -> Any:
        g = self.ap.last_readings.get("GpsReading")
        if g is None or (g.t_us == self._gps_sent_us and not forced):
            return None
        self._gps_sent_us = g.t_us
        vn, ve, _ = g.velocity_ned_m_s
        alt = u.mm(g.alt_m)
        return self.mav.gps_raw_int_encode(
            g.measured_t_us, int(g.fix_type), u.deg_e7(g.lat_deg), u.deg_e7(g.lon_deg), alt,
            u.cm(g.eph_m), u.cm(g.epv_m), u.cm_s_u16(math.hypot(vn, ve)), u.heading_cdeg(math.atan2(ve, vn)),
            max(0, min(254, int(g.satellites))),
            alt, u.mm_u32(g.eph_m), u.mm_u32(g.epv_m), 0, 0, 0)

    def _gps_global_origin(self, t_us: int, forced: bool) -> Any:
        """The geodetic origin of the local NED frame, once the estimate is global (PX4)."""
        est = self.ap.est
        if est is None or not est.global_position_valid:
            return None
        o = self.ap.origin
        return self.mav.gps_global_origin_encode(u.deg_e7(o.lat_deg), u.deg_e7(o.lon_deg), u.mm(o.alt_m), t_us)

    def _home_position(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        if not ap.home_set:
            return None
        lat, lon, alt = ap.home_geodetic
        x, y, z = ap.nav.home_ned
        return self.mav.home_position_encode(u.deg_e7(lat), u.deg_e7(lon), u.mm(alt), x, y, z,
                                             _IDENTITY_Q, 0.0, 0.0, 0.0, t_us)

    def _battery_status(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        if "BatteryReading" not in ap.last_readings:
            return None
        b = ap.battery
        cells = int(ap.param("BAT1_N_CELLS")) or 4  # 0 = unknown: the autopilot's own fallback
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
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, u.INT16_UNKNOWN, voltages,
            u.ca(b.current_a), u.mah(b.consumed_mah), -1, u.percent(b.remaining), 0,
            _WARNING_TO_CHARGE_STATE.get(b.warning, M.MAV_BATTERY_CHARGE_STATE_UNDEFINED), ext,
            M.MAV_BATTERY_MODE_UNKNOWN, 0)

    def _vfr_hud(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        if est is None:
            return None
        vn, ve, vd = est.velocity_ned
        ground = math.hypot(vn, ve)
        thrust = ap.control.thrust_setpoint if ap.armed else 0.0
        return self.mav.vfr_hud_encode(ground, ground, u.heading_deg(est.yaw_rad), u.percent_u16(thrust),
                                       ap.origin.alt_m - est.position_ned[2], -vd)

    def _altitude(self, t_us: int, forced: bool) -> Any:
        ap = self.ap
        est = ap.est
        if est is None:
            return None
        d = est.position_ned[2]
        baro = ap.last_readings.get("BaroReading")
        monotonic = baro.pressure_alt_m if baro is not None else math.nan
        valid = est.altitude_valid
        nan = math.nan
        return self.mav.altitude_encode(t_us, monotonic, ap.origin.alt_m - d if valid else nan,
                                        -d if valid else nan, self._home_down(d) if valid else nan, nan, nan)

    def _highres_imu(self, t_us: int, forced: bool) -> Any:
        last = self.ap.last_readings
        imu = last.get("ImuReading")
        if imu is None:
            return None
        sent = self._imu_sent
        if imu.t_us == sent[0] and not forced:
            return None
        mag = last.get("MagReading")
        baro = last.get("BaroReading")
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
        return self.mav.highres_imu_encode(imu.t_us, acc[0], acc[1], acc[2], gyro[0], gyro[1], gyro[2],
                                           field[0], field[1], field[2], press, 0.0, p_alt, temp, bits, 0)

    def _pwm_outputs(self) -> list[int]:
        """One PWM value (us) per motor, in PX4's motor order (see PWM_MIN_US)."""
        out = []
        for c in self.ap.commands:
            if c != c:
                out.append(PWM_DISARMED_US)
            else:
                c = 0.0 if c < 0.0 else 1.0 if c > 1.0 else c
                out.append(round(PWM_MIN_US + c * (PWM_MAX_US - PWM_MIN_US)))
        return out

    def _servo_output_raw(self, t_us: int, forced: bool) -> Any:
        """SERVO_OUTPUT_RAW port 0: the n motor outputs, unused channels 0 (as PX4's stream)."""
        pwm = self._pwm_outputs()[:SERVO_OUTPUT_CHANNELS]
        pwm += [0] * (SERVO_OUTPUT_CHANNELS - len(pwm))
        return self.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm)

    def _actuator_output_status(self, t_us: int, forced: bool) -> Any:
        """ACTUATOR_OUTPUT_STATUS: `active` is the number of outputs (as PX4 fills it), the n values."""
        pwm = [float(v) for v in self._pwm_outputs()[:32]]
        return self.mav.actuator_output_status_encode(t_us, len(pwm), pwm + [0.0] * (32 - len(pwm)))

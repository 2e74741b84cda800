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
used here). They lie within every range docs/qgc.md §7.1 gives. Two exceptions, for
the MAVSDK scripts that PX4 serves on its onboard link (14540) and this one table must
serve too: LOCAL_POSITION_NED, which normal mode sends at 1 Hz, below the 2 Hz minimum of docs/mavsdk.md
§2, and HIGHRES_IMU, which normal mode does not send at all, take PX4's
onboard-mode rates (30 Hz, 50 Hz). One node serves every peer with this one table.

Streams gated on data, as PX4's are on their uORB topics: GLOBAL_POSITION_INT needs a
valid global position estimate, LOCAL_POSITION_NED a valid horizontal one, ATTITUDE and
ATTITUDE_QUATERNION a valid attitude, HOME_POSITION a home, BATTERY_STATUS a battery,
GPS_RAW_INT and HIGHRES_IMU a new GPS or IMU sample since they were last sent (so GPS
off stops GPS_RAW_INT). A gated message that is due is skipped, not delayed.

This module schedules; the messages are built in telemetry_messages.py from the autopilot's
status records (autopilot/status.py) and readings.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...autopilot.events import ArmedChanged, Event, Failsafe, HomeChanged, LandedStateChanged, ModeChanged, StatusText
from ..context import NodeContext, Peer
from .telemetry_messages import (  # noqa: F401  (the SYS_STATUS bits: part of this module's interface)
    ACCEL,
    AHRS,
    ATT_STAB,
    BARO,
    BATTERY,
    GPS,
    GYRO,
    MAG,
    MOTORS,
    PREARM,
    PROTOCOL_VERSION,
    PWM_DISARMED_US,
    PWM_MAX_US,
    PWM_MIN_US,
    RC,
    STATUSTEXT_CHUNK,
    XY_POS,
    ProtocolVersionMessage,
    TelemetryMessages,
)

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

# PX4 MAVLINK_MODE_NORMAL rates (mavlink_main.cpp configure_streams_to_default), Hz; 0 = on request only;
# two from MAVLINK_MODE_ONBOARD (see the module docstring).
DEFAULT_RATES_HZ: Mapping[int, float] = {
    HEARTBEAT: 1.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    GLOBAL_POSITION_INT: 5.0,
    LOCAL_POSITION_NED: 30.0,  # onboard rate (normal: 1 Hz, below the 2 Hz minimum of docs/mavsdk.md §2)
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


# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

_NO_FAILSAFE_ACTIONS = ("none", "warn")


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
        assert num is not None, "a stopped stream is not advanced"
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


class TelemetryService:
    """HEARTBEAT, the telemetry streams, STATUSTEXT, and on-demand messages of one vehicle.

    rates_hz overrides entries of DEFAULT_RATES_HZ (msg id -> Hz, 0 = on request only).
    """

    def __init__(self, ctx: NodeContext, rates_hz: Mapping[int, float] | None = None):
        self.ctx = ctx
        self.mav = ctx.mav
        self.ap = ctx.autopilot
        self.messages = m = TelemetryMessages(ctx)
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {"HEARTBEAT": self._on_heartbeat}
        builders: dict[int, Callable[[int, bool], Any]] = {
            HEARTBEAT: m.heartbeat,
            SYS_STATUS: m.sys_status,
            EXTENDED_SYS_STATE: m.extended_sys_state,
            GLOBAL_POSITION_INT: m.global_position_int,
            LOCAL_POSITION_NED: m.local_position_ned,
            ATTITUDE: m.attitude,
            ATTITUDE_QUATERNION: m.attitude_quaternion,
            GPS_RAW_INT: m.gps_raw_int,
            HOME_POSITION: m.home_position,
            GPS_GLOBAL_ORIGIN: m.gps_global_origin,
            BATTERY_STATUS: m.battery_status,
            VFR_HUD: m.vfr_hud,
            ALTITUDE: m.altitude,
            HIGHRES_IMU: m.highres_imu,
            SERVO_OUTPUT_RAW: m.servo_output_raw,
            ACTUATOR_OUTPUT_STATUS: m.actuator_output_status,
            AUTOPILOT_VERSION: m.autopilot_version,
        }
        # what each autopilot event makes this service do (events.py)
        self._events: dict[type, Callable[[Any, int], None]] = {
            StatusText: lambda e, t_us: self.send_statustext(e.severity, e.text),
            ModeChanged: lambda e, t_us: self._send_now(m.heartbeat, t_us),
            ArmedChanged: self._on_armed,
            LandedStateChanged: lambda e, t_us: self._send_now(m.extended_sys_state, t_us),
            HomeChanged: lambda e, t_us: self._send_now(m.home_position, t_us),
            Failsafe: self._on_failsafe,
        }
        rates = dict(DEFAULT_RATES_HZ)
        rates.update(rates_hz or {})
        self._streams: dict[int, _Stream] = {}
        for msg_id, build in builders.items():
            s = _Stream(msg_id, build, _period(rates.get(msg_id, 0.0)))
            s.configure(s.default, 0)
            self._streams[msg_id] = s
        self._order = tuple(self._streams.values())
        self._active = self._running()
        self._next_due = self._earliest()
        self._statustext_id = 0

    # ------------------------------------------------------------------ Service protocol
    def tick(self, t_us: int) -> None:
        if t_us < self._next_due:
            return
        send = self.ctx.send
        next_due = 1 << 62
        for s in self._active:  # the running streams in table order (a sent one stays running)
            due: int = s.due  # type: ignore[assignment]
            if due <= t_us:
                msg = self._build(s.build, t_us, False)
                if msg is not None:
                    send(msg, None)
                s.advance(t_us)
                due = s.due  # type: ignore[assignment]
            if due < next_due:
                next_due = due
        self._next_due = next_due  # as _earliest(), worked out in the same pass

    def next_tick_us(self, t_us: int) -> int:
        """When the earliest stream is due (the node skips the ticks before it)."""
        return self._next_due

    def on_event(self, event: Event, t_us: int) -> None:
        handler = self._events.get(type(event))
        if handler is None:
            return
        try:
            handler(event, t_us)
        except Exception:  # a handler never raises
            log.exception("telemetry: event %r", event)

    def _on_armed(self, event: ArmedChanged, t_us: int) -> None:
        if not event.armed:
            self.messages.failsafe = False
        self._send_now(self.messages.heartbeat, t_us)

    def _on_failsafe(self, event: Failsafe, t_us: int) -> None:
        if event.action not in _NO_FAILSAFE_ACTIONS:
            self.messages.failsafe = True

    # ------------------------------------------------------------------ API for the command service
    def request_message(self, msg_id: int, peer: Peer | None, t_us: int, params: tuple = ()) -> int:
        """MAV_CMD_REQUEST_MESSAGE: send msg_id once now; returns the MAV_RESULT to ACK with.

        params are the command's param2..param7 (a 7-tuple param1..param7 is accepted too);
        param7 = 2 broadcasts the answer, else it goes to the requester. ACCEPTED once sent;
        DENIED for a message this vehicle has but cannot fill now (no home yet, no GPS
        sample, ...), as PX4; UNSUPPORTED for any other id (docs/qgc.md §2 and §9).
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
        self._active = self._running()
        self._next_due = self._earliest()
        self.ctx.wake()  # the node's idea of when this service is due is older
        return ACCEPTED

    def message_interval_us(self, msg_id: int) -> int:
        """For MESSAGE_INTERVAL: the interval in us, -1 if stopped, 0 for an id not sent here."""
        s = self._streams.get(msg_id)
        return 0 if s is None else s.interval_us

    def autopilot_version(self) -> Any:
        return self.messages.autopilot_version()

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
        chunks = [raw[i : i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks[:256]):
            self.ctx.send(self.mav.statustext_encode(severity, chunk, self._statustext_id, seq), to)

    # ------------------------------------------------------------------ scheduling
    def _running(self) -> tuple[_Stream, ...]:
        """The streams with a schedule (not stopped, not on request only), in table order."""
        return tuple(s for s in self._order if s.due is not None)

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
            if (mtype == M.MAV_TYPE_GCS and src != self.ctx.sysid) or (
                mtype == M.MAV_TYPE_ONBOARD_CONTROLLER and src == self.ctx.sysid
            ):
                self.ap.gcs_heartbeat()
        except Exception:
            log.exception("telemetry: heartbeat from %s", peer)

"""Fly a Scenario through the real MAVLink path, in lockstep, deterministically.

The vehicle is sitl_runtime's built-in one, in-process on ephemeral loopback ports; the
ground station is a UDP socket speaking pymavlink (HEARTBEAT at 1 Hz of simulated time,
COMMAND_LONG/COMMAND_INT answered by COMMAND_ACK, PARAM_SET answered by PARAM_VALUE, the
MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK upload, and the
streams: SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET and MANUAL_CONTROL at 20 Hz of
simulated time). Per control tick: the client acts (steps, then the streams send) ->
node.poll -> physics and autopilot one control period -> node.tick -> the client reads the
replies. Loopback datagrams are queued at once, so the flight depends only on the scenario
(and its seed).

Nothing raises out of `run_scenario`: a crash, a refused command, a timeout or a bug is a
failed ScenarioResult with its reason.
"""

from __future__ import annotations

import csv
import math
import socket
import struct
import time
import traceback
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.clock import Pacer
from sitl.geodesy import geodetic_to_ned, ned_to_geodetic
from sitl.loop import run_loop
from sitl.rotation import euler_to_quat
from sitl_runtime.builtin import BuiltinPart, BuiltinVehicle, build_vehicle
from sitl_runtime.lockstep import SimClient
from sitl_runtime.options import CONTROL_PERIOD_US, RunOptions

from .schema import (FAILURE_TYPES, FAILURE_UNITS, MODE_BY_CUSTOM, Condition, Expectation, MissionItemSpec,
                     Scenario, Step, custom_mode)

TRACE_PERIOD_US = 100_000  # truth trace at 10 Hz
HEARTBEAT_PERIOD_US = 1_000_000
ACK_TIMEOUT_US = 1_000_000
ACK_TRIES = 3
MISSION_TIMEOUT_US = 2_000_000
STREAM_PERIOD_US = 50_000  # offboard setpoints and sticks at 20 Hz of simulated time, as MAVSDK's offboard plugin
STREAM_LEAD_US = 500_000  # setpoints (sticks) sent before a stream step's DO_SET_MODE
STATUSTEXT_CHUNK = 50  # bytes: a shorter chunk ends a chunked STATUSTEXT
# SET_POSITION_TARGET_LOCAL_NED type masks as MAVSDK's set_position_ned / set_velocity_ned send them
MASK_POSITION, MASK_VELOCITY, MASK_NO_YAW = 0x09F8, 0x09C7, 0x0400
MASK_ATTITUDE = 0x07  # SET_ATTITUDE_TARGET: body rates ignored (MAVSDK's set_attitude)
# mission commands that carry a position (x/y lat/lon): the waypoints of the plots
POSITION_COMMANDS = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
                               mavlink.MAV_CMD_NAV_LOITER_TURNS, mavlink.MAV_CMD_NAV_LOITER_TIME,
                               mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF,
                               mavlink.MAV_CMD_NAV_LOITER_TO_ALT, mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT})
AMSL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
# trace row layout (indices are used by the expectations and plots): truth, then the autopilot's
# position setpoint (NaN where free) and the pack's remaining charge (0..1, NaN without a battery)
TRACE_FIELDS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s", "roll_rad", "pitch_rad",
                "yaw_rad", "on_ground", "sp_north_m", "sp_east_m", "sp_down_m", "battery_remaining")
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
RESULTS = {v: e.name.removeprefix("MAV_RESULT_") for v, e in mavlink.enums["MAV_RESULT"].items()}


class StepFailed(Exception):
    pass


@dataclass
class CheckResult:
    expectation: str
    passed: bool
    detail: str
    at_s: float | None = None  # when it failed (or passed), for the plots' marker; None: no one time
    where_ned: tuple[float, float, float] | None = None  # the point it concerns, NED from home, if any


@dataclass
class ScenarioResult:
    name: str
    source: str
    passed: bool
    reason: str = ""  # why it failed (a step, a crash, an error), "" if the flight went through
    checks: list[CheckResult] = field(default_factory=list)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    trace: list[tuple] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    statustexts: list[tuple[float, str]] = field(default_factory=list)
    crashed: bool = False
    files: list[Path] = field(default_factory=list)
    waypoints_ned: list[tuple[float, float, float]] = field(default_factory=list)  # uploaded mission, NED
    fence_radius_m: float | None = None  # GF_MAX_HOR_DIST when the scenario set one > 0
    crash_t_s: float | None = None  # when ground contact reported the crash
    crash_detail: str = ""  # e.g. 'impact 7.3 m/s at (12.0, 3.1) m'
    airframe: str = ""  # the airframe flown (name), "" if it was never loaded
    skipped: str = ""  # why it was not flown on this airframe (then passed is False and nothing flew)

    @property
    def failures(self) -> list[str]:
        out = [self.reason] if self.reason else []
        return out + [f"{c.expectation}: {c.detail}" for c in self.checks if not c.passed]


# ---------------------------------------------------------------------------- ground station
class GroundStation:
    """The scenario's MAVLink client on its own UDP socket (sysid 255, compid 190).

    Two views of what the vehicle sends: the live one (`last`, `inbox`: what the steps act
    on) and the flight record (`modes`, `statustexts`, `mission_complete_t`: what the
    expectations judge after the flight, as a telemetry log would hold it). With the link
    cut (`cut`) nothing is sent and the live view freezes; the record goes on.
    """

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.dec = mavlink.MAVLink(None)
        self.dec.robust_parsing = True
        self.vehicle: tuple[str, int] | None = None
        self.last: dict[str, Any] = {}
        self.inbox: list[Any] = []  # messages since the current step last looked
        self.modes: list[str] = []
        self.statustexts: list[tuple[float, str]] = []
        self.mode_changes: list[tuple[float, str]] = []  # (t_s, mode) of the record, repeats collapsed
        self.mission_complete_t: float | None = None  # the record's
        self.mission_complete_live = False  # the live view's
        self.cut = False
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self.t_s = 0.0

    def send(self, msg: Any) -> None:
        if self.vehicle is not None and not self.cut:
            self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def receive(self, t_s: float) -> None:
        self.t_s = t_s
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.vehicle = self.vehicle or addr
            self.dec.buf, self.dec.buf_index = bytearray(), 0
            self.dec.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = self.dec.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                kind = m.get_type()
                if kind == "BAD_DATA" or m.get_srcComponent() != 1:
                    continue
                if not self.cut:
                    self.last[kind] = m
                    self.inbox.append(m)
                self._record(m, kind, t_s)

    def _record(self, m: Any, kind: str, t_s: float) -> None:
        if kind == "HEARTBEAT":
            name = MODE_BY_CUSTOM.get(m.custom_mode, f"{m.custom_mode:#x}")
            if not self.modes or self.modes[-1] != name:
                self.modes.append(name)
                self.mode_changes.append((t_s, name))
        elif kind == "STATUSTEXT":
            text = self._statustext(m)
            if text is not None:
                self.statustexts.append((t_s, text))
        elif kind == "MISSION_CURRENT" and getattr(m, "mission_state", 0) == mavlink.MISSION_STATE_COMPLETE:
            if self.mission_complete_t is None:
                self.mission_complete_t = t_s
            self.mission_complete_live = self.mission_complete_live or not self.cut

    def _statustext(self, m: Any) -> str | None:
        """The whole text, or None while a chunked one (id != 0) is incomplete."""
        text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
        text_id = getattr(m, "id", 0)
        if not text_id:
            return text
        chunks = self._chunks.setdefault(text_id, [])
        if getattr(m, "chunk_seq", 0) == 0:
            chunks.clear()
        chunks.append(text)
        if len(text.encode("utf-8")) < STATUSTEXT_CHUNK:
            del self._chunks[text_id]
            return "".join(chunks)
        return None

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    # state views
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & ARMED)

    def mode(self) -> str:
        hb = self.last.get("HEARTBEAT")
        return "" if hb is None else MODE_BY_CUSTOM.get(hb.custom_mode, f"{hb.custom_mode:#x}")

    def rel_alt_m(self) -> float | None:
        p = self.last.get("GLOBAL_POSITION_INT")
        return None if p is None else p.relative_alt / 1000.0

    def landed_state(self) -> int | None:
        e = self.last.get("EXTENDED_SYS_STATE")
        return None if e is None else e.landed_state

    def holds(self, c: Condition) -> bool:
        if c.kind == "landed":
            return self.landed_state() == mavlink.MAV_LANDED_STATE_ON_GROUND
        if c.kind == "in_air":
            return self.landed_state() == mavlink.MAV_LANDED_STATE_IN_AIR
        if c.kind == "armed":
            return "HEARTBEAT" in self.last and self.armed()
        if c.kind == "disarmed":
            return "HEARTBEAT" in self.last and not self.armed()
        if c.kind == "mission_finished":
            return self.mission_complete_live
        if c.kind == "mode":
            return self.mode() == c.mode
        if c.kind == "time":
            return self.t_s >= c.value_m
        alt = self.rel_alt_m()
        if alt is None:
            return False
        return alt > c.value_m if c.kind == "altitude_above" else alt < c.value_m

    def summary(self) -> str:
        alt = self.rel_alt_m()
        out = [f"mode {self.mode() or '?'}", f"armed {self.armed()}"]
        if alt is not None:
            out.append(f"altitude {alt:.2f} m")
        if self.statustexts:
            out.append(f"last texts {[t for _, t in self.statustexts[-3:]]}")
        return ", ".join(out)


# ---------------------------------------------------------------------------- streams
def figure_eight_velocity(t_s: float, radius_m: float, period_s: float, heading_rad: float) -> tuple[float, float]:
    """NE velocity (m/s) along a figure eight of two circles of radius_m that touch at the
    start point, flown at constant speed in period_s: the first half turns right (clockwise
    seen from above) from the initial heading, the second half turns left back to it."""
    half = period_s / 2.0
    omega = 2.0 * math.pi / half  # rad/s of course change
    tau = t_s % period_s
    course = heading_rad + omega * tau if tau < half else heading_rad - omega * (tau - half)
    speed = omega * radius_m
    return speed * math.cos(course), speed * math.sin(course)


@dataclass
class Stream:
    """A message sent every STREAM_PERIOD_US of simulated time from t0_us."""

    build: Callable[[int, float], Any]  # (t_us, seconds since t0) -> message
    t0_us: int
    next_us: int


def _time_boot_ms(t_us: int) -> int:
    return (t_us // 1000) & 0xFFFFFFFF


def _offboard_builder(step: Step, mav: Any, target: int) -> Callable[[int, float], Any]:
    """The SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET of an offboard step, by time."""
    c = mavlink
    yaw_deg = step.get("yaw_deg")
    yaw = math.radians(yaw_deg) if yaw_deg is not None else 0.0
    no_yaw = MASK_NO_YAW if yaw_deg is None else 0
    if step.action == "offboard_position":
        n, e, d = step.get("north_m"), step.get("east_m"), -step.get("alt_m")
        return lambda t_us, _: mav.set_position_target_local_ned_encode(
            _time_boot_ms(t_us), target, 1, c.MAV_FRAME_LOCAL_NED, MASK_POSITION | no_yaw, n, e, d,
            0, 0, 0, 0, 0, 0, yaw, 0)
    if step.action == "offboard_velocity":
        vd = step.get("vd_m_s")
        if step.get("pattern") == "figure_eight":
            r, period, heading = step.get("radius_m"), step.get("period_s"), math.radians(step.get("heading_deg"))

            def velocity(t_s: float) -> tuple[float, float]:
                return figure_eight_velocity(t_s, r, period, heading)
        else:
            vn, ve = step.get("vn_m_s"), step.get("ve_m_s")

            def velocity(t_s: float) -> tuple[float, float]:
                return vn, ve

        def build(t_us: int, t_s: float) -> Any:
            vn_, ve_ = velocity(t_s)
            return mav.set_position_target_local_ned_encode(
                _time_boot_ms(t_us), target, 1, c.MAV_FRAME_LOCAL_NED, MASK_VELOCITY | no_yaw, 0, 0, 0,
                vn_, ve_, vd, 0, 0, 0, yaw, 0)
        return build
    q = euler_to_quat(math.radians(step.get("roll_deg")), math.radians(step.get("pitch_deg")), yaw)
    thrust = step.get("thrust")
    return lambda t_us, _: mav.set_attitude_target_encode(_time_boot_ms(t_us), target, 1, MASK_ATTITUDE, q,
                                                          0, 0, 0, thrust)


def _sticks_builder(step: Step, mav: Any, target: int) -> Callable[[int, float], Any]:
    """MANUAL_CONTROL: x pitch, y roll, r yaw in -1000..1000, z throttle 0..1000 (MAVSDK's manual_control)."""
    x, y, z, r = (round(step.get(k) * 1000) for k in ("x", "y", "z", "r"))
    return lambda t_us, _: mav.manual_control_encode(target, x, y, z, r, 0)


# ---------------------------------------------------------------------------- steps
Ticks = Generator[None, None, None]  # a step: yields once per control tick


class Client:
    def __init__(self, gcs: GroundStation, scenario: Scenario, vehicle: Any, period_us: int):
        self.gcs, self.sc, self.veh, self.period_us = gcs, scenario, vehicle, period_us
        self.home = scenario.vehicle.home
        self.target = 1 + vehicle.index
        self.t_us = 0
        self.streams: dict[str, Stream] = {}  # 'offboard', 'manual'
        self.waypoints_ned: list[tuple[float, float, float]] = []  # of the last uploaded mission
        self.params_set: dict[str, float | int] = {}  # values the vehicle confirmed

    def pump(self) -> None:
        """Send what the streams owe at this tick (after the step ran: a new stream sends at once)."""
        for stream in self.streams.values():
            if self.t_us >= stream.next_us:
                self.gcs.send(stream.build(self.t_us, (self.t_us - stream.t0_us) * 1e-6))
                while stream.next_us <= self.t_us:
                    stream.next_us += STREAM_PERIOD_US

    def stream_step(self, kind: str, build: Callable[[int, float], Any], step: Step, mode: str | None) -> Ticks:
        """Stream for the step's duration_s; switch to `mode` after STREAM_LEAD_US of it unless the
        vehicle is in it already; stop at the end unless keep (then it goes on until replaced or stopped)."""
        t0 = self.t_us
        stream = Stream(build, t0, t0)
        self.streams[kind] = stream
        end = t0 + round(step.get("duration_s") * 1e6)
        if mode is not None and self.gcs.mode() != mode:
            while self.t_us < t0 + STREAM_LEAD_US:
                yield
            yield from self.set_mode(mode)
        while self.t_us < end:
            yield
        if not step.get("keep") and self.streams.get(kind) is stream:
            del self.streams[kind]

    def now(self) -> float:
        return self.t_us * 1e-6

    def _wait_for(self, pred, timeout_us: int) -> Generator[None, None, Any]:
        deadline = self.t_us + timeout_us
        while True:
            for m in self.gcs.inbox:
                if pred(m):
                    self.gcs.inbox.remove(m)
                    return m
            self.gcs.inbox.clear()
            if self.t_us >= deadline:
                return None
            yield

    def command(self, what: str, command: int, params: tuple, *, frame: int | None = None,
                x: int = 0, y: int = 0) -> Ticks:
        """COMMAND_LONG (or COMMAND_INT with a frame); fails the step unless ACCEPTED."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(ACK_TRIES):
            self.gcs.inbox.clear()
            if frame is None:
                self.gcs.send(self.gcs.mav.command_long_encode(self.target, 1, command, attempt, *p))
            else:
                self.gcs.send(self.gcs.mav.command_int_encode(self.target, 1, frame, command, 0, 0, p[0], p[1],
                                                              p[2], p[3], x, y, p[6]))
            ack = yield from self._wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                                            ACK_TIMEOUT_US)
            if ack is None:
                continue
            if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                ack = yield from self._wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                                                and m.result != mavlink.MAV_RESULT_IN_PROGRESS, 10 * ACK_TIMEOUT_US)
                if ack is None:
                    raise StepFailed(f"{what}: no final COMMAND_ACK after IN_PROGRESS")
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                texts = [t for ts, t in self.gcs.statustexts if ts >= self.now() - 1.0]
                raise StepFailed(f"{what}: {RESULTS.get(ack.result, ack.result)}"
                                 + (f" ({'; '.join(texts)})" if texts else ""))
            return
        raise StepFailed(f"{what}: no COMMAND_ACK within {ACK_TIMEOUT_US / 1e6:g} s x {ACK_TRIES}")

    def set_mode(self, name: str) -> Ticks:
        main, sub = custom_mode(name) >> 16 & 0xFF, custom_mode(name) >> 24 & 0xFF
        yield from self.command(f"set_mode {name}", mavlink.MAV_CMD_DO_SET_MODE,
                                (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))

    def set_param(self, name: str, value: float | int) -> Ticks:
        from firmware_bridge.params import encode_bytewise_bytes
        d = self.veh.autopilot.params.definition(name) if hasattr(self.veh.autopilot, "params") else None
        ptype = d.type if d is not None else ("INT32" if isinstance(value, int) else "FLOAT")
        if ptype == "INT32":
            wire = struct.unpack("<f", encode_bytewise_bytes(int(value), "INT32"))[0]
            mtype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, mtype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        for _ in range(ACK_TRIES):
            self.gcs.inbox.clear()
            self.gcs.send(self.gcs.mav.param_set_encode(self.target, 1, name.encode(), wire, mtype))
            reply = yield from self._wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                                              ACK_TIMEOUT_US)
            if reply is None:
                continue
            got = struct.unpack("<i", struct.pack("<f", reply.param_value))[0] if ptype == "INT32" \
                else reply.param_value
            if (ptype == "INT32" and got != int(value)) or (ptype != "INT32" and
                                                            not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-6)):
                raise StepFailed(f"set_param {name} = {value}: the vehicle kept {got}")
            self.params_set[name] = value
            return
        raise StepFailed(f"set_param {name}: no PARAM_VALUE within {ACK_TIMEOUT_US / 1e6:g} s x {ACK_TRIES}")

    def _items(self, step: Step) -> list[Any]:
        from firmware_bridge.autopilot.mission import MissionItem, parse_plan
        if step.get("plan") is not None:
            return list(parse_plan(Path(step.get("plan"))).mission)
        out = []
        cmds = {"waypoint": mavlink.MAV_CMD_NAV_WAYPOINT, "takeoff": mavlink.MAV_CMD_NAV_TAKEOFF,
                "land": mavlink.MAV_CMD_NAV_LAND, "rtl": mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                "loiter_time": mavlink.MAV_CMD_NAV_LOITER_TIME}
        for seq, it in enumerate(step.get("items")):
            it: MissionItemSpec
            cmd = cmds[it.command]
            if it.command == "rtl":
                out.append(MissionItem(seq, mavlink.MAV_FRAME_MISSION, cmd))
                continue
            lat, lon = self._latlon(it.north_m, it.east_m, it.lat, it.lon)
            p1 = it.hold_s if it.command in ("waypoint", "loiter_time") else 0.0
            p2 = it.acceptance_radius_m if it.command == "waypoint" else 0.0
            nan = float("nan")
            if lat is None:
                lat_i, lon_i = 0, 0
            else:
                lat_i, lon_i = round(lat * 1e7), round(lon * 1e7)
            out.append(MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, param1=p1, param2=p2,
                                   param4=nan, x=lat_i, y=lon_i, z=it.alt_m))
        return out

    def _latlon(self, north, east, lat, lon) -> tuple[float | None, float | None]:
        if lat is not None:
            return lat, lon
        if north is None:
            here = self.gcs.last.get("GLOBAL_POSITION_INT")
            return (here.lat / 1e7, here.lon / 1e7) if here is not None else (None, None)
        la, lo, _ = ned_to_geodetic(self.home, north, east, 0.0)
        return la, lo

    def _waypoints_ned(self, items: list[Any]) -> list[tuple[float, float, float]]:
        """The items that carry a position, NED metres from home (altitude frames as the autopilot reads them)."""
        out = []
        for it in items:
            if it.command not in POSITION_COMMANDS or (it.x == 0 and it.y == 0):
                continue
            if it.frame in AMSL_FRAMES:
                amsl = it.z
            elif it.frame in RELATIVE_FRAMES:
                amsl = self.home.alt_m + it.z
            else:  # terrain frames: the terrain is flat at home
                amsl = self.home.alt_m + it.z
            out.append(tuple(geodetic_to_ned(self.home, it.x / 1e7, it.y / 1e7, amsl)))
        return out

    def upload(self, step: Step) -> Ticks:
        items = self._items(step)
        self.waypoints_ned = self._waypoints_ned(items)
        mav = self.gcs.mav
        self.gcs.inbox.clear()
        self.gcs.send(mav.mission_count_encode(self.target, 1, len(items), 0))
        last_count_resend = 0
        while True:
            m = yield from self._wait_for(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                                     "MISSION_ACK"), MISSION_TIMEOUT_US)
            if m is None:
                if last_count_resend < 2:
                    last_count_resend += 1
                    self.gcs.send(mav.mission_count_encode(self.target, 1, len(items), 0))
                    continue
                raise StepFailed("upload_mission: the vehicle stopped asking for items")
            if m.get_type() == "MISSION_ACK":
                if m.type != mavlink.MAV_MISSION_ACCEPTED:
                    e = mavlink.enums["MAV_MISSION_RESULT"].get(m.type)
                    raise StepFailed(f"upload_mission: {e.name if e else m.type}")
                return
            if not 0 <= m.seq < len(items):
                raise StepFailed(f"upload_mission: the vehicle asked for item {m.seq} of {len(items)}")
            it = items[m.seq]
            self.gcs.send(mav.mission_item_int_encode(self.target, 1, it.seq, it.frame, it.command,
                                                      int(it.seq == 0), int(it.autocontinue), it.param1, it.param2,
                                                      it.param3, it.param4, it.x, it.y, it.z, 0))

    def run_step(self, step: Step) -> Ticks:
        a = step.action
        c = mavlink
        amsl0 = self.home.alt_m
        if a == "wait_ready":
            deadline = self.t_us + round(step.get("timeout_s") * 1e6)
            while not self._ready():
                if self.t_us >= deadline:
                    raise StepFailed(f"wait_ready: not ready within {step.get('timeout_s'):g} s "
                                     f"({self.gcs.summary()})")
                yield
        elif a == "arm":
            yield from self.command("arm", c.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
        elif a == "disarm":
            yield from self.command("disarm", c.MAV_CMD_COMPONENT_ARM_DISARM, (0,))
        elif a == "takeoff":
            alt = step.get("alt_m")
            nan = float("nan")
            yield from self.command("takeoff", c.MAV_CMD_NAV_TAKEOFF,
                                    (nan, 0, 0, nan, nan, nan, amsl0 + alt if alt == alt else nan))
        elif a == "goto":
            lat, lon = self._latlon(step.get("north_m"), step.get("east_m"), step.get("lat"), step.get("lon"))
            yield from self.command("goto", c.MAV_CMD_DO_REPOSITION,
                                    (step.get("speed_m_s"), c.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, float("nan"),
                                     0, 0, amsl0 + step.get("alt_m")),
                                    frame=c.MAV_FRAME_GLOBAL, x=round(lat * 1e7), y=round(lon * 1e7))
        elif a == "upload_mission":
            yield from self.upload(step)
        elif a == "start_mission":
            yield from self.command("start_mission", c.MAV_CMD_MISSION_START, (0, 0))
        elif a == "hold":
            yield from self.set_mode("HOLD")
        elif a == "rtl":
            yield from self.command("rtl", c.MAV_CMD_NAV_RETURN_TO_LAUNCH, ())
        elif a == "land":
            yield from self.command("land", c.MAV_CMD_NAV_LAND, ())
        elif a == "set_mode":
            yield from self.set_mode(step.get("mode"))
        elif a == "set_param":
            yield from self.set_param(step.get("name"), step.get("value"))
        elif a == "wait":
            end = self.t_us + round(step.get("s") * 1e6)
            while self.t_us < end:
                yield
        elif a == "wait_until":
            cond: Condition = step.get("condition")
            deadline = self.t_us + round(step.get("timeout_s") * 1e6)
            while not self.gcs.holds(cond):
                if self.t_us >= deadline:
                    raise StepFailed(f"wait_until {cond}: not within {step.get('timeout_s'):g} s "
                                     f"({self.gcs.summary()})")
                yield
        elif a in ("offboard_position", "offboard_velocity", "offboard_attitude"):
            build = _offboard_builder(step, self.gcs.mav, self.target)
            yield from self.stream_step("offboard", build, step, "OFFBOARD" if step.get("start") else None)
        elif a == "offboard_stop":  # MAVSDK's offboard.stop(): stop the setpoints, then Hold
            self.streams.pop("offboard", None)
            yield from self.set_mode("HOLD")
        elif a == "manual_sticks":
            build = _sticks_builder(step, self.gcs.mav, self.target)
            yield from self.stream_step("manual", build, step, step.get("mode"))
        elif a == "manual_stop":
            self.streams.pop("manual", None)
        elif a == "inject_failure":
            unit, kind = step.get("unit"), step.get("type")
            yield from self.command(f"inject_failure {unit} {kind}", c.MAV_CMD_INJECT_FAILURE,
                                    (FAILURE_UNITS[unit], FAILURE_TYPES[kind], step.get("instance")))
        elif a == "cut_link":
            self.gcs.cut = True
        elif a == "restore_link":
            self.gcs.cut = False
        else:  # the loader refuses these
            raise StepFailed(f"unknown step {a!r}")

    def _ready(self) -> bool:
        g = self.gcs.last
        gps = g.get("GPS_RAW_INT")
        return ("HEARTBEAT" in g and "HOME_POSITION" in g and "GLOBAL_POSITION_INT" in g
                and gps is not None and gps.fix_type >= 3)

    def script(self) -> Ticks:
        for name, value in self.sc.vehicle.params:
            yield from self.set_param(name, value)
        for step in self.sc.steps:
            try:
                yield from self.run_step(step)
            except StepFailed as e:
                raise StepFailed(f"{step.where} ({step.action}) failed at t={self.now():.2f} s: {e}") from None


# ---------------------------------------------------------------------------- flying
def _build_vehicle(sc: Scenario, gcs_port: int, api_port: int, log_dir: Path | None) -> BuiltinVehicle:
    opts = RunOptions(airframe=sc.vehicle.airframe, home=sc.vehicle.home, seed=sc.metadata.seed,
                      wind_ned_m_s=sc.environment.steady_ned_m_s, turbulence=sc.environment.turbulence,
                      speed=None, gcs=("127.0.0.1", gcs_port), api=("127.0.0.1", api_port),
                      gcs_bind_port=0, api_bind_port=0, log_dir=log_dir, gusts=sc.environment.gusts,
                      battery_remaining=sc.vehicle.battery_remaining)
    return build_vehicle(opts, 0)


def _fly(sc: Scenario, result: ScenarioResult, log_dir: Path | None, speed: float | None,
         progress: Progress | None = None) -> None:
    """The ground station and the script (a SimClient) before the vehicle (a BuiltinPart) on one
    sitl.loop.run_loop; speed None: lockstep as fast as possible."""
    gcs = GroundStation()
    api_sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the API link's peer: drained, unused
    api_sink.bind(("127.0.0.1", 0))
    api_sink.setblocking(False)
    veh = client = None
    try:
        veh = _build_vehicle(sc, gcs.port, api_sink.getsockname()[1], log_dir)
        sim = veh.sim
        result.airframe = sim.vehicle.airframe.name
        client = Client(gcs, sc, veh, CONTROL_PERIOD_US)
        script = client.script()
        limit_us = round(sc.metadata.time_limit_s * 1e6)
        next_hb = 0
        next_trace = 0
        done = False

        def act(t: int) -> bool:
            """One control tick of the client at t: read the replies, sample, act; False: the flight is over."""
            nonlocal next_hb, next_trace, done
            gcs.receive(round(t * 1e-6, 6))  # what the vehicle answered at the last tick
            try:
                while api_sink.recv(65535):
                    pass
            except (BlockingIOError, OSError):
                pass
            client.t_us = t
            if t >= next_trace:
                _sample(result, veh, t)
                next_trace += TRACE_PERIOD_US
                if sim.vehicle.contact.crashed:
                    n, e, d = sim.vehicle.state.position_ned
                    result.crashed, result.crash_t_s = True, t * 1e-6
                    result.crash_detail = (f"impact {sim.vehicle.contact.last_impact_speed_m_s:.1f} m/s "
                                           f"at ({n:.1f}, {e:.1f}) m")
                    if sc.expects_crash:  # the outcome the scenario asked for: the flight ends here
                        return False
                    raise StepFailed(f"the vehicle crashed at t={t * 1e-6:.2f} s ({result.crash_detail})")
            if done:
                return False
            if t >= limit_us:
                raise StepFailed(f"time limit of {sc.metadata.time_limit_s:g} s reached ({gcs.summary()})")
            if t >= next_hb and gcs.vehicle is not None and not gcs.cut:
                gcs.heartbeat()
                next_hb = t + HEARTBEAT_PERIOD_US
            if progress is not None and t % 1_000_000 == 0:
                progress(t * 1e-6, gcs.mode())
            try:
                next(script)
            except StopIteration:
                done = True  # one last tick, then the trace's final sample
            client.pump()
            return True

        vehicle = BuiltinPart([veh], Pacer(speed), poll_each_tick=True)
        run_loop([SimClient(vehicle, act), vehicle])
    finally:
        result.sim_time_s = veh.sim.t_us * 1e-6 if veh is not None else 0.0
        result.modes = list(gcs.modes)
        result.statustexts = list(gcs.statustexts)
        result._gcs = gcs  # type: ignore[attr-defined]
        if client is not None:
            result.waypoints_ned = list(client.waypoints_ned)
            fence = client.params_set.get("GF_MAX_HOR_DIST")
            result.fence_radius_m = float(fence) if fence is not None and fence > 0 else None
        if veh is not None:
            veh.close()
        gcs.sock.close()
        api_sink.close()


_NAN3 = (math.nan, math.nan, math.nan)


def _sample(result: ScenarioResult, veh: BuiltinVehicle, t_us: int) -> None:
    sim = veh.sim
    s = sim.vehicle.state
    roll, pitch, yaw = s.euler
    sp = getattr(veh.autopilot.setpoint, "position_ned", _NAN3)
    battery = sim.vehicle.battery
    result.trace.append((round(t_us * 1e-6, 6), *s.position_ned, *s.velocity_ned, roll, pitch, yaw,
                         bool(s.on_ground), *sp, battery.remaining if battery is not None else math.nan))


# ---------------------------------------------------------------------------- expectations
def _window(trace: list[tuple], e: Expectation) -> list[tuple]:
    t0 = e.get("from_s", 0.0) or 0.0
    t1 = e.get("to_s")
    return [r for r in trace if r[0] >= t0 and (t1 is None or r[0] <= t1)]


def _where(r: tuple) -> tuple[float, float, float]:
    return (r[1], r[2], r[3])


def _row_at(trace: list[tuple], t_s: float) -> tuple | None:
    """The last trace sample at or before t_s (the first one if none)."""
    best = None
    for r in trace:
        if r[0] > t_s:
            break
        best = r
    return best if best is not None else (trace[0] if trace else None)


def failsafes(statustexts: list[tuple[float, str]]) -> list[tuple[float, str, str]]:
    """(t_s, reason, ACTION) of the autopilot's failsafe STATUSTEXTs: 'Failsafe: <reason>, <action>'
    and 'Failsafe warning: <reason>' (action WARN)."""
    out = []
    for t, text in statustexts:
        if text.startswith("Failsafe warning: "):
            out.append((t, text.removeprefix("Failsafe warning: "), "WARN"))
        elif text.startswith("Failsafe: "):
            reason, _, action = text.removeprefix("Failsafe: ").rpartition(", ")
            out.append((t, reason, action.upper()))
    return out


def evaluate(e: Expectation, result: ScenarioResult, sc: Scenario) -> CheckResult:
    trace = result.trace
    gcs = getattr(result, "_gcs", None)
    desc = e.describe()
    by = e.get("by_s")

    def at(t_s: float | None) -> tuple[float, float, float] | None:
        r = _row_at(trace, t_s) if t_s is not None else None
        return _where(r) if r is not None else None

    if e.type == "reach":
        n0, e0, alt = e.get("north_m"), e.get("east_m"), e.get("alt_m")
        best, closest = math.inf, None
        for r in trace:
            if by is not None and r[0] > by:
                break
            d2 = (r[1] - n0) ** 2 + (r[2] - e0) ** 2 + ((-r[3] - alt) ** 2 if alt is not None else 0.0)
            if d2 < best:
                best, closest = d2, r
            if d2 <= e.get("radius_m") ** 2:
                return CheckResult(desc, True, f"within {math.sqrt(d2):.2f} m at t={r[0]:.1f} s", r[0], _where(r))
        when = closest[0] if closest is not None else None
        return CheckResult(desc, False, f"closest {math.sqrt(best):.2f} m" + (f" at t={when:.1f} s" if when else "")
                           + f", radius {e.get('radius_m'):g} m" + (f", by {by:g} s" if by is not None else ""),
                           when, _where(closest) if closest is not None else None)
    if e.type == "altitude_band":
        rows = _window(trace, e)
        bad = [r for r in rows if not e.get("min_m") <= -r[3] <= e.get("max_m")]
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        if bad:
            worst = max(bad, key=lambda r: max(e.get("min_m") + r[3], -r[3] - e.get("max_m")))
            return CheckResult(desc, False, f"altitude {-worst[3]:.2f} m at t={worst[0]:.1f} s "
                                            f"({len(bad)} of {len(rows)} samples outside)", worst[0], _where(worst))
        lo, hi = min(-r[3] for r in rows), max(-r[3] for r in rows)
        return CheckResult(desc, True, f"altitude {lo:.2f}..{hi:.2f} m")
    if e.type in ("max_tilt_deg", "max_speed_m_s"):
        rows = _window(trace, e)
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        if e.type == "max_tilt_deg":
            vals = [(math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r[7]) * math.cos(r[8]))))), r[0], i)
                    for i, r in enumerate(rows)]
            unit = "deg"
        else:
            vals = [(math.sqrt(r[4] ** 2 + r[5] ** 2 + r[6] ** 2), r[0], i) for i, r in enumerate(rows)]
            unit = "m/s"
        peak, when, i = max(vals)
        return CheckResult(desc, peak <= e.get("value"), f"peak {peak:.2f} {unit} at t={when:.1f} s",
                           when, _where(rows[i]))
    if e.type == "land_near_home":
        if not trace or not trace[-1][10]:
            return CheckResult(desc, False, "not on the ground at the end", trace[-1][0] if trace else None,
                               _where(trace[-1]) if trace else None)
        i = len(trace) - 1
        while i > 0 and trace[i - 1][10]:
            i -= 1
        if i == 0:
            return CheckResult(desc, False, "never took off")
        r = trace[-1]
        dist = math.hypot(r[1], r[2])
        landed_t = trace[i][0]
        ok = dist <= e.get("radius_m") and (by is None or landed_t <= by)
        return CheckResult(desc, ok, f"landed {dist:.2f} m from home at t={landed_t:.1f} s", landed_t, _where(r))
    if e.type == "final_disarmed":
        if gcs is None or "HEARTBEAT" not in gcs.last:
            return CheckResult(desc, False, "no HEARTBEAT received", result.sim_time_s)
        armed = gcs.armed()
        return CheckResult(desc, not armed, "still armed" if armed else "disarmed",
                           result.sim_time_s if armed else None)
    if e.type == "mission_finished":
        t = gcs.mission_complete_t if gcs is not None else None
        if t is None:
            return CheckResult(desc, False, "MISSION_CURRENT never reported MISSION_STATE_COMPLETE")
        return CheckResult(desc, by is None or t <= by, f"complete at t={t:.1f} s", t, at(t))
    if e.type == "statustext_seen":
        want = e.get("text").lower()
        for t, text in result.statustexts:
            if want in text.lower() and (by is None or t <= by):
                return CheckResult(desc, True, f"{text!r} at t={t:.1f} s", t, at(t))
        return CheckResult(desc, False, f"not seen; texts: {[x for _, x in result.statustexts][-5:]}", by)
    if e.type == "modes_sequence":
        want = list(e.get("modes"))
        it: Iterator[str] = iter(result.modes)
        missing = next((m for m in want if not any(x == m for x in it)), None)
        return CheckResult(desc, missing is None, f"modes {' > '.join(result.modes)}"
                           + (f"; {missing} missing from {' > '.join(want)}" if missing else ""))
    if e.type == "failsafe":
        t0, t1 = e.get("from_s"), e.get("to_s")
        action, reason = e.get("action"), e.get("reason").lower()
        seen = failsafes(result.statustexts)
        hits = [(t, why, act) for t, why, act in seen if t >= t0 and (t1 is None or t <= t1)
                and (action == "ANY" or act == action) and reason in why.lower()]
        listed = "; ".join(f"{why}, {act} at t={t:.1f} s" for t, why, act in seen) or "none"
        if hits:
            t, why, act = hits[0]
            return CheckResult(desc, e.get("happens"), f"{why}, {act} at t={t:.1f} s", t, at(t))
        return CheckResult(desc, not e.get("happens"), f"no matching failsafe; failsafes seen: {listed}")
    if e.type == "inside_fence":
        rows = _window(trace, e)
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        radius, top, margin = e.get("radius_m"), e.get("max_alt_m"), e.get("margin_m")

        def outside(r: tuple) -> float:
            over = math.hypot(r[1], r[2]) - radius
            return max(over, -r[3] - top) if top is not None else over
        worst = max(rows, key=outside)
        excess = outside(worst)
        dist = math.hypot(worst[1], worst[2])
        detail = (f"farthest {dist:.2f} m from home, altitude {-worst[3]:.2f} m at t={worst[0]:.1f} s: "
                  + (f"{excess:.2f} m outside" if excess > 0 else "inside")
                  + f" (fence {radius:g} m" + (f", {top:g} m up" if top is not None else "")
                  + f", margin {margin:g} m)")
        return CheckResult(desc, excess <= margin, detail, worst[0], _where(worst))
    if e.type == "battery_above":
        rows = [r for r in _window(trace, e) if len(r) > 14 and r[14] == r[14]]
        if not rows:
            return CheckResult(desc, False, "no battery charge in the trace (an ideal supply?)")
        low = min(rows, key=lambda r: r[14])
        return CheckResult(desc, low[14] >= e.get("value"), f"lowest {low[14]:.3f} at t={low[0]:.1f} s",
                           low[0], _where(low))
    if e.type == "crash_detected":
        t = result.crash_t_s
        if not result.crashed or t is None:
            return CheckResult(desc, False, "no crash", result.sim_time_s)
        ok = t >= e.get("from_s") and (by is None or t <= by)
        return CheckResult(desc, ok, f"crashed at t={t:.1f} s ({result.crash_detail}); the flight stopped there",
                           t, at(t))
    return CheckResult(desc, False, f"unknown expectation {e.type!r}")


# ---------------------------------------------------------------------------- entry points
def report_name(name: str) -> str:
    """The folder of a scenario in a report: its name with anything unsafe for a path replaced."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "scenario"


Progress = Callable[[float, str], None]  # (simulated s, the mode the ground station sees)


def run_scenario(scenario: Scenario, report_dir: str | Path | None = None,
                 speed: float | None = None, progress: Progress | None = None) -> ScenarioResult:
    """Fly `scenario` and check its expectations. Never raises. speed: times real time
    (paced on the wall clock); None: lockstep as fast as possible (the flight is the same).
    progress(sim_time_s, mode), if given, is called once per simulated second."""
    t0 = time.perf_counter()
    result = ScenarioResult(scenario.name, scenario.source, passed=False)
    log_dir = Path(report_dir) / report_name(scenario.name) if report_dir is not None else None
    try:
        try:
            _fly(scenario, result, log_dir, speed, progress)
        except StepFailed as e:
            result.reason = str(e)
        except Exception as e:  # a bug or a broken vehicle is an outcome, not a crash of the runner
            result.reason = f"error: {type(e).__name__}: {e} ({traceback.format_exc(limit=-3).strip().splitlines()[-3:]})"
        for e in scenario.expect:
            try:
                result.checks.append(evaluate(e, result, scenario))
            except Exception as err:
                result.checks.append(CheckResult(e.describe(), False, f"error: {type(err).__name__}: {err}"))
        result.passed = not result.reason and all(c.passed for c in result.checks)
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            path = log_dir / "trace.csv"
            with open(path, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(TRACE_FIELDS)
                for r in result.trace:
                    w.writerow([f"{r[0]:.3f}", *(f"{v:.6g}" for v in r[1:10]), int(r[10]),
                                *(f"{v:.6g}" for v in r[11:])])
            result.files = sorted(log_dir.iterdir())
    except Exception as e:
        result.passed = False
        result.reason = result.reason or f"error: {type(e).__name__}: {e}"
    if hasattr(result, "_gcs"):
        del result._gcs  # type: ignore[attr-defined]
    result.wall_time_s = time.perf_counter() - t0
    return result


def skipped_result(scenario: Scenario, reason: str, airframe: str = "") -> ScenarioResult:
    """The result of a scenario that does not apply to the airframe: not flown, not failed."""
    return ScenarioResult(scenario.name, scenario.source, passed=False, airframe=airframe, skipped=reason)


def check_determinism(scenario: Scenario) -> tuple[bool, str]:
    """Fly twice; (True, '') when the truth traces are identical, else the first difference."""
    a, b = run_scenario(scenario), run_scenario(scenario)
    if a.trace == b.trace:
        return True, f"{len(a.trace)} samples identical"
    for i, (ra, rb) in enumerate(zip(a.trace, b.trace)):
        if ra != rb:
            return False, f"traces differ first at t={ra[0]:.2f} s: {ra} vs {rb}"
    return False, f"traces differ in length: {len(a.trace)} vs {len(b.trace)}"

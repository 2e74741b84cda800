"""Fly a Scenario through the real MAVLink path, in lockstep, deterministically.

The vehicle is `sitl_cli.run.Vehicle` built in-process on ephemeral loopback ports; the
ground station is a UDP socket speaking pymavlink (HEARTBEAT at 1 Hz of simulated time,
COMMAND_LONG/COMMAND_INT answered by COMMAND_ACK, PARAM_SET answered by PARAM_VALUE, the
MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK upload). Per control
tick: the client acts (sends) -> node.poll -> physics and autopilot one control period ->
node.tick -> the client reads the replies. Loopback datagrams are queued at once, so the
flight depends only on the scenario (and its seed).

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
from sitl.geodesy import ned_to_geodetic
from sitl.wind import WindConfig, WindModel

from .schema import MODE_BY_CUSTOM, Condition, Expectation, MissionItemSpec, Scenario, Step, custom_mode

TRACE_PERIOD_US = 100_000  # truth trace at 10 Hz
HEARTBEAT_PERIOD_US = 1_000_000
ACK_TIMEOUT_US = 1_000_000
ACK_TRIES = 3
MISSION_TIMEOUT_US = 2_000_000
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

    @property
    def failures(self) -> list[str]:
        out = [self.reason] if self.reason else []
        return out + [f"{c.expectation}: {c.detail}" for c in self.checks if not c.passed]


# ---------------------------------------------------------------------------- ground station
class GroundStation:
    """The scenario's MAVLink client on its own UDP socket (sysid 255, compid 190)."""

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
        self.mission_complete_t: float | None = None
        self.t_s = 0.0

    def send(self, msg: Any) -> None:
        if self.vehicle is not None:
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
                self.last[kind] = m
                self.inbox.append(m)
                if kind == "HEARTBEAT":
                    name = MODE_BY_CUSTOM.get(m.custom_mode, f"{m.custom_mode:#x}")
                    if not self.modes or self.modes[-1] != name:
                        self.modes.append(name)
                elif kind == "STATUSTEXT":
                    self.statustexts.append((t_s, m.text))
                elif kind == "MISSION_CURRENT" and getattr(m, "mission_state", 0) == mavlink.MISSION_STATE_COMPLETE:
                    if self.mission_complete_t is None:
                        self.mission_complete_t = t_s

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    # state views
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & ARMED)

    def mode(self) -> str:
        return self.modes[-1] if self.modes else ""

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
            return self.mission_complete_t is not None
        if c.kind == "mode":
            return self.mode() == c.mode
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


# ---------------------------------------------------------------------------- steps
Ticks = Generator[None, None, None]  # a step: yields once per control tick


class Client:
    def __init__(self, gcs: GroundStation, scenario: Scenario, vehicle: Any, period_us: int):
        self.gcs, self.sc, self.veh, self.period_us = gcs, scenario, vehicle, period_us
        self.home = scenario.vehicle.home
        self.target = 1 + vehicle.index
        self.t_us = 0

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

    def upload(self, step: Step) -> Ticks:
        items = self._items(step)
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
def _build_vehicle(sc: Scenario, gcs_port: int, api_port: int, log_dir: Path | None):
    from sitl_cli.run import RunOptions, Vehicle
    opts = RunOptions(airframe=sc.vehicle.airframe, home=sc.vehicle.home, seed=sc.metadata.seed,
                      wind_ned_m_s=sc.environment.steady_ned_m_s, turbulence=sc.environment.turbulence,
                      speed=None, gcs=("127.0.0.1", gcs_port), api=("127.0.0.1", api_port),
                      gcs_bind_port=0, api_bind_port=0, log_dir=log_dir)
    veh = Vehicle(opts, 0)
    if sc.environment.gusts:  # RunOptions has no gusts: the same wind model, with them
        sv = veh.sim.vehicle
        cfg = WindConfig(sc.environment.steady_ned_m_s, sc.environment.turbulence, sc.environment.gusts)
        sv._wind_model = WindModel(cfg, sv._random.generator("wind"))
    return veh


def _fly(sc: Scenario, result: ScenarioResult, log_dir: Path | None, speed: float | None,
         progress: Progress | None = None) -> None:
    gcs = GroundStation()
    api_sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the API link's peer: drained, unused
    api_sink.bind(("127.0.0.1", 0))
    api_sink.setblocking(False)
    veh = None
    try:
        veh = _build_vehicle(sc, gcs.port, api_sink.getsockname()[1], log_dir)
        sim = veh.sim
        from sitl_cli.run import CONTROL_RATE_HZ
        period_us = 1_000_000 // CONTROL_RATE_HZ
        steps = period_us // sim.physics_dt_us
        client = Client(gcs, sc, veh, period_us)
        script = client.script()
        limit_us = round(sc.metadata.time_limit_s * 1e6)
        next_hb = 0
        next_trace = 0
        done = False
        logs = veh.logs_truth
        pacer = Pacer(speed)  # None: lockstep as fast as possible
        while True:
            t = sim.t_us
            pacer.wait_until(t)
            client.t_us = t
            if t >= next_trace:
                _sample(result, veh, t)
                next_trace += TRACE_PERIOD_US
                if sim.vehicle.contact.crashed:
                    result.crashed = True
                    raise StepFailed(f"the vehicle crashed at t={t * 1e-6:.2f} s "
                                     f"(impact {sim.vehicle.contact.last_impact_speed_m_s:.1f} m/s)")
            if done:
                break
            if t >= limit_us:
                raise StepFailed(f"time limit of {sc.metadata.time_limit_s:g} s reached ({gcs.summary()})")
            # 1. the client acts
            if t >= next_hb and gcs.vehicle is not None:
                gcs.heartbeat()
                next_hb = t + HEARTBEAT_PERIOD_US
            if progress is not None and t % 1_000_000 == 0:
                progress(t * 1e-6)
            try:
                next(script)
            except StopIteration:
                done = True  # one last tick, then the trace's final sample
            # 2. the vehicle takes in, flies one control period and answers
            veh.node.poll(t)
            veh.node.flush()
            for _ in range(steps):
                sim.step()
                if logs:
                    veh.write_truth()
            veh.node.tick(sim.t_us)
            # 3. the client reads the replies
            gcs.receive(sim.t_us * 1e-6)
            try:
                while api_sink.recv(65535):
                    pass
            except (BlockingIOError, OSError):
                pass
    finally:
        result.sim_time_s = veh.sim.t_us * 1e-6 if veh is not None else 0.0
        result.modes = list(gcs.modes)
        result.statustexts = list(gcs.statustexts)
        result._gcs = gcs  # type: ignore[attr-defined]
        if veh is not None:
            veh.close()
        gcs.sock.close()
        api_sink.close()


_NAN3 = (math.nan, math.nan, math.nan)


def _sample(result: ScenarioResult, veh: Any, t_us: int) -> None:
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


def evaluate(e: Expectation, result: ScenarioResult, sc: Scenario) -> CheckResult:
    trace = result.trace
    gcs = getattr(result, "_gcs", None)
    desc = e.describe()
    by = e.get("by_s")
    if e.type == "reach":
        n0, e0, alt = e.get("north_m"), e.get("east_m"), e.get("alt_m")
        best, when = math.inf, None
        for r in trace:
            if by is not None and r[0] > by:
                break
            d2 = (r[1] - n0) ** 2 + (r[2] - e0) ** 2 + ((-r[3] - alt) ** 2 if alt is not None else 0.0)
            if d2 < best:
                best, when = d2, r[0]
            if d2 <= e.get("radius_m") ** 2:
                return CheckResult(desc, True, f"within {math.sqrt(d2):.2f} m at t={r[0]:.1f} s")
        return CheckResult(desc, False, f"closest {math.sqrt(best):.2f} m" + (f" at t={when:.1f} s" if when else "")
                           + f", radius {e.get('radius_m'):g} m" + (f", by {by:g} s" if by is not None else ""))
    if e.type == "altitude_band":
        rows = _window(trace, e)
        bad = [r for r in rows if not e.get("min_m") <= -r[3] <= e.get("max_m")]
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        if bad:
            worst = max(bad, key=lambda r: max(e.get("min_m") + r[3], -r[3] - e.get("max_m")))
            return CheckResult(desc, False, f"altitude {-worst[3]:.2f} m at t={worst[0]:.1f} s "
                                            f"({len(bad)} of {len(rows)} samples outside)")
        lo, hi = min(-r[3] for r in rows), max(-r[3] for r in rows)
        return CheckResult(desc, True, f"altitude {lo:.2f}..{hi:.2f} m")
    if e.type in ("max_tilt_deg", "max_speed_m_s"):
        rows = _window(trace, e)
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        if e.type == "max_tilt_deg":
            vals = [(math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r[7]) * math.cos(r[8]))))), r[0])
                    for r in rows]
            unit = "deg"
        else:
            vals = [(math.sqrt(r[4] ** 2 + r[5] ** 2 + r[6] ** 2), r[0]) for r in rows]
            unit = "m/s"
        peak, when = max(vals)
        return CheckResult(desc, peak <= e.get("value"), f"peak {peak:.2f} {unit} at t={when:.1f} s")
    if e.type == "land_near_home":
        if not trace or not trace[-1][10]:
            return CheckResult(desc, False, "not on the ground at the end")
        i = len(trace) - 1
        while i > 0 and trace[i - 1][10]:
            i -= 1
        if i == 0:
            return CheckResult(desc, False, "never took off")
        r = trace[-1]
        dist = math.hypot(r[1], r[2])
        landed_t = trace[i][0]
        ok = dist <= e.get("radius_m") and (by is None or landed_t <= by)
        return CheckResult(desc, ok, f"landed {dist:.2f} m from home at t={landed_t:.1f} s")
    if e.type == "final_disarmed":
        armed = gcs.armed() if gcs is not None else True
        return CheckResult(desc, not armed and gcs is not None and "HEARTBEAT" in gcs.last,
                           "disarmed" if not armed else "still armed")
    if e.type == "mission_finished":
        t = gcs.mission_complete_t if gcs is not None else None
        if t is None:
            return CheckResult(desc, False, "MISSION_CURRENT never reported MISSION_STATE_COMPLETE")
        return CheckResult(desc, by is None or t <= by, f"complete at t={t:.1f} s")
    if e.type == "statustext_seen":
        want = e.get("text").lower()
        for t, text in result.statustexts:
            if want in text.lower() and (by is None or t <= by):
                return CheckResult(desc, True, f"{text!r} at t={t:.1f} s")
        return CheckResult(desc, False, f"not seen; texts: {[x for _, x in result.statustexts][-5:]}")
    if e.type == "modes_sequence":
        want = list(e.get("modes"))
        it: Iterator[str] = iter(result.modes)
        missing = next((m for m in want if not any(x == m for x in it)), None)
        return CheckResult(desc, missing is None, f"modes {' > '.join(result.modes)}"
                           + (f"; {missing} missing from {' > '.join(want)}" if missing else ""))
    return CheckResult(desc, False, f"unknown expectation {e.type!r}")


# ---------------------------------------------------------------------------- entry points
def _safe_name(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "scenario"


Progress = Callable[[float], None]


def run_scenario(scenario: Scenario, report_dir: str | Path | None = None,
                 speed: float | None = None, progress: Progress | None = None) -> ScenarioResult:
    """Fly `scenario` and check its expectations. Never raises. speed: times real time
    (paced on the wall clock); None: lockstep as fast as possible (the flight is the same).
    progress(sim_time_s), if given, is called once per simulated second."""
    t0 = time.perf_counter()
    result = ScenarioResult(scenario.name, scenario.source, passed=False)
    log_dir = Path(report_dir) / _safe_name(scenario.name) if report_dir is not None else None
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


def check_determinism(scenario: Scenario) -> tuple[bool, str]:
    """Fly twice; (True, '') when the truth traces are identical, else the first difference."""
    a, b = run_scenario(scenario), run_scenario(scenario)
    if a.trace == b.trace:
        return True, f"{len(a.trace)} samples identical"
    for i, (ra, rb) in enumerate(zip(a.trace, b.trace)):
        if ra != rb:
            return False, f"traces differ first at t={ra[0]:.2f} s: {ra} vs {rb}"
    return False, f"traces differ in length: {len(a.trace)} vs {len(b.trace)}"

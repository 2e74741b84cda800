"""The command microservice and the setpoint/stick/link-alive messages, as PX4's
mavlink_receiver + commander + navigator answer them (mavsdk.md 4-6, 8, 10; qgc.md 2, 5, 8, 9).

Commands (COMMAND_LONG, COMMAND_INT)
------------------------------------
- **Exactly one COMMAND_ACK per command**, to the peer it came from, with target_system /
  target_component set to the sender (MAVSDK and QGC match an ACK on its source compid and
  command id). Unknown commands: MAV_RESULT_UNSUPPORTED.
- **Addressing** (PX4 ``evaluate_target_ok``): target_system ours or 0, target_component ours
  or 0 (REQUEST_AUTOPILOT_CAPABILITIES / REQUEST_PROTOCOL_VERSION: any component). Anything
  else is someone else's command: no ACK (newest PX4 ignores it too). A command that comes
  from our own sysid/compid (a loop-back echo) is ignored, as PX4 does.
- **Parameters.** NaN means "default / keep". A value the command needs that is infinite,
  out of range, not integral where an integer is meant, or missing where there is no default
  gives DENIED and changes nothing. Parameters a command does not use are not looked at.
  COMMAND_INT carries lat/lon as degE7 in x/y (INT32_MAX in both = "not given"; the bit
  pattern of a float NaN sent as int, 0x7ff80000, is refused as PX4 does) and z in its
  frame: GLOBAL / GLOBAL_INT (0, 5) are AMSL, GLOBAL_RELATIVE_ALT(_INT) (3, 6) are above
  home, GLOBAL_TERRAIN_ALT(_INT) (10, 11) above the terrain, which is flat at the origin's
  altitude in this simulator. COMMAND_LONG carries degrees in p5/p6 and AMSL in p7.
- The vehicle-side answers are the Autopilot's ``Result`` (its reason is already queued as a
  STATUSTEXT event by the autopilot); refusals decided here are logged.

Per command (PX4 behaviour unless a "choice" is noted in the method's docstring).

Messages
--------
SET_MODE (answered with COMMAND_ACK(DO_SET_MODE), as PX4 does), MANUAL_CONTROL,
SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET,
HEARTBEAT (a GCS's: the data-link-alive signal), PING (a request, target 0/0, is echoed back
to its sender). A setpoint with a NaN or infinite value in a field it asks to be used, an
unsupported frame or an impossible mask is dropped (logged, at most once per second per
reason) and nothing changes. Messages for another system (target neither ours nor 0) are
ignored. No handler raises: an unexpected error is logged (and a command answered FAILED).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import geodetic_to_ned, ned_to_geodetic
from sitl.rotation import quat_rotate

from ...autopilot.manual import Sticks
from ...autopilot.modes import Mode
from ...autopilot.types import (NAN, NAN3, ActuatorSetpoint, AttitudeSetpoint, RateSetpoint,
                                TrajectorySetpoint)
from ..context import NodeContext, Peer

logger = logging.getLogger(__name__)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
_MAV_RESULTS = frozenset(range(0, 10))

FORCE_MAGIC = 21196  # ARM_DISARM p2: forced (PX4)
INT32_MAX = 2**31 - 1
NAN_AS_INT = 0x7FF80000  # a float NaN's upper bits sent as an int: PX4 refuses the command
MSG_ID_MAX = 2**24 - 1  # MAVLink 2 message ids are 24 bits
MSG_AUTOPILOT_VERSION, MSG_HOME_POSITION, MSG_PROTOCOL_VERSION = 148, 242, 300

# MAV_MODE_FLAG
MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_FLAG_AUTO, MODE_FLAG_GUIDED = 1, 4, 8
MODE_FLAG_STABILIZE, MODE_FLAG_MANUAL_INPUT = 16, 64
# PX4 custom modes: main -> Mode (non-AUTO), AUTO sub -> Mode
_MAIN_MODES = {1: Mode.MANUAL, 2: Mode.ALTCTL, 3: Mode.POSCTL, 5: Mode.ACRO, 6: Mode.OFFBOARD,
               7: Mode.STABILIZED}
_AUTO_SUB_MODES = {0: Mode.AUTO_MISSION, 1: Mode.AUTO_READY, 2: Mode.AUTO_TAKEOFF, 3: Mode.AUTO_LOITER,
                   4: Mode.AUTO_MISSION, 5: Mode.AUTO_RTL, 6: Mode.AUTO_LAND}
# modes PX4 has that this autopilot does not fly: UNSUPPORTED rather than DENIED
_PX4_AUTO_SUB_UNSUPPORTED = {7: "Return to groundstation", 8: "Follow me", 9: "Precision land",
                             10: "VTOL takeoff", **{11 + i: f"External {i + 1}" for i in range(8)}}
_PX4_MAIN_UNSUPPORTED = {8: "Rattitude", 9: "Simple", 10: "Termination"}

FRAMES_AMSL = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
FRAMES_RELATIVE = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
FRAMES_TERRAIN = frozenset({mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})

# POSITION_TARGET_TYPEMASK
PT_X, PT_Y, PT_Z = 1, 2, 4
PT_VX, PT_VY, PT_VZ = 8, 16, 32
PT_AX, PT_AY, PT_AZ = 64, 128, 256
PT_FORCE, PT_YAW, PT_YAW_RATE = 512, 1024, 2048
PT_POS, PT_VEL, PT_ACC = PT_X | PT_Y | PT_Z, PT_VX | PT_VY | PT_VZ, PT_AX | PT_AY | PT_AZ
# ATTITUDE_TARGET_TYPEMASK
AT_ROLL_RATE, AT_PITCH_RATE, AT_YAW_RATE = 1, 2, 4
AT_THRUST_BODY, AT_THROTTLE, AT_ATTITUDE = 32, 64, 128

FAILURE_UNIT_MOTOR = 101  # FAILURE_UNIT_SYSTEM_MOTOR: instance 1..n (PX4's motor order), 0 all
FAILURE_UNITS = frozenset({*range(0, 9), *range(100, 106)})  # mavsdk.md 10: sensors 0-8, systems 100-105
FAILURE_TYPES = frozenset(range(0, 8))  # OK .. INTERMITTENT
MOTOR_TEST_PERCENT = mavlink.MOTOR_TEST_THROTTLE_PERCENT
MOTOR_TEST_MAX_S = 3.0  # PX4: timeout 0 or above 3 s becomes 3 s
MOTOR_TEST_STOP_S = 0.001  # PX4 stops a motor tested at 0 %: a 1 ms test at 0 ends on the next tick
DEFAULT_ORBIT_SPEED_M_S = 1.0  # PX4 FlightTaskOrbit's default tangential speed
ACTUATOR_SET_SIZE = 6  # DO_SET_ACTUATOR: p1..p6 of actuator set p7
LOG_EVERY_US = 1_000_000  # a repeated setpoint refusal is logged at most once per second

_SENTINEL_CURRENT = -1  # MISSION_START / DO_SET_MISSION_CURRENT p1: keep the current item


class TelemetryRequests(Protocol):
    """What the command service delegates to the telemetry service."""

    def request_message(self, msg_id: int, peer: Peer, t_us: int, params: tuple[float, ...]) -> int:
        ...

    def set_interval(self, msg_id: int, interval_us: float, peer: Peer, t_us: int) -> int:
        ...


class _Refuse(Exception):
    """A command refused before it reached the autopilot: its MAV_RESULT and why."""

    def __init__(self, result: int, reason: str):
        super().__init__(reason)
        self.result = result
        self.reason = reason


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised.

    `params` are param1..param7 (params[0] is param1). For COMMAND_INT, param5/param6 are x/y
    as plain numbers and param7 is z; `lat_lon` decodes x/y as degE7 for the commands that
    carry a position.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None  # COMMAND_INT only
    x: int | None
    y: int | None
    src_system: int
    src_component: int
    peer: Peer
    t_us: int

    @property
    def is_int(self) -> bool:
        return self.frame is not None

    def p(self, i: int) -> float:
        """param i (1-based)."""
        return self.params[i - 1]

    def lat_lon(self) -> tuple[float, float]:
        """(lat, lon) in degrees, NaN where not given."""
        if not self.is_int:
            return self.p(5), self.p(6)
        if self.x == INT32_MAX and self.y == INT32_MAX:
            return NAN, NAN
        return self.x / 1e7, self.y / 1e7


def _f(v: Any) -> float:
    return float(v)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _finite_or_nan(v: float, what: str) -> float:
    """v itself; NaN allowed ('default'), infinity refused."""
    if math.isinf(v):
        raise _Refuse(DENIED, f"{what} is not finite")
    return v


def _required(v: float, what: str) -> float:
    if not math.isfinite(v):
        raise _Refuse(DENIED, f"{what} missing or not finite")
    return v


def _integer(v: float, what: str, lo: int, hi: int, default: int | None = None) -> int:
    """An integer parameter: NaN gives `default` (refused if None), non-integral or out of
    [lo, hi] is refused."""
    if v != v:
        if default is None:
            raise _Refuse(DENIED, f"{what} missing")
        return default
    if math.isinf(v):
        raise _Refuse(DENIED, f"{what} is not finite")
    n = round(v)
    if abs(v - n) > 1e-3:
        raise _Refuse(DENIED, f"{what} {v:g} is not an integer")
    if not lo <= n <= hi:
        raise _Refuse(DENIED, f"{what} {n} out of range {lo}..{hi}")
    return n


def _result(r: Any) -> tuple[int, str]:
    """An Autopilot Result (or a bare MAV_RESULT) as (MAV_RESULT, reason)."""
    ack = getattr(r, "ack", r)
    reason = getattr(r, "reason", "")
    try:
        value = int(ack)
    except (TypeError, ValueError):
        return FAILED, f"bad result {r!r}"
    if value not in _MAV_RESULTS:
        return FAILED, f"bad result {r!r}"
    return value, reason


class CommandService:
    """COMMAND_LONG / COMMAND_INT, SET_MODE, sticks, offboard setpoints, GCS heartbeat, PING.

    ``telemetry`` (optional) answers REQUEST_MESSAGE, SET_MESSAGE_INTERVAL and the legacy
    requests (REQUEST_AUTOPILOT_CAPABILITIES, REQUEST_PROTOCOL_VERSION, GET_HOME_POSITION);
    without it they are UNSUPPORTED. ``on_reboot`` / ``on_shutdown`` (set by the composition
    root) are called after the ACK of an accepted PREFLIGHT_REBOOT_SHUTDOWN has been queued;
    they should defer the actual restart until the outbox has been flushed.
    """

    #: PX4 runs the arming checks for a MAVLink arm even with the force magic (only the
    #: commander's own shell `arm -f` skips them: run_preflight_checks = from_external || !forced).
    #: Set True to let ARM_DISARM(1, 21196) call Autopilot.arm(force=True).
    force_arm_skips_checks: bool = True  # MAV_CMD_COMPONENT_ARM_DISARM: 21196 overrides preflight checks

    def __init__(self, ctx: NodeContext, telemetry: TelemetryRequests | None = None):
        self.ctx = ctx
        self.telemetry = telemetry
        self.on_reboot: Callable[[], None] | None = None
        self.on_shutdown: Callable[[], None] | None = None
        self.actuator_set: dict[int, float] = {}  # DO_SET_ACTUATOR values by 0-based actuator index
        self._logged: dict[str, int] = {}
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {
            "COMMAND_LONG": self._guard(self._on_command_long),
            "COMMAND_INT": self._guard(self._on_command_int),
            "SET_MODE": self._guard(self._on_set_mode),
            "MANUAL_CONTROL": self._guard(self._on_manual_control),
            "SET_POSITION_TARGET_LOCAL_NED": self._guard(self._on_position_target_local),
            "SET_POSITION_TARGET_GLOBAL_INT": self._guard(self._on_position_target_global),
            "SET_ATTITUDE_TARGET": self._guard(self._on_attitude_target),
            "SET_ACTUATOR_CONTROL_TARGET": self._guard(self._on_actuator_control_target),
            "HEARTBEAT": self._guard(self._on_heartbeat),
            "PING": self._guard(self._on_ping),
        }
        c = mavlink
        self.commands: dict[int, Callable[[Command], tuple[int, str]]] = {
            c.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            c.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            c.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            c.MAV_CMD_NAV_LAND: self._land,
            c.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._rtl,
            c.MAV_CMD_DO_REPOSITION: self._reposition,
            c.MAV_CMD_DO_ORBIT: self._orbit,
            c.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            c.MAV_CMD_DO_SET_HOME: self._set_home,
            c.MAV_CMD_MISSION_START: self._mission_start,
            c.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            c.MAV_CMD_DO_MOTOR_TEST: self._motor_test,
            c.MAV_CMD_DO_SET_ACTUATOR: self._set_actuator,
            c.MAV_CMD_DO_FLIGHTTERMINATION: self._terminate,
            c.MAV_CMD_INJECT_FAILURE: self._inject_failure,
            c.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._reboot_shutdown,
            c.MAV_CMD_RUN_PREARM_CHECKS: self._run_prearm_checks,
            c.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            c.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            c.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._legacy_request(MSG_AUTOPILOT_VERSION),
            c.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._legacy_request(MSG_PROTOCOL_VERSION),
            c.MAV_CMD_GET_HOME_POSITION: self._legacy_request(MSG_HOME_POSITION),
        }
        self._after_ack: Callable[[], None] | None = None

    # ------------------------------------------------------------------ service interface
    def tick(self, t_us: int) -> None:
        """Nothing periodic: every answer goes out from its handler."""

    def on_event(self, kind: str, data: dict, t_us: int) -> None:
        """The autopilot's events are the telemetry service's business."""

    @property
    def ap(self):
        return self.ctx.autopilot

    # ------------------------------------------------------------------ plumbing
    def _guard(self, handler: Callable[[Any, Peer, int], None]) -> Callable[[Any, Peer, int], None]:
        def guarded(msg: Any, peer: Peer, t_us: int) -> None:
            try:
                handler(msg, peer, t_us)
            except Exception:  # a handler never raises (context.py)
                logger.exception("%s from %s dropped", getattr(msg, "get_type", lambda: "?")(), peer)
        guarded.__name__ = handler.__name__
        return guarded

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.ctx.sysid):
            return False
        return target_component is None or target_component in (0, self.ctx.compid)

    def _log_refusal(self, kind: str, reason: str, t_us: int) -> None:
        key = f"{kind}: {reason}"
        last = self._logged.get(key)
        if last is None or t_us - last >= LOG_EVERY_US or t_us < last:
            self._logged[key] = t_us
            logger.warning("%s ignored: %s", kind, reason)

    # ------------------------------------------------------------------ COMMAND_LONG / COMMAND_INT
    def _on_command_long(self, msg: Any, peer: Peer, t_us: int) -> None:
        params = (_f(msg.param1), _f(msg.param2), _f(msg.param3), _f(msg.param4), _f(msg.param5),
                  _f(msg.param6), _f(msg.param7))
        self._command(msg, params, None, None, None, peer, t_us)

    def _on_command_int(self, msg: Any, peer: Peer, t_us: int) -> None:
        x, y = int(msg.x), int(msg.y)
        params = (_f(msg.param1), _f(msg.param2), _f(msg.param3), _f(msg.param4), float(x), float(y),
                  _f(msg.z))
        self._command(msg, params, int(msg.frame), x, y, peer, t_us)

    def _command(self, msg: Any, params: tuple, frame: int | None, x: int | None, y: int | None,
                 peer: Peer, t_us: int) -> None:
        command = int(msg.command)
        src_sys, src_comp = int(msg.get_srcSystem()), int(msg.get_srcComponent())
        ts, tc = int(msg.target_system), int(msg.target_component)
        any_component = command in (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                                    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION)
        if not self._for_us(ts, None if any_component else tc):
            logger.debug("command %d for %d/%d ignored", command, ts, tc)
            return
        if (src_sys, src_comp) == (self.ctx.sysid, self.ctx.compid):
            logger.warning("ignoring command %d with our own system/component id", command)
            return
        cmd = Command(command, params, frame, x, y, src_sys, src_comp, peer, t_us)
        self._after_ack = None
        try:
            if frame is not None and x == NAN_AS_INT and y == NAN_AS_INT:
                raise _Refuse(DENIED, "x/y look like a NaN sent as an integer")
            handler = self.commands.get(command)
            if handler is None:
                result, reason = UNSUPPORTED, "unknown command"
            else:
                result, reason = handler(cmd)
        except _Refuse as r:
            result, reason = r.result, r.reason
        except Exception:
            logger.exception("command %d failed", command)
            result, reason = FAILED, "internal error"
        if result != ACCEPTED:
            self._after_ack = None
        if result != ACCEPTED and reason:
            logger.info("command %d from %d/%d: result %d (%s)", command, src_sys, src_comp, result, reason)
        self._ack(command, result, src_sys, src_comp, peer)
        hook, self._after_ack = self._after_ack, None
        if hook is not None:
            try:
                hook()
            except Exception:
                logger.exception("hook after command %d failed", command)

    def _ack(self, command: int, result: int, sys: int, comp: int, peer: Peer) -> None:
        ack = self.ctx.mav.command_ack_encode(command, result, 0, 0, sys, comp)
        self.ctx.send(ack, to=peer)

    # ---- altitude and position helpers
    def _home_alt_amsl(self) -> float:
        return float(self.ap.home_geodetic[2])

    def _alt_amsl(self, cmd: Command) -> float:
        """param7 / z as AMSL (NaN stays NaN), converted from a COMMAND_INT frame."""
        z = _finite_or_nan(cmd.p(7), "altitude")
        if not cmd.is_int or cmd.frame in FRAMES_AMSL:
            return z
        if cmd.frame in FRAMES_RELATIVE:
            return self._home_alt_amsl() + z
        if cmd.frame in FRAMES_TERRAIN:
            return self.ap.origin.alt_m + z  # flat terrain at the origin's altitude
        raise _Refuse(DENIED, f"frame {cmd.frame} not supported")

    @staticmethod
    def _lat_lon(cmd: Command) -> tuple[float, float]:
        """Both given (and valid) or both NaN; half a position is refused."""
        lat, lon = cmd.lat_lon()
        lat, lon = _finite_or_nan(lat, "latitude"), _finite_or_nan(lon, "longitude")
        if (lat != lat) != (lon != lon):
            raise _Refuse(DENIED, "only one of latitude / longitude given")
        if lat == lat and not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
            raise _Refuse(DENIED, f"invalid coordinates {lat:g}, {lon:g}")
        return lat, lon

    def _estimate(self):
        est = self.ap.est
        if est is None or not est.local_position_valid:
            raise _Refuse(DENIED, "no position estimate")
        return est

    # ---- commands
    def _arm_disarm(self, cmd: Command) -> tuple[int, str]:
        """p1 1 arm / 0 disarm, p2 21196 forced. A forced disarm kills in the air; a forced
        arm skips the preflight checks, as PX4's Commander does (`force_arm_skips_checks`)."""
        action = _integer(cmd.p(1), "arm/disarm action", 0, 1)
        p2 = _finite_or_nan(cmd.p(2), "param2")
        forced = p2 == p2 and round(p2) == FORCE_MAGIC
        if action == 1:
            return _result(self.ap.arm(force=forced and self.force_arm_skips_checks))
        return _result(self.ap.disarm(force=forced))

    def _mode(self, base_mode: int, main: int, sub: int) -> Mode:
        """PX4 commander's DO_SET_MODE decoding (custom main/sub, else the base-mode flags)."""
        if base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == 4:
                if sub in _AUTO_SUB_MODES:
                    return _AUTO_SUB_MODES[sub]
                if sub in _PX4_AUTO_SUB_UNSUPPORTED:
                    raise _Refuse(UNSUPPORTED, f"{_PX4_AUTO_SUB_UNSUPPORTED[sub]} mode not supported")
                raise _Refuse(DENIED, f"unknown auto mode {sub}")
            if main in _MAIN_MODES:  # PX4 ignores the sub mode outside AUTO (Position/Orbit -> Position)
                return _MAIN_MODES[main]
            if main in _PX4_MAIN_UNSUPPORTED:
                raise _Refuse(UNSUPPORTED, f"{_PX4_MAIN_UNSUPPORTED[main]} mode not supported")
            raise _Refuse(DENIED, f"unknown main mode {main}")
        if base_mode & MODE_FLAG_AUTO:
            return Mode.AUTO_MISSION
        if base_mode & MODE_FLAG_MANUAL_INPUT:
            if base_mode & MODE_FLAG_GUIDED:
                return Mode.POSCTL
            if base_mode & MODE_FLAG_STABILIZE:
                return Mode.STABILIZED
            return Mode.MANUAL
        raise _Refuse(DENIED, f"base mode {base_mode} selects no mode")  # choice: PX4 ACKs and does nothing

    def _set_mode(self, base_mode: int, main: int, sub: int) -> tuple[int, str]:
        return _result(self.ap.set_mode(self._mode(base_mode, main, sub)))

    def _do_set_mode(self, cmd: Command) -> tuple[int, str]:
        """p1 base mode (CUSTOM_MODE_ENABLED: p2 main, p3 sub; armed/HIL bits ignored)."""
        base = _integer(cmd.p(1), "base mode", 0, 255)
        main = _integer(cmd.p(2), "custom main mode", 0, 255, default=0)
        sub = _integer(cmd.p(3), "custom sub mode", 0, 255, default=0)
        return self._set_mode(base, main, sub)

    def _takeoff(self, cmd: Command) -> tuple[int, str]:
        """p7 (z) AMSL altitude, NaN: MIS_TAKEOFF_ALT above home. p4 yaw and p5/p6 position are
        not used (the autopilot takes off where it stands, keeping its heading)."""
        return _result(self.ap.takeoff(self._alt_amsl(cmd)))

    def _land(self, cmd: Command) -> tuple[int, str]:
        """Land at the current position (PX4 "Landing at current position"; p5/p6 ignored)."""
        return _result(self.ap.land())

    def _rtl(self, cmd: Command) -> tuple[int, str]:
        return _result(self.ap.rtl())

    def _reposition(self, cmd: Command) -> tuple[int, str]:
        """DO_REPOSITION: fly to p5/p6/p7 in Hold at ground speed p1 (<= 0 or NaN: cruise),
        heading p4 rad (NaN: keep). p2 bit 0 (CHANGE_MODE) switches to Hold; without it the
        command only applies while already in Hold, and other flag bits are UNSUPPORTED (PX4).
        NaN lat/lon keeps the horizontal position, NaN alt the altitude; all of lat, lon, alt
        and yaw NaN is QGC's "Pause": brake and hold where the vehicle stops (PX4)."""
        flags = _integer(cmd.p(2), "reposition flags", 0, 2**32 - 1, default=0)
        if flags & ~mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            raise _Refuse(UNSUPPORTED, f"reposition flags {flags:#x} not supported")
        if not flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE and self.ap.mode is not Mode.AUTO_LOITER:
            raise _Refuse(UNSUPPORTED, "reposition without CHANGE_MODE outside Hold")
        speed = _finite_or_nan(cmd.p(1), "speed")
        yaw = _finite_or_nan(cmd.p(4), "yaw")
        lat, lon = self._lat_lon(cmd)
        alt = self._alt_amsl(cmd)
        if lat != lat and alt != alt and yaw != yaw:
            return _result(self.ap.hold())
        if lat != lat or alt != alt:
            est = self._estimate()
            n, e, d = est.position_ned
            here_lat, here_lon, here_alt = ned_to_geodetic(self.ap.origin, n, e, d)
            if lat != lat:
                lat, lon = here_lat, here_lon
            if alt != alt:
                alt = here_alt
        speed = speed if speed == speed and speed > 0 else NAN
        return _result(self.ap.goto(lat, lon, alt, speed, _wrap_pi(yaw) if yaw == yaw else NAN))

    def _orbit(self, cmd: Command) -> tuple[int, str]:
        """DO_ORBIT: p1 radius (sign: + clockwise, NaN default), p2 tangential speed (NaN 1 m/s),
        p3 yaw behaviour 0-4 (NaN or 5 UNCHANGED: MC_ORBIT_YAW_MOD), p5/p6 centre (NaN: here),
        p7 altitude AMSL (NaN: current). As PX4 (and MAVSDK, which sends frame 3 with an AMSL z)
        the COMMAND_INT frame is not used: z is always AMSL. p4 (orbit count) is ignored."""
        radius = _finite_or_nan(cmd.p(1), "radius")
        speed = _finite_or_nan(cmd.p(2), "velocity")
        clockwise = not (radius == radius and radius < 0)
        speed = speed if speed == speed else DEFAULT_ORBIT_SPEED_M_S
        yaw_mode = _integer(cmd.p(3), "yaw behaviour", 0, mavlink.ORBIT_YAW_BEHAVIOUR_UNCHANGED,
                            default=mavlink.ORBIT_YAW_BEHAVIOUR_UNCHANGED)
        if yaw_mode == mavlink.ORBIT_YAW_BEHAVIOUR_UNCHANGED:
            yaw_mode = int(self._param("MC_ORBIT_YAW_MOD", 0))
        lat, lon = self._lat_lon(cmd)
        alt = _finite_or_nan(cmd.p(7), "altitude")
        return _result(self.ap.orbit(abs(radius) if radius == radius else NAN,
                                     speed if clockwise else -speed, yaw_mode, lat, lon, alt))

    def _change_speed(self, cmd: Command) -> tuple[int, str]:
        """DO_CHANGE_SPEED: p1 speed type (0 air / 1 ground: the horizontal cruise speed; 2 climb
        / 3 descent: UNSUPPORTED), p2 m/s (-1 or NaN: no change, -2: back to MPC_XY_CRUISE).
        p3 (throttle) is not used by a multicopter."""
        kind = _integer(cmd.p(1), "speed type", 0, 3, default=1)
        if kind in (2, 3):
            raise _Refuse(UNSUPPORTED, "climb/descent speed change not supported")
        speed = _finite_or_nan(cmd.p(2), "speed")
        if speed != speed or speed == -1:
            return ACCEPTED, ""
        if speed == -2:
            return _result(self.ap.change_speed(self._param("MPC_XY_CRUISE", NAN)))
        return _result(self.ap.change_speed(speed))

    def _set_home(self, cmd: Command) -> tuple[int, str]:
        """DO_SET_HOME: p1 1 = here, else p5/p6/p7 (all needed; COMMAND_INT frames converted).
        DENIED while COM_HOME_EN is 0 (PX4)."""
        if int(self._param("COM_HOME_EN", 1)) == 0:
            raise _Refuse(DENIED, "home position disabled (COM_HOME_EN)")
        use_current = _finite_or_nan(cmd.p(1), "param1")
        if use_current == use_current and use_current > 0.5:
            return _result(self.ap.set_home(use_current=True))
        lat, lon = self._lat_lon(cmd)
        alt = self._alt_amsl(cmd)
        if not (lat == lat and alt == alt):
            raise _Refuse(DENIED, "home position needs latitude, longitude and altitude")
        return _result(self.ap.set_home(lat, lon, alt))

    def _mission_start(self, cmd: Command) -> tuple[int, str]:
        """MISSION_START: p1 first item (NaN or -1: the current one), then arm if disarmed, as
        PX4's commander does (p2, the last item, is not supported and ignored)."""
        first = _integer(cmd.p(1), "first item", _SENTINEL_CURRENT, 2**16, default=_SENTINEL_CURRENT)
        result, reason = _result(self.ap.start_mission(None if first == _SENTINEL_CURRENT else first))
        if result != ACCEPTED or self.ap.armed:
            return result, reason
        return _result(self.ap.arm())

    def _set_mission_current(self, cmd: Command) -> tuple[int, str]:
        """DO_SET_MISSION_CURRENT: p1 seq (NaN or -1: keep), p2 1 restarts the current item."""
        seq = _integer(cmd.p(1), "mission item", _SENTINEL_CURRENT, 2**16, default=_SENTINEL_CURRENT)
        reset = _integer(cmd.p(2), "reset", 0, 1, default=0)
        if seq == _SENTINEL_CURRENT:
            if not reset or not self.ap.missions.get(0):
                return ACCEPTED, ""
            seq = self.ap.mission_current
        return _result(self.ap.set_current_item(seq))

    def _motor_test(self, cmd: Command) -> tuple[int, str]:
        """DO_MOTOR_TEST: p1 motor (1-based), p2 throttle type (PERCENT only, as PX4), p3 value
        0-100 %, p4 timeout s (NaN/0 or above 3 s: 3 s), p5 motor count (more than 1:
        UNSUPPORTED). 0 % stops the motor (PX4). Needs COM_MOT_TEST_EN and a disarmed vehicle."""
        if self.ap.armed:
            raise _Refuse(DENIED, "motor test while armed")
        if int(self._param("COM_MOT_TEST_EN", 1)) != 1:
            raise _Refuse(DENIED, "motor test disabled (COM_MOT_TEST_EN)")
        motor = _integer(cmd.p(1), "motor", 1, self.ap.num_motors)
        kind = _integer(cmd.p(2), "throttle type", 0, 255, default=MOTOR_TEST_PERCENT)
        if kind != MOTOR_TEST_PERCENT:
            raise _Refuse(UNSUPPORTED, f"throttle type {kind} not supported")
        count = _integer(cmd.p(5), "motor count", 0, 255, default=0)
        if count > 1:
            raise _Refuse(UNSUPPORTED, "testing several motors not supported")
        value = _required(cmd.p(3), "throttle")
        if not 0.0 <= value <= 100.0:
            raise _Refuse(DENIED, f"throttle {value:g} % out of range 0..100")
        timeout = _finite_or_nan(cmd.p(4), "timeout")
        if timeout == timeout and timeout < 0:
            raise _Refuse(DENIED, f"timeout {timeout:g} s negative")
        if timeout != timeout or timeout == 0 or timeout > MOTOR_TEST_MAX_S:
            timeout = MOTOR_TEST_MAX_S
        if value == 0.0:
            return _result(self.ap.motor_test(motor - 1, 0.0, MOTOR_TEST_STOP_S))
        return _result(self.ap.motor_test(motor - 1, value / 100.0, timeout))

    def _set_actuator(self, cmd: Command) -> tuple[int, str]:
        """DO_SET_ACTUATOR: p1..p6 values in [-1, 1] (NaN: unchanged) of actuator set p7.

        Choice, after PX4: these drive only outputs assigned to "Peripheral via Actuator Set"
        (PX4 >= 1.13; AUX passthrough before), never the motors of a multirotor, whose outputs
        are Motor 1..n. So the values are stored in `actuator_set` and ACCEPTED,
        and nothing spins; use DO_MOTOR_TEST to spin a motor."""
        index = _integer(cmd.p(7), "actuator set", 0, 255, default=0)
        values = {}
        for k in range(ACTUATOR_SET_SIZE):
            v = _finite_or_nan(cmd.p(k + 1), f"actuator {k + 1}")
            if v == v:
                if not -1.0 <= v <= 1.0:
                    raise _Refuse(DENIED, f"actuator value {v:g} out of range -1..1")
                values[index * ACTUATOR_SET_SIZE + k] = v
        self.actuator_set.update(values)
        return ACCEPTED, ""

    def _terminate(self, cmd: Command) -> tuple[int, str]:
        """DO_FLIGHTTERMINATION: p1 > 0.5 terminates an armed vehicle; disarmed or p1 <= 0.5
        (there is no undoing it) is DENIED, as PX4 >= 1.14."""
        p1 = _required(cmd.p(1), "param1")
        if p1 <= 0.5:
            raise _Refuse(DENIED, "flight termination cannot be cancelled")
        if not self.ap.armed:
            raise _Refuse(DENIED, "flight termination while disarmed")
        return _result(self.ap.terminate())

    def _inject_failure(self, cmd: Command) -> tuple[int, str]:
        """INJECT_FAILURE: DENIED unless SYS_FAILURE_EN is 1 (PX4's mavlink receiver); p1 unit,
        p2 type (mavsdk.md 10), p3 instance (NaN/0: all; a motor beyond the vehicle's n: DENIED
        with the reason). Applied by ctx.faults: ACCEPTED, or
        UNSUPPORTED with its reason (PX4's failure injector answers unsupported combinations
        so); no injector: UNSUPPORTED."""
        if int(self._param("SYS_FAILURE_EN", 0)) != 1:
            raise _Refuse(DENIED, "failure injection disabled (SYS_FAILURE_EN)")
        unit = _integer(cmd.p(1), "failure unit", 0, 255)
        kind = _integer(cmd.p(2), "failure type", 0, 255)
        instance = _integer(cmd.p(3), "instance", 0, 255, default=0)
        if unit not in FAILURE_UNITS:
            raise _Refuse(DENIED, f"unknown failure unit {unit}")
        if kind not in FAILURE_TYPES:
            raise _Refuse(DENIED, f"unknown failure type {kind}")
        n = self.ap.num_motors
        if unit == FAILURE_UNIT_MOTOR and instance > n:
            raise _Refuse(DENIED, f"no motor {instance}: this vehicle has motors 1..{n}")
        faults = self.ctx.faults
        if faults is None:
            raise _Refuse(UNSUPPORTED, "no failure injector")
        ok, reason = faults(unit, kind, instance)
        if ok:
            logger.warning("failure injected: unit %d type %d instance %d %s", unit, kind, instance, reason)
            return ACCEPTED, reason
        return UNSUPPORTED, reason or "failure not supported"

    def _reboot_shutdown(self, cmd: Command) -> tuple[int, str]:
        """PREFLIGHT_REBOOT_SHUTDOWN p1: 0/NaN nothing, 1 reboot (on_reboot), 2 shutdown
        (on_shutdown), 3 bootloader: UNSUPPORTED. Refused while armed (PX4). p2 (companion)
        is not ours."""
        action = _integer(cmd.p(1), "reboot action", 0, 3, default=0)
        if action == 0:
            return ACCEPTED, ""
        if action == 3:
            raise _Refuse(UNSUPPORTED, "no bootloader in SITL")
        if self.ap.armed:
            raise _Refuse(DENIED, "reboot/shutdown while armed")
        self._after_ack = self.on_reboot if action == 1 else self.on_shutdown
        logger.warning("%s requested", "reboot" if action == 1 else "shutdown")
        return ACCEPTED, ""

    def _run_prearm_checks(self, cmd: Command) -> tuple[int, str]:
        """The checks run continuously; ACCEPTED as PX4 (QGC sends it)."""
        return ACCEPTED, ""

    # ---- delegated to the telemetry service
    def _request_message(self, cmd: Command) -> tuple[int, str]:
        """REQUEST_MESSAGE: p1 message id; all seven params are passed on (params[0] = p1)."""
        msg_id = _integer(cmd.p(1), "message id", 0, MSG_ID_MAX)
        return self._delegate(lambda t: t.request_message(msg_id, cmd.peer, cmd.t_us, cmd.params))

    def _set_message_interval(self, cmd: Command) -> tuple[int, str]:
        """SET_MESSAGE_INTERVAL: p1 message id, p2 interval us (-1 off, 0 or NaN default)."""
        msg_id = _integer(cmd.p(1), "message id", 0, MSG_ID_MAX)
        interval = _finite_or_nan(cmd.p(2), "interval")
        interval = 0.0 if interval != interval else interval
        return self._delegate(lambda t: t.set_interval(msg_id, interval, cmd.peer, cmd.t_us))

    def _legacy_request(self, msg_id: int) -> Callable[[Command], tuple[int, str]]:
        def request(cmd: Command) -> tuple[int, str]:
            params = (float(msg_id),) + cmd.params[1:]
            return self._delegate(lambda t: t.request_message(msg_id, cmd.peer, cmd.t_us, params))
        return request

    def _delegate(self, call: Callable[[TelemetryRequests], Any]) -> tuple[int, str]:
        if self.telemetry is None:
            raise _Refuse(UNSUPPORTED, "no telemetry service")
        return _result(call(self.telemetry))

    def _param(self, name: str, default: float) -> float:
        try:
            return float(self.ap.param(name))
        except KeyError:
            return default

    # ------------------------------------------------------------------ SET_MODE
    def _on_set_mode(self, msg: Any, peer: Peer, t_us: int) -> None:
        """QGC's way to change mode. PX4 turns it into DO_SET_MODE and answers it with a
        COMMAND_ACK(DO_SET_MODE) to the sender (QGC does not wait for it; it reads the
        heartbeat). The armed bit QGC copies into base_mode is ignored."""
        if not self._for_us(int(msg.target_system)):
            return
        custom = int(msg.custom_mode)
        try:
            result, reason = self._set_mode(int(msg.base_mode), (custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        except _Refuse as r:
            result, reason = r.result, r.reason
        except Exception:
            logger.exception("SET_MODE %#x failed", custom)
            result, reason = FAILED, "internal error"
        if result != ACCEPTED:
            logger.info("SET_MODE %#x: result %d (%s)", custom, result, reason)
        self._ack(mavlink.MAV_CMD_DO_SET_MODE, result, int(msg.get_srcSystem()), int(msg.get_srcComponent()),
                  peer)

    # ------------------------------------------------------------------ sticks, setpoints
    def _on_manual_control(self, msg: Any, peer: Peer, t_us: int) -> None:
        """x pitch, y roll, r yaw in [-1000, 1000] -> [-1, 1]; z throttle [0, 1000] -> [0, 1].
        As PX4, an axis out of its range (INT16_MAX marks an unused axis) reads as centred;
        a message with no valid axis is dropped."""
        if not self._for_us(int(msg.target)):
            return
        x, y, z, r = int(msg.x), int(msg.y), int(msg.z), int(msg.r)
        valid = (-1000 <= x <= 1000, -1000 <= y <= 1000, 0 <= z <= 1000, -1000 <= r <= 1000)
        if not any(valid):
            self._log_refusal("MANUAL_CONTROL", "no axis in range", t_us)
            return
        self.ap.manual_control(Sticks(x=x / 1000.0 if valid[0] else 0.0, y=y / 1000.0 if valid[1] else 0.0,
                                      z=z / 1000.0 if valid[2] else 0.5, r=r / 1000.0 if valid[3] else 0.0))

    @staticmethod
    def _masked(mask: int, bits: tuple[int, int, int], values: tuple) -> tuple:
        """The values with NaN where the mask ignores them; ValueError if a used one is not finite."""
        out = tuple(NAN if mask & b else float(v) for b, v in zip(bits, values))
        if not all(math.isfinite(v) for b, v in zip(bits, out) if not mask & b):
            raise ValueError("NaN or infinite value")
        return out

    def _on_position_target_local(self, msg: Any, peer: Peer, t_us: int) -> None:
        """LOCAL_NED (1): each axis as its mask says. BODY_NED (8): the velocity is forward /
        right / down, rotated by the current yaw, the acceleration by the current attitude
        (each only when none of its three axes is ignored), no position (PX4). Every type mask
        MAVSDK sends (mavsdk.md 8) is covered."""
        kind = "SET_POSITION_TARGET_LOCAL_NED"
        if not self._for_us(int(msg.target_system), int(msg.target_component)):
            return
        mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
        try:
            if frame == mavlink.MAV_FRAME_LOCAL_NED:
                pos = self._masked(mask, (PT_X, PT_Y, PT_Z), (msg.x, msg.y, msg.z))
                vel = self._masked(mask, (PT_VX, PT_VY, PT_VZ), (msg.vx, msg.vy, msg.vz))
                acc = self._masked(mask, (PT_AX, PT_AY, PT_AZ), (msg.afx, msg.afy, msg.afz))
            elif frame == mavlink.MAV_FRAME_BODY_NED:
                est = self.ap.est
                if est is None or not est.attitude_valid:
                    return self._log_refusal(kind, "BODY_NED without an attitude estimate", t_us)
                pos = NAN3
                vel = self._masked(PT_VEL if mask & PT_VEL else 0, (PT_VX, PT_VY, PT_VZ), (msg.vx, msg.vy, msg.vz))
                if vel[0] == vel[0]:
                    cy, sy = math.cos(est.yaw_rad), math.sin(est.yaw_rad)
                    vel = (cy * vel[0] - sy * vel[1], sy * vel[0] + cy * vel[1], vel[2])
                acc = self._masked(PT_ACC if mask & PT_ACC else 0, (PT_AX, PT_AY, PT_AZ), (msg.afx, msg.afy, msg.afz))
                if acc[0] == acc[0]:
                    acc = tuple(quat_rotate(est.quaternion, acc))
            else:
                return self._log_refusal(kind, f"frame {frame} not supported", t_us)
            self._trajectory(mask, pos, vel, acc, msg)
        except ValueError as e:
            self._log_refusal(kind, str(e), t_us)

    def _on_position_target_global(self, msg: Any, peer: Peer, t_us: int) -> None:
        """lat/lon degE7 and alt (frames 0/5 AMSL, 3/6 above home, 10/11 above the flat
        terrain) to local NED around the autopilot's origin, when none of x/y/z is ignored
        (PX4); velocities and accelerations are NED."""
        kind = "SET_POSITION_TARGET_GLOBAL_INT"
        if not self._for_us(int(msg.target_system), int(msg.target_component)):
            return
        mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
        try:
            if mask & PT_POS:
                pos = NAN3
            else:
                lat, lon, alt = int(msg.lat_int) / 1e7, int(msg.lon_int) / 1e7, float(msg.alt)
                if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
                    raise ValueError("invalid position")
                if frame in FRAMES_AMSL:
                    amsl = alt
                elif frame in FRAMES_RELATIVE:
                    if not self.ap.home_set:
                        raise ValueError("relative altitude without a home position")
                    amsl = self._home_alt_amsl() + alt
                elif frame in FRAMES_TERRAIN:
                    amsl = self.ap.origin.alt_m + alt
                else:
                    raise ValueError(f"frame {frame} not supported")
                pos = tuple(geodetic_to_ned(self.ap.origin, lat, lon, amsl))
            vel = self._masked(mask, (PT_VX, PT_VY, PT_VZ), (msg.vx, msg.vy, msg.vz))
            acc = self._masked(mask, (PT_AX, PT_AY, PT_AZ), (msg.afx, msg.afy, msg.afz))
            self._trajectory(mask, pos, vel, acc, msg)
        except ValueError as e:
            self._log_refusal(kind, str(e), t_us)

    def _trajectory(self, mask: int, pos: tuple, vel: tuple, acc: tuple, msg: Any) -> None:
        yaw, yaw_rate = self._masked(mask, (PT_YAW, PT_YAW_RATE, 0), (msg.yaw, msg.yaw_rate, 0.0))[:2]
        has_acc = any(v == v for v in acc)
        if has_acc and mask & PT_FORCE:
            raise ValueError("force setpoints not supported")
        if not (has_acc or any(v == v for v in pos) or any(v == v for v in vel)):
            raise ValueError("no position, velocity or acceleration")
        self.ap.offboard_setpoint(TrajectorySetpoint(
            position_ned=pos, velocity_ned=vel, acceleration_ned=acc,
            yaw_rad=_wrap_pi(yaw) if yaw == yaw else NAN, yaw_rate_rad_s=yaw_rate))

    def _on_attitude_target(self, msg: Any, peer: Peer, t_us: int) -> None:
        """Attitude (q w,x,y,z + thrust 0..1, body yaw rate as feed-forward unless ignored) or,
        with the attitude ignored, body rates (roll and pitch needed; an ignored yaw rate is 0)
        + thrust. Choice: a message that ignores the throttle is dropped (PX4 would fly zero
        thrust), as is one asking for 3D body thrust."""
        kind = "SET_ATTITUDE_TARGET"
        if not self._for_us(int(msg.target_system), int(msg.target_component)):
            return
        mask = int(msg.type_mask)
        if mask & AT_THRUST_BODY:
            return self._log_refusal(kind, "body thrust vector not supported", t_us)
        if mask & AT_THROTTLE:
            return self._log_refusal(kind, "no thrust given", t_us)
        thrust = float(msg.thrust)
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            return self._log_refusal(kind, "thrust not in 0..1", t_us)
        rates = tuple(float(v) for v in (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate))
        if not mask & AT_ATTITUDE:
            q = tuple(float(v) for v in msg.q)
            norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else NAN
            if not abs(norm - 1.0) <= 0.1:
                return self._log_refusal(kind, "quaternion not of unit length", t_us)
            ff = 0.0 if mask & AT_YAW_RATE else rates[2]
            if not math.isfinite(ff):
                return self._log_refusal(kind, "NaN or infinite yaw rate", t_us)
            self.ap.offboard_setpoint(AttitudeSetpoint(tuple(v / norm for v in q), thrust, ff))
            return
        if mask & (AT_ROLL_RATE | AT_PITCH_RATE):
            return self._log_refusal(kind, "neither attitude nor roll and pitch rates", t_us)
        rate = (rates[0], rates[1], 0.0 if mask & AT_YAW_RATE else rates[2])
        if not all(math.isfinite(v) for v in rate):
            return self._log_refusal(kind, "NaN or infinite body rate", t_us)
        self.ap.offboard_setpoint(RateSetpoint(rate, thrust))

    def _on_actuator_control_target(self, msg: Any, peer: Peer, t_us: int) -> None:
        """Group 0 controls[0..n-1] -> motor 1..n commands (PX4 motor order, n rotors, at most
        the message's 8). The MAVLink range is -1..1 with motors using 0..1 (negative: reverse,
        not supported: clipped to 0). Other groups are ignored."""
        kind = "SET_ACTUATOR_CONTROL_TARGET"
        if not self._for_us(int(msg.target_system), int(msg.target_component)):
            return
        if int(msg.group_mlx) != 0:
            return self._log_refusal(kind, f"group {int(msg.group_mlx)} not used", t_us)
        n = min(self.ap.num_motors, 8)
        controls = [float(v) for v in list(msg.controls)[:n]]
        if len(controls) < n or not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in controls):
            return self._log_refusal(kind, "controls not in -1..1", t_us)
        self.ap.offboard_setpoint(ActuatorSetpoint(tuple(max(0.0, v) for v in controls)))

    # ------------------------------------------------------------------ link
    def _on_heartbeat(self, msg: Any, peer: Peer, t_us: int) -> None:
        """A ground station's heartbeat (type GCS, any component) keeps the data link alive;
        other vehicles' and components' heartbeats are not ours to count (PX4)."""
        if int(msg.type) == mavlink.MAV_TYPE_GCS:
            self.ap.gcs_heartbeat()

    def _on_ping(self, msg: Any, peer: Peer, t_us: int) -> None:
        """A PING with target 0/0 is a request: echoed with its seq and time_usec to the
        sender. Anything else is an answer to someone's ping: not ours to answer (PX4)."""
        if int(msg.target_system) != 0 or int(msg.target_component) != 0:
            return
        reply = self.ctx.mav.ping_encode(int(msg.time_usec), int(msg.seq), int(msg.get_srcSystem()),
                                         int(msg.get_srcComponent()))
        self.ctx.send(reply, to=peer)

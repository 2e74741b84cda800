"""The command microservice and the setpoint/stick/link-alive messages, as PX4's
mavlink_receiver + commander + navigator answer them (docs/mavsdk.md §4-§6, §8, §10; docs/qgc.md §2, §5, §8, §9).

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
  STATUSTEXT event by the autopilot); refusals decided here are logged, and a target outside
  the limits (docs/limits.md §2) is also announced as a STATUSTEXT, queued as the autopilot's are.

Per command (PX4 behaviour unless a "choice" is noted in the method's docstring); the
navigation commands (takeoff, land, RTL, reposition, orbit, speed, home, mission start /
current) are in nav_commands.py, the checks every handler shares in command_params.py.

Messages (the sticks and setpoints in setpoints.py)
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
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...autopilot.api import AutopilotApi
from ...autopilot.events import Event, StatusText
from ...autopilot.modes import Mode, UnknownMode, UnsupportedMode
from ..context import NodeContext, Peer
from .command_params import (
    ACCEPTED,
    ACTUATOR_SET_SIZE,
    DENIED,
    FAILED,
    FAILURE_TYPES,
    FAILURE_UNIT_MOTOR,
    FAILURE_UNITS,
    FORCE_MAGIC,
    LOG_EVERY_US,
    MODE_FLAG_AUTO,
    MODE_FLAG_CUSTOM_MODE_ENABLED,
    MODE_FLAG_GUIDED,
    MODE_FLAG_MANUAL_INPUT,
    MODE_FLAG_STABILIZE,
    MOTOR_TEST_MAX_S,
    MOTOR_TEST_PERCENT,
    MOTOR_TEST_STOP_S,
    MSG_AUTOPILOT_VERSION,
    MSG_HOME_POSITION,
    MSG_ID_MAX,
    MSG_PROTOCOL_VERSION,
    NAN_AS_INT,
    UNSUPPORTED,
    Command,
    Refuse,
    TelemetryRequests,
    answer,
    finite_or_nan,
    integer,
    param_or,
    required,
    to_float,
)
from .nav_commands import NavCommands
from .setpoints import SetpointInputs

logger = logging.getLogger(__name__)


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
        self.setpoints = inputs = SetpointInputs(ctx, self._for_us, self._log_refusal)
        nav = NavCommands(ctx)
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {
            "COMMAND_LONG": self._guard(self._on_command_long),
            "COMMAND_INT": self._guard(self._on_command_int),
            "SET_MODE": self._guard(self._on_set_mode),
            "MANUAL_CONTROL": self._guard(inputs.on_manual_control),
            "SET_POSITION_TARGET_LOCAL_NED": self._guard(inputs.on_position_target_local),
            "SET_POSITION_TARGET_GLOBAL_INT": self._guard(inputs.on_position_target_global),
            "SET_ATTITUDE_TARGET": self._guard(inputs.on_attitude_target),
            "SET_ACTUATOR_CONTROL_TARGET": self._guard(inputs.on_actuator_control_target),
            "HEARTBEAT": self._guard(self._on_heartbeat),
            "PING": self._guard(self._on_ping),
        }
        c = mavlink
        self.commands: dict[int, Callable[[Command], tuple[int, str]]] = {
            c.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            c.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            c.MAV_CMD_NAV_TAKEOFF: nav.takeoff,
            c.MAV_CMD_NAV_LAND: nav.land,
            c.MAV_CMD_NAV_RETURN_TO_LAUNCH: nav.rtl,
            c.MAV_CMD_DO_REPOSITION: nav.reposition,
            c.MAV_CMD_DO_ORBIT: nav.orbit,
            c.MAV_CMD_DO_CHANGE_SPEED: nav.change_speed,
            c.MAV_CMD_DO_SET_HOME: nav.set_home,
            c.MAV_CMD_MISSION_START: nav.mission_start,
            c.MAV_CMD_DO_SET_MISSION_CURRENT: nav.set_mission_current,
            c.MAV_CMD_DO_MOTOR_TEST: self._motor_test,
            c.MAV_CMD_DO_SET_ACTUATOR: self._set_actuator,
            c.MAV_CMD_DO_FLIGHTTERMINATION: self._terminate,
            c.MAV_CMD_INJECT_FAILURE: self._inject_failure,
            c.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._reboot_shutdown,
            c.MAV_CMD_RUN_PREARM_CHECKS: self._run_prearm_checks,
            c.MAV_CMD_PREFLIGHT_CALIBRATION: self._calibration,
            c.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            c.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            c.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._legacy_request(MSG_AUTOPILOT_VERSION),
            c.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._legacy_request(MSG_PROTOCOL_VERSION),
            c.MAV_CMD_GET_HOME_POSITION: self._legacy_request(MSG_HOME_POSITION),
        }
        self._after_ack: Callable[[], None] | None = None

    # ------------------------------------------------------------------ service interface
    periodic = False  # tick does nothing: the node leaves it out of its tick (context.Service)

    def tick(self, t_us: int) -> None:
        """Nothing periodic: every answer goes out from its handler."""

    def on_event(self, event: Event, t_us: int) -> None:
        """The autopilot's events are the telemetry service's business."""

    @property
    def ap(self) -> AutopilotApi:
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
        params = (
            to_float(msg.param1),
            to_float(msg.param2),
            to_float(msg.param3),
            to_float(msg.param4),
            to_float(msg.param5),
            to_float(msg.param6),
            to_float(msg.param7),
        )
        self._command(msg, params, None, None, None, peer, t_us)

    def _on_command_int(self, msg: Any, peer: Peer, t_us: int) -> None:
        x, y = int(msg.x), int(msg.y)
        params = (
            to_float(msg.param1),
            to_float(msg.param2),
            to_float(msg.param3),
            to_float(msg.param4),
            float(x),
            float(y),
            to_float(msg.z),
        )
        self._command(msg, params, int(msg.frame), x, y, peer, t_us)

    def _command(
        self, msg: Any, params: tuple, frame: int | None, x: int | None, y: int | None, peer: Peer, t_us: int
    ) -> None:
        command = int(msg.command)
        src_sys, src_comp = int(msg.get_srcSystem()), int(msg.get_srcComponent())
        ts, tc = int(msg.target_system), int(msg.target_component)
        any_component = command in (
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION,
        )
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
                raise Refuse(DENIED, "x/y look like a NaN sent as an integer")
            handler = self.commands.get(command)
            if handler is None:
                result, reason = UNSUPPORTED, "unknown command"
            else:
                result, reason = handler(cmd)
        except Refuse as r:
            result, reason = r.result, r.reason
            if r.announce:
                self.ap.events.append(StatusText(mavlink.MAV_SEVERITY_CRITICAL, reason))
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

    # ---- commands
    def _arm_disarm(self, cmd: Command) -> tuple[int, str]:
        """p1 1 arm / 0 disarm, p2 21196 forced. A forced disarm kills in the air; a forced
        arm skips the preflight checks, as PX4's Commander does (`force_arm_skips_checks`)."""
        action = integer(cmd.p(1), "arm/disarm action", 0, 1)
        p2 = finite_or_nan(cmd.p(2), "param2")
        forced = p2 == p2 and round(p2) == FORCE_MAGIC
        if action == 1:
            return answer(self.ap.arm(force=forced and self.force_arm_skips_checks))
        return answer(self.ap.disarm(force=forced))

    def _mode(self, base_mode: int, main: int, sub: int) -> Mode:
        """PX4 commander's DO_SET_MODE decoding (custom main/sub by the mode table, Mode.decode;
        else the base-mode flags)."""
        if base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
            try:
                return Mode.decode(main, sub)
            except UnsupportedMode as e:
                raise Refuse(UNSUPPORTED, str(e)) from None
            except UnknownMode as e:
                raise Refuse(DENIED, str(e)) from None
        if base_mode & MODE_FLAG_AUTO:
            return Mode.AUTO_MISSION
        if base_mode & MODE_FLAG_MANUAL_INPUT:
            if base_mode & MODE_FLAG_GUIDED:
                return Mode.POSCTL
            if base_mode & MODE_FLAG_STABILIZE:
                return Mode.STABILIZED
            return Mode.MANUAL
        raise Refuse(DENIED, f"base mode {base_mode} selects no mode")  # choice: PX4 ACKs and does nothing

    def _set_mode(self, base_mode: int, main: int, sub: int) -> tuple[int, str]:
        return answer(self.ap.set_mode(self._mode(base_mode, main, sub)))

    def _do_set_mode(self, cmd: Command) -> tuple[int, str]:
        """p1 base mode (CUSTOM_MODE_ENABLED: p2 main, p3 sub; armed/HIL bits ignored)."""
        base = integer(cmd.p(1), "base mode", 0, 255)
        main = integer(cmd.p(2), "custom main mode", 0, 255, default=0)
        sub = integer(cmd.p(3), "custom sub mode", 0, 255, default=0)
        return self._set_mode(base, main, sub)

    def _motor_test(self, cmd: Command) -> tuple[int, str]:
        """DO_MOTOR_TEST: p1 motor (1-based), p2 throttle type (PERCENT only, as PX4), p3 value
        0-100 %, p4 timeout s (NaN/0 or above 3 s: 3 s), p5 motor count (more than 1:
        UNSUPPORTED). 0 % stops the motor (PX4). Needs COM_MOT_TEST_EN and a disarmed vehicle."""
        vs = self.ap.vehicle_status()
        if vs.armed:
            raise Refuse(DENIED, "motor test while armed")
        if int(param_or(self.ap, "COM_MOT_TEST_EN", 1)) != 1:
            raise Refuse(DENIED, "motor test disabled (COM_MOT_TEST_EN)")
        motor = integer(cmd.p(1), "motor", 1, vs.num_motors)
        kind = integer(cmd.p(2), "throttle type", 0, 255, default=MOTOR_TEST_PERCENT)
        if kind != MOTOR_TEST_PERCENT:
            raise Refuse(UNSUPPORTED, f"throttle type {kind} not supported")
        count = integer(cmd.p(5), "motor count", 0, 255, default=0)
        if count > 1:
            raise Refuse(UNSUPPORTED, "testing several motors not supported")
        value = required(cmd.p(3), "throttle")
        if not 0.0 <= value <= 100.0:
            raise Refuse(DENIED, f"throttle {value:g} % out of range 0..100")
        timeout = finite_or_nan(cmd.p(4), "timeout")
        if timeout == timeout and timeout < 0:
            raise Refuse(DENIED, f"timeout {timeout:g} s negative")
        if timeout != timeout or timeout == 0 or timeout > MOTOR_TEST_MAX_S:
            timeout = MOTOR_TEST_MAX_S
        if value == 0.0:
            return answer(self.ap.motor_test(motor - 1, 0.0, MOTOR_TEST_STOP_S))
        return answer(self.ap.motor_test(motor - 1, value / 100.0, timeout))

    def _set_actuator(self, cmd: Command) -> tuple[int, str]:
        """DO_SET_ACTUATOR: p1..p6 values in [-1, 1] (NaN: unchanged) of actuator set p7.

        Choice, after PX4: these drive only outputs assigned to "Peripheral via Actuator Set"
        (PX4 >= 1.13; AUX passthrough before), never the motors of a multirotor, whose outputs
        are Motor 1..n. So the values are stored in `actuator_set` and ACCEPTED,
        and nothing spins; use DO_MOTOR_TEST to spin a motor."""
        index = integer(cmd.p(7), "actuator set", 0, 255, default=0)
        values = {}
        for k in range(ACTUATOR_SET_SIZE):
            v = finite_or_nan(cmd.p(k + 1), f"actuator {k + 1}")
            if v == v:
                if not -1.0 <= v <= 1.0:
                    raise Refuse(DENIED, f"actuator value {v:g} out of range -1..1")
                values[index * ACTUATOR_SET_SIZE + k] = v
        self.actuator_set.update(values)
        return ACCEPTED, ""

    def _terminate(self, cmd: Command) -> tuple[int, str]:
        """DO_FLIGHTTERMINATION: p1 > 0.5 terminates an armed vehicle; disarmed or p1 <= 0.5
        (there is no undoing it) is DENIED, as PX4 >= 1.14."""
        p1 = required(cmd.p(1), "param1")
        if p1 <= 0.5:
            raise Refuse(DENIED, "flight termination cannot be cancelled")
        if not self.ap.vehicle_status().armed:
            raise Refuse(DENIED, "flight termination while disarmed")
        return answer(self.ap.terminate())

    def _inject_failure(self, cmd: Command) -> tuple[int, str]:
        """INJECT_FAILURE: DENIED unless SYS_FAILURE_EN is 1 (PX4's mavlink receiver); p1 unit,
        p2 type (docs/mavsdk.md §10), p3 instance (NaN/0: all; a motor beyond the vehicle's n: DENIED
        with the reason). Applied by ctx.faults: ACCEPTED, or
        UNSUPPORTED with its reason (PX4's failure injector answers unsupported combinations
        so); no injector: UNSUPPORTED."""
        if int(param_or(self.ap, "SYS_FAILURE_EN", 0)) != 1:
            raise Refuse(DENIED, "failure injection disabled (SYS_FAILURE_EN)")
        unit = integer(cmd.p(1), "failure unit", 0, 255)
        kind = integer(cmd.p(2), "failure type", 0, 255)
        instance = integer(cmd.p(3), "instance", 0, 255, default=0)
        if unit not in FAILURE_UNITS:
            raise Refuse(DENIED, f"unknown failure unit {unit}")
        if kind not in FAILURE_TYPES:
            raise Refuse(DENIED, f"unknown failure type {kind}")
        n = self.ap.vehicle_status().num_motors
        if unit == FAILURE_UNIT_MOTOR and instance > n:
            raise Refuse(DENIED, f"no motor {instance}: this vehicle has motors 1..{n}")
        faults = self.ctx.faults
        if faults is None:
            raise Refuse(UNSUPPORTED, "no failure injector")
        ok, reason = faults(unit, kind, instance)
        if ok:
            logger.warning("failure injected: unit %d type %d instance %d %s", unit, kind, instance, reason)
            return ACCEPTED, reason
        return UNSUPPORTED, reason or "failure not supported"

    def _reboot_shutdown(self, cmd: Command) -> tuple[int, str]:
        """PREFLIGHT_REBOOT_SHUTDOWN p1: 0/NaN nothing, 1 reboot (on_reboot), 2 shutdown
        (on_shutdown), 3 bootloader: UNSUPPORTED. Refused while armed (PX4). p2 (companion)
        is not ours."""
        action = integer(cmd.p(1), "reboot action", 0, 3, default=0)
        if action == 0:
            return ACCEPTED, ""
        if action == 3:
            raise Refuse(UNSUPPORTED, "no bootloader in SITL")
        if self.ap.vehicle_status().armed:
            raise Refuse(DENIED, "reboot/shutdown while armed")
        self._after_ack = self.on_reboot if action == 1 else self.on_shutdown
        logger.warning("%s requested", "reboot" if action == 1 else "shutdown")
        return ACCEPTED, ""

    def _calibration(self, cmd: Command) -> tuple[int, str]:
        """PREFLIGHT_CALIBRATION, decoded in PX4 commander's order: p1 1 gyro, p2 1 mag, p3 1
        baro, p5 1 accel / 2 level; all zero cancels; RC, trim, quick accel, airspeed, ESC and
        temperature: UNSUPPORTED (docs/calibration.md §1)."""
        p = [integer(cmd.p(i), f"param{i}", -1000, 1000, default=0) for i in range(1, 8)]
        wanted = {(1, 1): "gyro", (2, 1): "mag", (3, 1): "baro", (5, 1): "accel", (5, 2): "level"}
        for i, v in enumerate(p, start=1):
            if v != 0:
                sensor = wanted.get((i, v))
                if sensor is None:
                    raise Refuse(UNSUPPORTED, f"calibration param{i}={v} not supported")
                return answer(self.ap.calibrate(sensor))
        return answer(self.ap.calibrate("cancel"))

    def _run_prearm_checks(self, cmd: Command) -> tuple[int, str]:
        """The checks run continuously; ACCEPTED as PX4 (QGC sends it)."""
        return ACCEPTED, ""

    # ---- delegated to the telemetry service
    def _request_message(self, cmd: Command) -> tuple[int, str]:
        """REQUEST_MESSAGE: p1 message id; all seven params are passed on (params[0] = p1)."""
        msg_id = integer(cmd.p(1), "message id", 0, MSG_ID_MAX)
        return self._delegate(lambda t: t.request_message(msg_id, cmd.peer, cmd.t_us, cmd.params))

    def _set_message_interval(self, cmd: Command) -> tuple[int, str]:
        """SET_MESSAGE_INTERVAL: p1 message id, p2 interval us (-1 off, 0 or NaN default)."""
        msg_id = integer(cmd.p(1), "message id", 0, MSG_ID_MAX)
        interval = finite_or_nan(cmd.p(2), "interval")
        interval = 0.0 if interval != interval else interval
        return self._delegate(lambda t: t.set_interval(msg_id, interval, cmd.peer, cmd.t_us))

    def _legacy_request(self, msg_id: int) -> Callable[[Command], tuple[int, str]]:
        def request(cmd: Command) -> tuple[int, str]:
            params = (float(msg_id),) + cmd.params[1:]
            return self._delegate(lambda t: t.request_message(msg_id, cmd.peer, cmd.t_us, params))

        return request

    def _delegate(self, call: Callable[[TelemetryRequests], Any]) -> tuple[int, str]:
        if self.telemetry is None:
            raise Refuse(UNSUPPORTED, "no telemetry service")
        return answer(call(self.telemetry))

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
        except Refuse as r:
            result, reason = r.result, r.reason
        except Exception:
            logger.exception("SET_MODE %#x failed", custom)
            result, reason = FAILED, "internal error"
        if result != ACCEPTED:
            logger.info("SET_MODE %#x: result %d (%s)", custom, result, reason)
        self._ack(mavlink.MAV_CMD_DO_SET_MODE, result, int(msg.get_srcSystem()), int(msg.get_srcComponent()), peer)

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
        reply = self.ctx.mav.ping_encode(
            int(msg.time_usec), int(msg.seq), int(msg.get_srcSystem()), int(msg.get_srcComponent())
        )
        self.ctx.send(reply, to=peer)

"""The built-in autopilot: PX4's commander, navigator and controllers behind sitl's
Firmware interface, composed as PX4 composes them.

Each control tick: estimate from the sensor readings (estimator.py) -> motor failure check on
ESC telemetry (failure_detector.py; with CA_FAILURE_MODE 1 the allocator drops a failed motor)
-> the commander's failsafes (commander.py) -> the active mode's setpoint (a navigator task,
sticks, or offboard) -> land detector -> controllers (control/) -> one motor command per
rotor. Commands from a ground station or script (api.AutopilotApi: arm, modes, takeoff,
missions, ...) answer with a `Result` (MAV_RESULT semantics and the reason a ground station
shows) and take effect on the next tick. What the ground station should hear about is queued
in `events` (events.py); what it reads are the status records of status.py.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from sitl.airframe import Airframe
from sitl.geodesy import Home, geodetic_to_ned, ned_to_geodetic
from sitl.magnetic import MagneticField
from sitl.sensors import BatteryReading, CrashReading, EscReading

from ..airframe_params import px4_defaults
from ..param_defs import load_definitions
from ..params import ParamStore
from .arming import Health
from .battery_estimator import BatteryEstimator
from .calibration import Calibration
from .commander import Commander
from .control.controller import MulticopterControl
from .crash import crash_report
from .estimator import Estimator, TruthEstimator
from .events import Event, HomeChanged, ItemReached, MissionCurrent, MissionFinished, MotorFailure, StatusText
from .failure_detector import MOTOR_CHECK_PARAMS, MotorCheckConfig, MotorFailureDetector
from .follow_target import FollowInbox, FollowTask, TargetFix
from .geofence import Zone
from .land_detector import IN_AIR, LANDING, ON_GROUND, TAKEOFF, LandDetector
from .manual import ManualModes, Sticks
from .mission import MissionItem, validate_mission
from .mission_store import FENCE, MISSION, RALLY, MissionStore
from .modes import Mode
from .navigator import HoldTask, LandTask, MissionTask, NavContext, OrbitTask, RtlTask, TakeoffTask
from .status import OK, Ack, ActuatorOutputs, BatteryEstimate, CommanderStatus, HomeStatus, Result, VehicleStatus
from .types import NAN, NAN3, EstimatedState, Setpoint, TrajectorySetpoint, Vec3, trajectory_setpoint

__all__ = ["Ack", "Autopilot", "FENCE", "MISSION", "OK", "RALLY", "Result"]
log = logging.getLogger(__name__)
FORCE_MAGIC = 21196  # PX4: arm/disarm with this param2 skips the checks (and kills in the air)
MONITOR_PERIOD_US = 20_000
HOLD_HERE = TrajectorySetpoint()  # disarmed, no task: "stay here", built when asked (Autopilot.setpoint)
R = TypeVar("R")


class Autopilot:
    """A PX4-style multicopter flight stack for one vehicle (implements api.AutopilotApi)."""

    def __init__(
        self,
        airframe: Airframe,
        home: Home | None = None,
        *,
        params: ParamStore | None = None,
        magnetic: MagneticField | None = None,
        estimator: str = "ekf",
        state_dir: Path | str | None = None,
        defaults: dict[str, float | int] | None = None,
    ):
        """params: a store to use as it is; else the PX4 definitions with the airframe's defaults
        (airframe_params.px4_defaults: derived from the file, then its [px4] table) and then
        `defaults` as their defaults (what a saved or set value overrides), kept in
        state_dir/parameters.tsv when there is a state dir."""
        self.airframe = airframe
        self.num_motors = airframe.num_rotors  # motor outputs, PX4's order (CA_ROTORn)
        self._stopped = (NAN,) * self.num_motors  # disarmed: every motor stopped
        self._idle = (0.0,) * self.num_motors  # armed on the ground: every motor at idle
        self.origin = home or Home()
        self.state_dir = Path(state_dir) if state_dir is not None else None
        if self.state_dir is not None:
            self.state_dir.mkdir(parents=True, exist_ok=True)
        if params is None:
            state_file = self.state_dir / "parameters.tsv" if self.state_dir is not None else None
            params = ParamStore(load_definitions({**px4_defaults(airframe), **(defaults or {})}), state_file)
        self.params = params
        # every module reads parameters each tick: a dict kept current by the store's
        # notifications makes that a plain look-up, and a change still applies at once
        self._param_values = dict(params.items())
        params.subscribe(self._param_values.__setitem__)
        self.param: Callable[[str], float] = self._param_values.__getitem__
        if estimator == "truth":
            self.estimator: Estimator | TruthEstimator = TruthEstimator()
        elif estimator == "ekf":
            self.estimator = Estimator(self.origin, magnetic or MagneticField())
        else:
            raise ValueError(f"estimator must be 'ekf' or 'truth', got {estimator!r}")
        self.calibration = Calibration(params, self._emit, magnetic)  # docs/calibration.md
        self.control = MulticopterControl(airframe, params)
        self.motor_check = MotorFailureDetector(self.num_motors, airframe.speed_min_rad_s, airframe.speed_max_rad_s)
        self._esc_checked: object = None  # the EscReading last checked
        self._motor_check_cfg: MotorCheckConfig | None = None  # made again after an FD_* change
        params.subscribe(self._motor_check_changed, MOTOR_CHECK_PARAMS)
        self.land_detector = LandDetector(self.param)
        self.manual = ManualModes(self.param)
        self.events: deque[Event] = deque(maxlen=1000)
        self.last_readings: dict[type, Any] = {}  # latest reading by its class, for telemetry
        self.nav = NavContext(self.param, self.origin, (0.0, 0.0, 0.0), self._emit)
        self.store = MissionStore(self.origin, self.state_dir)
        self.commander = Commander(self.param, self._emit, self.store, self)
        self.mission_current = 0
        self.home_set = False
        self.t_us = 0
        self.commands: tuple[float, ...] = self._stopped
        self._task: Any = None
        self._takeoff_down = NAN
        self._last_tick_us: int | None = None
        self._monitor_us = -MONITOR_PERIOD_US
        self._landed = True
        self._setpoint: Setpoint = TrajectorySetpoint()
        self._hold_here: EstimatedState | None = None  # the estimate a HOLD_HERE setpoint stands for
        self._motor_test: tuple[int, float, int] | None = None  # (motor index, command, until_us)
        self.follow_inbox = FollowInbox()  # the latest FOLLOW_TARGET fix (docs/follow_me.md)
        self._load_missions()

    # ------------------------------------------------------------------ firmware interface
    def tick(self, t_us: int, readings: Sequence[Any], truth: Callable[..., Any] | None = None) -> tuple[float, ...]:
        dt = (t_us - self._last_tick_us) * 1e-6 if self._last_tick_us is not None else 0.004
        self._last_tick_us = self.t_us = t_us
        c = self.commander
        c.t_us = t_us
        readings = self.calibration.tick(t_us, readings, c.est)  # CAL_* applied (docs/calibration.md §4)
        est = self.estimator.update(t_us, readings, truth)
        c.est = est
        if readings:
            last = self.last_readings
            for r in readings:
                kind = type(r)
                last[kind] = r
                if kind is BatteryReading:
                    c.battery.update(r)
                elif kind is CrashReading:  # the world's report (docs/battery.md §3)
                    self.events.extend(crash_report(r))
            esc = last.get(EscReading)
            if esc is not None and esc is not self._esc_checked:
                self._esc_checked = esc
                self._check_motors(esc)
        # commander work (failsafes, land detector) at 50 Hz, as PX4's land detector runs
        monitor = t_us - self._monitor_us >= MONITOR_PERIOD_US
        if monitor:
            self._monitor_us = t_us
            if not self.home_set and est.global_position_valid:
                self._set_home(est.position_ned, announce=False)
            c.failsafes(est, self.nav.home_ned, self.home_set)
        if c.pending_mode is not None:
            self._enter_mode(c.pending_mode, est)
        sp = self._mode_setpoint(dt, est)
        self._setpoint = sp
        armed = c.armed
        if monitor:
            thrust = self.control.thrust_setpoint if armed else 0.0
            descend = sp.velocity_ned[2] if isinstance(sp, TrajectorySetpoint) else 0.0
            self._landed = landed = self.land_detector.update(
                t_us, est, armed, thrust, descend if descend == descend else 0.0
            )
            c.update_landed_state(ON_GROUND if not armed or landed else self._flight_phase())
            armed = c.armed
        self.commands = self._motors(dt, est, sp, self._landed and armed or not armed)
        return self.commands

    # ------------------------------------------------------------------ commands
    def arm(self, force: bool = False) -> Result:
        if self.calibration.busy:
            return self.commander.deny("Arming denied: calibration in progress")
        return self.commander.arm(force)

    def calibrate(self, sensor: str) -> Result:
        """PREFLIGHT_CALIBRATION of one sensor (calibration.KINDS), or "cancel"."""
        cal = self.calibration
        return cal.cancel() if sensor == "cancel" else cal.start(sensor, self.commander.armed)

    def disarm(self, force: bool = False) -> Result:
        return self.commander.disarm(force)

    def set_mode(self, mode: Mode) -> Result:
        return self.commander.set_mode(mode)

    def takeoff(self, alt_amsl_m: float = NAN) -> Result:
        """NAV_TAKEOFF: climb to alt_amsl_m, or MIS_TAKEOFF_ALT above home when NaN."""
        c = self.commander
        if alt_amsl_m == alt_amsl_m and not math.isfinite(alt_amsl_m):
            return c.deny("Takeoff denied: invalid altitude")
        reason = c.mode_failure(Mode.AUTO_TAKEOFF)
        if reason:
            return c.deny(f"Takeoff denied: {reason}")
        home_down = self.nav.home_ned[2]
        self._takeoff_down = (
            (self.origin.alt_m - alt_amsl_m) if alt_amsl_m == alt_amsl_m else home_down - self.param("MIS_TAKEOFF_ALT")
        )
        c.pending_mode = Mode.AUTO_TAKEOFF
        return OK

    def land(self) -> Result:
        return self.set_mode(Mode.AUTO_LAND)

    def rtl(self) -> Result:
        return self.set_mode(Mode.AUTO_RTL)

    def hold(self) -> Result:
        return self.set_mode(Mode.AUTO_LOITER)

    def goto(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float, speed_m_s: float = NAN, yaw_rad: float = NAN
    ) -> Result:
        """DO_REPOSITION: fly to a point in Hold at a ground speed (NaN or <= 0: cruise)."""
        c = self.commander
        if not (abs(lat_deg) <= 90 and abs(lon_deg) <= 180 and math.isfinite(alt_amsl_m)):
            return c.deny("Reposition denied: invalid coordinates")
        if self.est is None or not self.est.local_position_valid:
            return c.deny("Reposition denied: no position estimate")
        if not c.armed or c.landed_state == ON_GROUND:
            return c.deny("Reposition denied: not flying")
        target = self._to_ned(lat_deg, lon_deg, alt_amsl_m)
        speed = speed_m_s if speed_m_s == speed_m_s and speed_m_s > 0 else None
        self._task = HoldTask(self.nav, self.est, target, speed, yaw_rad)
        c.set_mode_now(Mode.AUTO_LOITER)
        return OK

    def orbit(
        self,
        radius_m: float,
        speed_m_s: float = NAN,
        yaw_behaviour: int = 0,
        lat_deg: float = NAN,
        lon_deg: float = NAN,
        alt_amsl_m: float = NAN,
    ) -> Result:
        """DO_ORBIT around a centre (NaN: here) at radius and tangential speed (+ clockwise)."""
        c = self.commander
        if self.est is None or not self.est.local_position_valid or not c.armed or c.landed_state == ON_GROUND:
            return c.deny("Orbit denied: not flying with a position estimate")
        radius = radius_m if radius_m == radius_m else 10.0
        if not 1.0 <= abs(radius) <= 1000.0:
            return c.deny("Orbit denied: radius out of range")
        speed = speed_m_s if speed_m_s == speed_m_s else 1.0
        p = self.est.position_ned
        centre_ne = self._to_ned(lat_deg, lon_deg, self.origin.alt_m)[:2] if lat_deg == lat_deg else p[:2]
        down = self.origin.alt_m - alt_amsl_m if alt_amsl_m == alt_amsl_m else p[2]
        self._task = OrbitTask(self.nav, self.est, (*centre_ne, down), abs(radius), speed, int(yaw_behaviour))
        c.set_mode_now(Mode.ORBIT)
        return OK

    def change_speed(self, speed_m_s: float) -> Result:
        if not (math.isfinite(speed_m_s) and 0 < speed_m_s <= self.param("MPC_XY_VEL_MAX")):
            return self.commander.deny("Change speed denied: speed out of range")
        self.nav.cruise_speed = speed_m_s
        return OK

    def set_home(
        self, lat_deg: float = NAN, lon_deg: float = NAN, alt_amsl_m: float = NAN, use_current: bool = False
    ) -> Result:
        if use_current:
            if self.est is None:
                return self.commander.deny("Set home denied: no position")
            self._set_home(self.est.position_ned)
            return OK
        if not (abs(lat_deg) <= 90 and abs(lon_deg) <= 180 and math.isfinite(alt_amsl_m)):
            return self.commander.deny("Set home denied: invalid coordinates")
        self._set_home(self._to_ned(lat_deg, lon_deg, alt_amsl_m))
        return OK

    def upload(self, items: Sequence[MissionItem], mission_type: int = MISSION) -> Result:
        """Replace the mission, fence or rally points. Items the autopilot cannot fly are
        refused here, at upload, and the old list is kept. A mission replaced in flight
        continues from its current index when that still exists."""
        items = tuple(items)
        problems = validate_mission(items, mission_type)
        if problems:
            first = problems[0]
            seq, code, reason = first.seq, first.result, first.reason
            self._emit(StatusText(4, f"Mission rejected: item {seq}: {reason}"))
            return Result(Ack.DENIED, f"item {seq}: {reason}", code)
        self.store.put(items, mission_type, self.home_geodetic[2])
        if mission_type == RALLY:
            self.nav.rally_ned = self.store.rally_ned
        self.store.save(self.home_geodetic, int(self.param("MAV_TYPE")))
        if mission_type == MISSION:
            c = self.commander
            if c.mode is Mode.AUTO_MISSION:
                self.mission_current = min(self.mission_current, max(len(items) - 1, 0))
                c.pending_mode = Mode.AUTO_MISSION if items else Mode.AUTO_LOITER
            else:
                self.mission_current = 0
            self._emit(MissionCurrent(self.mission_current))
        return OK

    def start_mission(self, first: int | None = None) -> Result:
        if first is not None:
            r = self.set_current_item(first)
            if not r.ok:
                return r
        return self.set_mode(Mode.AUTO_MISSION)

    def set_current_item(self, seq: int) -> Result:
        if not 0 <= seq < len(self.store.lists[MISSION]):
            return self.commander.deny(f"Mission item {seq} does not exist")
        self.mission_current = seq
        self._emit(MissionCurrent(seq))
        if self.commander.mode is Mode.AUTO_MISSION:
            self.commander.pending_mode = Mode.AUTO_MISSION
        return OK

    def manual_control(self, sticks: Sticks) -> None:
        h = self.commander.health
        h.sticks, h.sticks_us = sticks, self.t_us
        if h.sticks_lost:
            h.sticks_lost = False
            self._emit(StatusText(6, "Manual control regained"))

    def offboard_setpoint(self, sp: Setpoint) -> None:
        h = self.commander.health
        h.offboard_sp, h.offboard_us = sp, self.t_us

    def gcs_heartbeat(self) -> None:
        self.commander.gcs_heartbeat()

    def follow_target(self, fix: TargetFix) -> None:
        self.follow_inbox.put(fix, self.t_us)

    def motor_test(self, motor: int, command: float, duration_s: float) -> Result:
        """DO_MOTOR_TEST: spin one motor (0-based, of num_motors) on the ground while disarmed."""
        if self.commander.armed:
            return self.commander.deny("Motor test denied: vehicle armed")
        if not (0 <= motor < self.num_motors and 0.0 <= command <= 1.0 and 0 < duration_s <= 10):
            return self.commander.deny("Motor test denied: invalid motor, value or duration")
        self._motor_test = (motor, command, self.t_us + round(duration_s * 1e6))
        return OK

    def terminate(self) -> Result:
        self.commander.terminate("Flight termination by command")
        return OK

    def _enter_mode(self, mode: Mode, est: EstimatedState) -> None:
        """Start the task of a mode (also when re-entering it)."""
        c = self.commander
        landed = c.landed_state == ON_GROUND
        previous, self._task = self._task, None
        if mode is Mode.AUTO_TAKEOFF:
            if self._takeoff_down == self._takeoff_down:
                down = self._takeoff_down
            elif isinstance(previous, TakeoffTask) and c.mode is Mode.AUTO_TAKEOFF:
                down = previous.target[2]  # re-entered (QGC arms after the takeoff ACK): keep its altitude
            else:
                down = self.nav.home_ned[2] - self.param("MIS_TAKEOFF_ALT")
            self._takeoff_down = NAN
            self._task = TakeoffTask(self.nav, est, down)
        elif mode is Mode.AUTO_LOITER:
            hold = previous.hold_target if previous is not None and previous.done else None
            self._task = HoldTask(self.nav, est, hold) if not landed else None
        elif mode is Mode.AUTO_LAND:
            self._task = LandTask(self.nav, est)
        elif mode is Mode.AUTO_RTL:
            self._task = RtlTask(self.nav, est) if not landed else None
        elif mode is Mode.AUTO_MISSION:
            self._task = MissionTask(self.nav, est, self.store.lists[MISSION], self.mission_current, landed)
        elif mode is Mode.AUTO_FOLLOW_TARGET:
            self._task = FollowTask(self.nav, est, self.follow_inbox, lambda: self.t_us) if not landed else None
        elif mode.is_manual:
            self.manual.reset(est)
        c.set_mode_now(mode)

    def _mode_setpoint(self, dt: float, est: EstimatedState) -> Setpoint:
        c = self.commander
        mode = c.mode
        if mode.is_manual:
            return self.manual.update(mode, dt, est, c.health.sticks or Sticks())
        if mode is Mode.OFFBOARD:
            return c.health.offboard_sp or TrajectorySetpoint(velocity_ned=(0.0, 0.0, 0.0))
        task = self._task
        if task is None:  # landed in Hold or Return: stay put
            if not c.armed:  # nothing flies it (PX4 runs no controller disarmed): made when asked for
                self._hold_here = est
                return HOLD_HERE
            return trajectory_setpoint(est.position_ned, NAN3, NAN3, est.yaw_rad)
        if isinstance(task, MissionTask) and task.seq != self.mission_current:
            self.mission_current = task.seq
        sp: Setpoint = task.update(dt, est)
        if task.done and task.next_mode is not None:
            c.pending_mode = task.next_mode
        return sp

    def _motors(self, dt: float, est: EstimatedState, sp: Setpoint, landed: bool) -> tuple[float, ...]:
        c = self.commander
        if not c.armed:
            mt = self._motor_test
            if mt is not None and self.t_us < mt[2]:
                return tuple(mt[1] if i == mt[0] else NAN for i in range(self.num_motors))
            self._motor_test = None
            return self._stopped
        if landed:  # on the ground: idle through the spool-up, and unless this mode takes off
            mode = c.mode
            spooling = (self.t_us - c.armed_us) * 1e-6 < self.param("COM_SPOOLUP_TIME")
            takes_off = mode is Mode.AUTO_TAKEOFF or mode is Mode.OFFBOARD or mode.is_manual
            if spooling or not (takes_off or isinstance(self._task, MissionTask)):
                if mode is Mode.AUTO_TAKEOFF and isinstance(self._task, TakeoffTask) and spooling:
                    self._task = TakeoffTask(self.nav, est, self._task.target[2])  # start the climb after spool-up
                self.control.reset()
                return self._idle
        commands: tuple[float, ...] = self.control.update(dt, est, sp, landed)
        return commands

    def _flight_phase(self) -> int:
        """The land state of an armed vehicle in the air, from what its navigator task does."""
        task = self._task
        if isinstance(task, TakeoffTask) or (isinstance(task, MissionTask) and isinstance(task.sub, TakeoffTask)):
            return TAKEOFF
        if isinstance(task, LandTask) or (
            isinstance(task, (RtlTask, MissionTask))
            and isinstance(getattr(task, "land", None) or getattr(task, "sub", None), LandTask)
        ):
            return LANDING
        return IN_AIR

    # ------------------------------------------------------------------ state for the ground station
    @property
    def home_geodetic(self) -> tuple[float, float, float]:
        return ned_to_geodetic(self.origin, *self.nav.home_ned)

    @property
    def setpoint(self) -> Setpoint:
        sp, est = self._setpoint, self._hold_here
        if sp is HOLD_HERE and est is not None:  # a disarmed vehicle's "stay here" of its last tick
            sp = self._setpoint = trajectory_setpoint(est.position_ned, NAN3, NAN3, est.yaw_rad)
        return sp

    def vehicle_status(self) -> VehicleStatus:
        c = self.commander
        return VehicleStatus(
            self.t_us,
            c.armed,
            c.mode,
            c.landed_state,
            c.terminated,
            self.home_set,
            self.mission_current,
            self.num_motors,
        )

    def commander_status(self) -> CommanderStatus:
        c = self.commander
        h = c.health
        return CommanderStatus(
            c.prearm_failure(),
            h.gcs_lost,
            h.sticks_lost,
            h.position_lost,
            h.fence_breached,
            h.gcs_seen_us,
            h.sticks_us,
            h.offboard_us,
            h.offboard_sp,
        )

    def home_status(self) -> HomeStatus:
        lat, lon, alt = self.home_geodetic
        n, e, d = self.nav.home_ned
        return HomeStatus(self.home_set, lat, lon, alt, (n, e, d))

    def battery_status(self) -> BatteryEstimate:
        return self.commander.battery.estimate()

    def actuator_outputs(self) -> ActuatorOutputs:
        return ActuatorOutputs(self.commands, self.control.thrust_setpoint if self.commander.armed else 0.0)

    def reading(self, kind: type[R]) -> R | None:
        r: R | None = self.last_readings.get(kind)
        return r

    def mission_items(self, mission_type: int) -> tuple[MissionItem, ...]:
        return self.store.lists.get(mission_type, ())

    # the commander's state, as the autopilot's (tests and scripts read these)
    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def mode(self) -> Mode:
        return self.commander.mode

    @mode.setter
    def mode(self, mode: Mode) -> None:  # tests put the vehicle in a mode without flying it there
        self.commander.mode = mode

    @property
    def terminated(self) -> bool:
        return self.commander.terminated

    @terminated.setter
    def terminated(self, value: bool) -> None:
        self.commander.terminated = value

    @property
    def est(self) -> EstimatedState | None:
        """The estimator's latest output (None before the first tick)."""
        return self.commander.est

    @est.setter
    def est(self, est: EstimatedState | None) -> None:
        self.commander.est = est

    @property
    def landed_state(self) -> int:
        return self.commander.landed_state

    @property
    def health(self) -> Health:
        return self.commander.health

    @property
    def battery(self) -> BatteryEstimator:
        return self.commander.battery

    @property
    def missions(self) -> dict[int, tuple[MissionItem, ...]]:
        return self.store.lists

    @property
    def fence_zones(self) -> tuple[Zone, ...]:
        return self.store.fence_zones

    # ------------------------------------------------------------------ commander hooks
    def on_armed(self) -> None:
        self.control.reset()
        c = self.commander
        if self.est is not None and (not self.home_set or c.landed_state == ON_GROUND):
            self._set_home(self.est.position_ned)

    def on_disarmed(self) -> None:
        self._motor_test = None
        self.motor_check.reset()
        self.control.motor_failures(())  # all motors back in the allocation (PX4: failure cleared)
        self.control.reset()

    def on_touchdown(self) -> None:
        task = self._task
        if isinstance(task, MissionTask) and isinstance(task.sub, (LandTask, RtlTask)) and not task.done:
            self._emit(ItemReached(task.seq))  # a mission that ends on the ground
            self._emit(MissionFinished())
            task.done = True

    # ------------------------------------------------------------------ internals
    def _load_missions(self) -> None:
        plan = self.store.load()
        if plan is None:
            return
        for kind, items in ((FENCE, plan.fence), (RALLY, plan.rally), (MISSION, plan.mission)):
            if items:
                self.upload(items, kind)

    def _emit(self, event: Event) -> None:
        self.events.append(event)
        if isinstance(event, StatusText):
            log.info("%s", event.text)

    def _to_ned(self, lat: float, lon: float, alt_amsl: float) -> tuple[float, float, float]:
        return geodetic_to_ned(self.origin, lat, lon, alt_amsl)

    def _set_home(self, ned: Vec3, announce: bool = True) -> None:
        n, e, d = ned
        self.nav.home_ned = (n, e, d)
        self.home_set = True
        self._emit(HomeChanged())
        if announce:
            self._emit(StatusText(6, "Home position set"))

    def _motor_check_changed(self, name: str, value: object) -> None:
        self._motor_check_cfg = None

    def _check_motors(self, esc: EscReading) -> None:
        """PX4's failure detector on one ESC reading, against the commands the motors had; a
        newly failed motor is announced, and handed to the allocator (CA_FAILURE_MODE decides)."""
        c = self.commander
        airborne = c.armed and c.landed_state != ON_GROUND
        cfg = self._motor_check_cfg
        if cfg is None:
            cfg = self._motor_check_cfg = MotorCheckConfig.from_params(self.param)
        new = self.motor_check.update(esc.t_us, esc.rotor_speeds_rad_s, self.commands, cfg, airborne)
        for i in new:
            self._emit(StatusText(2, f"Motor {i + 1} failure detected"))
            self._emit(MotorFailure(i + 1))
        if new:
            removed = self.control.motor_failures(self.motor_check.failed)
            if removed:
                self._emit(StatusText(4, f"Motor {removed[0] + 1} removed from allocation"))

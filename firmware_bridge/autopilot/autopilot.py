"""The built-in autopilot: PX4's commander, navigator and controllers behind sitl's
Firmware interface.

Each control tick: estimate from the sensor readings -> motor failure check on ESC telemetry
(failure_detector.py; with CA_FAILURE_MODE 1 the allocator drops a failed motor) -> failsafes
-> the active mode's setpoint (navigator task, sticks, or offboard) -> land detector ->
controllers -> one motor command per rotor. Commands from a ground station or script
(arm, modes, takeoff, missions, ...) are methods that answer with a `Result` (MAV_RESULT
semantics and the reason a ground station shows) and take effect on the next tick. Everything the ground station
should hear about (mode and arming changes, mission progress, warnings) is queued in
`events` as (kind, data) for the MAVLink layer.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Callable, Sequence

from sitl.airframe import Airframe
from sitl.geodesy import Home, geodetic_to_ned, ned_to_geodetic
from sitl.magnetic import MagneticField

from ..airframe_params import px4_defaults
from ..params import ParamStore, load_definitions
from .control.controller import MulticopterControl
from .estimator import Estimator, TruthEstimator
from .failure_detector import MotorCheckConfig, MotorFailureDetector
from .failsafe import Action, battery_action, geofence_action, link_loss_action, offboard_loss_action
from .geofence import Zone, breach
from .land_detector import IN_AIR, LANDING, ON_GROUND, TAKEOFF, LandDetector
from .manual import ManualModes, Sticks
from .mission import PlanError, PlanFile, parse_plan, to_plan, validate_mission
from .modes import Mode
from .navigator import (HoldTask, LandTask, MissionTask, NavContext, OrbitTask, RtlTask, TakeoffTask,
                        NAV_TAKEOFF)
from .types import NAN, EstimatedState, Setpoint, TrajectorySetpoint

log = logging.getLogger(__name__)
FORCE_MAGIC = 21196  # PX4: arm/disarm with this param2 skips the checks (and kills in the air)
MISSION, FENCE, RALLY = 0, 1, 2  # MAV_MISSION_TYPE
MONITOR_PERIOD_US = 20_000


class Ack(IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass(frozen=True)
class Result:
    ack: Ack
    reason: str = ""
    mission_result: int = 0  # MAV_MISSION_RESULT for a refused upload

    @property
    def ok(self) -> bool:
        return self.ack is Ack.ACCEPTED


OK = Result(Ack.ACCEPTED)


@dataclass
class BatteryState:
    """What the autopilot knows of its battery (PX4's battery_status)."""

    voltage_v: float = NAN
    current_a: float = NAN
    consumed_mah: float = 0.0
    remaining: float = 1.0  # 0..1
    warning: str = "none"  # none, low, critical, emergency


@dataclass
class Health:
    """Inputs the commander watches, with the time each was last heard (us)."""

    gcs_seen_us: int | None = None
    gcs_lost: bool = False
    sticks: Sticks | None = None
    sticks_us: int | None = None
    sticks_lost: bool = False
    offboard_sp: Setpoint | None = None
    offboard_us: int | None = None
    fence_breached: bool = False
    position_lost: bool = False


class Autopilot:
    """A PX4-style multicopter flight stack for one vehicle."""

    def __init__(self, airframe: Airframe, home: Home | None = None, *, params: ParamStore | None = None,
                 magnetic: MagneticField | None = None, estimator: str = "ekf",
                 state_dir: Path | str | None = None, defaults: dict[str, float | int] | None = None):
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
            self.estimator = TruthEstimator()
        elif estimator == "ekf":
            self.estimator = Estimator(self.origin, magnetic or MagneticField())
        else:
            raise ValueError(f"estimator must be 'ekf' or 'truth', got {estimator!r}")
        self.control = MulticopterControl(airframe, params)
        self.motor_check = MotorFailureDetector(self.num_motors, airframe.speed_min_rad_s, airframe.speed_max_rad_s)
        self._esc_checked: object = None  # the EscReading last checked
        self.land_detector = LandDetector(self.param)
        self.manual = ManualModes(self.param)
        self.events: deque[tuple[str, dict]] = deque(maxlen=1000)
        self.last_readings: dict[str, object] = {}  # latest reading by type name, for telemetry
        self.nav = NavContext(self.param, self.origin, (0.0, 0.0, 0.0), self._emit)
        self.health = Health()
        self.battery = BatteryState()
        self._battery_start: tuple[float, float] | None = None  # (remaining, consumed mAh) at first reading
        self.missions: dict[int, tuple] = {MISSION: (), FENCE: (), RALLY: ()}
        self.fence_zones: tuple[Zone, ...] = ()
        self.mission_current = 0
        self.mode = Mode.AUTO_LOITER
        self.armed = False
        self.terminated = False
        self.landed_state = ON_GROUND
        self.home_set = False
        self.est: EstimatedState | None = None
        self.t_us = 0
        self.commands: tuple[float, ...] = self._stopped
        self._task = None
        self._pending_mode: Mode | None = None
        self._armed_us = 0
        self._landed_us: int | None = None
        self._was_airborne = False
        self._takeoff_down = NAN
        self._last_tick_us: int | None = None
        self._monitor_us = -MONITOR_PERIOD_US
        self._landed = True
        self._setpoint: Setpoint = TrajectorySetpoint()
        self._motor_test: tuple[int, float, int] | None = None  # (motor index, command, until_us)
        self._load_missions()

    # ------------------------------------------------------------------ firmware interface
    def tick(self, t_us: int, readings: Sequence, truth: Callable | None = None):
        dt = (t_us - self._last_tick_us) * 1e-6 if self._last_tick_us is not None else 0.004
        self._last_tick_us = self.t_us = t_us
        est = self.estimator.update(t_us, readings, truth)
        self.est = est
        if readings:
            self._battery(readings)
            esc = self.last_readings.get("EscReading")
            if esc is not None and esc is not self._esc_checked:
                self._esc_checked = esc
                self._check_motors(esc)
        # commander work (failsafes, land detector) at 50 Hz, as PX4's land detector runs
        monitor = t_us - self._monitor_us >= MONITOR_PERIOD_US
        if monitor:
            self._monitor_us = t_us
            if not self.home_set and est.global_position_valid:
                self._set_home(est.position_ned, announce=False)
            self._failsafes(est)
        if self._pending_mode is not None:
            self._enter_mode(self._pending_mode, est)
        sp = self._mode_setpoint(dt, est)
        self._setpoint = sp
        if monitor:
            thrust = self.control.thrust_setpoint if self.armed else 0.0
            descend = sp.velocity_ned[2] if isinstance(sp, TrajectorySetpoint) else 0.0
            self._landed = self.land_detector.update(t_us, est, self.armed, thrust,
                                                     descend if descend == descend else 0.0)
            self._update_landed_state(self._landed, est)
        self.commands = self._motors(dt, est, sp, self._landed and self.armed or not self.armed)
        return self.commands

    # ------------------------------------------------------------------ commands
    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return OK
        if self.terminated:
            return self._deny("Arming denied: flight terminated, reboot required")
        if not force:
            reason = self._prearm_failure()
            if reason:
                return self._deny(f"Arming denied: {reason}")
        self.armed = True
        self._armed_us = self.t_us
        self._was_airborne = False
        self.control.reset()
        if self.est is not None and (not self.home_set or self.landed_state == ON_GROUND):
            self._set_home(self.est.position_ned)
        self._emit("armed", armed=True)
        self._emit("statustext", severity=6, text="Armed by external command")
        if self.mode in (Mode.AUTO_TAKEOFF, Mode.AUTO_MISSION) and self.est is not None:
            self._pending_mode = self.mode  # restart the task now that the motors run
        return OK

    def disarm(self, force: bool = False) -> Result:
        if not self.armed:
            return OK
        if not force and self.landed_state != ON_GROUND:
            return self._deny("Disarming denied: not landed")
        self._disarm("Disarmed by external command" if not force else "Killed by external command")
        return OK

    def set_mode(self, mode: Mode) -> Result:
        if mode is Mode.AUTO_READY:
            return self._deny("Mode Ready cannot be selected")
        reason = self._mode_failure(mode)
        if reason:
            return self._deny(f"Switching to {mode.label} is currently not possible: {reason}")
        self._pending_mode = mode
        return OK

    def takeoff(self, alt_amsl_m: float = NAN) -> Result:
        """NAV_TAKEOFF: climb to alt_amsl_m, or MIS_TAKEOFF_ALT above home when NaN."""
        if alt_amsl_m == alt_amsl_m and not math.isfinite(alt_amsl_m):
            return self._deny("Takeoff denied: invalid altitude")
        reason = self._mode_failure(Mode.AUTO_TAKEOFF)
        if reason:
            return self._deny(f"Takeoff denied: {reason}")
        home_down = self.nav.home_ned[2]
        self._takeoff_down = (self.origin.alt_m - alt_amsl_m) if alt_amsl_m == alt_amsl_m \
            else home_down - self.param("MIS_TAKEOFF_ALT")
        self._pending_mode = Mode.AUTO_TAKEOFF
        return OK

    def land(self) -> Result:
        return self.set_mode(Mode.AUTO_LAND)

    def rtl(self) -> Result:
        return self.set_mode(Mode.AUTO_RTL)

    def hold(self) -> Result:
        return self.set_mode(Mode.AUTO_LOITER)

    def goto(self, lat_deg: float, lon_deg: float, alt_amsl_m: float, speed_m_s: float = NAN,
             yaw_rad: float = NAN) -> Result:
        """DO_REPOSITION: fly to a point in Hold at a ground speed (NaN or <= 0: cruise)."""
        if not (abs(lat_deg) <= 90 and abs(lon_deg) <= 180 and math.isfinite(alt_amsl_m)):
            return self._deny("Reposition denied: invalid coordinates")
        if self.est is None or not self.est.local_position_valid:
            return self._deny("Reposition denied: no position estimate")
        if not self.armed or self.landed_state == ON_GROUND:
            return self._deny("Reposition denied: not flying")
        target = self._to_ned(lat_deg, lon_deg, alt_amsl_m)
        speed = speed_m_s if speed_m_s == speed_m_s and speed_m_s > 0 else None
        self._task = HoldTask(self.nav, self.est, target, speed, yaw_rad)
        self._set_mode_now(Mode.AUTO_LOITER)
        return OK

    def orbit(self, radius_m: float, speed_m_s: float = NAN, yaw_behaviour: int = 0, lat_deg: float = NAN,
              lon_deg: float = NAN, alt_amsl_m: float = NAN) -> Result:
        """DO_ORBIT around a centre (NaN: here) at radius and tangential speed (+ clockwise)."""
        if self.est is None or not self.est.local_position_valid or not self.armed or \
                self.landed_state == ON_GROUND:
            return self._deny("Orbit denied: not flying with a position estimate")
        radius = radius_m if radius_m == radius_m else 10.0
        if not 1.0 <= abs(radius) <= 1000.0:
            return self._deny("Orbit denied: radius out of range")
        speed = speed_m_s if speed_m_s == speed_m_s else 1.0
        p = self.est.position_ned
        centre_ne = self._to_ned(lat_deg, lon_deg, self.origin.alt_m)[:2] if lat_deg == lat_deg else p[:2]
        down = self.origin.alt_m - alt_amsl_m if alt_amsl_m == alt_amsl_m else p[2]
        self._task = OrbitTask(self.nav, self.est, (*centre_ne, down), abs(radius), speed, int(yaw_behaviour))
        self._set_mode_now(Mode.ORBIT)
        return OK

    def change_speed(self, speed_m_s: float) -> Result:
        if not (math.isfinite(speed_m_s) and 0 < speed_m_s <= self.param("MPC_XY_VEL_MAX")):
            return self._deny("Change speed denied: speed out of range")
        self.nav.cruise_speed = speed_m_s
        return OK

    def set_home(self, lat_deg: float = NAN, lon_deg: float = NAN, alt_amsl_m: float = NAN,
                 use_current: bool = False) -> Result:
        if use_current:
            if self.est is None:
                return self._deny("Set home denied: no position")
            self._set_home(self.est.position_ned)
            return OK
        if not (abs(lat_deg) <= 90 and abs(lon_deg) <= 180 and math.isfinite(alt_amsl_m)):
            return self._deny("Set home denied: invalid coordinates")
        self._set_home(self._to_ned(lat_deg, lon_deg, alt_amsl_m))
        return OK

    def upload(self, items: Sequence, mission_type: int = MISSION) -> Result:
        """Replace the mission, fence or rally points. Items the autopilot cannot fly are
        refused here, at upload, and the old list is kept. A mission replaced in flight
        continues from its current index when that still exists."""
        items = tuple(items)
        problems = validate_mission(items, mission_type)
        if problems:
            seq, code, reason = problems[0]
            self._emit("statustext", severity=4, text=f"Mission rejected: item {seq}: {reason}")
            return Result(Ack.DENIED, f"item {seq}: {reason}", code)
        if mission_type == FENCE:
            self.fence_zones = self._fence_from_items(items)
        elif mission_type == RALLY:
            self.nav.rally_ned = tuple(self._to_ned(i.lat_deg, i.lon_deg, self._item_alt_amsl(i)) for i in items)
        self.missions[mission_type] = items
        self._save_missions()
        if mission_type == MISSION:
            if self.mode is Mode.AUTO_MISSION:
                self.mission_current = min(self.mission_current, max(len(items) - 1, 0))
                self._pending_mode = Mode.AUTO_MISSION if items else Mode.AUTO_LOITER
            else:
                self.mission_current = 0
            self._emit("mission_current", seq=self.mission_current)
        return OK

    def start_mission(self, first: int | None = None) -> Result:
        if first is not None:
            r = self.set_current_item(first)
            if not r.ok:
                return r
        return self.set_mode(Mode.AUTO_MISSION)

    def set_current_item(self, seq: int) -> Result:
        if not 0 <= seq < len(self.missions[MISSION]):
            return self._deny(f"Mission item {seq} does not exist")
        self.mission_current = seq
        self._emit("mission_current", seq=seq)
        if self.mode is Mode.AUTO_MISSION:
            self._pending_mode = Mode.AUTO_MISSION
        return OK

    def manual_control(self, sticks: Sticks) -> None:
        self.health.sticks, self.health.sticks_us = sticks, self.t_us
        if self.health.sticks_lost:
            self.health.sticks_lost = False
            self._emit("statustext", severity=6, text="Manual control regained")

    def offboard_setpoint(self, sp: Setpoint) -> None:
        self.health.offboard_sp, self.health.offboard_us = sp, self.t_us

    def gcs_heartbeat(self) -> None:
        self.health.gcs_seen_us = self.t_us
        if self.health.gcs_lost:
            self.health.gcs_lost = False
            self._emit("statustext", severity=6, text="Data link regained")

    def motor_test(self, motor: int, command: float, duration_s: float) -> Result:
        """DO_MOTOR_TEST: spin one motor (0-based, of num_motors) on the ground while disarmed."""
        if self.armed:
            return self._deny("Motor test denied: vehicle armed")
        if not (0 <= motor < self.num_motors and 0.0 <= command <= 1.0 and 0 < duration_s <= 10):
            return self._deny("Motor test denied: invalid motor, value or duration")
        self._motor_test = (motor, command, self.t_us + round(duration_s * 1e6))
        return OK

    def terminate(self) -> Result:
        self._terminate("Flight termination by command")
        return OK

    # ------------------------------------------------------------------ state for the ground station
    @property
    def home_geodetic(self) -> tuple[float, float, float]:
        return ned_to_geodetic(self.origin, *self.nav.home_ned)

    @property
    def setpoint(self) -> Setpoint:
        return self._setpoint

    # ------------------------------------------------------------------ internals
    def _missions_file(self) -> Path | None:
        return self.state_dir / "missions.plan" if self.state_dir is not None else None

    def _save_missions(self) -> None:
        """The last uploaded mission, fence and rally points, as a QGroundControl plan."""
        path = self._missions_file()
        if path is None:
            return
        plan = PlanFile(self.missions[MISSION], self.missions[FENCE], self.missions[RALLY], self.home_geodetic)
        tmp = path.with_suffix(".tmp")
        try:
            to_plan(plan, tmp, vehicle_type=int(self.param("MAV_TYPE")))
            tmp.replace(path)
        except OSError as e:
            log.warning("could not save missions to %s: %s", path, e)

    def _load_missions(self) -> None:
        path = self._missions_file()
        if path is None or not path.exists():
            return
        try:
            plan = parse_plan(path)
        except (PlanError, ValueError) as e:
            log.warning("ignoring saved missions: %s", e)
            return
        for kind, items in ((FENCE, plan.fence), (RALLY, plan.rally), (MISSION, plan.mission)):
            if items:
                self.upload(items, kind)

    def _emit(self, kind: str, **data) -> None:
        self.events.append((kind, data))
        if kind == "statustext":
            log.info("%s", data.get("text"))

    def _deny(self, text: str) -> Result:
        self._emit("statustext", severity=4, text=text)
        return Result(Ack.DENIED, text)

    def _to_ned(self, lat: float, lon: float, alt_amsl: float):
        return geodetic_to_ned(self.origin, lat, lon, alt_amsl)

    def _item_alt_amsl(self, item) -> float:
        return item.z if item.frame in (0, 5) else self.home_geodetic[2] + item.z

    def _fence_from_items(self, items) -> tuple[Zone, ...]:
        zones, poly, want = [], [], 0
        for it in items:
            ne = self._to_ned(it.lat_deg, it.lon_deg, self.origin.alt_m)[:2]
            if it.command in (5001, 5002):
                want = int(it.param1)
                poly.append(ne)
                if len(poly) == want:
                    zones.append(Zone(it.command == 5001, tuple(poly)))
                    poly = []
            elif it.command in (5003, 5004):
                zones.append(Zone(it.command == 5003, centre=ne, radius_m=it.param1))
        return tuple(zones)

    def _set_home(self, ned, announce: bool = True) -> None:
        self.nav.home_ned = tuple(ned)
        self.home_set = True
        self._emit("home_changed")
        if announce:
            self._emit("statustext", severity=6, text="Home position set")

    def _check_motors(self, esc) -> None:
        """PX4's failure detector on one ESC reading, against the commands the motors had; a
        newly failed motor is announced, and handed to the allocator (CA_FAILURE_MODE decides)."""
        airborne = self.armed and self.landed_state != ON_GROUND
        new = self.motor_check.update(esc.t_us, esc.rotor_speeds_rad_s, self.commands,
                                      MotorCheckConfig.from_params(self.param), airborne)
        for i in new:
            self._emit("statustext", severity=2, text=f"Motor {i + 1} failure detected")
            self._emit("motor_failure", motor=i + 1)
        if new:
            removed = self.control.motor_failures(self.motor_check.failed)
            if removed:
                self._emit("statustext", severity=4, text=f"Motor {removed[0] + 1} removed from allocation")

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._motor_test = None
        self.motor_check.reset()
        self.control.motor_failures(())  # all motors back in the allocation (PX4: failure cleared)
        self.control.reset()
        self._emit("armed", armed=False)
        self._emit("statustext", severity=6, text=text)

    def _terminate(self, text: str) -> None:
        self.terminated = True
        self._emit("statustext", severity=0, text=text)
        if self.armed:
            self._disarm("Disarmed: flight terminated")

    def _prearm_failure(self) -> str | None:
        est = self.est
        if est is None or not est.attitude_valid:
            return "attitude estimate not ready"
        if self.mode.needs_position and not (est.local_position_valid and est.global_position_valid):
            return f"{self.mode.label} mode requires a GPS fix"
        if self.battery.remaining < self.param("BAT_LOW_THR"):
            return f"low battery ({self.battery.remaining:.0%})"
        if self.mode.is_manual:
            s = self.health.sticks
            if s is None or self._stale(self.health.sticks_us, self.param("COM_RC_LOSS_T")):
                return "manual control lost"
            if self.mode in (Mode.MANUAL, Mode.STABILIZED, Mode.ACRO) and s.z > 0.1:
                return "throttle not zero"
            if self.mode in (Mode.ALTCTL, Mode.POSCTL) and s.z > 0.6:
                return "throttle above center"
            if max(abs(s.x), abs(s.y), abs(s.r)) > 0.1:
                return "sticks not centered"
        if self.mode is Mode.OFFBOARD and self._stale(self.health.offboard_us, self.param("COM_OF_LOSS_T")):
            return "no offboard setpoints"
        return None

    def _mode_failure(self, mode: Mode) -> str | None:
        est = self.est
        if mode.needs_position and (est is None or not est.local_position_valid):
            return "no valid position estimate"
        if mode.needs_altitude and (est is None or not est.altitude_valid):
            return "no valid altitude estimate"
        if mode is Mode.AUTO_MISSION and not self.missions[MISSION]:
            return "no mission available"
        if mode is Mode.OFFBOARD and self._stale(self.health.offboard_us, self.param("COM_OF_LOSS_T")):
            return "no offboard signal"
        if mode.is_manual and self._stale(self.health.sticks_us, self.param("COM_RC_LOSS_T")):
            return "no manual control"
        return None

    def _stale(self, seen_us: int | None, timeout_s: float) -> bool:
        return seen_us is None or (self.t_us - seen_us) * 1e-6 > timeout_s

    def _set_mode_now(self, mode: Mode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self._emit("mode", mode=mode)
        self._pending_mode = None

    def _enter_mode(self, mode: Mode, est: EstimatedState) -> None:
        """Start the task of a mode (also when re-entering it)."""
        landed = self.landed_state == ON_GROUND
        previous, self._task = self._task, None
        if mode is Mode.AUTO_TAKEOFF:
            if self._takeoff_down == self._takeoff_down:
                down = self._takeoff_down
            elif isinstance(previous, TakeoffTask) and self.mode is Mode.AUTO_TAKEOFF:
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
            self._task = MissionTask(self.nav, est, self.missions[MISSION], self.mission_current, landed)
        elif mode.is_manual:
            self.manual.reset(est)
        self._set_mode_now(mode)

    def _mode_setpoint(self, dt: float, est: EstimatedState) -> Setpoint:
        mode = self.mode
        if mode.is_manual:
            return self.manual.update(mode, dt, est, self.health.sticks or Sticks())
        if mode is Mode.OFFBOARD:
            return self.health.offboard_sp or TrajectorySetpoint(velocity_ned=(0.0, 0.0, 0.0))
        task = self._task
        if task is None:  # landed in Hold or Return: stay put
            return TrajectorySetpoint(position_ned=est.position_ned, yaw_rad=est.yaw_rad)
        if isinstance(task, MissionTask):
            if task.seq != self.mission_current:
                self.mission_current = task.seq
        sp = task.update(dt, est)
        if task.done and task.next_mode is not None:
            self._pending_mode = task.next_mode
        return sp

    def _motors(self, dt: float, est: EstimatedState, sp: Setpoint, landed: bool):
        if not self.armed:
            mt = self._motor_test
            if mt is not None and self.t_us < mt[2]:
                return tuple(mt[1] if i == mt[0] else NAN for i in range(self.num_motors))
            self._motor_test = None
            return self._stopped
        mode = self.mode
        spooling = (self.t_us - self._armed_us) * 1e-6 < self.param("COM_SPOOLUP_TIME")
        taking_off = mode is Mode.AUTO_TAKEOFF or (isinstance(self._task, MissionTask) and landed) \
            or mode is Mode.OFFBOARD or mode.is_manual
        if landed and (spooling or not taking_off):
            if mode is Mode.AUTO_TAKEOFF and isinstance(self._task, TakeoffTask) and spooling:
                self._task = TakeoffTask(self.nav, est, self._task.target[2])  # start the climb after spool-up
            self.control.reset()
            return self._idle
        return self.control.update(dt, est, sp, landed)

    def _update_landed_state(self, landed: bool, est: EstimatedState) -> None:
        task = self._task
        if not self.armed or landed:
            new = ON_GROUND
        elif isinstance(task, TakeoffTask) or (isinstance(task, MissionTask) and isinstance(task.sub, TakeoffTask)):
            new = TAKEOFF
        elif isinstance(task, LandTask) or (isinstance(task, (RtlTask, MissionTask)) and
                                            isinstance(getattr(task, "land", None) or getattr(task, "sub", None),
                                                       LandTask)):
            new = LANDING
        else:
            new = IN_AIR
        if new != ON_GROUND:
            self._was_airborne = True
        if new != self.landed_state:
            self.landed_state = new
            self._emit("landed_state", state=new)
            if new == ON_GROUND:
                self._landed_us = self.t_us
                task = self._task
                if isinstance(task, MissionTask) and isinstance(task.sub, (LandTask, RtlTask)) and not task.done:
                    self._emit("item_reached", seq=task.seq)  # a mission that ends on the ground
                    self._emit("mission_finished")
                    task.done = True
        if not self.armed:
            return
        # auto-disarm: after landing, and after arming without taking off
        if self.landed_state == ON_GROUND:
            if self._was_airborne:
                t = self.param("COM_DISARM_LAND")
                if t > 0 and self._landed_us is not None and (self.t_us - self._landed_us) * 1e-6 >= t:
                    self._disarm("Disarmed by auto disarm on land")
            else:
                t = self.param("COM_DISARM_PRFLT")
                if t > 0 and (self.t_us - self._armed_us) * 1e-6 >= t and self.mode is not Mode.AUTO_TAKEOFF:
                    self._disarm("Disarmed by auto preflight disarming")

    def _apply(self, action: Action, why: str) -> None:
        if action is Action.NONE:
            return
        self._emit("failsafe", action=action.value, reason=why)
        if action is Action.WARN:
            self._emit("statustext", severity=4, text=f"Failsafe warning: {why}")
            return
        self._emit("statustext", severity=2, text=f"Failsafe: {why}, {action.value}")
        if action is Action.TERMINATE:
            self._terminate(f"Flight termination: {why}")
        elif action is Action.DISARM:
            if self.armed:
                self._disarm(f"Disarmed: {why}")
        else:
            mode = action.mode
            if mode is not None and mode.is_manual and self._stale(self.health.sticks_us, self.param("COM_RC_LOSS_T")):
                mode = Mode.AUTO_LOITER  # no sticks to fly it with: hold instead
            # Hold is re-entered even from Hold: a reposition in progress must stop
            if mode is not None and (mode is not self.mode or mode is Mode.AUTO_LOITER):
                if mode.needs_position and (self.est is None or not self.est.local_position_valid):
                    mode = Mode.AUTO_LAND
                self._pending_mode = mode

    def _failsafes(self, est: EstimatedState) -> None:
        h, p = self.health, self.param
        flying = self.armed and self.landed_state != ON_GROUND
        # data link (GCS heartbeats)
        if h.gcs_seen_us is not None and not h.gcs_lost and self._stale(h.gcs_seen_us, p("COM_DL_LOSS_T")):
            h.gcs_lost = True
            self._emit("statustext", severity=2, text="Connection to ground station lost")
            if flying:
                self._apply(link_loss_action(p("NAV_DLL_ACT")), "data link lost")
        # manual control, in the manual modes
        if h.sticks_us is not None and not h.sticks_lost and self._stale(h.sticks_us, p("COM_RC_LOSS_T")):
            h.sticks_lost = True
            self._emit("statustext", severity=2, text="Manual control lost")
            if flying and self.mode.is_manual:
                self._apply(link_loss_action(p("NAV_RCL_ACT")), "manual control lost")
        # offboard setpoints
        if self.mode is Mode.OFFBOARD and self._stale(h.offboard_us, p("COM_OF_LOSS_T")) and self._pending_mode is None:
            self._apply(offboard_loss_action(p("COM_OBL_RC_ACT")), "offboard setpoints lost")
            if self._pending_mode is None:
                self._pending_mode = Mode.AUTO_LOITER if est.local_position_valid else Mode.AUTO_LAND
        # position loss: position modes fall back (POSCTL -> ALTCTL with sticks, else land)
        if not est.local_position_valid:
            if not h.position_lost and self.home_set:  # before the first fix (boot) nothing was lost
                h.position_lost = True
                self._emit("statustext", severity=2, text="Position estimate lost")
            if self.mode.needs_position or self.mode is Mode.OFFBOARD or self.mode is Mode.ORBIT:
                if self.mode is Mode.POSCTL and not self._stale(h.sticks_us, p("COM_RC_LOSS_T")):
                    self._pending_mode = Mode.ALTCTL
                elif self.mode is not Mode.AUTO_LAND and flying:
                    self._apply(Action.LAND, "no position estimate")
        elif h.position_lost:
            h.position_lost = False
            self._emit("statustext", severity=6, text="Position estimate regained")
        # battery
        level = self._battery_level()
        if level != self.battery.warning:
            worse = ["none", "low", "critical", "emergency"].index(level) > \
                ["none", "low", "critical", "emergency"].index(self.battery.warning)
            self.battery.warning = level
            if worse:
                self._emit("statustext", severity=3, text=f"Battery {level}: {self.battery.remaining:.0%} remaining")
                if flying:
                    action = battery_action(p("COM_LOW_BAT_ACT"), level)
                    if action is not Action.WARN:
                        self._apply(action, f"battery {level}")
        # geofence
        if flying and est.local_position_valid:
            why = breach(est.position_ned, self.nav.home_ned, p("GF_MAX_HOR_DIST"), p("GF_MAX_VER_DIST"),
                         self.fence_zones)
            if why and not h.fence_breached:
                h.fence_breached = True
                self._apply(geofence_action(p("GF_ACTION")), f"geofence breached ({why})")
            elif not why:
                h.fence_breached = False

    def _battery_level(self) -> str:
        r, p = self.battery.remaining, self.param
        if r <= p("BAT_EMERGEN_THR"):
            return "emergency"
        if r <= p("BAT_CRIT_THR"):
            return "critical"
        if r <= p("BAT_LOW_THR"):
            return "low"
        return "none"

    def _battery(self, readings: Sequence) -> None:
        last = self.last_readings
        for r in readings:
            name = type(r).__name__
            last[name] = r
            if name == "BatteryReading":
                b = self.battery
                b.voltage_v, b.current_a = r.voltage_v, r.current_a
                b.consumed_mah = r.consumed_mah
                b.remaining = self._remaining(r)

    def _remaining(self, r) -> float:
        """PX4's estimate: the cell voltage (load-compensated with BAT1_R_INTERNAL) gives the
        charge at the first reading; after that, charge drawn over BAT1_CAPACITY when set."""
        cells = int(self.param("BAT1_N_CELLS")) or 4
        v_cell = (r.voltage_v + r.current_a * max(self.param("BAT1_R_INTERNAL"), 0.0)) / cells
        empty, full = self.param("BAT1_V_EMPTY"), self.param("BAT1_V_CHARGED")
        by_voltage = max(0.0, min(1.0, (v_cell - empty) / (full - empty)))
        cap = self.param("BAT1_CAPACITY")
        if cap <= 0:
            return by_voltage
        if self._battery_start is None:
            self._battery_start = (by_voltage, r.consumed_mah)
        start, consumed0 = self._battery_start
        return max(0.0, min(1.0, start - (r.consumed_mah - consumed0) / cap))

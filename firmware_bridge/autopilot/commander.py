"""PX4's commander: arming state, mode selection, failsafes, battery and land state.

It decides; the autopilot carries out. Arming and disarming call the autopilot's hooks
(reset the controllers, set home, stop a motor test), a mode it selects is `pending_mode`
until the autopilot starts that mode's navigator task on the next tick, and a touch-down
is handed to the autopilot (a mission that ends on the ground) before the auto-disarm.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from .arming import Health, mode_failure, prearm_failure, stale
from .battery_estimator import LEVELS, BatteryEstimator
from .events import ArmedChanged, Event, Failsafe, LandedStateChanged, ModeChanged, StatusText
from .failsafe import Action, battery_action, geofence_action, link_loss_action, offboard_loss_action
from .geofence import breach
from .land_detector import ON_GROUND
from .mission_store import MISSION, MissionStore
from .modes import Mode
from .status import OK, Ack, Result
from .types import EstimatedState, Vec3


class CommanderHooks(Protocol):
    """What the commander has the rest of the autopilot do."""

    def on_armed(self) -> None:
        """Just armed: reset the controllers, take home here."""

    def on_disarmed(self) -> None:
        """Just disarmed: stop a motor test, clear motor failures, reset the controllers."""

    def on_touchdown(self) -> None:
        """The land state just became ON_GROUND."""


class Commander:
    def __init__(
        self, param: Callable[[str], float], emit: Callable[[Event], None], store: MissionStore, hooks: CommanderHooks
    ):
        self.param = param
        self.emit = emit
        self.store = store
        self.hooks = hooks
        self.health = Health()
        self.battery = BatteryEstimator(param)
        self.mode = Mode.AUTO_LOITER
        self.pending_mode: Mode | None = None
        self.armed = False
        self.terminated = False
        self.landed_state = ON_GROUND
        self.t_us = 0
        self.est: EstimatedState | None = None
        self.armed_us = 0
        self._landed_us: int | None = None
        self._was_airborne = False

    # ------------------------------------------------------------------ arming
    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return OK
        if self.terminated:
            return self.deny("Arming denied: flight terminated, reboot required")
        if not force:
            reason = self.prearm_failure()
            if reason:
                return self.deny(f"Arming denied: {reason}")
        self.armed = True
        self.armed_us = self.t_us
        self._was_airborne = False
        self.hooks.on_armed()
        self.emit(ArmedChanged(True))
        self.emit(StatusText(6, "Armed by external command"))
        if self.mode in (Mode.AUTO_TAKEOFF, Mode.AUTO_MISSION) and self.est is not None:
            self.pending_mode = self.mode  # restart the task now that the motors run
        return OK

    def disarm(self, force: bool = False) -> Result:
        if not self.armed:
            return OK
        if not force and self.landed_state != ON_GROUND:
            return self.deny("Disarming denied: not landed")
        self._disarm("Disarmed by external command" if not force else "Killed by external command")
        return OK

    def terminate(self, text: str) -> None:
        self.terminated = True
        self.emit(StatusText(0, text))
        if self.armed:
            self._disarm("Disarmed: flight terminated")

    def prearm_failure(self) -> str | None:
        return prearm_failure(self.est, self.mode, self.battery.remaining, self.health, self.param, self.t_us)

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.hooks.on_disarmed()
        self.emit(ArmedChanged(False))
        self.emit(StatusText(6, text))

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: Mode) -> Result:
        if mode is Mode.AUTO_READY:
            return self.deny("Mode Ready cannot be selected")
        reason = self.mode_failure(mode)
        if reason:
            return self.deny(f"Switching to {mode.label} is currently not possible: {reason}")
        self.pending_mode = mode
        return OK

    def mode_failure(self, mode: Mode) -> str | None:
        return mode_failure(mode, self.est, bool(self.store.lists[MISSION]), self.health, self.param, self.t_us)

    def set_mode_now(self, mode: Mode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.emit(ModeChanged(mode))
        self.pending_mode = None

    def deny(self, text: str) -> Result:
        self.emit(StatusText(4, text))
        return Result(Ack.DENIED, text)

    def stale(self, seen_us: int | None, timeout_s: float) -> bool:
        return stale(seen_us, timeout_s, self.t_us)

    # ------------------------------------------------------------------ land state
    def update_landed_state(self, new: int) -> None:
        """The land state the land detector and the navigator task give; auto-disarm."""
        if new != ON_GROUND:
            self._was_airborne = True
        if new != self.landed_state:
            self.landed_state = new
            self.emit(LandedStateChanged(new))
            if new == ON_GROUND:
                self._landed_us = self.t_us
                self.hooks.on_touchdown()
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
                if t > 0 and (self.t_us - self.armed_us) * 1e-6 >= t and self.mode is not Mode.AUTO_TAKEOFF:
                    self._disarm("Disarmed by auto preflight disarming")

    # ------------------------------------------------------------------ failsafes
    def apply(self, action: Action, why: str) -> None:
        if action is Action.NONE:
            return
        self.emit(Failsafe(action.value, why))
        if action is Action.WARN:
            self.emit(StatusText(4, f"Failsafe warning: {why}"))
            return
        self.emit(StatusText(2, f"Failsafe: {why}, {action.value}"))
        if action is Action.TERMINATE:
            self.terminate(f"Flight termination: {why}")
        elif action is Action.DISARM:
            if self.armed:
                self._disarm(f"Disarmed: {why}")
        else:
            mode = action.mode
            if mode is not None and mode.is_manual and self.stale(self.health.sticks_us, self.param("COM_RC_LOSS_T")):
                mode = Mode.AUTO_LOITER  # no sticks to fly it with: hold instead
            # Hold is re-entered even from Hold: a reposition in progress must stop
            if mode is not None and (mode is not self.mode or mode is Mode.AUTO_LOITER):
                if mode.needs_position and (self.est is None or not self.est.local_position_valid):
                    mode = Mode.AUTO_LAND
                self.pending_mode = mode

    def failsafes(self, est: EstimatedState, home_ned: Vec3, home_set: bool) -> None:
        h, p = self.health, self.param
        flying = self.armed and self.landed_state != ON_GROUND
        # data link (GCS heartbeats)
        if h.gcs_seen_us is not None and not h.gcs_lost and self.stale(h.gcs_seen_us, p("COM_DL_LOSS_T")):
            h.gcs_lost = True
            self.emit(StatusText(2, "Connection to ground station lost"))
            if flying:
                self.apply(link_loss_action(p("NAV_DLL_ACT")), "data link lost")
        # manual control, in the manual modes
        if h.sticks_us is not None and not h.sticks_lost and self.stale(h.sticks_us, p("COM_RC_LOSS_T")):
            h.sticks_lost = True
            self.emit(StatusText(2, "Manual control lost"))
            if flying and self.mode.is_manual:
                self.apply(link_loss_action(p("NAV_RCL_ACT")), "manual control lost")
        # offboard setpoints
        if self.mode is Mode.OFFBOARD and self.stale(h.offboard_us, p("COM_OF_LOSS_T")) and self.pending_mode is None:
            self.apply(offboard_loss_action(p("COM_OBL_RC_ACT")), "offboard setpoints lost")
            if self.pending_mode is None:
                self.pending_mode = Mode.AUTO_LOITER if est.local_position_valid else Mode.AUTO_LAND
        # position loss: position modes fall back (POSCTL -> ALTCTL with sticks, else land)
        if not est.local_position_valid:
            if not h.position_lost and home_set:  # before the first fix (boot) nothing was lost
                h.position_lost = True
                self.emit(StatusText(2, "Position estimate lost"))
            if self.mode.needs_position or self.mode is Mode.OFFBOARD or self.mode is Mode.ORBIT:
                if self.mode is Mode.POSCTL and not self.stale(h.sticks_us, p("COM_RC_LOSS_T")):
                    self.pending_mode = Mode.ALTCTL
                elif self.mode is not Mode.AUTO_LAND and flying:
                    self.apply(Action.LAND, "no position estimate")
        elif h.position_lost:
            h.position_lost = False
            self.emit(StatusText(6, "Position estimate regained"))
        # battery
        b = self.battery
        level = b.level()
        if level != b.warning:
            worse = LEVELS.index(level) > LEVELS.index(b.warning)
            b.warning = level
            if worse:
                self.emit(StatusText(3, f"Battery {level}: {b.remaining:.0%} remaining"))
                if flying:
                    action = battery_action(p("COM_LOW_BAT_ACT"), level)
                    if action is not Action.WARN:
                        self.apply(action, f"battery {level}")
        # geofence
        if flying and est.local_position_valid:
            why = breach(est.position_ned, home_ned, p("GF_MAX_HOR_DIST"), p("GF_MAX_VER_DIST"), self.store.fence_zones)
            if why and not h.fence_breached:
                h.fence_breached = True
                self.apply(geofence_action(p("GF_ACTION")), f"geofence breached ({why})")
            elif not why:
                h.fence_breached = False

    # ------------------------------------------------------------------ inputs
    def gcs_heartbeat(self) -> None:
        self.health.gcs_seen_us = self.t_us
        if self.health.gcs_lost:
            self.health.gcs_lost = False
            self.emit(StatusText(6, "Data link regained"))

"""PX4 commander's checks: may the vehicle arm (preflight checks), may it enter a mode."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .manual import Sticks
from .modes import Mode
from .types import EstimatedState, Setpoint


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


def stale(seen_us: int | None, timeout_s: float, t_us: int) -> bool:
    """Never heard, or last heard more than timeout_s before t_us."""
    return seen_us is None or (t_us - seen_us) * 1e-6 > timeout_s


def prearm_failure(
    est: EstimatedState | None,
    mode: Mode,
    battery_remaining: float,
    h: Health,
    param: Callable[[str], float],
    t_us: int,
) -> str | None:
    """Why arming in `mode` is refused now (PX4's preflight checks), or None."""
    if est is None or not est.attitude_valid:
        return "attitude estimate not ready"
    if mode.needs_position and not (est.local_position_valid and est.global_position_valid):
        return f"{mode.label} mode requires a GPS fix"
    if battery_remaining < param("BAT_LOW_THR"):
        return f"low battery ({battery_remaining:.0%})"
    if mode.is_manual:
        s = h.sticks
        if s is None or stale(h.sticks_us, param("COM_RC_LOSS_T"), t_us):
            return "manual control lost"
        if mode in (Mode.MANUAL, Mode.STABILIZED, Mode.ACRO) and s.z > 0.1:
            return "throttle not zero"
        if mode in (Mode.ALTCTL, Mode.POSCTL) and s.z > 0.6:
            return "throttle above center"
        if max(abs(s.x), abs(s.y), abs(s.r)) > 0.1:
            return "sticks not centered"
    if mode is Mode.OFFBOARD and stale(h.offboard_us, param("COM_OF_LOSS_T"), t_us):
        return "no offboard setpoints"
    return None


def mode_failure(
    mode: Mode, est: EstimatedState | None, has_mission: bool, h: Health, param: Callable[[str], float], t_us: int
) -> str | None:
    """Why `mode` cannot be entered now, or None."""
    if mode.needs_position and (est is None or not est.local_position_valid):
        return "no valid position estimate"
    if mode.needs_altitude and (est is None or not est.altitude_valid):
        return "no valid altitude estimate"
    if mode is Mode.AUTO_MISSION and not has_mission:
        return "no mission available"
    if mode is Mode.OFFBOARD and stale(h.offboard_us, param("COM_OF_LOSS_T"), t_us):
        return "no offboard signal"
    if mode.is_manual and stale(h.sticks_us, param("COM_RC_LOSS_T"), t_us):
        return "no manual control"
    return None

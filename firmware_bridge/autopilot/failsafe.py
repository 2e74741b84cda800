"""Failsafe actions: PX4's parameter values mapped to what the autopilot does.

Each trigger has its own parameter and numbering in PX4; this module is the one place
that translates them into an `Action`, so the autopilot applies every failsafe alike.
"""

from __future__ import annotations

from enum import Enum

from .modes import Mode


class Action(Enum):
    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TERMINATE = "terminate"
    DISARM = "disarm"
    POSCTL = "posctl"
    ALTCTL = "altctl"
    MANUAL = "manual"

    @property
    def mode(self) -> Mode | None:
        return {
            Action.HOLD: Mode.AUTO_LOITER,
            Action.RTL: Mode.AUTO_RTL,
            Action.LAND: Mode.AUTO_LAND,
            Action.POSCTL: Mode.POSCTL,
            Action.ALTCTL: Mode.ALTCTL,
            Action.MANUAL: Mode.STABILIZED,
        }.get(self)


def link_loss_action(value: float) -> Action:
    """NAV_DLL_ACT and NAV_RCL_ACT: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm."""
    return {0: Action.NONE, 1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.DISARM}.get(
        int(value), Action.RTL
    )


def offboard_loss_action(value: float) -> Action:
    """COM_OBL_RC_ACT: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold, 6 terminate, 7 disarm."""
    return {
        0: Action.POSCTL,
        1: Action.ALTCTL,
        2: Action.MANUAL,
        3: Action.RTL,
        4: Action.LAND,
        5: Action.HOLD,
        6: Action.TERMINATE,
        7: Action.DISARM,
    }.get(int(value), Action.HOLD)


def geofence_action(value: float) -> Action:
    """GF_ACTION: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land."""
    return {0: Action.NONE, 1: Action.WARN, 2: Action.HOLD, 3: Action.RTL, 4: Action.TERMINATE, 5: Action.LAND}.get(
        int(value), Action.WARN
    )


def battery_action(value: float, level: str) -> Action:
    """COM_LOW_BAT_ACT at a battery level ('low', 'critical', 'emergency').

    0 warning only, 2 land at critical, 3 return at critical and land at emergency
    (1 is PX4's old 'return' value: treated as 3).
    """
    v = int(value)
    if level == "low" or v == 0:
        return Action.WARN
    if level == "critical":
        return Action.LAND if v == 2 else Action.RTL
    return Action.LAND

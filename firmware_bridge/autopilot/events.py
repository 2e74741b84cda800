"""What the autopilot tells its ground station: one small record per kind of event.

The autopilot queues these in `Autopilot.events` as they happen (in the order they happen);
the MAVLink services turn them into messages (STATUSTEXT, HEARTBEAT, EXTENDED_SYS_STATE,
MISSION_CURRENT, MISSION_ITEM_REACHED, HOME_POSITION), each dispatching on the event's class
(one it has no handler for, it ignores).
`kind` names the event in logs and in tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .modes import Mode


@dataclass(frozen=True, slots=True)
class StatusText:
    """A line for the operator; severity is MAV_SEVERITY (0 emergency .. 7 debug)."""

    kind: ClassVar[str] = "statustext"
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class ArmedChanged:
    kind: ClassVar[str] = "armed"
    armed: bool


@dataclass(frozen=True, slots=True)
class ModeChanged:
    kind: ClassVar[str] = "mode"
    mode: Mode


@dataclass(frozen=True, slots=True)
class LandedStateChanged:
    """state: MAV_LANDED_STATE (1 on ground, 2 in air, 3 taking off, 4 landing)."""

    kind: ClassVar[str] = "landed_state"
    state: int


@dataclass(frozen=True, slots=True)
class HomeChanged:
    kind: ClassVar[str] = "home_changed"


@dataclass(frozen=True, slots=True)
class Failsafe:
    """A failsafe decision: action is failsafe.Action's value (none, warn, hold, return, land, ...)."""

    kind: ClassVar[str] = "failsafe"
    action: str
    reason: str


@dataclass(frozen=True, slots=True)
class MissionCurrent:
    """The mission item now current (0-based seq)."""

    kind: ClassVar[str] = "mission_current"
    seq: int


@dataclass(frozen=True, slots=True)
class ItemReached:
    kind: ClassVar[str] = "item_reached"
    seq: int


@dataclass(frozen=True, slots=True)
class MissionFinished:
    kind: ClassVar[str] = "mission_finished"


@dataclass(frozen=True, slots=True)
class MotorFailure:
    """A motor the failure detector found failed (1-based, PX4's motor order)."""

    kind: ClassVar[str] = "motor_failure"
    motor: int


@dataclass(frozen=True, slots=True)
class Crashed:
    """The world reported a crash (sitl.sensors.CrashReading): vertical impact speed (m/s) and
    tilt from level (rad) at the touchdown (docs/battery.md §3)."""

    kind: ClassVar[str] = "crash"
    impact_speed_m_s: float
    tilt_rad: float


Event = (
    StatusText
    | ArmedChanged
    | ModeChanged
    | LandedStateChanged
    | HomeChanged
    | Failsafe
    | MissionCurrent
    | ItemReached
    | MissionFinished
    | MotorFailure
    | Crashed
)

"""PX4 flight modes and their custom_mode encoding (main << 16 | sub << 24): the product's one
mode table. The MAVLink side decodes SET_MODE / DO_SET_MODE with `Mode.decode`, scenarios
name modes with `Mode.from_name` (their short names, `Mode.short_name`), and a client test
knows every mode PX4 has from PX4_CUSTOM_MODES."""

from __future__ import annotations

from enum import Enum


class Mode(Enum):
    """(main, sub, what it needs). Values as PX4's px4_custom_mode.h."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    ORBIT = (3, 1)  # PX4 reports orbit as a Position sub-mode
    AUTO_READY = (4, 1)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    AUTO_FOLLOW_TARGET = (4, 8)  # Follow Me (follow_target.py, docs/follow_me.md)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        return (self.main << 16) | (self.sub << 24)

    @property
    def is_manual(self) -> bool:
        """Flown with sticks (MANUAL_CONTROL); the rest are autonomous."""
        return self._manual  # type: ignore[attr-defined, no-any-return]  # set below: asked twice a tick

    @property
    def needs_position(self) -> bool:
        """Needs a valid horizontal position estimate."""
        return self in POSITION_MODES

    @property
    def needs_altitude(self) -> bool:
        return self in POSITION_MODES or self is Mode.ALTCTL

    @classmethod
    def from_main_sub(cls, main: int, sub: int = 0) -> Mode | None:
        for m in cls:
            if m.main == main and m.sub == sub:
                return m
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Mode | None:
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @property
    def label(self) -> str:
        """The name PX4 and QGroundControl show."""
        return LABELS[self]

    @property
    def short_name(self) -> str:
        """The name a scenario file uses (MAVSDK's FlightMode names, RTL for Return)."""
        return SHORT_NAMES[self]

    @classmethod
    def from_name(cls, name: str) -> Mode | None:
        """A mode by its short name (HOLD), enum name (AUTO_LOITER) or label (Hold)."""
        return BY_NAME.get(name)

    @classmethod
    def from_short_name(cls, name: str) -> Mode | None:
        """A mode by its short name only (HOLD, RTL): what a scenario file may say."""
        return BY_SHORT_NAME.get(name)

    @classmethod
    def decode(cls, main: int, sub: int) -> Mode:
        """PX4 commander's reading of a custom mode (SET_MODE, DO_SET_MODE): AUTO sub 0 is
        Mission, outside AUTO the sub mode is ignored (Position/Orbit -> Position). A mode PX4
        has that this autopilot does not fly raises UnsupportedMode, any other UnknownMode."""
        if main == AUTO_MAIN:
            mode = _AUTO_BY_SUB.get(sub)
            if mode is not None:
                return mode
            if sub in PX4_UNSUPPORTED_AUTO_SUB:
                raise UnsupportedMode(f"{PX4_UNSUPPORTED_AUTO_SUB[sub]} mode not supported")
            raise UnknownMode(f"unknown auto mode {sub}")
        mode = _BY_MAIN.get(main)
        if mode is not None:
            return mode
        if main in PX4_UNSUPPORTED_MAIN:
            raise UnsupportedMode(f"{PX4_UNSUPPORTED_MAIN[main]} mode not supported")
        raise UnknownMode(f"unknown main mode {main}")


class UnknownMode(ValueError):
    """A custom mode PX4 does not have (DO_SET_MODE: DENIED)."""


class UnsupportedMode(ValueError):
    """A PX4 mode this autopilot does not fly (DO_SET_MODE: UNSUPPORTED)."""


MANUAL_MODES = frozenset({Mode.MANUAL, Mode.STABILIZED, Mode.ACRO, Mode.ALTCTL, Mode.POSCTL})
for _mode in Mode:
    object.__setattr__(_mode, "_manual", _mode in MANUAL_MODES)  # is_manual without an enum hash
POSITION_MODES = frozenset(
    {
        Mode.POSCTL,
        Mode.ORBIT,
        Mode.AUTO_TAKEOFF,
        Mode.AUTO_LOITER,
        Mode.AUTO_MISSION,
        Mode.AUTO_RTL,
        Mode.AUTO_LAND,
        Mode.AUTO_READY,
        Mode.AUTO_FOLLOW_TARGET,
    }
)
LABELS = {
    Mode.MANUAL: "Manual",
    Mode.ALTCTL: "Altitude",
    Mode.POSCTL: "Position",
    Mode.ORBIT: "Orbit",
    Mode.AUTO_READY: "Ready",
    Mode.AUTO_TAKEOFF: "Takeoff",
    Mode.AUTO_LOITER: "Hold",
    Mode.AUTO_MISSION: "Mission",
    Mode.AUTO_RTL: "Return",
    Mode.AUTO_LAND: "Land",
    Mode.AUTO_FOLLOW_TARGET: "Follow Me",
    Mode.ACRO: "Acro",
    Mode.OFFBOARD: "Offboard",
    Mode.STABILIZED: "Stabilized",
}
# scenario-file names, in Mode order (scenarios/README.md lists them in this order)
SHORT_NAMES = {
    Mode.MANUAL: "MANUAL",
    Mode.ALTCTL: "ALTCTL",
    Mode.POSCTL: "POSCTL",
    Mode.ORBIT: "ORBIT",
    Mode.AUTO_READY: "READY",
    Mode.AUTO_TAKEOFF: "TAKEOFF",
    Mode.AUTO_LOITER: "HOLD",
    Mode.AUTO_MISSION: "MISSION",
    Mode.AUTO_RTL: "RTL",
    Mode.AUTO_LAND: "LAND",
    Mode.AUTO_FOLLOW_TARGET: "FOLLOW_ME",
    Mode.ACRO: "ACRO",
    Mode.OFFBOARD: "OFFBOARD",
    Mode.STABILIZED: "STABILIZED",
}
# PX4's vehicle_status.nav_state of each mode (msg/VehicleStatus.msg NAVIGATION_STATE_*): what the
# ULog's vehicle_status and the shell's `listener vehicle_status` show (Ready is PX4's Hold, 4)
NAV_STATE = {
    Mode.MANUAL: 0,
    Mode.ALTCTL: 1,
    Mode.POSCTL: 2,
    Mode.AUTO_MISSION: 3,
    Mode.AUTO_LOITER: 4,
    Mode.AUTO_RTL: 5,
    Mode.ACRO: 10,
    Mode.OFFBOARD: 14,
    Mode.STABILIZED: 15,
    Mode.AUTO_TAKEOFF: 17,
    Mode.AUTO_LAND: 18,
    Mode.AUTO_FOLLOW_TARGET: 19,
    Mode.ORBIT: 21,
    Mode.AUTO_READY: 4,
}
BY_NAME: dict[str, Mode] = {
    **{m.label: m for m in Mode},
    **{m.name: m for m in Mode},
    **{n: m for m, n in SHORT_NAMES.items()},
}
BY_SHORT_NAME: dict[str, Mode] = {n: m for m, n in SHORT_NAMES.items()}

AUTO_MAIN = 4
_AUTO_BY_SUB = {0: Mode.AUTO_MISSION, **{m.sub: m for m in Mode if m.main == AUTO_MAIN}}
_BY_MAIN = {m.main: m for m in Mode if m.main != AUTO_MAIN and m.sub == 0}
# modes PX4 has that this autopilot does not fly (px4_custom_mode.h): UNSUPPORTED rather than DENIED
PX4_UNSUPPORTED_AUTO_SUB = {
    7: "Return to groundstation",
    9: "Precision land",
    10: "VTOL takeoff",
    **{11 + i: f"External {i + 1}" for i in range(8)},
}
PX4_UNSUPPORTED_MAIN = {8: "Rattitude", 9: "Simple", 10: "Termination"}
# every custom_mode a PX4 vehicle may report in its heartbeat (QGroundControl's PX4 mode list)
PX4_CUSTOM_MODES = frozenset({m.custom_mode for m in Mode} | {(AUTO_MAIN << 16) | (sub << 24) for sub in (7, 9)})

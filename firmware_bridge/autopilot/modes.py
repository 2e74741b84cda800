"""PX4 flight modes and their custom_mode encoding (main << 16 | sub << 24)."""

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
        return self in MANUAL_MODES

    @property
    def needs_position(self) -> bool:
        """Needs a valid horizontal position estimate."""
        return self in POSITION_MODES

    @property
    def needs_altitude(self) -> bool:
        return self in POSITION_MODES or self is Mode.ALTCTL

    @classmethod
    def from_main_sub(cls, main: int, sub: int = 0) -> "Mode | None":
        for m in cls:
            if m.main == main and m.sub == sub:
                return m
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> "Mode | None":
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @property
    def label(self) -> str:
        """The name PX4 and QGroundControl show."""
        return LABELS[self]

    @property
    def short_name(self) -> str:
        """The upper-case name scenario files and test logs use (PX4's nav-state style: HOLD, RTL)."""
        return SHORT_NAMES[self]

    @classmethod
    def from_short_name(cls, name: str) -> Mode | None:
        return BY_SHORT_NAME.get(name)


MANUAL_MODES = frozenset({Mode.MANUAL, Mode.STABILIZED, Mode.ACRO, Mode.ALTCTL, Mode.POSCTL})
POSITION_MODES = frozenset({Mode.POSCTL, Mode.ORBIT, Mode.AUTO_TAKEOFF, Mode.AUTO_LOITER, Mode.AUTO_MISSION,
                            Mode.AUTO_RTL, Mode.AUTO_LAND, Mode.AUTO_READY})
LABELS = {
    Mode.MANUAL: "Manual", Mode.ALTCTL: "Altitude", Mode.POSCTL: "Position", Mode.ORBIT: "Orbit",Mode.AUTO_READY: "Ready",
    Mode.AUTO_TAKEOFF: "Takeoff", Mode.AUTO_LOITER: "Hold", Mode.AUTO_MISSION: "Mission",
    Mode.AUTO_RTL: "Return", Mode.AUTO_LAND: "Land", Mode.ACRO: "Acro", Mode.OFFBOARD: "Offboard",
    Mode.STABILIZED: "Stabilized",
}
# scenario-file names, in Mode order (scenarios/README.md lists them in this order)
SHORT_NAMES = {
    Mode.MANUAL: "MANUAL", Mode.ALTCTL: "ALTCTL", Mode.POSCTL: "POSCTL", Mode.ORBIT: "ORBIT",
    Mode.AUTO_READY: "READY", Mode.AUTO_TAKEOFF: "TAKEOFF", Mode.AUTO_LOITER: "HOLD", Mode.AUTO_MISSION: "MISSION",
    Mode.AUTO_RTL: "RTL", Mode.AUTO_LAND: "LAND", Mode.ACRO: "ACRO", Mode.OFFBOARD: "OFFBOARD",
    Mode.STABILIZED: "STABILIZED",
}
BY_SHORT_NAME = {name: mode for mode, name in SHORT_NAMES.items()}

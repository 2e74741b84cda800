"""What the autopilot publishes for its MAVLink side (PX4's vehicle_status, home_position,
battery_status, failsafe_flags, actuator_outputs topics), as small frozen records.

Each is built when read (`Autopilot.vehicle_status()` and friends), so the control tick pays
nothing for them; the ground-station streams read them at their own rates. Frames and units
as everywhere: NED metres from the origin, SI units, geodetic degrees and metres AMSL.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from .modes import Mode
from .types import Setpoint, Vec3

ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4  # MAV_LANDED_STATE


class Ack(IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass(frozen=True)
class Result:
    """A command's answer: ack its MAV_RESULT, reason what a ground station shows,
    mission_result the MAV_MISSION_RESULT of a refused upload."""

    ack: Ack
    reason: str = ""
    mission_result: int = 0

    @property
    def ok(self) -> bool:
        return self.ack is Ack.ACCEPTED


OK = Result(Ack.ACCEPTED)


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """Arming, mode and land state at t_us (simulated us)."""

    t_us: int
    armed: bool
    mode: Mode
    landed_state: int  # MAV_LANDED_STATE
    terminated: bool  # flight termination: stays until a reboot
    home_set: bool
    mission_current: int  # 0-based seq of the current mission item
    num_motors: int


@dataclass(frozen=True, slots=True)
class CommanderStatus:
    """The commander's checks: why arming would be refused now (None: it would not), the
    failsafe flags, and the inputs it watches with the time each was last heard (us, None: never)."""

    prearm_failure: str | None
    gcs_lost: bool
    sticks_lost: bool
    position_lost: bool
    fence_breached: bool
    gcs_seen_us: int | None
    sticks_seen_us: int | None
    offboard_seen_us: int | None
    offboard_setpoint: Setpoint | None  # the last offboard setpoint, whatever its kind


@dataclass(frozen=True, slots=True)
class HomeStatus:
    """Home: set is False until the first position fix (or a DO_SET_HOME)."""

    set: bool
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    position_ned: Vec3  # m from the origin


@dataclass(frozen=True, slots=True)
class BatteryEstimate:
    """The commander's battery estimate; seen is False until the first battery reading (the
    other fields are then NaN / defaults). remaining 0..1; warning none, low, critical, emergency."""

    seen: bool
    voltage_v: float
    current_a: float
    consumed_mah: float
    remaining: float
    warning: str
    cells: int  # BAT1_N_CELLS, 4 when unknown


@dataclass(frozen=True, slots=True)
class ActuatorOutputs:
    """Motor commands as last sent, PX4's motor order, normalised 0..1 (NaN: stopped), and the
    collective thrust setpoint as a fraction of full thrust (0 disarmed)."""

    commands: tuple[float, ...]
    thrust: float

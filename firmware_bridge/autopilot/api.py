"""The narrow interface between the built-in autopilot and its MAVLink side.

The services read the autopilot only through these status records and readings, and
command it only through these methods; each command answers with a `Result` (MAV_RESULT
semantics, and the reason a ground station shows, already queued as a StatusText event)
and takes effect on the next control tick. Frames and units as in status.py.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol, TypeVar

from sitl.geodesy import Home

from .events import Event
from .follow_target import TargetFix
from .manual import Sticks
from .modes import Mode
from .status import ActuatorOutputs, BatteryEstimate, CommanderStatus, HomeStatus, Result, VehicleStatus
from .types import EstimatedState, Setpoint

if TYPE_CHECKING:
    from ..params import ParamStore
    from .mission import MissionItem

R = TypeVar("R")


class AutopilotApi(Protocol):
    """What a MAVLink service may read from and ask of the autopilot."""

    # ---- state, read
    @property
    def events(self) -> deque[Event]:
        """Events in the order they happened; the MAVLink node drains them each tick."""

    @property
    def origin(self) -> Home:
        """The geodetic origin of the local NED frame."""

    @property
    def params(self) -> ParamStore:
        """The parameter store (the parameter service serves it)."""

    @property
    def est(self) -> EstimatedState | None:
        """The estimator's latest output (None before the first tick)."""

    def param(self, name: str) -> float:
        """A parameter's current value (KeyError if there is none of that name)."""

    def vehicle_status(self) -> VehicleStatus: ...

    def commander_status(self) -> CommanderStatus: ...

    def home_status(self) -> HomeStatus: ...

    def battery_status(self) -> BatteryEstimate: ...

    def actuator_outputs(self) -> ActuatorOutputs: ...

    def reading(self, kind: type[R]) -> R | None:
        """The latest sensor reading of a kind (sitl.sensors.GpsReading, ...), None if none came."""

    def mission_items(self, mission_type: int) -> tuple[MissionItem, ...]:
        """The stored mission (0), fence (1) or rally points (2); the same tuple until replaced."""

    # ---- commands
    def arm(self, force: bool = False) -> Result: ...

    def disarm(self, force: bool = False) -> Result: ...

    def set_mode(self, mode: Mode) -> Result: ...

    def takeoff(self, alt_amsl_m: float = ...) -> Result: ...

    def land(self) -> Result: ...

    def rtl(self) -> Result: ...

    def hold(self) -> Result: ...

    def goto(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float, speed_m_s: float = ..., yaw_rad: float = ...
    ) -> Result: ...

    def orbit(
        self,
        radius_m: float,
        speed_m_s: float = ...,
        yaw_behaviour: int = 0,
        lat_deg: float = ...,
        lon_deg: float = ...,
        alt_amsl_m: float = ...,
    ) -> Result: ...

    def change_speed(self, speed_m_s: float) -> Result: ...

    def set_home(
        self, lat_deg: float = ..., lon_deg: float = ..., alt_amsl_m: float = ..., use_current: bool = False
    ) -> Result: ...

    def upload(self, items: Sequence[MissionItem], mission_type: int = 0) -> Result: ...

    def start_mission(self, first: int | None = None) -> Result: ...

    def set_current_item(self, seq: int) -> Result: ...

    def motor_test(self, motor: int, command: float, duration_s: float) -> Result: ...

    def terminate(self) -> Result: ...

    def calibrate(self, sensor: str) -> Result:
        """Start a sensor calibration (gyro, accel, mag, level, baro) or "cancel" one (docs/calibration.md)."""

    # ---- inputs (no answer)
    def manual_control(self, sticks: Sticks) -> None: ...

    def offboard_setpoint(self, sp: Setpoint) -> None: ...

    def gcs_heartbeat(self) -> None: ...

    def follow_target(self, fix: TargetFix) -> None:
        """A FOLLOW_TARGET report for Follow Me (follow_target.py)."""

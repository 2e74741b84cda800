"""Messages between the autopilot's modules (the uORB topics of a PX4 flight stack).

Frames: NED world with its origin at home, FRD body, SI units, radians. NaN in a
setpoint component means 'not controlled', as in PX4's trajectory_setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
NAN = math.nan
NAN3: Vec3 = (NAN, NAN, NAN)


@dataclass(frozen=True, slots=True)
class EstimatedState:
    """What the estimator believes (PX4's vehicle_attitude + vehicle_local_position)."""

    t_us: int
    position_ned: Vec3
    velocity_ned: Vec3
    quaternion: Quat  # FRD -> NED
    rate_frd: Vec3  # bias-corrected gyro, rad/s
    attitude_valid: bool = True
    local_position_valid: bool = True  # horizontal position and velocity usable
    altitude_valid: bool = True  # vertical position and velocity usable
    global_position_valid: bool = True  # lat/lon known (GPS fused)

    @property
    def yaw_rad(self) -> float:
        w, x, y, z = self.quaternion
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """Position / velocity / acceleration targets in NED; NaN components are free."""

    position_ned: Vec3 = NAN3
    velocity_ned: Vec3 = NAN3
    acceleration_ned: Vec3 = NAN3
    yaw_rad: float = NAN
    yaw_rate_rad_s: float = NAN


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """Attitude target and collective thrust as a fraction of full thrust [0, 1]."""

    quaternion: Quat
    thrust: float
    yaw_rate_ff_rad_s: float = 0.0


@dataclass(frozen=True, slots=True)
class RateSetpoint:
    """Body-rate target (FRD, rad/s) and collective thrust as a fraction of full thrust."""

    rate_frd: Vec3
    thrust: float


@dataclass(frozen=True, slots=True)
class ActuatorSetpoint:
    """Direct motor commands, normalized [0, 1] (NaN = stopped), PX4 motor order, one per rotor
    (fewer: the rest stop; more: the extra are dropped)."""

    motors: tuple[float, ...]


Setpoint = TrajectorySetpoint | AttitudeSetpoint | RateSetpoint | ActuatorSetpoint

# Constructors for the records made every control tick that set the slots directly: the very
# objects the generated __init__ makes (equal, frozen), at about half its cost (it goes through
# object.__setattr__ once per field; docs/speed.md §4). Every field is given, in field order.
_new = object.__new__
_E = [EstimatedState.__dict__[name].__set__ for name in EstimatedState.__slots__]
_T = [TrajectorySetpoint.__dict__[name].__set__ for name in TrajectorySetpoint.__slots__]


def estimated_state(
    t_us: int,
    position_ned: Vec3,
    velocity_ned: Vec3,
    quaternion: Quat,
    rate_frd: Vec3,
    attitude_valid: bool,
    local_position_valid: bool,
    altitude_valid: bool,
    global_position_valid: bool,
    _new: Any = _new,
    _cls: Any = EstimatedState,
    _s: Any = tuple(_E),
) -> EstimatedState:
    """EstimatedState(...) with all nine fields, its slots set directly."""
    r = _new(_cls)
    _s[0](r, t_us)
    _s[1](r, position_ned)
    _s[2](r, velocity_ned)
    _s[3](r, quaternion)
    _s[4](r, rate_frd)
    _s[5](r, attitude_valid)
    _s[6](r, local_position_valid)
    _s[7](r, altitude_valid)
    _s[8](r, global_position_valid)
    return r  # type: ignore[no-any-return]


def trajectory_setpoint(
    position_ned: Vec3,
    velocity_ned: Vec3,
    acceleration_ned: Vec3,
    yaw_rad: float,
    yaw_rate_rad_s: float = NAN,
    _new: Any = _new,
    _cls: Any = TrajectorySetpoint,
    _s: Any = tuple(_T),
) -> TrajectorySetpoint:
    """TrajectorySetpoint(...) with its fields given in order, its slots set directly."""
    r = _new(_cls)
    _s[0](r, position_ned)
    _s[1](r, velocity_ned)
    _s[2](r, acceleration_ned)
    _s[3](r, yaw_rad)
    _s[4](r, yaw_rate_rad_s)
    return r  # type: ignore[no-any-return]

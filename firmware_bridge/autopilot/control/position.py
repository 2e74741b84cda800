"""Position and velocity control (PX4's mc_pos_control / PositionControl): NED setpoints -> attitude + thrust.

Frames and units: NED world, m, m/s, m/s^2; thrust as a fraction of full thrust (a vector in
NED, pointing up for a hovering vehicle, so its z is negative).

- Position P (MPC_XY_P, MPC_Z_P) gives a velocity setpoint, added to the velocity feed-forward;
  horizontally limited to MPC_XY_VEL_MAX, the part that closes the position error first
  (PX4's constrainXY), vertically to MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN.
- Velocity PID (MPC_*_VEL_P/I/D_ACC; D on the low-passed velocity derivative, MPC_VELD_LP) gives
  an acceleration, added to the acceleration feed-forward.
- Acceleration -> thrust: the tilt follows (-ax, -ay, g), limited to MPC_TILTMAX_AIR; the
  collective scales with MPC_THR_HOVER (hover thrust gives 1 g) and is projected on the tilt.
  Vertical thrust is capped at sqrt(MPC_THR_MAX^2 - min(|thrust_xy|, MPC_THR_XY_MARG)^2), so the
  vertical axis has priority but keeps a horizontal margin; the horizontal part gets what is left.
- Anti-windup: vertically the integrator stops at the thrust limits; horizontally PX4's tracking
  anti-windup (gain 2 / MPC_XY_VEL_P_ACC) feeds back the acceleration the saturation took away;
  the vertical integrator is bounded by g.
- NaN as in PX4's trajectory_setpoint: a NaN position component leaves that axis to its velocity
  setpoint, NaN position and velocity leave it to the acceleration setpoint. Every axis needs one
  of the three, x and y come in pairs, and a controlled state must be valid; otherwise PX4's
  failsafe setpoint (stop horizontally if the velocity is known, else blind-land; hold or gently
  descend vertically) is flown and `failsafe` is set.
- Attitude: body z opposite the thrust, body x towards the yaw setpoint (current yaw if NaN).

The step itself is position_kernel.py's compiled function, on the state and configuration this
class keeps in two flat vectors (docs/speed.md §4).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType

from ...params import DEG
from ..types import AttitudeSetpoint, Quat, TrajectorySetpoint, Vec3
from . import position_kernel as pk
from .position_kernel import GRAVITY_M_S2, constrain_xy, thrust_to_attitude
from .vectors import vec3, vector

__all__ = ["POSITION_PARAMS", "PositionControl", "PositionControlConfig", "constrain_xy", "thrust_to_attitude"]
logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PositionControlConfig:
    """Gains (1/s, and accelerations per m/s), limits (m/s, fractions of full thrust, rad), cut-off (Hz)."""

    pos_p_xy: float
    pos_p_z: float
    vel_p_xy: float
    vel_i_xy: float
    vel_d_xy: float
    vel_p_z: float
    vel_i_z: float
    vel_d_z: float
    vel_max_xy_m_s: float
    vel_max_up_m_s: float
    vel_max_down_m_s: float
    hover_thrust: float
    thrust_min: float
    thrust_max: float
    thrust_xy_margin: float
    tilt_max_rad: float
    vel_deriv_cutoff_hz: float
    land_speed_m_s: float


POSITION_PARAMS: Mapping[str, str | tuple[str, float]] = MappingProxyType(
    {
        "pos_p_xy": "MPC_XY_P",
        "pos_p_z": "MPC_Z_P",
        "vel_p_xy": "MPC_XY_VEL_P_ACC",
        "vel_i_xy": "MPC_XY_VEL_I_ACC",
        "vel_d_xy": "MPC_XY_VEL_D_ACC",
        "vel_p_z": "MPC_Z_VEL_P_ACC",
        "vel_i_z": "MPC_Z_VEL_I_ACC",
        "vel_d_z": "MPC_Z_VEL_D_ACC",
        "vel_max_xy_m_s": "MPC_XY_VEL_MAX",
        "vel_max_up_m_s": "MPC_Z_VEL_MAX_UP",
        "vel_max_down_m_s": "MPC_Z_VEL_MAX_DN",
        "hover_thrust": "MPC_THR_HOVER",
        "thrust_min": "MPC_THR_MIN",
        "thrust_max": "MPC_THR_MAX",
        "thrust_xy_margin": "MPC_THR_XY_MARG",
        "tilt_max_rad": ("MPC_TILTMAX_AIR", DEG),
        "vel_deriv_cutoff_hz": "MPC_VELD_LP",
        "land_speed_m_s": "MPC_LAND_SPEED",
    }
)


class PositionControl:
    """PX4's PositionControl; state (velocity integrator, velocity derivative, the last
    setpoints) in the vector `s`, configuration in `c` (position_kernel.py's layouts)."""

    def __init__(self, config: PositionControlConfig):
        self.s = vector(pk.STATE_SIZE)
        self.c = vector(pk.CONFIG_SIZE)
        self.set_config(config)
        self.reset()

    def set_config(self, config: PositionControlConfig) -> None:
        """New gains at once; a new hover thrust moves the integrator so the thrust does not jump."""
        s = self.s
        old = getattr(self, "config", None)
        h_new = config.hover_thrust
        if old is not None and h_new != old.hover_thrust and h_new > 1.1920929e-07:
            iz = s[pk.VEL_INT + 2]
            az = s[pk.ACC_SP + 2] if s[pk.ACC_SP + 2] == s[pk.ACC_SP + 2] else 0.0
            iz += (az - GRAVITY_M_S2) * old.hover_thrust / h_new + GRAVITY_M_S2 - az
            s[pk.VEL_INT + 2] = float(iz)
        self.config = config
        c = self.c
        for i, value in enumerate(astuple_floats(config)):
            c[i] = value
        c[pk.SIN_TILT_MAX] = math.sin(config.tilt_max_rad)
        c[pk.COS_TILT_MAX] = math.cos(config.tilt_max_rad)
        s[pk.DT], s[pk.ALPHA] = 0.0, 1.0  # the derivative's filter follows at the next step

    def reset(self) -> None:
        """Clear the integrator and the derivative filter."""
        s = self.s
        for i in range(pk.DT):
            s[i] = 0.0
        for i in range(3):
            s[pk.VEL_SP + i] = s[pk.ACC_SP + i] = math.nan

    def restart(self) -> None:
        """Forget the last velocity (after steps flown at another setpoint level), keep the integrator."""
        s = self.s
        s[pk.HAS_PREV] = 0.0
        s[pk.VEL_DOT] = s[pk.VEL_DOT + 1] = s[pk.VEL_DOT + 2] = 0.0

    @property
    def vel_int(self) -> Vec3:
        """The velocity integrator, m/s^2 NED."""
        return vec3(self.s, pk.VEL_INT)

    @vel_int.setter
    def vel_int(self, value: Vec3) -> None:
        self.s[pk.VEL_INT], self.s[pk.VEL_INT + 1], self.s[pk.VEL_INT + 2] = value

    @property
    def vel_sp_ned(self) -> Vec3:
        """The last velocity setpoint (m/s, NaN where not controlled)."""
        return vec3(self.s, pk.VEL_SP)

    @property
    def acc_sp_ned(self) -> Vec3:
        """The last acceleration setpoint (m/s^2)."""
        return vec3(self.s, pk.ACC_SP)

    @property
    def thrust_ned(self) -> Vec3:
        """The last thrust vector (NED, fractions of full thrust)."""
        return vec3(self.s, pk.THRUST_NED)

    @property
    def failsafe(self) -> bool:
        """Whether the last setpoint was unusable and PX4's failsafe setpoint was flown."""
        return bool(self.s[pk.FAILSAFE])

    def update(
        self,
        dt: float,
        position_ned: Vec3,
        velocity_ned: Vec3,
        yaw_rad: float,
        sp: TrajectorySetpoint,
        landed: bool = False,
    ) -> AttitudeSetpoint:
        """One control step: the attitude setpoint and collective thrust for a trajectory setpoint.

        position_ned / velocity_ned components are NaN where the estimate is invalid. While
        landed the integrator is held at zero and the minimum thrust is 0, as PX4 before take-off.
        """
        return AttitudeSetpoint(*self.attitude_target(dt, position_ned, velocity_ned, yaw_rad, sp, landed))

    def attitude_target(
        self,
        dt: float,
        position_ned: Vec3,
        velocity_ned: Vec3,
        yaw_rad: float,
        sp: TrajectorySetpoint,
        landed: bool = False,
    ) -> tuple[Quat, float, float]:
        """update() as the fields of its AttitudeSetpoint: (quaternion, thrust, yaw-rate feed-forward)."""
        ps, vs, acs = sp.position_ned, sp.velocity_ned, sp.acceleration_ned
        qw, qx, qy, qz, thrust, yaw_rate, entered = pk.position_target(
            self.s,
            self.c,
            dt,
            *position_ned,
            *velocity_ned,
            yaw_rad,
            *ps,
            *vs,
            *acs,
            sp.yaw_rad,
            sp.yaw_rate_rad_s,
            landed,
        )
        if entered:
            self.warn_failsafe(sp)
        return (qw, qx, qy, qz), thrust, yaw_rate

    @staticmethod
    def warn_failsafe(sp: TrajectorySetpoint) -> None:
        logger.warning("invalid trajectory setpoint %r for the estimate; failsafe setpoint", sp)


def astuple_floats(config: PositionControlConfig) -> tuple[float, ...]:
    """The configuration's fields in order (position_kernel.py's configuration layout)."""
    return tuple(float(getattr(config, f.name)) for f in fields(config))

"""The built-in autopilot's multicopter control cascade, as PX4 runs it:

    TrajectorySetpoint -> PositionControl (mc_pos_control)  -> AttitudeSetpoint
    AttitudeSetpoint   -> AttitudeControl (mc_att_control)  -> RateSetpoint
    RateSetpoint       -> RateControl     (mc_rate_control) -> normalized torque + thrust
    torque + thrust    -> ControlAllocator (control_allocator) -> motor thrust -> ThrustCurve -> command

A setpoint enters the cascade at its own level (an ActuatorSetpoint passes straight through).
NED world, FRD body, SI units and radians; thrust is a fraction of full thrust (1.0 = all
motors at full speed). There are as many motor commands as the airframe has rotors, in PX4's
motor order (the CA_ROTORn order); a motor the allocation does not cover gets NaN (stopped).
Parameters come from the store in PX4's units, are converted once per change (a subscription
marks them stale; the next update rebuilds them), and so take effect at the next control step.

Defaults: PX4's gains, with the airframe file's [px4] overrides on top (the x500 flies well on
PX4's defaults; a small or large vehicle sets its own, as PX4's airframe scripts do).

One step of the cascade is one compiled call (cascade_kernel.py, docs/speed.md §4) on the state
vectors the four controllers keep; the controllers' own methods run the same compiled steps.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

from sitl.airframe import Airframe

from ...param_defs import Value
from ...params import ParamStore, bind, param_names
from ..types import (
    ActuatorSetpoint,
    AttitudeSetpoint,
    EstimatedState,
    RateSetpoint,
    Setpoint,
    TrajectorySetpoint,
    Vec3,
)
from . import inner_kernel as ik
from . import position_kernel as pk
from .allocation import ControlAllocator, ThrustCurve, allocation_config, allocation_param_names
from .attitude import ATTITUDE_PARAMS, AttitudeControl, AttitudeControlConfig
from .cascade_kernel import ATTITUDE, FAILSAFE_ENTERED, NONFINITE_CONTROL, RATE, TRAJECTORY, cascade
from .position import POSITION_PARAMS, PositionControl, PositionControlConfig
from .rate import RATE_PARAMS, RateControl, RateControlConfig
from .vectors import vec3

logger = logging.getLogger(__name__)

_NAN3 = (math.nan, math.nan, math.nan)
_ZERO3 = (0.0, 0.0, 0.0)


class MulticopterControl:
    """Setpoint + estimate -> n normalized motor commands, once per control period (250 Hz).

    After each update: `attitude_setpoint`, `rate_setpoint`, `torque_setpoint` (normalized FRD),
    `thrust_setpoint` (collective fraction), `motor_thrust` (per-motor fractions) and
    `saturated` / `unallocated_torque` describe that step, for logging.
    """

    def __init__(self, airframe: Airframe, params: ParamStore):
        self.airframe = airframe
        self.params = params
        self._thrust_curve = ThrustCurve(airframe)
        self.num_motors = airframe.num_rotors
        self._failed: tuple[int, ...] = ()  # motors removed from the allocation (CA_FAILURE_MODE 1)
        self._stale = True
        names = set(param_names(POSITION_PARAMS)) | set(param_names(ATTITUDE_PARAMS))
        names |= set(param_names(RATE_PARAMS)) | set(allocation_param_names())
        self._unsubscribe = params.subscribe(self._on_param, sorted(names))
        self._position = PositionControl(bind(params, PositionControlConfig, POSITION_PARAMS))
        self._attitude = AttitudeControl(bind(params, AttitudeControlConfig, ATTITUDE_PARAMS))
        self._rate = RateControl(bind(params, RateControlConfig, RATE_PARAMS))
        self._allocator = ControlAllocator(allocation_config(params))
        # the controllers' vectors, which they keep for their lifetime (set_config writes into them)
        self._pos_s, self._pos_c = self._position.s, self._position.c
        self._att_c = self._attitude.c
        self._rate_s, self._rate_c = self._rate.s, self._rate.c
        self._stale = False
        self._att_sp: AttitudeSetpoint | None = None
        self._att_from_position = False  # the last step's attitude setpoint is the position controller's
        self._forget_rate_setpoint()
        self._curve_a, self._curve_b = self._thrust_curve._a, self._thrust_curve._b
        self._motors: tuple[float, ...] = (math.nan,) * self.num_motors
        self._passthrough = False
        self._ran_position = False  # whether the previous step ran the position controller

    # ---- parameters ----
    def _on_param(self, name: str, value: Value) -> None:
        self._stale = True  # may run on a MAVLink thread: only flag it

    def _refresh(self) -> None:
        self._stale = False
        p = self.params
        self._position.set_config(bind(p, PositionControlConfig, POSITION_PARAMS))
        self._attitude.set_config(bind(p, AttitudeControlConfig, ATTITUDE_PARAMS))
        self._rate.set_config(bind(p, RateControlConfig, RATE_PARAMS))
        alloc = allocation_config(p)
        if alloc != self._allocator.config:
            self._allocator = ControlAllocator(alloc, self._failed)
        logger.debug("control parameters refreshed")

    def motor_failures(self, failed: tuple[int, ...]) -> tuple[int, ...] | None:
        """The failure detector's failed motors (0-based) -> the allocation's, as PX4's
        ControlAllocator::check_for_motor_failures: with CA_FAILURE_MODE 1 the first single
        failure is removed from the effectiveness (a second one is not handled); no failure
        reported restores all motors. Returns the motors now removed when that changed, else None.
        """
        failed = tuple(sorted(set(failed)))
        if int(self.params.get("CA_FAILURE_MODE")) < 1 or failed == self._failed:
            return None
        if failed and (self._failed or len(failed) != 1):
            return None  # only the first failure is handled
        self._failed = failed
        self._allocator = ControlAllocator(self._allocator.config, failed)
        if failed:
            logger.warning("removing motor %d from the allocation", failed[0] + 1)
        else:
            logger.info("restoring all motors to the allocation")
        return failed

    @property
    def failed_motors(self) -> tuple[int, ...]:
        """Motors (0-based) removed from the allocation."""
        return self._failed

    def close(self) -> None:
        """Stop following the parameter store."""
        self._unsubscribe()

    # ---- control ----
    def reset(self) -> None:
        """Clear every integrator and filter (e.g. at arming)."""
        self._position.reset()
        self._rate.reset()
        self._allocator.reset()
        self._ran_position = False

    def update(self, dt_s: float, est: EstimatedState, sp: Setpoint, landed: bool = False) -> tuple[float, ...]:
        """Normalized motor commands in [0, 1] (PX4 motor order; NaN = stopped) for one step of dt_s."""
        if self._stale:
            self._refresh()
        kind = type(sp)
        if kind is not TrajectorySetpoint and isinstance(sp, ActuatorSetpoint):
            self._passthrough = True
            self._ran_position = False
            self._att_sp, self._att_from_position = None, False
            self._forget_rate_setpoint()
            self._motors = self._fit(tuple(sp.motors))
            return self._motors
        if self._passthrough:  # back from passthrough: the rate filters hold stale samples
            self._rate.restart()
            self._passthrough = False
        ran_position = isinstance(sp, TrajectorySetpoint)
        if ran_position and not self._ran_position:
            self._position.restart()  # its velocity derivative would span the gap
        self._ran_position = ran_position
        rate = self._rate
        if dt_s != rate._dt:
            rate.set_dt(dt_s)
        yaw_now = 0.0
        sp_d = sp_e = 0.0
        if isinstance(sp, TrajectorySetpoint):  # ran_position, narrowed for mypy
            level = TRAJECTORY
            pos, vel = est.position_ned, est.velocity_ned
            if not est.local_position_valid:
                pos, vel = (math.nan, math.nan, pos[2]), (math.nan, math.nan, vel[2])
            if not est.altitude_valid:
                pos, vel = (pos[0], pos[1], math.nan), (vel[0], vel[1], math.nan)
            sp_d = sp.yaw_rad
            if self._failed and sp_d == sp_d:
                # A motor is out: the heading cannot be held (a hexa X then lacks yaw authority
                # one way), so the yaw setpoint follows the vehicle and the rate loop only damps
                # the spin. Holding a heading would, every half turn, drive the spin faster the
                # other way round.
                sp = replace(sp, yaw_rad=math.nan)
                sp_d = math.nan
            if sp_d != sp_d:
                yaw_now = est.yaw_rad  # the current yaw is only needed when the setpoint leaves it free
            sp_a, sp_b, sp_c, sp_e = sp.position_ned, sp.velocity_ned, sp.acceleration_ned, sp.yaw_rate_rad_s
            self._att_sp, self._att_from_position = None, True  # the AttitudeSetpoint is made when asked for
        else:
            self._att_from_position = False
            pos = vel = sp_c = _ZERO3
            if isinstance(sp, AttitudeSetpoint):
                level = ATTITUDE
                self._att_sp = sp
                qw, qx, qy, qz = sp.quaternion
                sp_a, sp_b = (qw, qx, qy), (qz, sp.thrust, sp.yaw_rate_ff_rad_s)
            elif isinstance(sp, RateSetpoint):
                level = RATE
                self._att_sp = None
                sp_a, sp_b = sp.rate_frd, (sp.thrust, 0.0, 0.0)
            else:
                raise TypeError(f"not a setpoint: {sp!r}")
        alloc = self._allocator
        out = cascade(
            level,
            self._pos_s,
            self._pos_c,
            self._att_c,
            self._rate_s,
            self._rate_c,
            alloc.m,
            alloc.s,
            dt_s,
            pos,
            vel,
            yaw_now,
            est.quaternion,
            est.rate_frd,
            sp_a,
            sp_b,
            sp_c,
            sp_d,
            sp_e,
            landed,
            self._curve_a,
            self._curve_b,
        )
        flags = out[8]
        if flags:
            if int(flags) & int(FAILSAFE_ENTERED):
                PositionControl.warn_failsafe(sp)  # type: ignore[arg-type]
            if int(flags) & int(NONFINITE_CONTROL):
                ControlAllocator.warn_nonfinite(self.torque_setpoint, self.thrust_setpoint)
        n = alloc.num_rotors
        self._motors = out[:n] if n == self.num_motors else self._fit(out[:n])
        return self._motors

    def _forget_rate_setpoint(self) -> None:
        """No rate setpoint, thrust or torque (NaN): before the first step and for a passthrough."""
        s = self._rate.s
        for i in range(ik.RATE_SP, ik.RATE_STATE_SIZE):
            s[i] = math.nan

    def _fit(self, commands: tuple[float, ...]) -> tuple[float, ...]:
        """Exactly num_motors commands: NaN (stopped) for motors not covered (CA_ROTOR_COUNT
        below the airframe's count), outputs beyond the airframe's motors dropped."""
        n = self.num_motors
        return commands[:n] + (math.nan,) * (n - len(commands))

    # ---- what the last step did (for logging) ----
    @property
    def attitude_setpoint(self) -> AttitudeSetpoint | None:
        """The attitude setpoint flown (from the position controller or given); None below it."""
        if self._att_sp is None and self._att_from_position:
            s = self._position.s
            q = (float(s[pk.Q_SP]), float(s[pk.Q_SP + 1]), float(s[pk.Q_SP + 2]), float(s[pk.Q_SP + 3]))
            self._att_sp = AttitudeSetpoint(q, float(s[pk.THRUST_SP]), float(s[pk.YAW_FF]))
        return self._att_sp

    @property
    def rate_setpoint(self) -> RateSetpoint | None:
        """Body-rate setpoint (FRD, rad/s) and collective thrust; None for a passthrough."""
        if self._passthrough:
            return None
        return RateSetpoint(vec3(self._rate.s, ik.RATE_SP), float(self._rate.s[ik.THRUST_SP]))

    @property
    def thrust_setpoint(self) -> float:
        """Collective thrust fraction asked of the allocator (NaN for a passthrough)."""
        return float(self._rate.s[ik.THRUST_SP])

    @property
    def torque_setpoint(self) -> Vec3:
        """Normalized torque (FRD, [-1, 1]) from the rate controller."""
        return vec3(self._rate.s, ik.TORQUE)

    @property
    def velocity_setpoint_ned(self) -> Vec3:
        """The position controller's last velocity setpoint (m/s, NaN where not controlled)."""
        return self._position.vel_sp_ned

    @property
    def acceleration_setpoint_ned(self) -> Vec3:
        """The position controller's last acceleration setpoint (m/s^2)."""
        return self._position.acc_sp_ned

    @property
    def thrust_vector_ned(self) -> Vec3:
        """The position controller's last thrust vector (NED, fractions of full thrust)."""
        return self._position.thrust_ned

    @property
    def position_failsafe(self) -> bool:
        """Whether the last trajectory setpoint was unusable and PX4's failsafe setpoint was flown."""
        return self._position.failsafe

    @property
    def motor_thrust(self) -> tuple[float, ...]:
        """Per-motor thrust fractions the allocator produced."""
        return self._allocator.motor_thrust

    @property
    def motor_commands(self) -> tuple[float, ...]:
        return self._motors

    @property
    def saturated(self) -> bool:
        """Whether the allocator could not produce the requested torque (PX4: !torque_setpoint_achieved)."""
        return not self._passthrough and not self._allocator.torque_achieved

    @property
    def unallocated_torque(self) -> Vec3:
        """Requested minus allocated normalized torque of the last step."""
        return self._allocator.unallocated_torque

    @property
    def allocator(self) -> ControlAllocator:
        return self._allocator

    @property
    def integrators(self) -> dict[str, Vec3]:
        """Velocity (m/s^2) and rate (normalized torque) integrators, for logging and tests."""
        return {"velocity": self._position.vel_int, "rate": self._rate.integral}

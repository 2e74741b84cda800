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
    Quat,
    RateSetpoint,
    Setpoint,
    TrajectorySetpoint,
    Vec3,
)
from .allocation import ControlAllocator, ThrustCurve, allocation_config, allocation_param_names
from .attitude import ATTITUDE_PARAMS, AttitudeControl, AttitudeControlConfig
from .position import POSITION_PARAMS, PositionControl, PositionControlConfig
from .rate import RATE_PARAMS, RateControl, RateControlConfig

logger = logging.getLogger(__name__)

_NAN3 = (math.nan, math.nan, math.nan)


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
        self._stale = False
        self._att_sp: AttitudeSetpoint | None = None
        self._att_target: tuple[Quat, float, float] | None = None  # _att_sp's fields, not yet made
        self._rate_sp: Vec3 = _NAN3
        self._thrust = math.nan
        self._torque: Vec3 = _NAN3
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
        if isinstance(sp, ActuatorSetpoint):
            self._passthrough = True
            self._ran_position = False
            self._att_sp = self._att_target = None
            self._rate_sp, self._thrust, self._torque = _NAN3, math.nan, _NAN3
            self._motors = self._fit(tuple(sp.motors))
            return self._motors
        if self._passthrough:  # back from passthrough: the rate filters hold stale samples
            self._rate.restart()
            self._passthrough = False
        q = est.quaternion
        ran_position = isinstance(sp, TrajectorySetpoint)
        if ran_position and not self._ran_position:
            self._position.restart()  # its velocity derivative would span the gap
        self._ran_position = ran_position
        if isinstance(sp, TrajectorySetpoint):  # ran_position, narrowed for mypy
            pos, vel = est.position_ned, est.velocity_ned
            if not est.local_position_valid:
                pos, vel = (math.nan, math.nan, pos[2]), (math.nan, math.nan, vel[2])
            if not est.altitude_valid:
                pos, vel = (pos[0], pos[1], math.nan), (vel[0], vel[1], math.nan)
            if self._failed and sp.yaw_rad == sp.yaw_rad:
                # A motor is out: the heading cannot be held (a hexa X then lacks yaw authority
                # one way), so the yaw setpoint follows the vehicle and the rate loop only damps
                # the spin. Holding a heading would, every half turn, drive the spin faster the
                # other way round.
                sp = replace(sp, yaw_rad=math.nan)
            yaw = sp.yaw_rad  # the current yaw is only needed when the setpoint leaves it free
            target = self._position.attitude_target(dt_s, pos, vel, yaw if yaw == yaw else est.yaw_rad, sp, landed)
            self._att_sp, self._att_target = None, target  # the AttitudeSetpoint is made when asked for
            q_sp, thrust, yaw_ff = target
            rate_sp = self._attitude.update(q, q_sp, yaw_ff)
        elif isinstance(sp, AttitudeSetpoint):
            self._att_sp, self._att_target = sp, None
            rate_sp = self._attitude.update(q, sp.quaternion, sp.yaw_rate_ff_rad_s)
            thrust = sp.thrust
        elif isinstance(sp, RateSetpoint):
            self._att_sp = self._att_target = None
            rate_sp, thrust = sp.rate_frd, sp.thrust
        else:
            raise TypeError(f"not a setpoint: {sp!r}")
        alloc = self._allocator
        torque = self._rate.update(
            dt_s, est.rate_frd, rate_sp, landed, alloc.saturation_positive, alloc.saturation_negative
        )
        motor_thrust = alloc.allocate(torque, thrust)
        self._rate_sp, self._thrust, self._torque = rate_sp, thrust, torque
        out = self._thrust_curve.commands(motor_thrust)
        self._motors = out if len(out) == self.num_motors else self._fit(out)
        return self._motors

    def _fit(self, commands: tuple[float, ...]) -> tuple[float, ...]:
        """Exactly num_motors commands: NaN (stopped) for motors not covered (CA_ROTOR_COUNT
        below the airframe's count), outputs beyond the airframe's motors dropped."""
        n = self.num_motors
        return commands[:n] + (math.nan,) * (n - len(commands))

    # ---- what the last step did (for logging) ----
    @property
    def attitude_setpoint(self) -> AttitudeSetpoint | None:
        """The attitude setpoint flown (from the position controller or given); None below it."""
        if self._att_sp is None and self._att_target is not None:
            self._att_sp = AttitudeSetpoint(*self._att_target)
        return self._att_sp

    @property
    def rate_setpoint(self) -> RateSetpoint | None:
        """Body-rate setpoint (FRD, rad/s) and collective thrust; None for a passthrough."""
        return None if self._passthrough else RateSetpoint(self._rate_sp, self._thrust)

    @property
    def thrust_setpoint(self) -> float:
        """Collective thrust fraction asked of the allocator (NaN for a passthrough)."""
        return self._thrust

    @property
    def torque_setpoint(self) -> Vec3:
        """Normalized torque (FRD, [-1, 1]) from the rate controller."""
        return self._torque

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

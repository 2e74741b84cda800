"""The manual modes: sticks (as MANUAL_CONTROL carries them) to setpoints.

Sticks: x pitch (forward +), y roll (right +), r yaw (right +) in [-1, 1]; z throttle in
[0, 1] with 0.5 at centre. As PX4: MANUAL and STABILIZED map sticks to tilt (up to
MPC_MAN_TILT_MAX) and thrust, ACRO to body rates, ALTCTL holds altitude with the
throttle stick as climb rate, POSCTL also holds position with the sticks as velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sitl.rotation import euler_to_quat

from .modes import Mode
from .types import NAN, AttitudeSetpoint, EstimatedState, RateSetpoint, TrajectorySetpoint

DEG = math.pi / 180
G = 9.80665


@dataclass(frozen=True)
class Sticks:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.5
    r: float = 0.0


def _deadzone(v: float, dz: float) -> float:
    if abs(v) <= dz:
        return 0.0
    return math.copysign((abs(v) - dz) / (1.0 - dz), v)


def throttle_to_thrust(z: float, param: Callable[[str], float]) -> float:
    """Throttle stick to collective thrust with hover at centre (PX4's MPC_THR_CURVE 0)."""
    lo, hover, hi = param("MPC_MANTHR_MIN"), param("MPC_THR_HOVER"), param("MPC_THR_MAX")
    if z < 0.5:
        return lo + (hover - lo) * z / 0.5
    return hover + (hi - hover) * (z - 0.5) / 0.5


class ManualModes:
    """Keeps the yaw, altitude and position that the manual modes hold."""

    def __init__(self, param: Callable[[str], float]):
        self.param = param
        self.yaw = NAN
        self.hold_down = NAN
        self.hold_ne: tuple[float, float] | None = None

    def reset(self, est: EstimatedState) -> None:
        """On entering a manual mode: keep the heading; altitude and position are captured
        once the vehicle has braked (so it does not fly back to where it was)."""
        self.yaw = est.yaw_rad
        self.hold_down = NAN
        self.hold_ne = None

    def update(
        self, mode: Mode, dt: float, est: EstimatedState, s: Sticks
    ) -> RateSetpoint | AttitudeSetpoint | TrajectorySetpoint:
        p = self.param
        if self.yaw != self.yaw:
            self.reset(est)
        yaw_rate = _deadzone(s.r, 0.05) * p("MPC_MAN_Y_MAX") * DEG
        self.yaw = (self.yaw + yaw_rate * dt + math.pi) % (2 * math.pi) - math.pi
        if mode is Mode.ACRO:
            rates = (s.y * p("MC_ACRO_R_MAX") * DEG, s.x * p("MC_ACRO_P_MAX") * DEG, s.r * p("MC_ACRO_Y_MAX") * DEG)
            return RateSetpoint(rates, throttle_to_thrust(s.z, p))
        tilt = p("MPC_MAN_TILT_MAX") * DEG
        if mode in (Mode.MANUAL, Mode.STABILIZED):
            q = euler_to_quat(s.y * tilt, -s.x * tilt, self.yaw)
            return AttitudeSetpoint(q, throttle_to_thrust(s.z, p), yaw_rate)
        # altitude: the throttle stick is a climb-rate demand, centred = hold
        climb = _deadzone(2.0 * (s.z - 0.5), p("MPC_HOLD_DZ"))
        if climb == 0.0:  # brake, then hold the altitude where it stopped
            if self.hold_down != self.hold_down and abs(est.velocity_ned[2]) < p("MPC_HOLD_MAX_Z"):
                self.hold_down = est.position_ned[2]
            down, vd = (self.hold_down, NAN) if self.hold_down == self.hold_down else (NAN, 0.0)
        else:
            self.hold_down = NAN
            down = NAN
            vd = -climb * (p("MPC_Z_VEL_MAX_UP") if climb > 0 else p("MPC_Z_VEL_MAX_DN"))
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        fwd, right = _deadzone(s.x, p("MPC_HOLD_DZ")), _deadzone(s.y, p("MPC_HOLD_DZ"))
        if mode is Mode.ALTCTL:
            a = G * math.tan(tilt)
            acc = (a * (fwd * cy - right * sy), a * (fwd * sy + right * cy), NAN)
            return TrajectorySetpoint(
                position_ned=(NAN, NAN, down), velocity_ned=(NAN, NAN, vd), acceleration_ned=acc, yaw_rad=self.yaw
            )
        # POSCTL: sticks are a velocity demand; centred = brake and hold the position
        vmax = p("MPC_VEL_MANUAL")
        if fwd == 0.0 and right == 0.0:
            if self.hold_ne is None and math.hypot(*est.velocity_ned[:2]) < p("MPC_HOLD_MAX_XY"):
                self.hold_ne = (est.position_ned[0], est.position_ned[1])
            if self.hold_ne is not None:
                return TrajectorySetpoint(
                    position_ned=(*self.hold_ne, down), velocity_ned=(NAN, NAN, vd), yaw_rad=self.yaw
                )
            vel = (0.0, 0.0)
        else:
            self.hold_ne = None
            vel = (vmax * (fwd * cy - right * sy), vmax * (fwd * sy + right * cy))
        return TrajectorySetpoint(position_ned=(NAN, NAN, down), velocity_ned=(*vel, vd), yaw_rad=self.yaw)

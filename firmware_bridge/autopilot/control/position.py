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
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from sitl.rotation import matrix_to_quat

from ...params import DEG
from ..types import NAN, AttitudeSetpoint, Quat, TrajectorySetpoint, Vec3

logger = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665  # PX4's CONSTANTS_ONE_G
MIN_THRUST = 10e-4  # PX4: keeps the thrust vector long enough to infer an attitude
FAILSAFE_DESCENT_ACC_M_S2 = 0.3  # PX4: blind descent a bit below hover thrust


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


def constrain_xy(v0x: float, v0y: float, v1x: float, v1y: float, vmax: float) -> tuple[float, float]:
    """PX4's ControlMath::constrainXY: v0 + v1 limited to vmax, v0 (the priority) kept as far as possible."""
    sx, sy = v0x + v1x, v0y + v1y
    if sx * sx + sy * sy <= vmax * vmax:
        return sx, sy
    n0 = math.sqrt(v0x * v0x + v0y * v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    dx, dy = v1x - v0x, v1y - v0y
    if dx * dx + dy * dy < 1e-6:
        return v0x / n0 * vmax, v0y / n0 * vmax
    n1 = math.sqrt(v1x * v1x + v1y * v1y)
    ux, uy = v1x / n1, v1y / n1
    if n0 < 0.001:
        return ux * vmax, uy * vmax
    m = ux * v0x + uy * v0y
    c = v0x * v0x + v0y * v0y - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return v0x + ux * s, v0y + uy * s


def thrust_to_attitude(tx: float, ty: float, tz: float, yaw: float) -> tuple[float, float, float, float]:
    """PX4's bodyzToAttitude: quaternion (FRD -> NED) with body z opposite the NED thrust, at the given yaw."""
    bx, by, bz = -tx, -ty, -tz
    n2 = bx * bx + by * by + bz * bz
    if n2 < 1.1920929e-07:
        bx, by, bz = 0.0, 0.0, 1.0
    else:
        n = 1.0 / math.sqrt(n2)
        bx, by, bz = bx * n, by * n, bz * n
    cy, sy = math.cos(yaw), math.sin(yaw)
    # body x = y_C x body_z with y_C = (-sin yaw, cos yaw, 0)
    xx, xy, xz = cy * bz, sy * bz, -sy * by - cy * bx
    if bz < 0.0:  # keep the nose forward upside down
        xx, xy, xz = -xx, -xy, -xz
    if abs(bz) < 1e-6:
        xx, xy, xz = 0.0, 0.0, 1.0
    n = 1.0 / math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx * n, xy * n, xz * n
    yx, yy, yz = by * xz - bz * xy, bz * xx - bx * xz, bx * xy - by * xx
    # the rotation matrix with columns body x, y, z, as a quaternion
    return matrix_to_quat(((xx, yx, bx), (xy, yy, by), (xz, yz, bz)))


class PositionControl:
    """PX4's PositionControl in plain floats; state: velocity integrator and velocity derivative."""

    vel_int: Vec3

    def __init__(self, config: PositionControlConfig):
        self.config = config
        self._dt_alpha = (0.0, 1.0)
        self.reset()

    def set_config(self, config: PositionControlConfig) -> None:
        """New gains at once; a new hover thrust moves the integrator so the thrust does not jump."""
        old = self.config
        h_new = config.hover_thrust
        if h_new != old.hover_thrust and h_new > 1.1920929e-07:
            ix, iy, iz = self.vel_int
            az = self.acc_sp_ned[2] if self.acc_sp_ned[2] == self.acc_sp_ned[2] else 0.0
            iz += (az - GRAVITY_M_S2) * old.hover_thrust / h_new + GRAVITY_M_S2 - az
            self.vel_int = (ix, iy, iz)
        self.config = config
        self._dt_alpha = (0.0, 1.0)

    def reset(self) -> None:
        """Clear the integrator and the derivative filter."""
        self.vel_int = (0.0, 0.0, 0.0)
        self._vel_prev: Vec3 | None = None
        self._vel_dot: Vec3 = (0.0, 0.0, 0.0)
        self.vel_sp_ned: Vec3 = (NAN, NAN, NAN)
        self.acc_sp_ned: Vec3 = (NAN, NAN, NAN)
        self.thrust_ned: Vec3 = (0.0, 0.0, 0.0)
        self.failsafe = False

    def restart(self) -> None:
        """Forget the last velocity (after steps flown at another setpoint level), keep the integrator."""
        self._vel_prev = None
        self._vel_dot = (0.0, 0.0, 0.0)

    def _derivative(self, dt: float, vel: Vec3) -> Vec3:
        """PX4's BlockDerivative: finite difference of the velocity, first-order low pass."""
        if self._dt_alpha[0] != dt:
            fc = self.config.vel_deriv_cutoff_hz
            b = 2.0 * math.pi * fc * dt
            self._dt_alpha = (dt, b / (1.0 + b) if fc > 0.0 else 1.0)
        prev = self._vel_prev
        self._vel_prev = vel
        if prev is None:
            return self._vel_dot
        a = self._dt_alpha[1]
        k = 1.0 / dt
        dx, dy, dz = self._vel_dot
        rx, ry, rz = (vel[0] - prev[0]) * k, (vel[1] - prev[1]) * k, (vel[2] - prev[2]) * k
        # a NaN difference: the state (re)appears, its derivative starts from rest
        self._vel_dot = d = (
            dx + a * (rx - dx) if rx == rx else 0.0,
            dy + a * (ry - dy) if ry == ry else 0.0,
            dz + a * (rz - dz) if rz == rz else 0.0,
        )
        return d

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
        vel_dot = self._derivative(dt, velocity_ned)
        pos_sp, vel_sp, acc_sp = sp.position_ned, sp.velocity_ned, sp.acceleration_ned
        if not _input_valid(position_ned, velocity_ned, pos_sp, vel_sp, acc_sp):
            if not self.failsafe:
                logger.warning("invalid trajectory setpoint %r for the estimate; failsafe setpoint", sp)
            self.failsafe = True
            pos_sp, vel_sp, acc_sp = self._failsafe_setpoint(velocity_ned, vel_sp)
        else:
            self.failsafe = False
        if landed:
            self.vel_int = (0.0, 0.0, 0.0)
        tx, ty, tz = self._control(dt, position_ned, velocity_ned, vel_dot, pos_sp, vel_sp, acc_sp, landed)
        yaw = sp.yaw_rad
        if yaw != yaw:
            yaw = yaw_rad
        yaw_rate = sp.yaw_rate_rad_s
        if yaw_rate != yaw_rate:
            yaw_rate = 0.0
        return thrust_to_attitude(tx, ty, tz, yaw), math.sqrt(tx * tx + ty * ty + tz * tz), yaw_rate

    def _failsafe_setpoint(self, vel: Vec3, vel_sp: Vec3) -> tuple[Vec3, Vec3, Vec3]:
        """PX4's MulticopterPositionControl::failsafe."""
        vx, vy, vz = NAN, NAN, NAN
        ax, ay, az = NAN, NAN, NAN
        if vel[0] == vel[0] and vel[1] == vel[1]:
            vx = vy = 0.0
        else:
            ax = ay = 0.0
            vz = self.config.land_speed_m_s
        if vel[2] == vel[2]:
            if vz != vz:
                vz = 0.0
        else:
            vz = NAN
            az = FAILSAFE_DESCENT_ACC_M_S2
        return (NAN, NAN, NAN), (vx, vy, vz), (ax, ay, az)

    def _control(
        self, dt: float, pos: Vec3, vel: Vec3, vel_dot: Vec3, pos_sp: Vec3, vel_ff: Vec3, acc_ff: Vec3, landed: bool
    ) -> Vec3:
        c = self.config
        vx, vy, vz = vel
        # ---- position P -> velocity setpoint (PX4 _positionControl) ----
        kxy, kz = c.pos_p_xy, c.pos_p_z
        pvx = (pos_sp[0] - pos[0]) * kxy
        pvy = (pos_sp[1] - pos[1]) * kxy
        pvz = (pos_sp[2] - pos[2]) * kz
        # PX4's addIfNotNan(sp, add): sp + add if both are numbers, add if sp is NaN, else sp
        fx, fy, fz = vel_ff
        vsx = (fx + pvx if pvx == pvx else fx) if fx == fx else pvx
        vsy = (fy + pvy if pvy == pvy else fy) if fy == fy else pvy
        vsz = (fz + pvz if pvz == pvz else fz) if fz == fz else pvz
        if pvx != pvx:
            pvx = 0.0
        if pvy != pvy:
            pvy = 0.0
        if vsx == vsx and vsy == vsy:
            vsx, vsy = constrain_xy(pvx, pvy, vsx - pvx, vsy - pvy, c.vel_max_xy_m_s)
        if vsz == vsz:
            up, dn = c.vel_max_up_m_s, c.vel_max_down_m_s
            vsz = -up if vsz < -up else dn if vsz > dn else vsz
        self.vel_sp_ned = (vsx, vsy, vsz)

        # ---- velocity PID -> acceleration (PX4 _velocityControl) ----
        ix, iy, iz = self.vel_int
        pxy, pz, dxy, dz = c.vel_p_xy, c.vel_p_z, c.vel_d_xy, c.vel_d_z
        ex, ey, ez = vsx - vx, vsy - vy, vsz - vz  # NaN where not velocity-controlled
        ddx, ddy, ddz = vel_dot
        ax, ay, az = ex * pxy + ix - ddx * dxy, ey * pxy + iy - ddy * dxy, ez * pz + iz - ddz * dz
        fx, fy, fz = acc_ff  # addIfNotNan again
        asx = (fx + ax if ax == ax else fx) if fx == fx else ax
        asy = (fy + ay if ay == ay else fy) if fy == fy else ay
        asz = (fz + az if az == az else fz) if fz == fz else az
        self.acc_sp_ned = (asx, asy, asz)

        # ---- acceleration -> thrust (PX4 _accelerationControl) ----
        hover = c.hover_thrust
        thr_min = MIN_THRUST if landed else max(c.thrust_min, MIN_THRUST)
        thr_max = c.thrust_max
        bx, by, bz = -asx, -asy, GRAVITY_M_S2
        n = 1.0 / math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx * n, by * n, bz * n
        # limit the tilt of body z from NED up... (PX4 limitTilt against (0, 0, 1))
        tilt = math.acos(bz if bz < 1.0 else 1.0)
        if tilt > c.tilt_max_rad:
            rx, ry = bx, by
            rn2 = rx * rx + ry * ry
            if rn2 < 1.1920929e-07:
                rx, ry, rn2 = 1.0, 0.0, 1.0
            rn = 1.0 / math.sqrt(rn2)
            st = math.sin(c.tilt_max_rad)
            bx, by, bz = st * rx * rn, st * ry * rn, math.cos(c.tilt_max_rad)
        collective = (asz * (hover / GRAVITY_M_S2) - hover) / bz
        if collective > -thr_min:
            collective = -thr_min
        tx, ty, tz = bx * collective, by * collective, bz * collective

        # vertical anti-windup: stop integrating into a thrust limit
        if (tz >= -thr_min and ez >= 0.0) or (tz <= -thr_max and ez <= 0.0):
            ez = 0.0

        # vertical priority with a horizontal margin
        txy = math.sqrt(tx * tx + ty * ty)
        tmax2 = thr_max * thr_max
        margin = txy if txy < c.thrust_xy_margin else c.thrust_xy_margin
        tz_max2 = tmax2 - margin * margin
        tz_lim = -math.sqrt(tz_max2) if tz_max2 > 0.0 else 0.0
        if tz < tz_lim:
            tz = tz_lim
        txy_max2 = tmax2 - tz * tz
        txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
        if txy > txy_max:
            k = txy_max / txy
            tx, ty = tx * k, ty * k
        self.thrust_ned = (tx, ty, tz)

        # horizontal tracking anti-windup (Rundqwist): feed back what the saturation removed
        g_per_thrust = GRAVITY_M_S2 / hover
        prx, pry = tx * g_per_thrust, ty * g_per_thrust
        if asx == asx and asy == asy and asx * asx + asy * asy > prx * prx + pry * pry:
            arw = 2.0 / pxy if pxy > 0.0 else 0.0
            ex -= arw * (asx - prx)
            ey -= arw * (asy - pry)
        if ex != ex:
            ex = 0.0
        if ey != ey:
            ey = 0.0
        if ez != ez:
            ez = 0.0
        if not landed:
            iz += ez * c.vel_i_z * dt
            g = GRAVITY_M_S2
            self.vel_int = (
                ix + ex * c.vel_i_xy * dt,
                iy + ey * c.vel_i_xy * dt,
                -g if iz < -g else g if iz > g else iz,
            )
        return tx, ty, tz


def _input_valid(pos: Vec3, vel: Vec3, pos_sp: Vec3, vel_sp: Vec3, acc_sp: Vec3) -> bool:
    """PX4's PositionControl::_inputValid (the velocity derivative is finite whenever the velocity is)."""
    px, py, pz = pos_sp
    vx, vy, vz = vel_sp
    ax, ay, az = acc_sp
    px, py, pz = px == px, py == py, pz == pz  # which components are set (not NaN)
    vx, vy, vz = vx == vx, vy == vy, vz == vz
    ax, ay, az = ax == ax, ay == ay, az == az
    if not ((px or vx or ax) and (py or vy or ay) and (pz or vz or az)):
        return False  # an axis with nothing to follow
    if px != py or vx != vy or ax != ay:
        return False  # x and y come in pairs
    if (px and pos[0] != pos[0]) or (py and pos[1] != pos[1]) or (pz and pos[2] != pos[2]):
        return False  # a position to hold that is not known
    return not ((vx and vel[0] != vel[0]) or (vy and vel[1] != vel[1]) or (vz and vel[2] != vel[2]))

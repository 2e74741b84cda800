"""Body-rate PID (PX4's mc_rate_control / RateControl): rate error (FRD, rad/s) -> normalized torque.

torque = K P e + I - K D dw/dt + FF w_sp per axis, with e = w_sp - w; the D term acts on the
measured angular acceleration (finite difference of the rate, low-passed as PX4's
IMU_DGYRO_CUTOFF does, 30 Hz). The integrator (gain K I) stops growing in a direction the
allocator reported saturated, is scaled down for large errors (PX4's i_factor), is clamped to
MC_RR_INT_LIM / MC_PR_INT_LIM / MC_YR_INT_LIM, and does not run while landed. The yaw torque
is low-passed at MC_YAW_TQ_CUTOFF (PX4 does it against rotor-acceleration torque spikes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ..types import Vec3

I_FACTOR_RATE_RAD_S = math.radians(400.0)  # PX4: the I gain fades with the rate error over this
DGYRO_CUTOFF_HZ = 30.0  # PX4's IMU_DGYRO_CUTOFF default (not in the parameter table)


@dataclass(frozen=True)
class RateControlConfig:
    """Gains as PX4 names them (torque is normalized, rates rad/s); cut-offs in Hz (0 = off)."""

    roll_p: float
    roll_i: float
    roll_d: float
    roll_k: float
    roll_ff: float
    pitch_p: float
    pitch_i: float
    pitch_d: float
    pitch_k: float
    pitch_ff: float
    yaw_p: float
    yaw_i: float
    yaw_d: float
    yaw_k: float
    yaw_ff: float
    roll_int_lim: float
    pitch_int_lim: float
    yaw_int_lim: float
    yaw_torque_cutoff_hz: float
    accel_cutoff_hz: float = DGYRO_CUTOFF_HZ


RATE_PARAMS: Mapping[str, str] = MappingProxyType(
    {
        **{
            f"{axis}_{g}": f"MC_{name}RATE_{g.upper()}"
            for axis, name in (("roll", "ROLL"), ("pitch", "PITCH"), ("yaw", "YAW"))
            for g in ("p", "i", "d", "k", "ff")
        },
        "roll_int_lim": "MC_RR_INT_LIM",
        "pitch_int_lim": "MC_PR_INT_LIM",
        "yaw_int_lim": "MC_YR_INT_LIM",
        "yaw_torque_cutoff_hz": "MC_YAW_TQ_CUTOFF",
    }
)


def _butterworth2(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float] | None:
    """(b0, b1, b2, a1, a2) of PX4's LowPassFilter2p, or None when the cut-off is off or too high."""
    if cutoff_hz <= 0.0 or cutoff_hz >= 0.5 * sample_hz:
        return None
    fr = sample_hz / cutoff_hz
    ohm = math.tan(math.pi / fr)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
    return b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, a2


class RateControl:
    """PX4's RateControl in plain floats; state: integrator, last rate, filters."""

    integral: Vec3

    def __init__(self, config: RateControlConfig):
        self._dt = 0.0
        self._lpf: tuple[float, float, float, float, float] | None = None
        self._yaw_alpha = 1.0
        self.set_config(config)
        self.reset()

    def set_config(self, config: RateControlConfig) -> None:
        c = config
        self.config = c
        self._kp = (c.roll_k * c.roll_p, c.pitch_k * c.pitch_p, c.yaw_k * c.yaw_p)
        self._ki = (c.roll_k * c.roll_i, c.pitch_k * c.pitch_i, c.yaw_k * c.yaw_i)
        self._kd = (c.roll_k * c.roll_d, c.pitch_k * c.pitch_d, c.yaw_k * c.yaw_d)
        self._kff = (c.roll_ff, c.pitch_ff, c.yaw_ff)
        self._lim = (c.roll_int_lim, c.pitch_int_lim, c.yaw_int_lim)
        lr, lp, ly = self._lim
        ir, ip, iy = getattr(self, "integral", (0.0, 0.0, 0.0))
        self.integral = (max(-lr, min(lr, ir)), max(-lp, min(lp, ip)), max(-ly, min(ly, iy)))
        self._dt = 0.0  # filter coefficients follow at the next update

    def reset(self) -> None:
        """Clear the integrator and the filters."""
        self.integral = (0.0, 0.0, 0.0)
        self.restart()

    def restart(self) -> None:
        """Clear the filters only (after steps without rate control), keep the integrator."""
        self._prev_rate: Vec3 | None = None
        self._z = [0.0] * 6  # biquad delay elements, two per axis
        self._yaw_out: float | None = None
        self.angular_accel: Vec3 = (0.0, 0.0, 0.0)

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        self._lpf = _butterworth2(1.0 / dt, self.config.accel_cutoff_hz)
        fc = self.config.yaw_torque_cutoff_hz
        self._yaw_alpha = dt / (dt + 1.0 / (2.0 * math.pi * fc)) if fc > 0.0 else 1.0

    def update(
        self,
        dt: float,
        rate: Vec3,
        rate_sp: Vec3,
        landed: bool,
        sat_pos: tuple[bool, bool, bool],
        sat_neg: tuple[bool, bool, bool],
    ) -> Vec3:
        """Normalized torque (FRD) for measured and desired body rates (rad/s)."""
        if dt != self._dt:
            self._set_dt(dt)
        wx, wy, wz = rate
        prev = self._prev_rate
        self._prev_rate = rate
        if prev is None:
            ax = ay = az = 0.0
        else:
            k = 1.0 / dt
            ax, ay, az = (wx - prev[0]) * k, (wy - prev[1]) * k, (wz - prev[2]) * k
            lpf = self._lpf
            if lpf is not None:  # direct form II, as PX4's LowPassFilter2p
                b0, b1, b2, a1, a2 = lpf
                z = self._z
                d0 = ax - z[0] * a1 - z[1] * a2
                ax, z[1], z[0] = d0 * b0 + z[0] * b1 + z[1] * b2, z[0], d0
                d0 = ay - z[2] * a1 - z[3] * a2
                ay, z[3], z[2] = d0 * b0 + z[2] * b1 + z[3] * b2, z[2], d0
                d0 = az - z[4] * a1 - z[5] * a2
                az, z[5], z[4] = d0 * b0 + z[4] * b1 + z[5] * b2, z[4], d0
        self.angular_accel = (ax, ay, az)
        sx, sy, sz = rate_sp
        ex, ey, ez = sx - wx, sy - wy, sz - wz
        kpx, kpy, kpz = self._kp
        kdx, kdy, kdz = self._kd
        kfx, kfy, kfz = self._kff
        ix, iy, iz = self.integral
        tx = kpx * ex + ix - kdx * ax + kfx * sx
        ty = kpy * ey + iy - kdy * ay + kfy * sy
        tz = kpz * ez + iz - kdz * az + kfz * sz
        if not landed:
            kix, kiy, kiz = self._ki
            lx, ly, lz = self._lim
            px, py, pz = sat_pos
            nx, ny, nz = sat_neg
            self.integral = (
                _integrate(ix, ex, dt, kix, lx, px, nx),
                _integrate(iy, ey, dt, kiy, ly, py, ny),
                _integrate(iz, ez, dt, kiz, lz, pz, nz),
            )
        y = self._yaw_out
        self._yaw_out = tz = tz if y is None else y + self._yaw_alpha * (tz - y)
        return tx, ty, tz


def _integrate(integ: float, e: float, dt: float, ki: float, lim: float, sat_pos: bool, sat_neg: bool) -> float:
    """One axis of the rate integrator: frozen towards a saturated side, faded for large errors, clamped."""
    if sat_pos and e > 0.0:
        e = 0.0
    if sat_neg and e < 0.0:
        e = 0.0
    f = e / I_FACTOR_RATE_RAD_S
    f = 1.0 - f * f
    if f < 0.0:
        f = 0.0
    v = integ + f * ki * e * dt
    if v != v:  # PX4 keeps the old value on NaN
        return integ
    return -lim if v < -lim else lim if v > lim else v

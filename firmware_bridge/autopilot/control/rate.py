"""Body-rate PID (PX4's mc_rate_control / RateControl): rate error (FRD, rad/s) -> normalized torque.

torque = K P e + I - K D dw/dt + FF w_sp per axis, with e = w_sp - w; the D term acts on the
measured angular acceleration (finite difference of the rate, low-passed as PX4's
IMU_DGYRO_CUTOFF does, 30 Hz). The integrator (gain K I) stops growing in a direction the
allocator reported saturated, is scaled down for large errors (PX4's i_factor), is clamped to
MC_RR_INT_LIM / MC_PR_INT_LIM / MC_YR_INT_LIM, and does not run while landed. The yaw torque
is low-passed at MC_YAW_TQ_CUTOFF (PX4 does it against rotor-acceleration torque spikes).
The step itself is inner_kernel.py's compiled `rate_torque` (docs/speed.md §4).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ..types import Vec3
from . import inner_kernel as ik
from .inner_kernel import I_FACTOR_RATE_RAD_S
from .vectors import vec3, vector

__all__ = ["I_FACTOR_RATE_RAD_S", "RATE_PARAMS", "RateControl", "RateControlConfig"]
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
    """PX4's RateControl; state (integrator, last rate, filters, and the cascade's last rate
    setpoint and torque) in the vector `s`, gains and filter coefficients in `c`
    (inner_kernel.py's layouts)."""

    def __init__(self, config: RateControlConfig):
        self.s = vector(ik.RATE_STATE_SIZE)
        self.c = vector(ik.RATE_CONFIG_SIZE)
        self._dt = 0.0
        self.set_config(config)
        self.reset()

    def set_config(self, config: RateControlConfig) -> None:
        c = config
        self.config = c
        v = self.c
        gains = (
            (c.roll_k * c.roll_p, c.pitch_k * c.pitch_p, c.yaw_k * c.yaw_p),
            (c.roll_k * c.roll_i, c.pitch_k * c.pitch_i, c.yaw_k * c.yaw_i),
            (c.roll_k * c.roll_d, c.pitch_k * c.pitch_d, c.yaw_k * c.yaw_d),
            (c.roll_ff, c.pitch_ff, c.yaw_ff),
            (c.roll_int_lim, c.pitch_int_lim, c.yaw_int_lim),
        )
        for base, triple in zip((ik.KP, ik.KI, ik.KD, ik.KFF, ik.INT_LIM), gains):
            for i, value in enumerate(triple):
                v[base + i] = float(value)
        s = self.s
        for i, lim in enumerate(gains[4]):
            integ = float(s[ik.INTEGRAL + i])
            s[ik.INTEGRAL + i] = float(max(-lim, min(lim, integ)))
        self._dt = 0.0  # filter coefficients follow at the next update

    def reset(self) -> None:
        """Clear the integrator and the filters."""
        s = self.s
        s[ik.INTEGRAL] = s[ik.INTEGRAL + 1] = s[ik.INTEGRAL + 2] = 0.0
        self.restart()

    def restart(self) -> None:
        """Clear the filters only (after steps without rate control), keep the integrator."""
        s = self.s
        for i in range(ik.HAS_PREV, ik.RATE_SP):
            s[i] = 0.0

    @property
    def integral(self) -> Vec3:
        """The integrator (normalized torque, FRD)."""
        return vec3(self.s, ik.INTEGRAL)

    @property
    def angular_accel(self) -> Vec3:
        """The filtered rate derivative of the last step (rad/s^2, FRD)."""
        return vec3(self.s, ik.ANGULAR_ACCEL)

    def set_dt(self, dt: float) -> None:
        """The filter coefficients for control steps of dt s (computed here, in Python's math)."""
        self._dt = dt
        v = self.c
        lpf = _butterworth2(1.0 / dt, self.config.accel_cutoff_hz)
        v[ik.HAS_LPF] = 0.0 if lpf is None else 1.0
        for i, value in enumerate(lpf or (0.0,) * 5):
            v[ik.LPF + i] = value
        fc = self.config.yaw_torque_cutoff_hz
        v[ik.YAW_ALPHA] = dt / (dt + 1.0 / (2.0 * math.pi * fc)) if fc > 0.0 else 1.0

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
            self.set_dt(dt)
        torque: Vec3 = ik.rate_torque(self.s, self.c, dt, *rate, *rate_sp, landed, *sat_pos, *sat_neg)
        return torque

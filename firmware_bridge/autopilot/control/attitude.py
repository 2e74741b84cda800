"""Quaternion attitude P controller (PX4's mc_att_control / AttitudeControl): attitude -> body rates.

Quaternions (w, x, y, z) rotate FRD into NED. As PX4, the error is split into a reduced
attitude (the shortest rotation of the thrust axis onto the desired one, so roll and pitch
come first) and a yaw rest, whose angle is scaled by MC_YAW_WEIGHT; the yaw gain is divided by
the weight to keep the yaw response. The rate setpoint is 2 sign(qe_w) qe_xyz times the gains,
plus the yaw-rate feed-forward (about NED down, expressed in FRD), limited per axis to
MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX (deg/s in PX4, rad/s here). The law
itself is inner_kernel.py's compiled `attitude_rates` (docs/speed.md §4).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ...params import DEG
from ..types import Quat, Vec3
from . import inner_kernel as ik
from .vectors import vector


@dataclass(frozen=True)
class AttitudeControlConfig:
    """P gains (1/s), yaw weight [0, 1] and rate limits (rad/s)."""

    roll_p: float
    pitch_p: float
    yaw_p: float
    yaw_weight: float
    roll_rate_max_rad_s: float
    pitch_rate_max_rad_s: float
    yaw_rate_max_rad_s: float


ATTITUDE_PARAMS: Mapping[str, str | tuple[str, float]] = MappingProxyType(
    {
        "roll_p": "MC_ROLL_P",
        "pitch_p": "MC_PITCH_P",
        "yaw_p": "MC_YAW_P",
        "yaw_weight": "MC_YAW_WEIGHT",
        "roll_rate_max_rad_s": ("MC_ROLLRATE_MAX", DEG),
        "pitch_rate_max_rad_s": ("MC_PITCHRATE_MAX", DEG),
        "yaw_rate_max_rad_s": ("MC_YAWRATE_MAX", DEG),
    }
)


class AttitudeControl:
    """Stateless apart from its configuration (the vector `c`, inner_kernel.py's layout)."""

    def __init__(self, config: AttitudeControlConfig):
        self.c = vector(ik.ATT_CONFIG_SIZE)
        self.set_config(config)

    def set_config(self, config: AttitudeControlConfig) -> None:
        self.config = config
        w = min(max(config.yaw_weight, 0.0), 1.0)
        yaw_gain = config.yaw_p / w if w > 1e-4 else config.yaw_p
        limits = (config.roll_rate_max_rad_s, config.pitch_rate_max_rad_s, config.yaw_rate_max_rad_s)
        for i, value in enumerate((w, config.roll_p, config.pitch_p, yaw_gain, *limits)):
            self.c[i] = float(value)

    def update(self, q: Quat, q_sp: Quat, yaw_rate_ff_rad_s: float = 0.0) -> Vec3:
        """Body-rate setpoint (FRD, rad/s) from the attitude q and its setpoint q_sp (FRD -> NED)."""
        rates: Vec3 = ik.attitude_rates(self.c, *q, *q_sp, yaw_rate_ff_rad_s)
        return rates

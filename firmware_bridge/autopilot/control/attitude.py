"""Quaternion attitude P controller (PX4's mc_att_control / AttitudeControl): attitude -> body rates.

Quaternions (w, x, y, z) rotate FRD into NED. As PX4, the error is split into a reduced
attitude (the shortest rotation of the thrust axis onto the desired one, so roll and pitch
come first) and a yaw rest, whose angle is scaled by MC_YAW_WEIGHT; the yaw gain is divided by
the weight to keep the yaw response. The rate setpoint is 2 sign(qe_w) qe_xyz times the gains,
plus the yaw-rate feed-forward (about NED down, expressed in FRD), limited per axis to
MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX (deg/s in PX4, rad/s here).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ...params import DEG
from ..types import Quat, Vec3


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
    """Stateless apart from its configuration."""

    def __init__(self, config: AttitudeControlConfig):
        self.set_config(config)

    def set_config(self, config: AttitudeControlConfig) -> None:
        self.config = config
        w = min(max(config.yaw_weight, 0.0), 1.0)
        self._yaw_w = w
        yaw_gain = config.yaw_p / w if w > 1e-4 else config.yaw_p
        self._gains = (config.roll_p, config.pitch_p, yaw_gain)
        self._limits = (config.roll_rate_max_rad_s, config.pitch_rate_max_rad_s, config.yaw_rate_max_rad_s)

    def update(self, q: Quat, q_sp: Quat, yaw_rate_ff_rad_s: float = 0.0) -> Vec3:
        """Body-rate setpoint (FRD, rad/s) from the attitude q and its setpoint q_sp (FRD -> NED)."""
        qw, qx, qy, qz = q
        dw, dx, dy, dz = q_sp
        n = dw * dw + dx * dx + dy * dy + dz * dz
        if n != 1.0:
            n = 1.0 / math.sqrt(n)
            dw, dx, dy, dz = dw * n, dx * n, dy * n, dz * n
        # thrust axes (body z in NED) of the attitude and of its setpoint
        ex, ey, ez = 2.0 * (qw * qy + qx * qz), 2.0 * (qy * qz - qw * qx), qw * qw - qx * qx - qy * qy + qz * qz
        fx, fy, fz = 2.0 * (dw * dy + dx * dz), 2.0 * (dy * dz - dw * dx), dw * dw - dx * dx - dy * dy + dz * dz
        # qd_red: the shortest rotation from e to f (PX4's Quaternion(src, dst))
        cx, cy, cz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
        dot = ex * fx + ey * fy + ez * fz
        if cx * cx + cy * cy + cz * cz < 1e-10 and dot < 0.0:
            ax, ay, az = abs(ex), abs(ey), abs(ez)
            if ax < ay:
                cx, cy, cz = (0.0, ez, -ey) if ax < az else (ey, -ex, 0.0)
            else:
                cx, cy, cz = (-ez, 0.0, ex) if ay < az else (ey, -ex, 0.0)
            rw = 0.0
        else:
            rw = dot + math.sqrt((ex * ex + ey * ey + ez * ez) * (fx * fx + fy * fy + fz * fz))
        n = 1.0 / math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
        rw, rx, ry, rz = rw * n, cx * n, cy * n, cz * n
        if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
            rw, rx, ry, rz = dw, dx, dy, dz  # opposite thrust axes: full attitude control
        else:  # qd_red *= q: a world-frame tilt correction applied to the current attitude
            rw, rx, ry, rz = (
                rw * qw - rx * qx - ry * qy - rz * qz,
                rw * qx + rx * qw + ry * qz - rz * qy,
                rw * qy - rx * qz + ry * qw + rz * qx,
                rw * qz + rx * qy - ry * qx + rz * qw,
            )
        # the yaw rest q_mix = qd_red^-1 * qd, a rotation about body z, scaled by the yaw weight
        mw = rw * dw + rx * dx + ry * dy + rz * dz
        mz = rw * dz - rx * dy + ry * dx - rz * dw
        if mw < 0.0:
            mw, mz = -mw, -mz
        mw = 1.0 if mw > 1.0 else mw
        mz = -1.0 if mz < -1.0 else 1.0 if mz > 1.0 else mz
        yw = self._yaw_w
        sw, sz = math.cos(yw * math.acos(mw)), math.sin(yw * math.asin(mz))
        # qd = qd_red * (sw, 0, 0, sz)
        tw, tx, ty, tz = rw * sw - rz * sz, rx * sw + ry * sz, ry * sw - rx * sz, rz * sw + rw * sz
        # qe = q^-1 * qd; error vector 2 sign(qe_w) qe_xyz
        ew = qw * tw + qx * tx + qy * ty + qz * tz
        e1 = qw * tx - qx * tw - qy * tz + qz * ty
        e2 = qw * ty + qx * tz - qy * tw - qz * tx
        e3 = qw * tz - qx * ty + qy * tx - qz * tw
        s = 2.0 if ew >= 0.0 else -2.0
        kr, kp, ky = self._gains
        r0, r1, r2 = s * e1 * kr, s * e2 * kp, s * e3 * ky
        if yaw_rate_ff_rad_s == yaw_rate_ff_rad_s and yaw_rate_ff_rad_s != 0.0:
            # NED down in FRD (third row of R) times the yaw rate
            y = yaw_rate_ff_rad_s
            r0 += 2.0 * (qx * qz - qw * qy) * y
            r1 += 2.0 * (qy * qz + qw * qx) * y
            r2 += (qw * qw - qx * qx - qy * qy + qz * qz) * y
        lr, lp, ly = self._limits
        return (
            -lr if r0 < -lr else lr if r0 > lr else r0,
            -lp if r1 < -lp else lp if r1 > lp else r1,
            -ly if r2 < -ly else ly if r2 > ly else r2,
        )

"""Sticks and offboard setpoints from MAVLink: MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED /
_GLOBAL_INT, SET_ATTITUDE_TARGET and SET_ACTUATOR_CONTROL_TARGET, as PX4's mavlink_receiver
reads them, handed to the autopilot as Sticks and setpoints (autopilot/types.py; NED world,
FRD body, SI units). A setpoint with a NaN or infinite value in a field it asks to be used,
an unsupported frame or an impossible mask is dropped (logged, at most once per second per
reason) and nothing changes. A setpoint out of range (autopilot/limits.py, docs/limits.md §4:
a position beyond the envelope around home, a velocity, acceleration or angular rate beyond its
bound) is rejected the same way, counted in `SetpointInputs.out_of_range` and logged with the
count at most once per second: the autopilot keeps the setpoint it had. The command service puts
these handlers in its table.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any, cast

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import geodetic_to_ned
from sitl.rotation import quat_rotate

from ...autopilot.limits import (
    Envelope,
    acceleration_problem,
    altitude_problem,
    envelope_of,
    horizontal_problem,
    rate_problem,
    velocity_problem,
)
from ...autopilot.manual import Sticks
from ...autopilot.types import NAN, NAN3, ActuatorSetpoint, AttitudeSetpoint, Quat, RateSetpoint, TrajectorySetpoint
from ..context import NodeContext, Peer
from .command_params import FRAMES_AMSL, FRAMES_RELATIVE, FRAMES_TERRAIN, LOG_EVERY_US, wrap_pi

logger = logging.getLogger(__name__)

# POSITION_TARGET_TYPEMASK
PT_X, PT_Y, PT_Z = 1, 2, 4
PT_VX, PT_VY, PT_VZ = 8, 16, 32
PT_AX, PT_AY, PT_AZ = 64, 128, 256
PT_FORCE, PT_YAW, PT_YAW_RATE = 512, 1024, 2048
PT_POS, PT_VEL, PT_ACC = PT_X | PT_Y | PT_Z, PT_VX | PT_VY | PT_VZ, PT_AX | PT_AY | PT_AZ
# ATTITUDE_TARGET_TYPEMASK
AT_ROLL_RATE, AT_PITCH_RATE, AT_YAW_RATE = 1, 2, 4
AT_THRUST_BODY, AT_THROTTLE, AT_ATTITUDE = 32, 64, 128


class SetpointInputs:
    """The stick and setpoint handlers; for_us and log_refusal are the command service's."""

    def __init__(self, ctx: NodeContext, for_us: Callable[..., bool], log_refusal: Callable[[str, str, int], None]):
        self.ctx = ctx
        self.ap = ctx.autopilot
        self.for_us = for_us
        self.log_refusal = log_refusal
        self.out_of_range = 0  # setpoints rejected as out of range (docs/limits.md §4)
        self._out_of_range_logged_us: int | None = None
        self._envelope_cache: Envelope | None = None
        self._envelope_us = -1

    def _reject(self, kind: str, reason: str, t_us: int) -> None:
        """An out-of-range setpoint: counted, logged at most once per second, not applied."""
        self.out_of_range += 1
        last = self._out_of_range_logged_us
        if last is None or t_us - last >= LOG_EVERY_US or t_us < last:
            self._out_of_range_logged_us = t_us
            logger.warning("%s rejected: %s (%d out-of-range setpoints so far)", kind, reason, self.out_of_range)

    def _envelope(self, t_us: int) -> Envelope:
        """The envelope around home, built at most once per tick (home moves between ticks only)."""
        if self._envelope_us != t_us or self._envelope_cache is None:
            self._envelope_cache, self._envelope_us = envelope_of(self.ap, fence=False), t_us
        return self._envelope_cache

    def _trajectory_problem(self, t_us: int, pos: tuple, vel: tuple, acc: tuple, yaw_rate: float) -> str | None:
        """Why a trajectory setpoint (local NED, NaN: not given) is out of range, or None."""
        if pos[0] == pos[0] or pos[1] == pos[1] or pos[2] == pos[2]:
            env = self._envelope(t_us)
            why = horizontal_problem(env, pos[0], pos[1]) or altitude_problem(env, pos[2])
            if why:
                return f"position {why}"
        return velocity_problem(vel) or acceleration_problem(acc) or rate_problem((yaw_rate,), "yaw rate")

    def on_manual_control(self, msg: Any, peer: Peer, t_us: int) -> None:
        """x pitch, y roll, r yaw in [-1000, 1000] -> [-1, 1]; z throttle [0, 1000] -> [0, 1].
        As PX4, an axis out of its range (INT16_MAX marks an unused axis) reads as centred;
        a message with no valid axis is dropped."""
        if not self.for_us(int(msg.target)):
            return
        x, y, z, r = int(msg.x), int(msg.y), int(msg.z), int(msg.r)
        valid = (-1000 <= x <= 1000, -1000 <= y <= 1000, 0 <= z <= 1000, -1000 <= r <= 1000)
        if not any(valid):
            self.log_refusal("MANUAL_CONTROL", "no axis in range", t_us)
            return
        self.ap.manual_control(
            Sticks(
                x=x / 1000.0 if valid[0] else 0.0,
                y=y / 1000.0 if valid[1] else 0.0,
                z=z / 1000.0 if valid[2] else 0.5,
                r=r / 1000.0 if valid[3] else 0.0,
            )
        )

    @staticmethod
    def _masked(mask: int, bits: tuple[int, int, int], values: tuple) -> tuple:
        """The values with NaN where the mask ignores them; ValueError if a used one is not finite."""
        out = tuple(NAN if mask & b else float(v) for b, v in zip(bits, values))
        if not all(math.isfinite(v) for b, v in zip(bits, out) if not mask & b):
            raise ValueError("NaN or infinite value")
        return out

    def on_position_target_local(self, msg: Any, peer: Peer, t_us: int) -> None:
        """LOCAL_NED (1): each axis as its mask says. BODY_NED (8): the velocity is forward /
        right / down, rotated by the current yaw, the acceleration by the current attitude
        (each only when none of its three axes is ignored), no position (PX4). Every type mask
        MAVSDK sends (docs/mavsdk.md §8) is covered."""
        kind = "SET_POSITION_TARGET_LOCAL_NED"
        if not self.for_us(int(msg.target_system), int(msg.target_component)):
            return
        mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
        try:
            if frame == mavlink.MAV_FRAME_LOCAL_NED:
                pos = self._masked(mask, (PT_X, PT_Y, PT_Z), (msg.x, msg.y, msg.z))
                vel = self._masked(mask, (PT_VX, PT_VY, PT_VZ), (msg.vx, msg.vy, msg.vz))
                acc = self._masked(mask, (PT_AX, PT_AY, PT_AZ), (msg.afx, msg.afy, msg.afz))
            elif frame == mavlink.MAV_FRAME_BODY_NED:
                est = self.ap.est
                if est is None or not est.attitude_valid:
                    return self.log_refusal(kind, "BODY_NED without an attitude estimate", t_us)
                pos = NAN3
                vel = self._masked(PT_VEL if mask & PT_VEL else 0, (PT_VX, PT_VY, PT_VZ), (msg.vx, msg.vy, msg.vz))
                if vel[0] == vel[0]:
                    cy, sy = math.cos(est.yaw_rad), math.sin(est.yaw_rad)
                    vel = (cy * vel[0] - sy * vel[1], sy * vel[0] + cy * vel[1], vel[2])
                acc = self._masked(PT_ACC if mask & PT_ACC else 0, (PT_AX, PT_AY, PT_AZ), (msg.afx, msg.afy, msg.afz))
                if acc[0] == acc[0]:
                    acc = tuple(quat_rotate(est.quaternion, acc))
            else:
                return self.log_refusal(kind, f"frame {frame} not supported", t_us)
            self._trajectory(kind, t_us, mask, pos, vel, acc, msg)
        except ValueError as e:
            self.log_refusal(kind, str(e), t_us)

    def on_position_target_global(self, msg: Any, peer: Peer, t_us: int) -> None:
        """lat/lon degE7 and alt (frames 0/5 AMSL, 3/6 above home, 10/11 above the flat
        terrain) to local NED around the autopilot's origin, when none of x/y/z is ignored
        (PX4); velocities and accelerations are NED."""
        kind = "SET_POSITION_TARGET_GLOBAL_INT"
        if not self.for_us(int(msg.target_system), int(msg.target_component)):
            return
        mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
        try:
            if mask & PT_POS:
                pos = NAN3
            else:
                lat, lon, alt = int(msg.lat_int) / 1e7, int(msg.lon_int) / 1e7, float(msg.alt)
                if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
                    raise ValueError("invalid position")
                if frame in FRAMES_AMSL:
                    amsl = alt
                elif frame in FRAMES_RELATIVE:
                    home = self.ap.home_status()
                    if not home.set:
                        raise ValueError("relative altitude without a home position")
                    amsl = home.alt_m + alt
                elif frame in FRAMES_TERRAIN:
                    amsl = self.ap.origin.alt_m + alt
                else:
                    raise ValueError(f"frame {frame} not supported")
                pos = cast("tuple[float, float, float]", tuple(geodetic_to_ned(self.ap.origin, lat, lon, amsl)))
            vel = self._masked(mask, (PT_VX, PT_VY, PT_VZ), (msg.vx, msg.vy, msg.vz))
            acc = self._masked(mask, (PT_AX, PT_AY, PT_AZ), (msg.afx, msg.afy, msg.afz))
            self._trajectory(kind, t_us, mask, pos, vel, acc, msg)
        except ValueError as e:
            self.log_refusal(kind, str(e), t_us)

    def _trajectory(self, kind: str, t_us: int, mask: int, pos: tuple, vel: tuple, acc: tuple, msg: Any) -> None:
        yaw, yaw_rate = self._masked(mask, (PT_YAW, PT_YAW_RATE, 0), (msg.yaw, msg.yaw_rate, 0.0))[:2]
        has_acc = any(v == v for v in acc)
        if has_acc and mask & PT_FORCE:
            raise ValueError("force setpoints not supported")
        if not (has_acc or any(v == v for v in pos) or any(v == v for v in vel)):
            raise ValueError("no position, velocity or acceleration")
        why = self._trajectory_problem(t_us, pos, vel, acc, yaw_rate)
        if why:
            return self._reject(kind, why, t_us)
        self.ap.offboard_setpoint(
            TrajectorySetpoint(
                position_ned=pos,
                velocity_ned=vel,
                acceleration_ned=acc,
                yaw_rad=wrap_pi(yaw) if yaw == yaw else NAN,
                yaw_rate_rad_s=yaw_rate,
            )
        )

    def on_attitude_target(self, msg: Any, peer: Peer, t_us: int) -> None:
        """Attitude (q w,x,y,z + thrust 0..1, body yaw rate as feed-forward unless ignored) or,
        with the attitude ignored, body rates (roll and pitch needed; an ignored yaw rate is 0)
        + thrust. Choice: a message that ignores the throttle is dropped (PX4 would fly zero
        thrust), as is one asking for 3D body thrust."""
        kind = "SET_ATTITUDE_TARGET"
        if not self.for_us(int(msg.target_system), int(msg.target_component)):
            return
        mask = int(msg.type_mask)
        if mask & AT_THRUST_BODY:
            return self.log_refusal(kind, "body thrust vector not supported", t_us)
        if mask & AT_THROTTLE:
            return self.log_refusal(kind, "no thrust given", t_us)
        thrust = float(msg.thrust)
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            return self.log_refusal(kind, "thrust not in 0..1", t_us)
        rates = tuple(float(v) for v in (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate))
        if not mask & AT_ATTITUDE:
            q = tuple(float(v) for v in msg.q)
            norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else NAN
            if not abs(norm - 1.0) <= 0.1:
                return self.log_refusal(kind, "quaternion not of unit length", t_us)
            ff = 0.0 if mask & AT_YAW_RATE else rates[2]
            if not math.isfinite(ff):
                return self.log_refusal(kind, "NaN or infinite yaw rate", t_us)
            why = rate_problem((ff,), "yaw rate")
            if why:
                return self._reject(kind, why, t_us)
            self.ap.offboard_setpoint(AttitudeSetpoint(cast("Quat", tuple(v / norm for v in q)), thrust, ff))
            return
        if mask & (AT_ROLL_RATE | AT_PITCH_RATE):
            return self.log_refusal(kind, "neither attitude nor roll and pitch rates", t_us)
        rate = (rates[0], rates[1], 0.0 if mask & AT_YAW_RATE else rates[2])
        if not all(math.isfinite(v) for v in rate):
            return self.log_refusal(kind, "NaN or infinite body rate", t_us)
        why = rate_problem(rate)
        if why:
            return self._reject(kind, why, t_us)
        self.ap.offboard_setpoint(RateSetpoint(rate, thrust))

    def on_actuator_control_target(self, msg: Any, peer: Peer, t_us: int) -> None:
        """Group 0 controls[0..n-1] -> motor 1..n commands (PX4 motor order, n rotors, at most
        the message's 8). The MAVLink range is -1..1 with motors using 0..1 (negative: reverse,
        not supported: clipped to 0). Other groups are ignored."""
        kind = "SET_ACTUATOR_CONTROL_TARGET"
        if not self.for_us(int(msg.target_system), int(msg.target_component)):
            return
        if int(msg.group_mlx) != 0:
            return self.log_refusal(kind, f"group {int(msg.group_mlx)} not used", t_us)
        n = min(self.ap.vehicle_status().num_motors, 8)
        controls = [float(v) for v in list(msg.controls)[:n]]
        if len(controls) < n or not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in controls):
            return self.log_refusal(kind, "controls not in -1..1", t_us)
        self.ap.offboard_setpoint(ActuatorSetpoint(tuple(max(0.0, v) for v in controls)))

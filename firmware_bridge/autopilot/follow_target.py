"""Follow Me (PX4's AUTO.FOLLOW_TARGET): fly at a set distance, angle and height from a moving
target that a ground station reports in FOLLOW_TARGET messages (docs/follow_me.md).

Three parts, as PX4 splits them: `TargetEstimate` filters the reported positions and velocities
(an alpha-beta-gamma filter whose gains come from FLW_TGT_RS, predicted every tick, fused at
most every 0.5 s for position and 0.1 s for velocity, frozen in place when no report came for
3 s); the pure functions `follow_point` and `follow_down` say where the vehicle should be; and
`FollowTask` (a navigator task) flies there with the target's velocity as feed-forward and the
nose on the target. Local NED metres around the estimator origin, seconds, radians inside;
FLW_TGT_FA is in degrees as PX4 stores it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from .navigator import DEG, NavContext, Task
from .types import NAN, NAN3, EstimatedState, TrajectorySetpoint, Vec3

STALE_AFTER_S = 3.0  # no report for this long: the target is lost, its estimate stops moving
POS_FUSION_MIN_S = 0.5  # fuse a position at most this often (GCS repeat the same fix)
VEL_FUSION_MIN_S = 0.1
ACCEL_LIMIT_M_S2 = 20.0  # a sane bound on the estimated target acceleration (2 g)
MOVING_SPEED_M_S = 0.1  # slower than this the target's course is kept, not recomputed
COURSE_FILTER_S = 3.0  # low-pass of the velocity the course is taken from (a stop's overshoot must not flip it)
YAW_MIN_DIST_M = 1.0  # closer than this to the target the yaw is held
MIN_SAFETY_ALT_M = 1.0  # never closer to home's altitude than this (3D tracking of a low target)
TRACK_GAIN_1_S = 0.8  # how fast the setpoint closes the gap to the follow point
ALT_2D, ALT_2D_TERRAIN, ALT_3D = 0, 1, 2  # FLW_TGT_ALT_M


@dataclass(frozen=True)
class TargetFix:
    """One FOLLOW_TARGET report: WGS84 degrees, altitude AMSL (m), velocity NED (m/s, NaN: not
    given), and t_us, the autopilot's time when it arrived (set by `FollowInbox.put`)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    velocity_ned: Vec3 = NAN3
    t_us: int = 0


class FollowInbox:
    """The latest target fix; the MAVLink side puts, the follow task reads."""

    def __init__(self) -> None:
        self.latest: TargetFix | None = None

    def put(self, fix: TargetFix, t_us: int) -> None:
        self.latest = replace(fix, t_us=t_us)


def filter_gains(responsiveness: float) -> tuple[float, float, float, float, float]:
    """(g_p, h_p, k_p, g_v, h_v) of a critically damped alpha-beta-gamma filter for FLW_TGT_RS
    (clamped to 0.1..1; lower is more responsive): position, velocity and acceleration gains of
    a position fusion, then velocity and acceleration gains of a velocity fusion."""
    r = min(max(responsiveness, 0.1), 1.0)
    b = r ** (1.0 / 3.0)
    bv = 0.9 * b  # velocity fused a little more gently
    return 1.0 - b**3, 1.5 * (1.0 - b) ** 2 * (1.0 + b), 0.5 * (1.0 - b) ** 3, 1.0 - bv * bv, (1.0 - bv) ** 2


def _add(a: Vec3, b: Vec3, k: float = 1.0) -> Vec3:
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def _finite(v: Vec3) -> bool:
    return all(math.isfinite(x) for x in v)


class TargetEstimate:
    """The target's position, velocity and acceleration (NED) filtered from its fixes."""

    def __init__(self) -> None:
        self.position: Vec3 | None = None  # None until the first fix
        self.velocity: Vec3 = (0.0, 0.0, 0.0)
        self.acceleration: Vec3 = (0.0, 0.0, 0.0)
        self.last_fix_us = -1
        self._pos_us = self._vel_us = -(10**12)

    def stale(self, t_us: int) -> bool:
        return self.position is None or (t_us - self.last_fix_us) * 1e-6 >= STALE_AFTER_S

    def predict(self, dt: float) -> None:
        if self.position is None:
            return
        self.position = _add(_add(self.position, self.velocity, dt), self.acceleration, 0.5 * dt * dt)
        self.velocity = _add(self.velocity, self.acceleration, dt)

    def fuse(self, t_us: int, position: Vec3, velocity: Vec3, responsiveness: float) -> None:
        """Fuse one fix (position NED; velocity NED or NaN) received at t_us; a repeat is skipped."""
        if t_us <= self.last_fix_us or not _finite(position):
            return
        self.last_fix_us = t_us
        has_vel = _finite(velocity)
        if self.position is None:
            self.position, self.velocity = position, velocity if has_vel else (0.0, 0.0, 0.0)
            self.acceleration = (0.0, 0.0, 0.0)
            self._pos_us = self._vel_us = t_us
            return
        g_p, h_p, k_p, g_v, h_v = filter_gains(responsiveness)
        if (t_us - self._pos_us) * 1e-6 >= POS_FUSION_MIN_S:
            dt = min(max((t_us - self._pos_us) * 1e-6, 1e-3), 20.0)
            self._pos_us = t_us
            inn = (position[0] - self.position[0], position[1] - self.position[1], position[2] - self.position[2])
            self.position = _add(self.position, inn, g_p)
            self.velocity = _add(self.velocity, inn, h_p / dt)
            self.acceleration = _add(self.acceleration, inn, 2.0 * k_p / (dt * dt))
        if has_vel and (t_us - self._vel_us) * 1e-6 >= VEL_FUSION_MIN_S:
            dt = min(max((t_us - self._vel_us) * 1e-6, 1e-3), 20.0)
            self._vel_us = t_us
            inn = (velocity[0] - self.velocity[0], velocity[1] - self.velocity[1], velocity[2] - self.velocity[2])
            self.velocity = _add(self.velocity, inn, g_v)
            self.acceleration = _add(self.acceleration, inn, h_v / dt)
        a = math.sqrt(sum(x * x for x in self.acceleration))
        if a > ACCEL_LIMIT_M_S2:
            self.acceleration = tuple(x * ACCEL_LIMIT_M_S2 / a for x in self.acceleration)  # type: ignore[assignment]

    def freeze(self) -> None:
        """A lost target: keep its last position, stop moving it (PX4's stale estimate)."""
        self.velocity = self.acceleration = (0.0, 0.0, 0.0)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def follow_point(target_ne: tuple[float, float], bearing_rad: float, distance_m: float) -> tuple[float, float]:
    """Where to be (north, east): distance_m from the target along bearing_rad (0 = north,
    clockwise), the bearing being the target's course plus FLW_TGT_FA."""
    return (target_ne[0] + distance_m * math.cos(bearing_rad), target_ne[1] + distance_m * math.sin(bearing_rad))


def follow_down(alt_mode: int, home_down: float, target_down: float, height_m: float) -> float:
    """The down coordinate to fly at: FLW_TGT_HT above home (2D, and 2D + terrain on our flat
    ground) or above the target (3D, when its altitude is known), never lower than
    MIN_SAFETY_ALT_M above home."""
    base = target_down if alt_mode == ALT_3D and math.isfinite(target_down) else home_down
    return min(base - height_m, home_down - MIN_SAFETY_ALT_M)


def step_bearing(current: float, desired: float, max_rate_rad_s: float, dt: float) -> float:
    """Turn the follow bearing toward desired at most max_rate_rad_s (the FLW_TGT_MAX_VEL orbit)."""
    step = max_rate_rad_s * dt
    return wrap_pi(current + max(-step, min(step, wrap_pi(desired - current))))


def _limit(v: tuple[float, float], limit: float) -> tuple[float, float]:
    n = math.hypot(v[0], v[1])
    return v if n <= limit or n == 0.0 else (v[0] * limit / n, v[1] * limit / n)


class FollowTask(Task):
    """AUTO.FOLLOW_TARGET: hover where it is until a target fix comes, then keep the follow
    point (FLW_TGT_DST at FLW_TGT_FA from the target's course, FLW_TGT_HT up), nose on the
    target. A target lost for STALE_AFTER_S: the vehicle holds at the last follow point, in
    this mode, as PX4 does; the ground station switches to Hold (MAVSDK follow_me.stop)."""

    def __init__(self, ctx: NavContext, est: EstimatedState, inbox: FollowInbox, now_us: Callable[[], int]):
        super().__init__(ctx, est)
        self.inbox = inbox
        self.now_us = now_us  # the autopilot's clock (the fixes' t_us are on it)
        self.target = TargetEstimate()
        self.course = NAN  # the target's course (rad), once known
        self.course_vel = (0.0, 0.0)  # the target's NE velocity, low-passed (m/s)
        self.bearing = NAN  # the follow bearing flown now (rad from north, target to vehicle)
        self.sp_pos: Vec3 = est.position_ned
        self.sp_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.hover: Vec3 = est.position_ned

    def _fuse_inbox(self) -> None:
        fix = self.inbox.latest
        if fix is None or fix.t_us <= self.target.last_fix_us:
            return
        n, e, d = self.ctx.item_ned(0, fix.lat_deg, fix.lon_deg, fix.alt_amsl_m)
        if not math.isfinite(d):
            d = self.ctx.home_ned[2]
        self.target.fuse(fix.t_us, (n, e, d), fix.velocity_ned, self.ctx.param("FLW_TGT_RS"))

    def update(self, dt: float, est: EstimatedState) -> TrajectorySetpoint:
        p = self.ctx.param
        self.target.predict(dt)
        self._fuse_inbox()
        tgt = self.target
        if tgt.position is None:  # no target yet: hover
            return self.fly_to(dt, self.hover)
        if tgt.stale(self.now_us()):
            tgt.freeze()
        pos = est.position_ned
        vn, ve = tgt.velocity[0], tgt.velocity[1]
        dist = max(p("FLW_TGT_DST"), 1.0)
        angle = wrap_pi(p("FLW_TGT_FA") * DEG)
        k = min(dt / COURSE_FILTER_S, 1.0)
        cn, ce = self.course_vel
        self.course_vel = cn, ce = cn + (vn - cn) * k, ce + (ve - ce) * k
        if math.hypot(cn, ce) > MOVING_SPEED_M_S:
            self.course = math.atan2(ce, cn)
        if self.bearing != self.bearing:  # first fix: stay on the side the vehicle is on
            self.bearing = math.atan2(pos[1] - tgt.position[1], pos[0] - tgt.position[0])
            if self.course != self.course:
                self.course = wrap_pi(self.bearing - angle)
        self.bearing = step_bearing(self.bearing, self.course + angle, p("FLW_TGT_MAX_VEL") / dist, dt)
        n, e = follow_point((tgt.position[0], tgt.position[1]), self.bearing, dist)
        down = follow_down(int(p("FLW_TGT_ALT_M")), self.ctx.home_ned[2], tgt.position[2], p("FLW_TGT_HT"))
        return self._track(dt, (n, e, down), (vn, ve), est)

    def _track(self, dt: float, goal: Vec3, ff_ne: tuple[float, float], est: EstimatedState) -> TrajectorySetpoint:
        """Slide the setpoint toward goal: the target's velocity plus a gap-closing term, at most
        MPC_XY_VEL_MAX across and MPC_Z_V_AUTO_UP/DN vertically, changed at most MPC_ACC_HOR."""
        p = self.ctx.param
        s = self.sp_pos
        corr = _limit(((goal[0] - s[0]) * TRACK_GAIN_1_S, (goal[1] - s[1]) * TRACK_GAIN_1_S), p("MPC_XY_CRUISE"))
        want = _limit((ff_ne[0] + corr[0], ff_ne[1] + corr[1]), p("MPC_XY_VEL_MAX"))
        vz = max(-p("MPC_Z_V_AUTO_UP"), min(p("MPC_Z_V_AUTO_DN"), (goal[2] - s[2]) * TRACK_GAIN_1_S))
        v0 = self.sp_vel
        dv = _limit((want[0] - v0[0], want[1] - v0[1]), p("MPC_ACC_HOR") * dt)
        dvz = max(-p("MPC_ACC_HOR") * dt, min(p("MPC_ACC_HOR") * dt, vz - v0[2]))
        v = (v0[0] + dv[0], v0[1] + dv[1], v0[2] + dvz)
        self.sp_vel = v
        self.sp_pos = _add(s, v, dt)
        tp = self.target.position
        assert tp is not None
        dn, de = tp[0] - est.position_ned[0], tp[1] - est.position_ned[1]
        if math.hypot(dn, de) > YAW_MIN_DIST_M:
            self.slew_yaw(dt, math.atan2(de, dn))
        self.ref.position, self.ref.velocity = self.sp_pos, v  # a later Hold starts from here
        return TrajectorySetpoint(position_ned=self.sp_pos, velocity_ned=v, yaw_rad=self.yaw)

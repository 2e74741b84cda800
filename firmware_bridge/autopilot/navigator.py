"""The auto modes: what to fly in Takeoff, Hold, Mission, Return, Land and Orbit.

Each mode is a small task with `update(dt, est) -> TrajectorySetpoint`; a task says
when it is finished (`done`) and which mode comes next (`next_mode`), as PX4's
navigator does (takeoff -> Hold, mission end -> Hold, RTL -> land). Positions are
local NED metres around the estimator origin; altitudes in items are converted once,
when the task starts. Parameters are read each tick, so a change applies at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sitl.geodesy import Home, geodetic_to_ned

from .events import Event, HomeChanged, ItemReached, MissionCurrent, MissionFinished, StatusText
from .modes import Mode
from .trajectory import LineReference
from .types import NAN, NAN3, EstimatedState, TrajectorySetpoint, Vec3, trajectory_setpoint

DEG = math.pi / 180.0
_PI = math.pi
_TWO_PI = 2 * math.pi
TAKEOFF_ACCEL_M_S2 = 1.0

# MAV_CMD ids the navigator flies
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH = 16, 17, 19, 20
NAV_LAND, NAV_TAKEOFF, NAV_DELAY, CONDITION_YAW = 21, 22, 93, 115
DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME = 177, 178, 179
NAV_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_DELAY}
FRAMES_AMSL = {0, 5}  # MAV_FRAME_GLOBAL, GLOBAL_INT: altitude above mean sea level


@dataclass
class NavContext:
    """What every task may read: parameters, home, the origin and event output."""

    param: Callable[[str], float]
    origin: Home  # the estimator's NED origin (lat, lon, alt AMSL)
    home_ned: Vec3  # home in local NED (set at arming, or by DO_SET_HOME)
    emit: Callable[[Event], None]  # events for the ground station (events.py)
    cruise_speed: float = NAN  # DO_CHANGE_SPEED / set_current_speed override (m/s), NaN = MPC_XY_CRUISE
    rally_ned: tuple[Vec3, ...] = ()

    def speed_xy(self) -> float:
        v = self.cruise_speed
        return v if v == v and v > 0 else self.param("MPC_XY_CRUISE")

    def item_ned(self, frame: int, lat_deg: float, lon_deg: float, alt_m: float) -> Vec3:
        n, e, _ = geodetic_to_ned(self.origin, lat_deg, lon_deg, self.origin.alt_m)
        return (n, e, self.item_down(frame, alt_m))

    def item_down(self, frame: int, alt_m: float) -> float:
        """An item altitude (m; AMSL or above home by frame) as local NED down (m)."""
        return self.origin.alt_m - alt_m if frame in FRAMES_AMSL else self.home_ned[2] - alt_m


def _yaw_toward(frm: Vec3, to: Vec3, current: float) -> float:
    dn, de = to[0] - frm[0], to[1] - frm[1]
    return math.atan2(de, dn) if dn * dn + de * de > 4.0 else current


def _wrap(a: float) -> float:
    return (a + _PI) % _TWO_PI - _PI


class Task:
    """One auto-mode behaviour. Subclasses implement update()."""

    done = False
    next_mode: Mode | None = None
    hold_target: Vec3 | None = None  # where the next mode's Hold should stay, when done

    def __init__(self, ctx: NavContext, est: EstimatedState):
        self.ctx = ctx
        self.ref = LineReference(est.position_ned, est.velocity_ned)
        self.yaw = est.yaw_rad

    def slew_yaw(self, dt: float, target: float) -> float:
        """Turn the yaw setpoint toward target at most MPC_YAWRAUTO_MAX."""
        if target != target:
            return self.yaw
        step = self.ctx.param("MPC_YAWRAUTO_MAX") * DEG * dt
        yaw = self.yaw
        err = (target - yaw + _PI) % _TWO_PI - _PI  # _wrap, written out
        err = err if err < step else step  # max(-step, min(step, err)), as the comparisons they make
        err = err if err > -step else -step
        self.yaw = yaw = (yaw + err + _PI) % _TWO_PI - _PI
        return yaw

    def fly_to(self, dt: float, target: Vec3, speed_xy: float | None = None) -> TrajectorySetpoint:
        ctx = self.ctx
        p = ctx.param
        ref = self.ref
        pos, vel = ref.step(
            dt,
            target,
            speed_xy or ctx.speed_xy(),
            p("MPC_Z_V_AUTO_UP"),
            p("MPC_Z_V_AUTO_DN"),
            p("MPC_ACC_HOR"),
            p("MPC_JERK_AUTO"),
        )
        return trajectory_setpoint(pos, vel, ref.acceleration, self.yaw)

    def update(self, dt: float, est: EstimatedState) -> TrajectorySetpoint:  # pragma: no cover
        raise NotImplementedError


class HoldTask(Task):
    """AUTO.LOITER: stop and hold (at the braking point), or fly to a reposition target."""

    def __init__(self, ctx, est, target: Vec3 | None = None, speed_xy: float | None = None, yaw: float = NAN):
        super().__init__(ctx, est)
        if target is None:  # brake to a stop and hold where it stopped
            v = est.velocity_ned
            a = ctx.param("MPC_ACC_HOR")
            target = tuple(pi + vi * abs(vi) / (2 * a) for pi, vi in zip(est.position_ned, v))
        self.target = target
        self.speed_xy = speed_xy
        self.yaw_target = yaw
        self.start = est.position_ned

    def update(self, dt, est):
        yaw_goal = (
            self.yaw_target
            if self.yaw_target == self.yaw_target
            else _yaw_toward(est.position_ned, self.target, NAN)
            if not self.ref.at_target(self.target)
            else NAN
        )
        self.slew_yaw(dt, yaw_goal)
        return self.fly_to(dt, self.target, self.speed_xy)


class TakeoffTask(Task):
    """AUTO.TAKEOFF: climb at MPC_TKO_SPEED over the takeoff point, then Hold."""

    def __init__(self, ctx, est, down_target: float):
        super().__init__(ctx, est)
        n, e, d = est.position_ned
        self.target = (n, e, min(down_target, d))
        self.ref = LineReference((n, e, d))

    def update(self, dt, est):
        p = self.ctx.param
        speed = p("MPC_TKO_SPEED")
        # a gentle acceleration: the climb rate eases in and out instead of stopping hard
        pos, vel = self.ref.step(dt, self.target, 1.0, speed, speed, TAKEOFF_ACCEL_M_S2, p("MPC_JERK_AUTO"))
        if self.ref.at_target(self.target) and abs(est.position_ned[2] - self.target[2]) < 0.3:
            self.done, self.next_mode, self.hold_target = True, Mode.AUTO_LOITER, self.target
        return trajectory_setpoint(pos, vel, self.ref.acceleration, self.yaw)


class LandTask(Task):
    """AUTO.LAND: hold the horizontal position, descend at MPC_LAND_SPEED near the ground.

    With no valid horizontal position (GPS lost) it descends level with zero horizontal
    velocity, as PX4's Descend does.
    """

    def __init__(self, ctx, est, target_xy: tuple[float, float] | None = None):
        super().__init__(ctx, est)
        self.target_xy = target_xy or (est.position_ned[0], est.position_ned[1])

    def update(self, dt, est):
        p = self.ctx.param
        agl = self.ctx.home_ned[2] - est.position_ned[2]
        slow, fast = p("MPC_LAND_SPEED"), p("MPC_Z_V_AUTO_DN")
        alt1, alt2 = p("MPC_LAND_ALT1"), p("MPC_LAND_ALT2")
        if agl <= alt2:
            vz = slow
        elif agl >= alt1:
            vz = fast
        else:
            vz = slow + (fast - slow) * (agl - alt2) / max(alt1 - alt2, 1e-6)
        if not est.local_position_valid:
            return TrajectorySetpoint(velocity_ned=(0.0, 0.0, vz), yaw_rad=self.yaw)
        pos, _ = self.ref.step(
            dt, (*self.target_xy, est.position_ned[2]), self.ctx.speed_xy(), 1.0, 1.0, p("MPC_ACC_HOR")
        )
        return trajectory_setpoint((pos[0], pos[1], NAN), (0.0, 0.0, vz), NAN3, self.yaw)


class RtlTask(Task):
    """AUTO.RTL: climb to RTL_RETURN_ALT (unless higher), fly home (or to the closest rally
    point) at cruise speed, descend to RTL_DESCEND_ALT, wait RTL_LAND_DELAY, land."""

    def __init__(self, ctx, est):
        super().__init__(ctx, est)
        p = ctx.param
        pos = est.position_ned
        dest = ctx.home_ned
        for r in ctx.rally_ned:  # closest of home and the rally points
            if math.dist(r[:2], pos[:2]) < math.dist(dest[:2], pos[:2]):
                dest = r
        self.dest = dest
        far = math.dist(dest[:2], pos[:2]) > p("RTL_MIN_DIST")
        return_down = ctx.home_ned[2] - p("RTL_RETURN_ALT")
        self.cruise_down = min(pos[2], return_down) if far else pos[2]
        self.phase = "climb"
        self.land: LandTask | None = None
        self.wait_until = NAN
        self.t = 0.0
        ctx.emit(StatusText(6, "RTL: climbing to return altitude" if far else "RTL: returning"))

    def update(self, dt, est):
        self.t += dt
        pos = est.position_ned
        if self.phase == "climb":
            sp = self.fly_to(dt, (self.ref.position[0], self.ref.position[1], self.cruise_down))
            if (
                self.ref.at_target((self.ref.position[0], self.ref.position[1], self.cruise_down))
                and abs(pos[2] - self.cruise_down) < 1.0
            ):
                self.phase = "return"
            return sp
        if self.phase == "return":
            target = (self.dest[0], self.dest[1], self.cruise_down)
            self.slew_yaw(dt, _yaw_toward(pos, target, NAN))
            sp = self.fly_to(dt, target)
            if self.ref.at_target(target) and math.dist(pos[:2], target[:2]) < self.ctx.param("NAV_ACC_RAD"):
                self.phase = "descend"
            return sp
        if self.phase == "descend":
            down = max(self.cruise_down, self.ctx.home_ned[2] - self.ctx.param("RTL_DESCEND_ALT"))
            target = (self.dest[0], self.dest[1], down)
            sp = self.fly_to(dt, target)
            if self.ref.at_target(target) and abs(pos[2] - down) < 1.0:
                self.phase = "loiter"
                delay = self.ctx.param("RTL_LAND_DELAY")
                self.wait_until = self.t + delay if delay >= 0 else math.inf
            return sp
        if self.phase == "loiter":
            sp = self.fly_to(dt, self.ref.position)
            if self.t >= self.wait_until:
                self.phase = "land"
                self.land = LandTask(self.ctx, est, (self.dest[0], self.dest[1]))
                self.ctx.emit(StatusText(6, "RTL: landing"))
            return sp
        return self.land.update(dt, est)  # type: ignore[union-attr]


class OrbitTask(Task):
    """Orbit a centre at a radius and tangential speed (positive: clockwise from above).

    Yaw behaviour as MAV_CMD_DO_ORBIT p3: 0 nose to centre, 1 hold initial heading,
    2 uncontrolled, 3 along the tangent, 4 as 2 (no RC yaw here).
    """

    def __init__(self, ctx, est, centre: Vec3, radius: float, speed: float, yaw_behaviour: int):
        super().__init__(ctx, est)
        self.centre, self.radius, self.speed = centre, radius, speed
        self.yaw_behaviour = yaw_behaviour
        self.initial_yaw = est.yaw_rad
        p = est.position_ned
        self.angle = math.atan2(p[1] - centre[1], p[0] - centre[0])
        self.approach = True

    def update(self, dt, est):
        c, r = self.centre, self.radius
        on_circle = (c[0] + r * math.cos(self.angle), c[1] + r * math.sin(self.angle), c[2])
        if self.approach:
            sp = self.fly_to(dt, on_circle)
            self.approach = not self.ref.at_target(on_circle)
            return sp
        w = self.speed / r  # clockwise from above is +angle in NED
        self.angle += w * dt
        ca, sa = math.cos(self.angle), math.sin(self.angle)
        pos = (c[0] + r * ca, c[1] + r * sa, c[2])
        vel = (-r * w * sa, r * w * ca, 0.0)
        acc = (-r * w * w * ca, -r * w * w * sa, 0.0)
        yb = self.yaw_behaviour
        if yb == 0:
            yaw = math.atan2(c[1] - pos[1], c[0] - pos[0])
        elif yb == 1:
            yaw = self.initial_yaw
        elif yb == 3:
            yaw = math.atan2(vel[1], vel[0])
        else:
            yaw = NAN
        self.ref.position, self.ref.velocity = pos, vel
        return TrajectorySetpoint(
            position_ned=pos, velocity_ned=vel, acceleration_ned=acc, yaw_rad=yaw if yaw == yaw else est.yaw_rad
        )


class MissionTask(Task):
    """AUTO.MISSION: fly the items in order, with DO_JUMP repeats and events.

    Events: mission_current(seq) when the current item changes, item_reached(seq),
    mission_finished. At the end it hands over to Hold (or the RTL / land of the items).
    """

    def __init__(self, ctx, est, items, start_seq: int, landed: bool):
        super().__init__(ctx, est)
        self.items = items
        self.seq = start_seq
        self.jumps_done: dict[int, int] = {}
        self.sub: Task | None = None
        self.hold_until = NAN
        self.t = 0.0
        self.landed_at_start = landed
        self.reached = False
        self.yaw_goal = NAN
        self.takeoff_for_waypoint = False
        self.land_target: Vec3 = est.position_ned
        self._north_east: dict[int, tuple[float, float]] = {}  # seq -> the item's (north, east), m
        self._waypoint: tuple[int, Vec3, Vec3 | None, float, float] | None = None  # _waypoint_of's, for its item
        self._enter(est)

    def _item_ned(self, item: Any) -> Vec3:
        """ctx.item_ned of the current item, its horizontal projection computed once per item
        (the same numbers each tick; the down part follows home, which DO_SET_HOME may move)."""
        ne = self._north_east.get(self.seq)
        if ne is None:
            n, e, _ = self.ctx.item_ned(item.frame, item.lat_deg, item.lon_deg, item.z)
            ne = self._north_east[self.seq] = (n, e)
        return (ne[0], ne[1], self.ctx.item_down(item.frame, item.z))

    def _waypoint_of(self, item: Any, home: Vec3) -> tuple[int, Vec3, Vec3 | None, float, float]:
        """What a waypoint or loiter item flies to, the same each tick while the item and home are
        (seq, home, its NED or None for here, its down, its yaw or NaN): made once per item and home."""
        target = self._item_ned(item) if (item.x or item.y) else None  # lat_deg or lon_deg, without the division
        yaw_item = item.param4 * DEG if item.command == NAV_WAYPOINT and item.param4 == item.param4 else NAN
        return (self.seq, home, target, self.ctx.item_down(item.frame, item.z), yaw_item)

    def _enter(self, est: EstimatedState) -> None:
        """Start the current item; run non-NAV items at once."""
        self.sub, self.hold_until, self.reached = None, NAN, False
        while self.seq < len(self.items):
            item = self.items[self.seq]
            cmd = item.command
            self.ctx.emit(MissionCurrent(self.seq))
            if cmd == DO_JUMP:
                target, repeat = int(item.param1), int(item.param2)
                done = self.jumps_done.get(self.seq, 0)
                if repeat < 0 or done < repeat:
                    self.jumps_done[self.seq] = done + 1
                    self.seq = target
                else:
                    self.seq += 1
                continue
            if cmd == DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.ctx.cruise_speed = item.param2
                self.seq += 1
                continue
            if cmd == DO_SET_HOME:
                if item.param1 != 1:
                    self.ctx.home_ned = self.ctx.item_ned(item.frame, item.lat_deg, item.lon_deg, item.z)
                else:
                    self.ctx.home_ned = est.position_ned
                self.ctx.emit(HomeChanged())
                self.seq += 1
                continue
            if cmd == CONDITION_YAW:
                target = item.param1 * DEG
                if item.param4:  # relative
                    target = self.yaw + (target if item.param3 >= 0 else -target)
                self.yaw_goal = _wrap(target)
                self.seq += 1
                continue
            break
        if self.seq >= len(self.items):
            self._finish()
            return
        item = self.items[self.seq]
        cmd = item.command
        if cmd == NAV_TAKEOFF or (self.landed_at_start and cmd == NAV_WAYPOINT):
            self.landed_at_start = False
            down = (
                self.ctx.item_ned(item.frame, item.lat_deg, item.lon_deg, item.z)[2]
                if cmd == NAV_TAKEOFF
                else self.ctx.home_ned[2] - self.ctx.param("MIS_TAKEOFF_ALT")
            )
            self.sub = TakeoffTask(self.ctx, est, down)
            self.takeoff_for_waypoint = cmd != NAV_TAKEOFF
        elif cmd == NAV_LAND:
            lat, lon = item.lat_deg, item.lon_deg
            if lat == 0 and lon == 0:  # land where it is
                n, e = est.position_ned[0], est.position_ned[1]
            else:
                n, e, _ = self.ctx.item_ned(item.frame, lat, lon, item.z)
            self.land_target = (n, e, est.position_ned[2])
        elif cmd == NAV_RETURN_TO_LAUNCH:
            self.sub = RtlTask(self.ctx, est)

    def _finish(self) -> None:
        self.ctx.emit(MissionFinished())
        self.done, self.next_mode, self.hold_target = True, Mode.AUTO_LOITER, self.ref.position

    def _advance(self, est: EstimatedState) -> None:
        self.ctx.emit(ItemReached(self.seq))
        self.seq += 1
        self.ref = LineReference(self.ref.position, self.ref.velocity)
        self._enter(est)

    def update(self, dt, est):
        self.t += dt
        sub = self.sub
        if sub is not None and isinstance(sub, (RtlTask, LandTask)):  # also after the finish: stay landed
            return sub.update(dt, est)
        if self.done or self.seq >= len(self.items):
            return self.fly_to(dt, self.ref.position)
        item = self.items[self.seq]
        cmd = item.command
        if sub is not None and isinstance(self.sub, TakeoffTask):
            sp = self.sub.update(dt, est)
            if self.sub.done:
                self.ref = LineReference(sp.position_ned, (0.0, 0.0, 0.0))
                self.yaw = self.sub.yaw
                if self.takeoff_for_waypoint:
                    self.sub = None  # the takeoff was inserted: now fly the waypoint
                else:
                    self._advance(est)
            return sp
        if cmd == NAV_LAND:
            target = self.land_target
            self.slew_yaw(dt, _yaw_toward(est.position_ned, target, NAN))
            sp = self.fly_to(dt, target)
            if self.ref.at_target(target) and math.dist(est.position_ned[:2], target[:2]) < 1.0:
                self.sub = LandTask(self.ctx, est, (target[0], target[1]))
            return sp
        if cmd in (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME):
            home = self.ctx.home_ned
            wp = self._waypoint
            if wp is None or wp[0] != self.seq or wp[1] is not home:
                wp = self._waypoint = self._waypoint_of(item, home)
            fixed = wp[2]
            # no position: here, at the item's altitude
            target = fixed if fixed is not None else (self.ref.position[0], self.ref.position[1], wp[3])
            yaw_item = wp[4]
            goal = yaw_item if yaw_item == yaw_item else self.yaw_goal
            if goal != goal:
                goal = _yaw_toward(est.position_ned, target, NAN)
            self.slew_yaw(dt, goal)
            sp = self.fly_to(dt, target)
            if not self.reached:
                radius = item.param2 if cmd == NAV_WAYPOINT and item.param2 > 0 else self.ctx.param("NAV_ACC_RAD")
                pos = est.position_ned
                if (
                    self.ref.at_target(target)
                    and math.dist(pos[:2], target[:2]) <= radius
                    and abs(pos[2] - target[2]) <= self.ctx.param("NAV_MC_ALT_RAD")
                ):
                    self.reached = True
                    hold = item.param1 if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) else math.inf
                    self.hold_until = self.t + max(hold, 0.0)
            if self.reached and self.t >= self.hold_until and item.autocontinue:
                self.yaw_goal = NAN
                self._advance(est)
            return sp
        if cmd == NAV_DELAY:
            if self.hold_until != self.hold_until:
                self.hold_until = self.t + max(item.param1, 0.0)
            if self.t >= self.hold_until:
                self._advance(est)
            return self.fly_to(dt, self.ref.position)
        self._advance(est)  # anything else validated at upload is a no-op here
        return self.fly_to(dt, self.ref.position)

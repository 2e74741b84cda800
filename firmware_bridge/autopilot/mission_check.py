"""Upload validation of mission, fence and rally lists (MAV_MISSION_RESULT codes) and DO_JUMP resolution.

`validate_mission` lists every problem, `check_mission` raises the first; `Mission` is a validated
list that knows its flight order (DO_JUMP as PX4: see mission_items). `limit_problems` checks a
valid list against the limits around home (limits.py, docs/limits.md §3): it needs the vehicle's
home and parameters, so the mission service calls it at upload, after `validate_mission`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

from sitl.geodesy import Home, geodetic_to_ned

from .limits import (
    MAX_FROM_HOME_M,
    Envelope,
    altitude_problem,
    fence_problem,
    first_waypoint_problem,
    horizontal_problem,
    speed_problem,
)
from .mission_fence import FenceShape, fence_shapes, scan_fence
from .mission_items import (
    AMSL_FRAMES,
    CONDITION_YAW,
    DO_CHANGE_SPEED,
    DO_JUMP,
    DO_SET_HOME,
    ERROR,
    FENCE,
    FENCE_CIRCLES,
    FENCE_POLYGONS,
    GLOBAL_FRAMES,
    INVALID_PARAM1,
    INVALID_PARAM2,
    INVALID_PARAM3,
    INVALID_PARAM4,
    INVALID_PARAM5_X,
    INVALID_PARAM6_Y,
    INVALID_PARAM7,
    INVALID_SEQUENCE,
    MAX_ITEMS,
    MAX_JUMP_CHAIN,
    MISSION,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    NO_SPACE,
    NON_POSITION_FRAMES,
    POSITION_NAV,
    RALLY,
    UNSUPPORTED,
    UNSUPPORTED_FRAME,
    Handling,
    MissionError,
    MissionItem,
    MissionProblem,
    command_name,
    handling,
)

logger = logging.getLogger(__name__)


# ---- validation ----
def is_whole(v: float) -> bool:
    return math.isfinite(v) and float(v).is_integer()


def _check_item(it: MissionItem, n: int, mission_type: int) -> MissionProblem | None:
    s, c, f = it.seq, it.command, it.frame
    how = handling(c, mission_type)
    if how is Handling.UNSUPPORTED:
        kind = {MISSION: "a mission", FENCE: "a fence", RALLY: "rally points"}.get(mission_type, "this list")
        return MissionProblem(s, UNSUPPORTED, f"{command_name(c)} ({c}) is not supported in {kind}")
    positioned = c in POSITION_NAV or mission_type in (FENCE, RALLY) or (c == DO_SET_HOME and it.param1 != 1)
    frames = GLOBAL_FRAMES if positioned else NON_POSITION_FRAMES
    if f not in frames:
        return MissionProblem(
            s,
            UNSUPPORTED_FRAME,
            f"{command_name(c)} cannot use frame {f}; use {', '.join(str(x) for x in sorted(frames))}",
        )
    if positioned:
        if not -900_000_000 <= it.x <= 900_000_000:
            return MissionProblem(s, INVALID_PARAM5_X, f"latitude {it.lat_deg:g} deg is beyond +-90")
        if not -1_800_000_000 <= it.y <= 1_800_000_000:
            return MissionProblem(s, INVALID_PARAM6_Y, f"longitude {it.lon_deg:g} deg is beyond +-180")
        if c not in FENCE_POLYGONS | FENCE_CIRCLES and not math.isfinite(it.z):
            return MissionProblem(s, INVALID_PARAM7, f"altitude {it.z} is not a finite number")
    p1, p2, p3, p4 = it.param1, it.param2, it.param3, it.param4
    if c in (NAV_WAYPOINT, NAV_LOITER_TIME) and not (math.isfinite(p1) and p1 >= 0):
        return MissionProblem(s, INVALID_PARAM1, f"hold time {p1:g} s must be >= 0")
    if c == NAV_WAYPOINT and not (math.isfinite(p2) and p2 >= 0):
        return MissionProblem(s, INVALID_PARAM2, f"acceptance radius {p2:g} m must be >= 0")
    if c in (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND) and math.isinf(p4):
        return MissionProblem(s, INVALID_PARAM4, "yaw must be finite (or NaN to keep it)")
    if c == NAV_DELAY and not (math.isfinite(p1) and p1 >= 0):
        return MissionProblem(s, INVALID_PARAM1, f"delay {p1:g} s must be >= 0 (time-of-day delays are not supported)")
    if c == DO_JUMP:
        if not (is_whole(p1) and 0 <= p1 < n):
            return MissionProblem(s, INVALID_PARAM1, f"DO_JUMP target {p1:g} is not an item 0..{n - 1}")
        if p1 == s:
            return MissionProblem(s, INVALID_PARAM1, "DO_JUMP jumps to itself")
        if not (is_whole(p2) and p2 >= -1):
            return MissionProblem(s, INVALID_PARAM2, f"DO_JUMP repeat count {p2:g} must be a whole number >= -1")
    if c == DO_CHANGE_SPEED and not (math.isfinite(p2) and (p2 >= 0 or p2 in (-1.0, -2.0))):
        return MissionProblem(s, INVALID_PARAM2, f"speed {p2:g} m/s must be >= 0, -1 (keep) or -2 (default)")
    if c == CONDITION_YAW:
        if not math.isfinite(p1):
            return MissionProblem(s, INVALID_PARAM1, "yaw angle must be finite")
        if not (math.isfinite(p2) and p2 >= 0):
            return MissionProblem(s, INVALID_PARAM2, f"yaw rate {p2:g} deg/s must be >= 0")
        if p3 not in (-1.0, 0.0, 1.0):
            return MissionProblem(s, INVALID_PARAM3, f"direction {p3:g} must be -1, 0 or 1")
        if p4 not in (0.0, 1.0):
            return MissionProblem(s, INVALID_PARAM4, f"relative flag {p4:g} must be 0 or 1")
    return None


def _jump_chain(items: Sequence[MissionItem], seq: int, jumps_done: dict[int, int]) -> int | None:
    """From seq, follow DO_JUMPs (counting them in jumps_done) to an item to execute or None at the end."""
    for _ in range(MAX_JUMP_CHAIN):
        if seq >= len(items):
            return None
        it = items[seq]
        if it.command != DO_JUMP:
            return seq
        repeat, done = int(it.param2), jumps_done.get(seq, 0)
        if repeat < 0 or done < repeat:
            jumps_done[seq] = done + 1
            seq = int(it.param1)
        else:
            seq += 1
    raise MissionError(seq, INVALID_PARAM1, f"DO_JUMPs loop more than {MAX_JUMP_CHAIN} times without an item to fly")


def validate_mission(items: Sequence[MissionItem], mission_type: int = MISSION) -> list[MissionProblem]:
    """Every reason to refuse these items at upload (empty: accept). Each unpacks as (seq, result, reason)."""
    items = tuple(items)
    if mission_type not in MAX_ITEMS:
        return [MissionProblem(0, UNSUPPORTED, f"mission type {mission_type} is not supported")]
    limit = MAX_ITEMS[mission_type]
    if len(items) > limit:
        return [MissionProblem(limit, NO_SPACE, f"{len(items)} items do not fit: at most {limit}")]
    problems: list[MissionProblem] = []
    for i, it in enumerate(items):
        if it.seq != i:
            problems.append(MissionProblem(i, INVALID_SEQUENCE, f"item {i} carries seq {it.seq}"))
            continue
        if it.mission_type != mission_type:
            problems.append(
                MissionProblem(i, ERROR, f"item has mission type {it.mission_type}, the list is type {mission_type}")
            )
            continue
        p = _check_item(it, len(items), mission_type)
        if p is not None:
            problems.append(p)
    if problems:
        return problems
    if mission_type == FENCE:
        problems.extend(scan_fence(items)[1])
    elif mission_type == MISSION:
        for it in items:
            if it.command == DO_JUMP:
                try:
                    _jump_chain(items, it.seq, {})
                except MissionError as e:
                    problems.append(MissionProblem(it.seq, e.result, e.reason))
    return problems


def check_mission(items: Sequence[MissionItem], mission_type: int = MISSION) -> None:
    """Raise MissionError for the first reason to refuse the items."""
    problems = validate_mission(items, mission_type)
    if problems:
        p = problems[0]
        raise MissionError(p.seq, p.result, p.reason)


# ---- limits around home (docs/limits.md §3) ----
_FIRST_WAYPOINT = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND})


def limit_problems(
    items: Sequence[MissionItem],
    mission_type: int,
    env: Envelope,
    origin: Home,
    start_ne: tuple[float, float] | None = None,
    mis_dist_1wp_m: float = 0.0,
) -> list[MissionProblem]:
    """The items of a valid list that lie outside the limits, at most one problem each.

    Every position an item carries is checked against the simulator's envelope around home
    (`env`; relative altitudes are above home); a mission's positions also against the geofence
    that `env` holds (DO_SET_HOME aside, as PX4), a DO_CHANGE_SPEED against the speed bound and a
    fence circle's radius against the distance bound. A mission item at latitude = longitude = 0
    is flown where the vehicle is and a NAV_TAKEOFF climbs where it stands: only their altitude is
    checked. The first waypoint (PX4's feasibility check) must be closer than MIS_DIST_1WP to
    start_ne (the vehicle's position; None: not checked). Codes: a horizontal problem is
    INVALID_PARAM5_X or INVALID_PARAM6_Y, whichever axis is the farther off; an altitude
    problem INVALID_PARAM7; a radius or speed the parameter's own."""
    problems: list[MissionProblem] = []
    first_done = start_ne is None
    for it in items:
        p = _item_limit_problem(it, mission_type, env, origin)
        if not first_done and mission_type == MISSION and it.command in _FIRST_WAYPOINT and (it.x or it.y):
            first_done = True
            assert start_ne is not None
            n, e, _ = geodetic_to_ned(origin, it.lat_deg, it.lon_deg, origin.alt_m)
            dn, de = n - start_ne[0], e - start_ne[1]
            why = first_waypoint_problem(math.hypot(dn, de), mis_dist_1wp_m)
            if why and p is None:
                p = MissionProblem(it.seq, _axis_code(dn, de), why)
        if p is not None:
            problems.append(p)
    return problems


def _axis_code(dn: float, de: float) -> int:
    """INVALID_PARAM5_X (latitude) when the north offset is the larger, else INVALID_PARAM6_Y."""
    code: int = INVALID_PARAM6_Y if abs(de) > abs(dn) else INVALID_PARAM5_X
    return code


def _item_limit_problem(it: MissionItem, mission_type: int, env: Envelope, origin: Home) -> MissionProblem | None:
    c, s = it.command, it.seq
    if mission_type == MISSION:
        if c == DO_CHANGE_SPEED:
            why = speed_problem(it.param2)
            return MissionProblem(s, INVALID_PARAM2, why) if why else None
        if not (c in POSITION_NAV or (c == DO_SET_HOME and it.param1 != 1)):
            return None
        horizontal = c != NAV_TAKEOFF and bool(it.x or it.y)
        has_alt, fence = True, c != DO_SET_HOME
    elif mission_type == FENCE:
        if c in FENCE_CIRCLES and not it.param1 <= MAX_FROM_HOME_M:
            why = f"fence circle radius {it.param1:.6g} m beyond the simulator's {MAX_FROM_HOME_M:.0f} m"
            return MissionProblem(s, INVALID_PARAM1, why)
        if c in FENCE_CIRCLES and it.param1 == 0:  # a circle that holds no point: where it is does not matter
            return None
        horizontal, has_alt, fence = True, c not in FENCE_POLYGONS | FENCE_CIRCLES, False
    else:
        horizontal, has_alt, fence = True, True, False
    n, e = env.home_ned[0], env.home_ned[1]
    if horizontal:
        n, e, _ = geodetic_to_ned(origin, it.lat_deg, it.lon_deg, origin.alt_m)
        why = horizontal_problem(env, n, e)
        if why:
            return MissionProblem(s, _axis_code(n - env.home_ned[0], e - env.home_ned[1]), why)
    if not has_alt:
        return None
    down = env.origin_alt_m - (it.z if it.frame in AMSL_FRAMES else env.home_alt_m + it.z)
    why = altitude_problem(env, down)
    if why:
        return MissionProblem(s, INVALID_PARAM7, why)
    if fence:
        why = fence_problem(env, (n, e, down))
        if why:
            level = fence_problem(env, (n, e, env.home_ned[2]))  # the same point at home's altitude
            code = INVALID_PARAM7 if level is None else _axis_code(n - env.home_ned[0], e - env.home_ned[1])
            return MissionProblem(s, code, why)
    return None


@dataclass(frozen=True)
class Mission:
    """A validated list of items of one mission type (MissionError if refused)."""

    items: tuple[MissionItem, ...] = ()
    mission_type: int = MISSION

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", tuple(self.items))
        check_mission(self.items, self.mission_type)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, seq: int) -> MissionItem:
        return self.items[seq]

    def __iter__(self) -> Iterator[MissionItem]:
        return iter(self.items)

    def nav_items(self) -> tuple[MissionItem, ...]:
        """The NAV items the navigator flies, in stored order."""
        return tuple(it for it in self.items if it.is_nav)

    def resolve(self, seq: int, jumps_done: Mapping[int, int]) -> tuple[int | None, dict[int, int]]:
        """The item to execute at seq after following DO_JUMPs (None: past the end), and the new counts."""
        counts = dict(jumps_done)
        return _jump_chain(self.items, seq, counts), counts

    def flight_order(self, start_seq: int = 0) -> Iterator[MissionItem]:
        """The items in the order they execute, DO_JUMPs resolved (endless for repeat -1)."""
        counts: dict[int, int] = {}
        seq = start_seq
        while True:
            at = _jump_chain(self.items, seq, counts)
            if at is None:
                return
            yield self.items[at]
            seq = at + 1

    def fence_shapes(self) -> tuple[FenceShape, ...]:
        return fence_shapes(self.items) if self.mission_type == FENCE else ()

"""Missions, geofences and rally points of the built-in autopilot, and QGroundControl plan files.

Independent of MAVLink bytes: a MissionItem mirrors MISSION_ITEM_INT (x/y are lat/lon in
degE7 for global frames, z metres), and every number of the protocol comes from pymavlink's
common dialect. The mission service turns its items into MissionItems, calls
`validate_mission` (or `check_mission`) and answers MISSION_ACK with the result code.

What a mission (mission_type 0) may hold, by command:
  flown     NAV_WAYPOINT 16, NAV_LOITER_UNLIM 17, NAV_LOITER_TIME 19, NAV_RETURN_TO_LAUNCH 20,
            NAV_LAND 21, NAV_TAKEOFF 22, NAV_DELAY 93, CONDITION_YAW 115, DO_JUMP 177,
            DO_CHANGE_SPEED 178, DO_SET_HOME 179.
  ignored   accepted and skipped, as a PX4 multicopter without camera, gimbal, servos or VTOL
            does: camera, video and gimbal items (2000/2001/2500/2501, 530-534, 1000/1001,
            202-206, 214, 2003), ROI (195-197, 201), DO_SET_SERVO 183 / DO_SET_ACTUATOR 187,
            DO_LAND_START 189 (a marker), DO_VTOL_TRANSITION 3000 (MAVSDK's transition items; a
            quad stays a quad) and every other MAV_CMD_DO_* (QGroundControl wants unknown DO_
            commands accepted rather than the whole upload failed, specs/qgc.md section 6).
  refused   MAV_MISSION_UNSUPPORTED: every other NAV command (the path flown would differ:
            LOITER_TURNS 18, LOITER_TO_ALT 31, SPLINE_WAYPOINT 82, VTOL_TAKEOFF 84, VTOL_LAND 85,
            ...), CONDITION_DELAY/_DISTANCE/_CHANGE_ALT (the timing would differ), DO_JUMP_TAG
            (control flow), fence or rally commands, and anything else.
A fence (mission_type 1) holds NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION 5001/5002
(param1 vertex count, consecutive vertices form one polygon), NAV_FENCE_CIRCLE_INCLUSION/
EXCLUSION 5003/5004 (param1 radius m) and NAV_FENCE_RETURN_POINT 5000 (stored, unused, as
PX4); rally points (mission_type 2) are NAV_RALLY_POINT 5100.

Frames: 3 GLOBAL_RELATIVE_ALT and 6 GLOBAL_RELATIVE_ALT_INT (z above home), 0 GLOBAL and
5 GLOBAL_INT (z AMSL), 2 MISSION for items without a position (RTL, NAV_DELAY, DO_*,
CONDITION_*). Terrain and local frames are refused (MAV_MISSION_UNSUPPORTED_FRAME).

DO_JUMP follows PX4: param1 is the target seq, param2 the repeat count (-1 forever); the
jump is taken while its count is below the repeat count, and counts last for the whole run
(an inner loop is not re-armed by an outer one).
"""

from __future__ import annotations

import json
import logging
import math
import numbers
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.strict_toml import ConfigError, Table

logger = logging.getLogger(__name__)

# ---- protocol numbers (pymavlink common) ----
MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY

FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT
FRAME_RELATIVE = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_RELATIVE_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_MISSION = mavlink.MAV_FRAME_MISSION
GLOBAL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_RELATIVE, FRAME_RELATIVE_INT})
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})
NON_POSITION_FRAMES = GLOBAL_FRAMES | {FRAME_MISSION}

NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
NAV_RETURN_TO_LAUNCH = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = mavlink.MAV_CMD_NAV_LAND
NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY
CONDITION_YAW = mavlink.MAV_CMD_CONDITION_YAW
DO_JUMP = mavlink.MAV_CMD_DO_JUMP
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
DO_SET_HOME = mavlink.MAV_CMD_DO_SET_HOME
FENCE_RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_POLYGON_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_POLYGON_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
FENCE_CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = mavlink.MAV_CMD_NAV_RALLY_POINT

ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
ERROR = mavlink.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
INVALID_PARAM1 = mavlink.MAV_MISSION_INVALID_PARAM1
INVALID_PARAM2 = mavlink.MAV_MISSION_INVALID_PARAM2
INVALID_PARAM3 = mavlink.MAV_MISSION_INVALID_PARAM3
INVALID_PARAM4 = mavlink.MAV_MISSION_INVALID_PARAM4
INVALID_PARAM5_X = mavlink.MAV_MISSION_INVALID_PARAM5_X
INVALID_PARAM6_Y = mavlink.MAV_MISSION_INVALID_PARAM6_Y
INVALID_PARAM7 = mavlink.MAV_MISSION_INVALID_PARAM7
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE

# This autopilot's storage per mission type (PX4's dataman holds similar amounts).
MAX_ITEMS: Mapping[int, int] = {MISSION: 2000, FENCE: 256, RALLY: 64}
MAX_JUMP_CHAIN = 10_000  # DO_JUMPs followed in a row without an item to execute

FLOWN_NAV = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
                       NAV_LAND, NAV_TAKEOFF, NAV_DELAY})
FLOWN = FLOWN_NAV | {CONDITION_YAW, DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME}
POSITION_NAV = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF})
FENCE_POLYGONS = frozenset({FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION})
FENCE_CIRCLES = frozenset({FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION})
FENCE_COMMANDS = FENCE_POLYGONS | FENCE_CIRCLES | {FENCE_RETURN_POINT}


def _commands(*names: str) -> frozenset[int]:
    """MAV_CMD values by name, skipping names an older pymavlink lacks."""
    return frozenset(v for v in (getattr(mavlink, "MAV_CMD_" + n, None) for n in names) if v is not None)


_CMD_NAMES: Mapping[int, str] = {k: e.name for k, e in mavlink.enums["MAV_CMD"].items()}
# Non-DO_ commands QGroundControl or MAVSDK put in plans that a PX4 quad without a camera skips.
IGNORED_NON_DO = _commands(
    "IMAGE_START_CAPTURE", "IMAGE_STOP_CAPTURE", "REQUEST_CAMERA_IMAGE_CAPTURE",
    "VIDEO_START_CAPTURE", "VIDEO_STOP_CAPTURE", "VIDEO_START_STREAMING", "VIDEO_STOP_STREAMING",
    "SET_CAMERA_MODE", "SET_CAMERA_ZOOM", "SET_CAMERA_FOCUS", "SET_CAMERA_SOURCE",
    "CAMERA_TRACK_POINT", "CAMERA_TRACK_RECTANGLE", "CAMERA_STOP_TRACKING",
    "OBLIQUE_SURVEY", "JUMP_TAG")
REFUSED_DO = _commands("DO_JUMP_TAG")  # control flow that skipping would get wrong


class Handling(Enum):
    """What the autopilot does with a command of a mission type."""

    FLOWN = "flown"
    IGNORED = "ignored"  # accepted, skipped in flight
    STORED = "stored"  # fence or rally geometry
    UNSUPPORTED = "unsupported"  # refused at upload


def command_name(command: int) -> str:
    return _CMD_NAMES.get(command, f"MAV_CMD {command}")


def result_name(result: int) -> str:
    e = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return e.name if e is not None else f"MAV_MISSION_RESULT {result}"


def handling(command: int, mission_type: int = MISSION) -> Handling:
    """How a command is treated in a mission, fence or rally list (module docstring)."""
    if mission_type == FENCE:
        return Handling.STORED if command in FENCE_COMMANDS else Handling.UNSUPPORTED
    if mission_type == RALLY:
        return Handling.STORED if command == RALLY_POINT else Handling.UNSUPPORTED
    if mission_type != MISSION:
        return Handling.UNSUPPORTED
    if command in FLOWN:
        return Handling.FLOWN
    if command in REFUSED_DO:
        return Handling.UNSUPPORTED
    if command in IGNORED_NON_DO or _CMD_NAMES.get(command, "").startswith("MAV_CMD_DO_"):
        return Handling.IGNORED
    return Handling.UNSUPPORTED


# ---- items ----
def _nan_normal(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise TypeError(f"MissionItem.{name} must be a number, got {v!r}")
    v = float(v)
    return math.nan if v != v else v


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT. x/y: degE7 ints in global frames (else the raw int params 5/6).

    NaN params are normalised to math.nan, so equal items compare equal.
    """

    seq: int
    frame: int
    command: int
    current: bool = False
    autocontinue: bool = True
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION

    def __post_init__(self) -> None:
        for name in ("seq", "frame", "command", "x", "y", "mission_type"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise TypeError(f"MissionItem.{name} must be an integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("param1", "param2", "param3", "param4", "z"):
            object.__setattr__(self, name, _nan_normal(getattr(self, name), name))
        object.__setattr__(self, "current", bool(self.current))
        object.__setattr__(self, "autocontinue", bool(self.autocontinue))

    @classmethod
    def at(cls, seq: int, command: int, lat_deg: float, lon_deg: float, alt_m: float, *,
           frame: int = FRAME_RELATIVE_INT, mission_type: int = MISSION, **fields: Any) -> "MissionItem":
        """An item at a position in degrees (x/y rounded to degE7)."""
        return cls(seq, frame, command, x=round(lat_deg * 1e7), y=round(lon_deg * 1e7), z=alt_m,
                   mission_type=mission_type, **fields)

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def alt_m(self) -> float:
        return self.z

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    @property
    def alt_is_amsl(self) -> bool:
        """z is AMSL (frames 0/5), not above home (3/6)."""
        return self.frame in AMSL_FRAMES

    @property
    def handling(self) -> Handling:
        return handling(self.command, self.mission_type)

    @property
    def is_nav(self) -> bool:
        """A NAV command the navigator flies (waypoint, loiter, RTL, land, takeoff, delay)."""
        return self.command in FLOWN_NAV and self.mission_type == MISSION


@dataclass(frozen=True)
class MissionProblem:
    """Why an upload is refused: the item (its position in the list), its MAV_MISSION_RESULT and a reason."""

    seq: int
    result: int
    reason: str

    def __iter__(self):  # unpacks as (seq, result, reason)
        return iter((self.seq, self.result, self.reason))

    def __str__(self) -> str:
        return f"item {self.seq}: {self.reason} ({result_name(self.result)})"


class MissionError(ValueError):
    """A refused mission: `seq`, `result` (MAV_MISSION_RESULT) and `reason`."""

    def __init__(self, seq: int, result: int, reason: str):
        super().__init__(str(MissionProblem(seq, result, reason)))
        self.seq, self.result, self.reason = seq, result, reason


# ---- fence geometry ----
@dataclass(frozen=True)
class FencePolygon:
    inclusion: bool
    vertices_deg: tuple[tuple[float, float], ...]  # (lat, lon)
    first_seq: int = 0


@dataclass(frozen=True)
class FenceCircle:
    inclusion: bool
    center_deg: tuple[float, float]  # (lat, lon)
    radius_m: float
    seq: int = 0


FenceShape = FencePolygon | FenceCircle


def _fence_scan(items: Sequence[MissionItem]) -> tuple[list[FenceShape], list[MissionProblem]]:
    shapes: list[FenceShape] = []
    problems: list[MissionProblem] = []
    poly: list[MissionItem] = []
    for it in items:
        c = it.command
        if poly and (c != poly[0].command or it.param1 != poly[0].param1):
            problems.append(MissionProblem(
                it.seq, INVALID_PARAM1,
                f"polygon from item {poly[0].seq} ends after {len(poly)} of {poly[0].param1:g} vertices"))
            poly = []
        if c in FENCE_POLYGONS:
            n = it.param1
            if not poly and not (n == n and n >= 3 and float(n).is_integer()):
                problems.append(MissionProblem(it.seq, INVALID_PARAM1,
                                               f"a fence polygon needs a whole vertex count >= 3, got {n:g}"))
                continue
            poly.append(it)
            if len(poly) == int(n):
                shapes.append(FencePolygon(c == FENCE_POLYGON_INCLUSION,
                                           tuple((p.lat_deg, p.lon_deg) for p in poly), poly[0].seq))
                poly = []
        elif c in FENCE_CIRCLES:
            r = it.param1
            if not (math.isfinite(r) and r > 0):
                problems.append(MissionProblem(it.seq, INVALID_PARAM1,
                                               f"a fence circle needs a radius > 0 m, got {r:g}"))
                continue
            shapes.append(FenceCircle(c == FENCE_CIRCLE_INCLUSION, (it.lat_deg, it.lon_deg), r, it.seq))
    if poly:
        problems.append(MissionProblem(
            poly[-1].seq, INVALID_PARAM1,
            f"polygon from item {poly[0].seq} has {len(poly)} of {poly[0].param1:g} vertices"))
    return shapes, problems


def fence_shapes(items: Sequence[MissionItem]) -> tuple[FenceShape, ...]:
    """The polygons and circles of fence items, in order; MissionError if malformed."""
    shapes, problems = _fence_scan(items)
    if problems:
        p = problems[0]
        raise MissionError(p.seq, p.result, p.reason)
    return tuple(shapes)


# ---- validation ----
def _is_whole(v: float) -> bool:
    return math.isfinite(v) and float(v).is_integer()


def _check_item(it: MissionItem, n: int, mission_type: int) -> MissionProblem | None:
    s, c, f = it.seq, it.command, it.frame
    how = handling(c, mission_type)
    if how is Handling.UNSUPPORTED:
        kind = {MISSION: "a mission", FENCE: "a fence", RALLY: "rally points"}.get(mission_type, "this list")
        return MissionProblem(s, UNSUPPORTED, f"{command_name(c)} ({c}) is not supported in {kind}")
    positioned = (c in POSITION_NAV or mission_type in (FENCE, RALLY)
                  or (c == DO_SET_HOME and it.param1 != 1))
    frames = GLOBAL_FRAMES if positioned else NON_POSITION_FRAMES
    if f not in frames:
        return MissionProblem(s, UNSUPPORTED_FRAME, f"{command_name(c)} cannot use frame {f}; "
                              f"use {', '.join(str(x) for x in sorted(frames))}")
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
        return MissionProblem(s, INVALID_PARAM1,
                              f"delay {p1:g} s must be >= 0 (time-of-day delays are not supported)")
    if c == DO_JUMP:
        if not (_is_whole(p1) and 0 <= p1 < n):
            return MissionProblem(s, INVALID_PARAM1, f"DO_JUMP target {p1:g} is not an item 0..{n - 1}")
        if p1 == s:
            return MissionProblem(s, INVALID_PARAM1, "DO_JUMP jumps to itself")
        if not (_is_whole(p2) and p2 >= -1):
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
            problems.append(MissionProblem(i, ERROR, f"item has mission type {it.mission_type}, "
                                                      f"the list is type {mission_type}"))
            continue
        p = _check_item(it, len(items), mission_type)
        if p is not None:
            problems.append(p)
    if problems:
        return problems
    if mission_type == FENCE:
        problems.extend(_fence_scan(items)[1])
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
        seq: int | None = start_seq
        while True:
            seq = _jump_chain(self.items, seq, counts)
            if seq is None:
                return
            yield self.items[seq]
            seq += 1

    def fence_shapes(self) -> tuple[FenceShape, ...]:
        return fence_shapes(self.items) if self.mission_type == FENCE else ()


# ---- QGroundControl plan files ----
PLAN_FILE_VERSION = 1
PLAN_MISSION_VERSION = 2
PLAN_GEOFENCE_VERSION = 2
PLAN_RALLY_VERSION = 2
EXPANDED_COMPLEX_TYPES = ("survey",)  # complex items whose generated items we fly
MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4
MAV_TYPE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR  # the .plan's vehicleType unless told (MAV_TYPE)


class PlanError(ConfigError):
    """A bad plan file; the message names the file and the JSON path (result: MAV_MISSION_RESULT or None)."""

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class PlanFile:
    """A QGroundControl plan as the vehicle sees it: items numbered for upload (home dropped)."""

    mission: tuple[MissionItem, ...] = ()
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    home: tuple[float, float, float] | None = None  # planned home (lat deg, lon deg, alt m AMSL)
    source: str = field(default="<memory>", compare=False)


def _params(t: Table) -> list[float]:
    v = t.raw("params")
    if not isinstance(v, list) or len(v) != 7:
        raise t.fail("params", f"expected 7 numbers or nulls, got {v!r}")
    out = []
    for i, p in enumerate(v):
        if p is None:
            out.append(math.nan)
        elif isinstance(p, bool) or not isinstance(p, (int, float)):
            raise t.fail(f"params[{i}]", f"expected a number or null, got {p!r}")
        else:
            out.append(float(p))
    return out


def _latlon_list(t: Table, key: str, n: int) -> list[tuple[float, ...]]:
    v = t.raw(key)
    if not isinstance(v, list):
        raise t.fail(key, f"expected a list of [lat, lon{', alt' if n == 3 else ''}], got {v!r}")
    out = []
    for i, p in enumerate(v):
        if (not isinstance(p, list) or len(p) != n
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)):
            raise t.fail(f"{key}[{i}]", f"expected {n} finite numbers, got {p!r}")
        out.append(tuple(float(x) for x in p))
    return out


def _degE7(deg: float) -> int:
    return round(deg * 1e7) if math.isfinite(deg) else 0


def _raw_int(v: float) -> int:
    return int(v) if math.isfinite(v) else 0


class _Simple:
    """A SimpleItem read from the file, before DO_JUMP targets are resolved."""

    def __init__(self, t: Table, path: str):
        self.path = path
        self.table = t
        self.command = t.integer("command")
        self.frame = t.integer("frame")
        self.params = _params(t)
        self.autocontinue = t.boolean("autoContinue", True)
        self.jump_id = t.integer("doJumpId") if t.has("doJumpId") else None
        if self.frame in GLOBAL_FRAMES and self.command in POSITION_NAV:
            for i in (4, 5, 6):
                if not math.isfinite(self.params[i]):
                    raise t.fail(f"params[{i}]", f"{command_name(self.command)} needs a "
                                 f"{('latitude', 'longitude', 'altitude')[i - 4]}, got null")


def _read_mission_items(t: Table) -> list[_Simple]:
    out: list[_Simple] = []
    for it in t.tables("items"):
        kind = it.text("type")
        where = f"{t.source}: {it.where}"
        if kind == "SimpleItem":
            out.append(_Simple(it, it.where))
        elif kind == "ComplexItem":
            ctype = it.text("complexItemType")
            if ctype not in EXPANDED_COMPLEX_TYPES:
                raise PlanError(f"{where}: complex item '{ctype}' is not supported "
                                f"(only {', '.join(EXPANDED_COMPLEX_TYPES)} is expanded); "
                                f"replace it with waypoints", UNSUPPORTED)
            transect = it.table("TransectStyleComplexItem")
            inner = transect.tables("Items", [])
            if not inner:
                raise PlanError(f"{t.source}: {transect.key('Items')}: the survey holds no generated items "
                                f"(QGroundControl writes them on save: open and save the plan there)")
            for sub in inner:
                out.append(_Simple(sub, sub.where))
        else:
            raise it.fail("type", f"expected 'SimpleItem' or 'ComplexItem', got {kind!r}")
    return out


def _mission_from(simples: list[_Simple], source: str) -> tuple[MissionItem, ...]:
    ids: dict[int, int] = {}
    any_ids = any(s.jump_id is not None for s in simples)
    for seq, s in enumerate(simples):
        jid = s.jump_id if any_ids else seq + 1
        if jid is None:
            continue
        if jid in ids:
            raise s.table.fail("doJumpId", f"{jid} repeats item {ids[jid]}'s")
        ids[jid] = seq
    items = []
    for seq, s in enumerate(simples):
        p = list(s.params)
        if s.command == DO_JUMP:
            target = p[0]
            if not _is_whole(target) or int(target) not in ids:
                raise PlanError(f"{source}: {s.path}.params[0]: DO_JUMP target doJumpId {target:g} "
                                f"matches no item", INVALID_PARAM1)
            p[0] = float(ids[int(target)])
        glob = s.frame in GLOBAL_FRAMES
        items.append(MissionItem(
            seq, s.frame, s.command, current=seq == 0, autocontinue=s.autocontinue,
            param1=p[0], param2=p[1], param3=p[2], param4=p[3],
            x=_degE7(p[4]) if glob else _raw_int(p[4]), y=_degE7(p[5]) if glob else _raw_int(p[5]),
            z=p[6], mission_type=MISSION))
    return tuple(items)


def _fence_from(t: Table) -> tuple[tuple[MissionItem, ...], list[str]]:
    items: list[MissionItem] = []
    paths: list[str] = []
    for poly in t.tables("polygons", []):
        inclusion = poly.boolean("inclusion", True)
        vertices = _latlon_list(poly, "polygon", 2)
        cmd = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
        for i, (lat, lon) in enumerate(vertices):
            items.append(MissionItem.at(len(items), cmd, lat, lon, 0.0, frame=FRAME_GLOBAL, mission_type=FENCE,
                                        autocontinue=False, param1=float(len(vertices))))
            paths.append(f"{poly.where}.polygon[{i}]")
    for circ in t.tables("circles", []):
        inclusion = circ.boolean("inclusion", True)
        c = circ.table("circle")
        lat, lon = c.vec("center", 2)
        radius = c.number("radius")
        cmd = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
        items.append(MissionItem.at(len(items), cmd, lat, lon, 0.0, frame=FRAME_GLOBAL, mission_type=FENCE,
                                    autocontinue=False, param1=radius))
        paths.append(f"{circ.where}.circle")
    if t.has("breachReturn"):
        lat, lon, alt = t.vec("breachReturn", 3)
        items.append(MissionItem.at(len(items), FENCE_RETURN_POINT, lat, lon, alt, frame=FRAME_RELATIVE,
                                    mission_type=FENCE, autocontinue=False))
        paths.append(t.key("breachReturn"))
    return tuple(items), paths


def _version(t: Table, key: str, want: int, what: str) -> None:
    v = t.integer(key)
    if v != want:
        raise t.fail(key, f"{what} version {v} is not supported (QGroundControl writes {want})")


def parse_plan(text_or_path: str | Path, *, source: str | None = None, validate: bool = True) -> PlanFile:
    """Read a QGroundControl .plan (JSON text or a path). Bad files raise PlanError naming the
    file and the JSON path; with validate, items the autopilot would refuse do too."""
    if isinstance(text_or_path, Path) or str(text_or_path).lstrip()[:1] not in ("{", "["):
        path = Path(text_or_path)
        source = source or str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise PlanError(f"{source}: cannot read: {e}") from None
    else:
        text, source = str(text_or_path), source or "<string>"
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise PlanError(f"{source}: not valid JSON: {e}") from None
    top = Table(data, source, "", PlanError)
    if top.text("fileType") != "Plan":
        raise top.fail("fileType", f"expected 'Plan', got {top.data['fileType']!r}")
    _version(top, "version", PLAN_FILE_VERSION, "plan file")
    m = top.table("mission")
    _version(m, "version", PLAN_MISSION_VERSION, "mission")
    home = m.vec3("plannedHomePosition") if m.has("plannedHomePosition") else None
    simples = _read_mission_items(m)
    mission = _mission_from(simples, source)
    mission_paths = [s.path for s in simples]
    fence: tuple[MissionItem, ...] = ()
    fence_paths: list[str] = []
    if top.has("geoFence"):
        g = top.table("geoFence")
        _version(g, "version", PLAN_GEOFENCE_VERSION, "geoFence")
        fence, fence_paths = _fence_from(g)
    rally: list[MissionItem] = []
    rally_paths: list[str] = []
    if top.has("rallyPoints"):
        r = top.table("rallyPoints")
        _version(r, "version", PLAN_RALLY_VERSION, "rallyPoints")
        for i, (lat, lon, alt) in enumerate(_latlon_list(r, "points", 3)):
            rally.append(MissionItem.at(i, RALLY_POINT, lat, lon, alt, frame=FRAME_RELATIVE, mission_type=RALLY,
                                        autocontinue=False))
            rally_paths.append(f"{r.where}.points[{i}]")
    plan = PlanFile(mission, fence, tuple(rally), home, source)
    if validate:
        for items, mtype, paths in ((plan.mission, MISSION, mission_paths), (plan.fence, FENCE, fence_paths),
                                    (plan.rally, RALLY, rally_paths)):
            problems = validate_mission(items, mtype)
            if problems:
                p = problems[0]
                where = paths[p.seq] if 0 <= p.seq < len(paths) else ("mission.items" if mtype == MISSION else
                                                                      "geoFence" if mtype == FENCE else "rallyPoints")
                raise PlanError(f"{source}: {where}: {p.reason} ({result_name(p.result)})", p.result)
    n_ignored = sum(1 for it in plan.mission if it.handling is Handling.IGNORED)
    if n_ignored:
        logger.info("%s: %d mission items are accepted but ignored (camera, gimbal, servo, VTOL, ...)",
                    source, n_ignored)
    return plan


def _json_number(v: float) -> float | None:
    return v if math.isfinite(v) else None  # QGroundControl writes NaN as null


def _simple_json(it: MissionItem) -> dict[str, Any]:
    glob = it.frame in GLOBAL_FRAMES
    p1 = it.param1 + 1 if it.command == DO_JUMP else it.param1  # targets are doJumpIds (seq + 1)
    x, y = (it.lat_deg, it.lon_deg) if glob else (it.x, it.y)
    return {"autoContinue": it.autocontinue, "command": it.command, "doJumpId": it.seq + 1, "frame": it.frame,
            "params": [_json_number(v) for v in (p1, it.param2, it.param3, it.param4)] + [x, y, _json_number(it.z)],
            "type": "SimpleItem"}


def to_plan(plan: PlanFile, path: str | Path | None = None, vehicle_type: int = MAV_TYPE_QUADROTOR) -> str:
    """The plan as QGroundControl .plan JSON (written to path if given). Surveys come back as
    their simple items; fence polygons are written before circles, as QGroundControl uploads them.
    vehicle_type: the MAV_TYPE QGroundControl records as the plan's vehicleType (the vehicle's
    MAV_TYPE parameter: 2 quad, 13 hexa, 14 octo, 15 tricopter)."""
    home = plan.home
    if home is None:
        first = next((it for it in plan.mission if it.frame in GLOBAL_FRAMES and (it.x or it.y)), None)
        home = (first.lat_deg, first.lon_deg, 0.0) if first is not None else (0.0, 0.0, 0.0)
    polygons, circles = [], []
    breach = None
    for shape in fence_shapes(plan.fence):
        if isinstance(shape, FencePolygon):
            polygons.append({"inclusion": shape.inclusion, "polygon": [list(v) for v in shape.vertices_deg],
                             "version": 1})
        else:
            circles.append({"circle": {"center": list(shape.center_deg), "radius": shape.radius_m},
                            "inclusion": shape.inclusion, "version": 1})
    for it in plan.fence:
        if it.command == FENCE_RETURN_POINT:
            breach = [it.lat_deg, it.lon_deg, it.z]
    geofence: dict[str, Any] = {"circles": circles, "polygons": polygons, "version": PLAN_GEOFENCE_VERSION}
    if breach is not None:
        geofence["breachReturn"] = breach
    points = []
    for it in plan.rally:
        if it.alt_is_amsl:
            raise ValueError(f"rally point {it.seq} has an AMSL altitude; a plan holds altitudes above home")
        points.append([it.lat_deg, it.lon_deg, it.z])
    doc = {
        "fileType": "Plan",
        "geoFence": geofence,
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15, "firmwareType": MAV_AUTOPILOT_PX4, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
            "items": [_simple_json(it) for it in plan.mission],
            "plannedHomePosition": list(home), "vehicleType": int(vehicle_type), "version": PLAN_MISSION_VERSION,
        },
        "rallyPoints": {"points": points, "version": PLAN_RALLY_VERSION},
        "version": PLAN_FILE_VERSION,
    }
    text = json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n"
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text

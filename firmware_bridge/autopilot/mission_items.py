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
            commands accepted rather than the whole upload failed, docs/qgc.md §6).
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

import logging
import math
import numbers
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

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

FLOWN_NAV = frozenset(
    {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_DELAY}
)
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
    "IMAGE_START_CAPTURE",
    "IMAGE_STOP_CAPTURE",
    "REQUEST_CAMERA_IMAGE_CAPTURE",
    "VIDEO_START_CAPTURE",
    "VIDEO_STOP_CAPTURE",
    "VIDEO_START_STREAMING",
    "VIDEO_STOP_STREAMING",
    "SET_CAMERA_MODE",
    "SET_CAMERA_ZOOM",
    "SET_CAMERA_FOCUS",
    "SET_CAMERA_SOURCE",
    "CAMERA_TRACK_POINT",
    "CAMERA_TRACK_RECTANGLE",
    "CAMERA_STOP_TRACKING",
    "OBLIQUE_SURVEY",
    "JUMP_TAG",
)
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
    def at(
        cls,
        seq: int,
        command: int,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        *,
        frame: int = FRAME_RELATIVE_INT,
        mission_type: int = MISSION,
        **fields: Any,
    ) -> MissionItem:
        """An item at a position in degrees (x/y rounded to degE7)."""
        return cls(
            seq,
            frame,
            command,
            x=round(lat_deg * 1e7),
            y=round(lon_deg * 1e7),
            z=alt_m,
            mission_type=mission_type,
            **fields,
        )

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

    def __iter__(self) -> Iterator[int | str]:  # unpacks as (seq, result, reason)
        return iter((self.seq, self.result, self.reason))

    def __str__(self) -> str:
        return f"item {self.seq}: {self.reason} ({result_name(self.result)})"


class MissionError(ValueError):
    """A refused mission: `seq`, `result` (MAV_MISSION_RESULT) and `reason`."""

    def __init__(self, seq: int, result: int, reason: str):
        super().__init__(str(MissionProblem(seq, result, reason)))
        self.seq, self.result, self.reason = seq, result, reason

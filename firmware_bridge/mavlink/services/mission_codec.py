"""MISSION_ITEM / MISSION_ITEM_INT to and from the autopilot's MissionItem, as PX4 converts them.

Kept apart from the transfer state machines (mission.py) so that those deal only in whole
items: here float degrees become degE7 (non-finite: INT32_MAX, which validation refuses),
values are clamped to what the MAVLink fields carry, and frames are reported as PX4 reports
them (relative altitude as 6 in MISSION_ITEM_INT, 3 in MISSION_ITEM; AMSL as 5 / 0).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.mission import (
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_RELATIVE,
    FRAME_RELATIVE_INT,
    GLOBAL_FRAMES,
    MissionItem,
)

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_FLOAT32_MAX = 3.4028234663852886e38
_TO_INT_FRAME = {FRAME_RELATIVE: FRAME_RELATIVE_INT, FRAME_GLOBAL: FRAME_GLOBAL_INT}
_TO_FLOAT_FRAME = {FRAME_RELATIVE_INT: FRAME_RELATIVE, FRAME_GLOBAL_INT: FRAME_GLOBAL}


def _i32(v: int) -> int:
    return max(_INT32_MIN, min(_INT32_MAX, int(v)))


def _f32(v: float) -> float:
    """A float a MAVLink float field can carry (huge values become +-inf, NaN stays)."""
    v = float(v)
    return math.copysign(math.inf, v) if math.isfinite(v) and abs(v) > _FLOAT32_MAX else v


def _deg_to_e7(v: float) -> int:
    """Float MISSION_ITEM degrees to degE7; non-finite -> INT32_MAX, beyond any latitude, so
    a positioned item is refused by validation."""
    v = float(v)
    return _i32(round(v * 1e7)) if math.isfinite(v) else _INT32_MAX


def _float_to_int(v: float) -> int:
    v = float(v)
    return _i32(round(v)) if math.isfinite(v) else 0


def decode_item(msg: Any, seq: int, mission_type: int, int_msg: bool) -> tuple[MissionItem, bool]:
    """Item `seq` of a `mission_type` list from a MISSION_ITEM_INT (int_msg) or MISSION_ITEM,
    and whether it is a float item in a frame that needs MISSION_ITEM_INT (5/6, PX4 refuses)."""
    frame, command = int(msg.frame), int(msg.command)
    bad_frame = False
    if int_msg:
        x, y = int(msg.x), int(msg.y)
    elif frame in GLOBAL_FRAMES:
        bad_frame = frame not in (FRAME_GLOBAL, FRAME_RELATIVE)  # PX4: INT frames need MISSION_ITEM_INT
        x, y = _deg_to_e7(msg.x), _deg_to_e7(msg.y)
    else:
        x, y = _float_to_int(msg.x), _float_to_int(msg.y)
    item = MissionItem(
        seq,
        frame,
        command,
        current=bool(msg.current),
        autocontinue=bool(msg.autocontinue),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=x,
        y=y,
        z=float(msg.z),
        mission_type=mission_type,
    )
    return item, bad_frame


def encode_item(
    mav: mavlink.MAVLink,
    sysid: int,
    compid: int,
    seq: int,
    it: MissionItem,
    mission_type: int,
    current: bool,
    int_mode: bool,
) -> Any:
    """Item `it` as MISSION_ITEM_INT (int_mode) or MISSION_ITEM number `seq`, to sysid/compid."""
    params = (_f32(it.param1), _f32(it.param2), _f32(it.param3), _f32(it.param4))
    if int_mode:
        frame = _TO_INT_FRAME.get(it.frame, it.frame)
        return mav.mission_item_int_encode(
            sysid,
            compid,
            seq,
            frame,
            it.command,
            int(current),
            int(bool(it.autocontinue)),
            *params,
            _i32(it.x),
            _i32(it.y),
            _f32(it.z),
            mission_type,
        )
    frame = _TO_FLOAT_FRAME.get(it.frame, it.frame)
    if frame in GLOBAL_FRAMES:
        x, y = it.x / 1e7, it.y / 1e7
    else:
        x, y = float(it.x), float(it.y)
    return mav.mission_item_encode(
        sysid,
        compid,
        seq,
        frame,
        it.command,
        int(current),
        int(bool(it.autocontinue)),
        *params,
        _f32(x),
        _f32(y),
        _f32(it.z),
        mission_type,
    )

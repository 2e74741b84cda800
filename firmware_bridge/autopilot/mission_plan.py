"""QGroundControl plan files (.plan JSON) read into and written from mission, fence and rally items.

Plan coordinates are degrees and metres; a bad file is a PlanError naming the file and the JSON path.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.strict_toml import ConfigError, Table

from .mission_check import is_whole, validate_mission
from .mission_fence import FencePolygon, fence_shapes
from .mission_items import (
    DO_JUMP,
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FRAME_GLOBAL,
    FRAME_RELATIVE,
    GLOBAL_FRAMES,
    INVALID_PARAM1,
    MISSION,
    POSITION_NAV,
    RALLY,
    RALLY_POINT,
    UNSUPPORTED,
    Handling,
    MissionItem,
    command_name,
    result_name,
)

logger = logging.getLogger(__name__)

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
        if (
            not isinstance(p, list)
            or len(p) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)
        ):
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
                    raise t.fail(
                        f"params[{i}]",
                        f"{command_name(self.command)} needs a "
                        f"{('latitude', 'longitude', 'altitude')[i - 4]}, got null",
                    )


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
                raise PlanError(
                    f"{where}: complex item '{ctype}' is not supported "
                    f"(only {', '.join(EXPANDED_COMPLEX_TYPES)} is expanded); "
                    f"replace it with waypoints",
                    UNSUPPORTED,
                )
            transect = it.table("TransectStyleComplexItem")
            inner = transect.tables("Items", [])
            if not inner:
                raise PlanError(
                    f"{t.source}: {transect.key('Items')}: the survey holds no generated items "
                    f"(QGroundControl writes them on save: open and save the plan there)"
                )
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
            if not is_whole(target) or int(target) not in ids:
                raise PlanError(
                    f"{source}: {s.path}.params[0]: DO_JUMP target doJumpId {target:g} matches no item", INVALID_PARAM1
                )
            p[0] = float(ids[int(target)])
        glob = s.frame in GLOBAL_FRAMES
        items.append(
            MissionItem(
                seq,
                s.frame,
                s.command,
                current=seq == 0,
                autocontinue=s.autocontinue,
                param1=p[0],
                param2=p[1],
                param3=p[2],
                param4=p[3],
                x=_degE7(p[4]) if glob else _raw_int(p[4]),
                y=_degE7(p[5]) if glob else _raw_int(p[5]),
                z=p[6],
                mission_type=MISSION,
            )
        )
    return tuple(items)


def _fence_from(t: Table) -> tuple[tuple[MissionItem, ...], list[str]]:
    items: list[MissionItem] = []
    paths: list[str] = []
    for poly in t.tables("polygons", []):
        inclusion = poly.boolean("inclusion", True)
        vertices = _latlon_list(poly, "polygon", 2)
        cmd = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
        for i, (lat, lon) in enumerate(vertices):
            items.append(
                MissionItem.at(
                    len(items),
                    cmd,
                    lat,
                    lon,
                    0.0,
                    frame=FRAME_GLOBAL,
                    mission_type=FENCE,
                    autocontinue=False,
                    param1=float(len(vertices)),
                )
            )
            paths.append(f"{poly.where}.polygon[{i}]")
    for circ in t.tables("circles", []):
        inclusion = circ.boolean("inclusion", True)
        c = circ.table("circle")
        lat, lon = c.vec("center", 2)
        radius = c.number("radius")
        cmd = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
        items.append(
            MissionItem.at(
                len(items),
                cmd,
                lat,
                lon,
                0.0,
                frame=FRAME_GLOBAL,
                mission_type=FENCE,
                autocontinue=False,
                param1=radius,
            )
        )
        paths.append(f"{circ.where}.circle")
    if t.has("breachReturn"):
        lat, lon, alt = t.vec("breachReturn", 3)
        items.append(
            MissionItem.at(
                len(items),
                FENCE_RETURN_POINT,
                lat,
                lon,
                alt,
                frame=FRAME_RELATIVE,
                mission_type=FENCE,
                autocontinue=False,
            )
        )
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
            rally.append(
                MissionItem.at(
                    i, RALLY_POINT, lat, lon, alt, frame=FRAME_RELATIVE, mission_type=RALLY, autocontinue=False
                )
            )
            rally_paths.append(f"{r.where}.points[{i}]")
    plan = PlanFile(mission, fence, tuple(rally), home, source)
    if validate:
        for items, mtype, paths in (
            (plan.mission, MISSION, mission_paths),
            (plan.fence, FENCE, fence_paths),
            (plan.rally, RALLY, rally_paths),
        ):
            problems = validate_mission(items, mtype)
            if problems:
                p = problems[0]
                where = (
                    paths[p.seq]
                    if 0 <= p.seq < len(paths)
                    else ("mission.items" if mtype == MISSION else "geoFence" if mtype == FENCE else "rallyPoints")
                )
                raise PlanError(f"{source}: {where}: {p.reason} ({result_name(p.result)})", p.result)
    n_ignored = sum(1 for it in plan.mission if it.handling is Handling.IGNORED)
    if n_ignored:
        logger.info(
            "%s: %d mission items are accepted but ignored (camera, gimbal, servo, VTOL, ...)", source, n_ignored
        )
    return plan


def _json_number(v: float) -> float | None:
    return v if math.isfinite(v) else None  # QGroundControl writes NaN as null


def _simple_json(it: MissionItem) -> dict[str, Any]:
    glob = it.frame in GLOBAL_FRAMES
    p1 = it.param1 + 1 if it.command == DO_JUMP else it.param1  # targets are doJumpIds (seq + 1)
    x, y = (it.lat_deg, it.lon_deg) if glob else (it.x, it.y)
    return {
        "autoContinue": it.autocontinue,
        "command": it.command,
        "doJumpId": it.seq + 1,
        "frame": it.frame,
        "params": [_json_number(v) for v in (p1, it.param2, it.param3, it.param4)] + [x, y, _json_number(it.z)],
        "type": "SimpleItem",
    }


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
            polygons.append(
                {"inclusion": shape.inclusion, "polygon": [list(v) for v in shape.vertices_deg], "version": 1}
            )
        else:
            circles.append(
                {
                    "circle": {"center": list(shape.center_deg), "radius": shape.radius_m},
                    "inclusion": shape.inclusion,
                    "version": 1,
                }
            )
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
            "cruiseSpeed": 15,
            "firmwareType": MAV_AUTOPILOT_PX4,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [_simple_json(it) for it in plan.mission],
            "plannedHomePosition": list(home),
            "vehicleType": int(vehicle_type),
            "version": PLAN_MISSION_VERSION,
        },
        "rallyPoints": {"points": points, "version": PLAN_RALLY_VERSION},
        "version": PLAN_FILE_VERSION,
    }
    text = json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n"
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text

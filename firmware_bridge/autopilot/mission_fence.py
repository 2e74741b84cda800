"""Geofence geometry of a fence list (mission_type 1): its inclusion/exclusion polygons and circles.

Vertices and centres are (lat, lon) in degrees, radii in metres; a malformed list is a MissionError
with the MAV_MISSION_RESULT that the upload would be refused with.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

from sitl.geodesy import Home, geodetic_to_ned

from .geofence import Zone
from .mission_items import (
    FENCE_CIRCLE_INCLUSION,
    FENCE_CIRCLES,
    FENCE_POLYGON_INCLUSION,
    FENCE_POLYGONS,
    INVALID_PARAM1,
    MissionError,
    MissionItem,
    MissionProblem,
)

logger = logging.getLogger(__name__)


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


def scan_fence(items: Sequence[MissionItem]) -> tuple[list[FenceShape], list[MissionProblem]]:
    shapes: list[FenceShape] = []
    problems: list[MissionProblem] = []
    poly: list[MissionItem] = []
    for it in items:
        c = it.command
        if poly and (c != poly[0].command or it.param1 != poly[0].param1):
            problems.append(
                MissionProblem(
                    it.seq,
                    INVALID_PARAM1,
                    f"polygon from item {poly[0].seq} ends after {len(poly)} of {poly[0].param1:g} vertices",
                )
            )
            poly = []
        if c in FENCE_POLYGONS:
            n = it.param1
            if not poly and not (n == n and n >= 3 and float(n).is_integer()):
                problems.append(
                    MissionProblem(
                        it.seq, INVALID_PARAM1, f"a fence polygon needs a whole vertex count >= 3, got {n:g}"
                    )
                )
                continue
            poly.append(it)
            if len(poly) == int(n):
                shapes.append(
                    FencePolygon(c == FENCE_POLYGON_INCLUSION, tuple((p.lat_deg, p.lon_deg) for p in poly), poly[0].seq)
                )
                poly = []
        elif c in FENCE_CIRCLES:
            r = it.param1
            # 0 is taken as PX4 takes it (mavlink_mission.cpp stores param1 unchecked): a circle that
            # holds no point. MAVSDK's geofence example uploads one beside its polygon.
            if not (math.isfinite(r) and r >= 0):
                problems.append(
                    MissionProblem(it.seq, INVALID_PARAM1, f"a fence circle needs a radius >= 0 m, got {r:g}")
                )
                continue
            shapes.append(FenceCircle(c == FENCE_CIRCLE_INCLUSION, (it.lat_deg, it.lon_deg), r, it.seq))
    if poly:
        problems.append(
            MissionProblem(
                poly[-1].seq,
                INVALID_PARAM1,
                f"polygon from item {poly[0].seq} has {len(poly)} of {poly[0].param1:g} vertices",
            )
        )
    return shapes, problems


def fence_shapes(items: Sequence[MissionItem]) -> tuple[FenceShape, ...]:
    """The polygons and circles of fence items, in order; MissionError if malformed."""
    shapes, problems = scan_fence(items)
    if problems:
        p = problems[0]
        raise MissionError(p.seq, p.result, p.reason)
    return tuple(shapes)


def fence_zones(items: Sequence[MissionItem], origin: Home) -> tuple[Zone, ...]:
    """The fence items' shapes as geofence zones in local NED (north, east) around the origin,
    at the origin's altitude (what the geofence tests a position against); MissionError if malformed."""
    zones = []
    for s in fence_shapes(items):
        if isinstance(s, FencePolygon):
            zones.append(Zone(s.inclusion, tuple(_ne(origin, lat, lon) for lat, lon in s.vertices_deg)))
        else:
            zones.append(Zone(s.inclusion, centre=_ne(origin, *s.center_deg), radius_m=s.radius_m))
    return tuple(zones)


def _ne(origin: Home, lat: float, lon: float) -> tuple[float, float]:
    n, e, _ = geodetic_to_ned(origin, lat, lon, origin.alt_m)
    return (n, e)

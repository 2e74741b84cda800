"""Geofence: PX4's cylinder (GF_MAX_HOR_DIST, GF_MAX_VER_DIST around home) plus the
uploaded fence items (inclusion/exclusion polygons and circles). Local NED metres."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Point = tuple[float, float]


@dataclass(frozen=True)
class Zone:
    inclusion: bool
    polygon: tuple[Point, ...] = ()  # (north, east) vertices
    centre: Point = (0.0, 0.0)
    radius_m: float = 0.0  # > 0 for a circle

    def contains(self, p: Point) -> bool:
        if self.radius_m > 0:
            return math.dist(p, self.centre) <= self.radius_m
        inside = False
        pts = self.polygon
        j = len(pts) - 1
        for i in range(len(pts)):  # even-odd ray casting along +east
            (ni, ei), (nj, ej) = pts[i], pts[j]
            if (ni > p[0]) != (nj > p[0]) and p[1] < (ej - ei) * (p[0] - ni) / (nj - ni) + ei:
                inside = not inside
            j = i
        return inside


def breach(
    position_ned: Sequence[float],
    home_ned: Sequence[float],
    max_hor_m: float,
    max_ver_m: float,
    zones: tuple[Zone, ...],
) -> str | None:
    """Why the position is outside the fence, or None. 0 disables a cylinder limit."""
    if max_hor_m > 0 and math.dist(position_ned[:2], home_ned[:2]) > max_hor_m:
        return f"horizontal distance to home above {max_hor_m:g} m"
    if max_ver_m > 0 and home_ned[2] - position_ned[2] > max_ver_m:
        return f"altitude above {max_ver_m:g} m"
    p = (position_ned[0], position_ned[1])
    inclusions = [z for z in zones if z.inclusion]
    if inclusions and not any(z.contains(p) for z in inclusions):
        return "outside the inclusion fence"
    if any(z.contains(p) for z in zones if not z.inclusion):
        return "inside an exclusion fence"
    return None

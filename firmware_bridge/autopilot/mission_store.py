"""The uploaded mission, fence and rally points (PX4's dataman), in the form the navigator
and the geofence fly them, kept across restarts as a QGroundControl plan in the state dir."""

from __future__ import annotations

import logging
from pathlib import Path

from sitl.geodesy import Home, geodetic_to_ned

from .geofence import Zone
from .mission import MissionItem, PlanError, PlanFile, parse_plan, to_plan
from .mission_fence import fence_zones
from .types import Vec3

log = logging.getLogger(__name__)
MISSION, FENCE, RALLY = 0, 1, 2  # MAV_MISSION_TYPE
AMSL_FRAMES = (0, 5)  # MAV_FRAME_GLOBAL(_INT): altitude AMSL; the others are above home


class MissionStore:
    """The three lists by MAV_MISSION_TYPE; fence zones and rally points in local NED."""

    def __init__(self, origin: Home, state_dir: Path | None):
        self.origin = origin
        self.path = state_dir / "missions.plan" if state_dir is not None else None
        self.lists: dict[int, tuple[MissionItem, ...]] = {MISSION: (), FENCE: (), RALLY: ()}
        self.fence_zones: tuple[Zone, ...] = ()
        self.rally_ned: tuple[Vec3, ...] = ()

    def put(self, items: tuple[MissionItem, ...], mission_type: int, home_alt_amsl_m: float) -> None:
        """Replace one list (validated by the caller); relative altitudes are above home."""
        if mission_type == FENCE:
            self.fence_zones = fence_zones(items, self.origin)
        elif mission_type == RALLY:
            self.rally_ned = tuple(
                self._ned(i.lat_deg, i.lon_deg, i.z if i.frame in AMSL_FRAMES else home_alt_amsl_m + i.z) for i in items
            )
        self.lists[mission_type] = items

    def save(self, home_geodetic: tuple[float, float, float], vehicle_type: int) -> None:
        """The three lists as a QGroundControl plan (written whole, then moved into place)."""
        path = self.path
        if path is None:
            return
        plan = PlanFile(self.lists[MISSION], self.lists[FENCE], self.lists[RALLY], home_geodetic)
        tmp = path.with_suffix(".tmp")
        try:
            to_plan(plan, tmp, vehicle_type=vehicle_type)
            tmp.replace(path)
        except OSError as e:
            log.warning("could not save missions to %s: %s", path, e)

    def load(self) -> PlanFile | None:
        """The saved plan, None when there is none or it cannot be read (logged)."""
        path = self.path
        if path is None or not path.exists():
            return None
        try:
            return parse_plan(path)
        except (PlanError, ValueError) as e:
            log.warning("ignoring saved missions: %s", e)
            return None

    def _ned(self, lat: float, lon: float, alt_amsl: float) -> Vec3:
        n, e, d = geodetic_to_ned(self.origin, lat, lon, alt_amsl)
        return (n, e, d)

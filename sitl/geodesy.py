"""Home point and local NED <-> WGS-84 geodetic, with PX4's map projection.

PX4 (``MapProjection`` / ``map_projection_project`` / ``map_projection_reproject``)
maps latitude/longitude to local north/east with an azimuthal equidistant projection
on a sphere of radius 6371000 m centred on the reference point, and altitude by
alt = ref_alt - down. This module implements the same projection, so the positions a
PX4 EKF derives from our GPS match our NED truth, but with the inverse trigonometry
written with atan2 (PX4 uses acos/asin), which is well conditioned everywhere,
including close to the poles. Angles in degrees at the interface, metres, alt AMSL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6371000.0  # PX4 CONSTANTS_RADIUS_OF_EARTH


@dataclass(frozen=True)
class Home:
    """The NED origin: geodetic latitude/longitude (deg) and altitude AMSL (m), on the ground.

    The default is PX4's SITL default home (Zurich, PX4_HOME_LAT/LON/ALT).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"Home.{name} must be a finite number, got {v!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"Home.lat_deg must be in [-90, 90], got {self.lat_deg!r}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"Home.lon_deg must be in [-180, 180], got {self.lon_deg!r}")


def _wrap_lon_deg(lon: float) -> float:
    """Longitude wrapped into [-180, 180)."""
    if -180.0 <= lon < 180.0:
        return lon
    return (lon + 180.0) % 360.0 - 180.0


def ned_to_geodetic(home: Home, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) of a local NED point (m from home); PX4 reproject.

    The point lies at angular distance c = hypot(n, e) / R from home, at azimuth
    atan2(e, n). Longitude is wrapped into [-180, 180).
    """
    lat0 = math.radians(home.lat_deg)
    sin0, cos0 = math.sin(lat0), math.cos(lat0)
    x = north_m / EARTH_RADIUS_M
    y = east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return home.lat_deg, home.lon_deg, home.alt_m - down_m
    sin_c, cos_c = math.sin(c), math.cos(c)
    s = sin_c / c  # sin(c) times the unit azimuth components x/c, y/c
    # Unit vector of the point in the home meridian frame (up, north, east):
    sin_lat = cos_c * sin0 + x * s * cos0
    cl_cos_dlon = cos_c * cos0 - x * s * sin0
    cl_sin_dlon = y * s
    lat = math.atan2(sin_lat, math.hypot(cl_cos_dlon, cl_sin_dlon))
    dlon = math.atan2(cl_sin_dlon, cl_cos_dlon)
    return math.degrees(lat), _wrap_lon_deg(home.lon_deg + math.degrees(dlon)), home.alt_m - down_m


def geodetic_to_ned(home: Home, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """(north_m, east_m, down_m) from home of a geodetic point (deg, alt AMSL m); PX4 project.

    k = c / sin(c) scales the direction to the point to its great-circle distance
    (c from atan2, not PX4's acos, for conditioning; the result is the same projection).
    """
    lat0 = math.radians(home.lat_deg)
    sin0, cos0 = math.sin(lat0), math.cos(lat0)
    lat = math.radians(lat_deg)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    dlon = math.radians(lon_deg - home.lon_deg)
    cos_dlon = math.cos(dlon)
    a = cos0 * sin_lat - sin0 * cos_lat * cos_dlon  # sin(c) cos(azimuth)
    b = cos_lat * math.sin(dlon)  # sin(c) sin(azimuth)
    sin_c = math.hypot(a, b)
    cos_c = sin0 * sin_lat + cos0 * cos_lat * cos_dlon
    k = 1.0 if sin_c == 0.0 else math.atan2(sin_c, cos_c) / sin_c
    return k * a * EARTH_RADIUS_M, k * b * EARTH_RADIUS_M, home.alt_m - alt_m

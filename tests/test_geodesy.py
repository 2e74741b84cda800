"""Local NED <-> WGS-84 with PX4's azimuthal equidistant projection (R = 6371000 m)."""

import dataclasses
import math
import random

import pytest

from sitl.geodesy import EARTH_RADIUS_M, Home, geodetic_to_ned, ned_to_geodetic

HOMES = [
    Home(),
    Home(0.0, 0.0, 0.0),
    Home(-33.9, 151.2, 10.0),
    Home(64.1, -179.99, 50.0),
    Home(89.99, 30.0, 2800.0),
    Home(-90.0, 0.0, 2835.0),
]


def test_home_defaults_and_validation():
    h = Home()
    assert (h.lat_deg, h.lon_deg, h.alt_m) == (47.397742, 8.545594, 488.0)
    for bad in [
        dict(lat_deg=90.1),
        dict(lat_deg=-91),
        dict(lon_deg=180.5),
        dict(lon_deg=-181),
        dict(lat_deg=math.nan),
        dict(lon_deg=math.inf),
        dict(alt_m=math.nan),
    ]:
        with pytest.raises(ValueError):
            Home(**bad)
    Home(90.0, 180.0, -10.0)  # bounds are inclusive
    with pytest.raises(dataclasses.FrozenInstanceError):
        h.lat_deg = 1.0  # frozen


@pytest.mark.parametrize("home", HOMES, ids=lambda h: f"{h.lat_deg},{h.lon_deg}")
def test_round_trip_within_10km(home):
    rnd = random.Random(1234)
    for _ in range(500):
        r = 10_000.0 * math.sqrt(rnd.random())
        az = rnd.uniform(-math.pi, math.pi)
        ned = (r * math.cos(az), r * math.sin(az), rnd.uniform(-3000.0, 100.0))
        lat, lon, alt = ned_to_geodetic(home, *ned)
        assert -90.0 <= lat <= 90.0 and -180.0 <= lon < 180.0
        back = geodetic_to_ned(home, lat, lon, alt)
        assert math.dist(ned, back) < 1e-3


def test_home_maps_to_origin():
    h = Home()
    assert ned_to_geodetic(h, 0.0, 0.0, 0.0) == (h.lat_deg, h.lon_deg, h.alt_m)
    assert geodetic_to_ned(h, h.lat_deg, h.lon_deg, h.alt_m) == (0.0, 0.0, 0.0)
    assert ned_to_geodetic(h, 0.0, 0.0, -12.5)[2] == h.alt_m + 12.5


def test_one_degree_of_latitude():
    h = Home()
    n, e, d = geodetic_to_ned(h, h.lat_deg + 1.0, h.lon_deg, h.alt_m)
    assert n == pytest.approx(EARTH_RADIUS_M * math.pi / 180.0, abs=1e-6)
    assert n == pytest.approx(111_194.93, abs=0.01)
    assert abs(e) < 1e-9 and d == 0.0
    lat, lon, _ = ned_to_geodetic(h, EARTH_RADIUS_M * math.pi / 180.0, 0.0, 0.0)
    assert lat == pytest.approx(h.lat_deg + 1.0, abs=1e-12) and lon == pytest.approx(h.lon_deg, abs=1e-12)


def test_east_is_east_and_distance_is_great_circle():
    h = Home()
    lat, lon, _ = ned_to_geodetic(h, 0.0, 1000.0, 0.0)
    assert lon > h.lon_deg and lat == pytest.approx(h.lat_deg, abs=1e-4)
    # azimuthal equidistant: the distance from home is the great-circle distance (haversine)
    for n, e in [(3000.0, -4000.0), (-7000.0, 7000.0)]:
        lat, lon, _ = ned_to_geodetic(h, n, e, 0.0)
        p1, p2 = math.radians(h.lat_deg), math.radians(lat)
        dl = math.radians(lon - h.lon_deg)
        a = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
        assert 2 * EARTH_RADIUS_M * math.asin(math.sqrt(a)) == pytest.approx(math.hypot(n, e), abs=1e-6)


def test_matches_px4_formulas():
    """Same numbers as PX4's acos/asin form of map_projection_project/reproject."""
    h = Home()
    lat0, lon0 = math.radians(h.lat_deg), math.radians(h.lon_deg)
    lat, lon = math.radians(h.lat_deg + 0.05), math.radians(h.lon_deg - 0.07)
    arg = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(lon - lon0)
    c = math.acos(arg)
    k = c / math.sin(c)
    x = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(lon - lon0)) * EARTH_RADIUS_M
    y = k * math.cos(lat) * math.sin(lon - lon0) * EARTH_RADIUS_M
    n, e, _ = geodetic_to_ned(h, math.degrees(lat), math.degrees(lon), 0.0)
    assert n == pytest.approx(x, abs=1e-6) and e == pytest.approx(y, abs=1e-6)
    xr, yr = x / EARTH_RADIUS_M, y / EARTH_RADIUS_M
    c = math.hypot(xr, yr)
    lat_px4 = math.asin(math.cos(c) * math.sin(lat0) + xr * math.sin(c) * math.cos(lat0) / c)
    lon_px4 = lon0 + math.atan2(yr * math.sin(c), c * math.cos(lat0) * math.cos(c) - xr * math.sin(lat0) * math.sin(c))
    glat, glon, _ = ned_to_geodetic(h, x, y, 0.0)
    assert glat == pytest.approx(math.degrees(lat_px4), abs=1e-12)
    assert glon == pytest.approx(math.degrees(lon_px4), abs=1e-12)


def test_longitude_wraps_at_antimeridian():
    h = Home(0.0, 179.99, 0.0)
    lat, lon, _ = ned_to_geodetic(h, 0.0, 5000.0, 0.0)
    assert lon < -179.9
    n, e, _ = geodetic_to_ned(h, lat, lon, 0.0)
    assert (n, e) == pytest.approx((0.0, 5000.0), abs=1e-6)

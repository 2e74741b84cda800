"""What the autopilot publishes to its MAVLink side (status.py records, events.py events, the
api.AutopilotApi methods) and the one mode table (modes.py), read from a real autopilot in
lockstep on the real physics (autopilot_harness)."""

import dataclasses
import math

import pytest

from autopilot_harness import fly, takeoff
from firmware_bridge.autopilot.events import ArmedChanged, HomeChanged, LandedStateChanged, ModeChanged
from firmware_bridge.autopilot.geofence import Zone
from firmware_bridge.autopilot.land_detector import IN_AIR, ON_GROUND
from firmware_bridge.autopilot.modes import PX4_CUSTOM_MODES, Mode, UnknownMode, UnsupportedMode
from sitl.geodesy import geodetic_to_ned
from sitl.sensors import BatteryReading, GpsReading, ImuReading


def test_records_follow_the_flight_and_are_frozen():
    f = fly()
    ap = f.ap
    s = ap.vehicle_status()
    assert (s.armed, s.mode, s.landed_state, s.terminated, s.num_motors) == (
        False,
        Mode.AUTO_LOITER,
        ON_GROUND,
        False,
        4,
    )
    assert ap.commander_status().prearm_failure is None  # settled on the ground with a GPS fix
    home = ap.home_status()
    assert home.set and (home.lat_deg, home.lon_deg, home.alt_m) == ap.home_geodetic
    b = ap.battery_status()  # this simulation has no battery: nothing seen, the defaults
    assert not b.seen and ap.reading(BatteryReading) is None and b.remaining == 1.0 and b.warning == "none"
    assert isinstance(ap.reading(GpsReading), GpsReading) and isinstance(ap.reading(ImuReading), ImuReading)
    assert all(math.isnan(c) for c in ap.actuator_outputs().commands)  # disarmed: stopped
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.armed = True  # type: ignore[misc]
    takeoff(f, 3.0)
    s = ap.vehicle_status()
    assert s.armed and s.landed_state == IN_AIR and s.mode is Mode.AUTO_LOITER
    assert 0.3 < ap.actuator_outputs().thrust < 0.9 and all(0 < c <= 1 for c in ap.actuator_outputs().commands)
    kinds = [type(e) for e in ap.events]
    for kind in (HomeChanged, ArmedChanged, ModeChanged, LandedStateChanged):
        assert kind in kinds


def test_fence_zones_come_from_the_mission_fence_shapes():
    """A fence polygon and circle become zones in local NED, vertex order and radius kept."""
    f = fly(settle_s=0.1)
    poly = [(30.0, -30.0), (30.0, 30.0), (-30.0, 30.0), (-30.0, -30.0)]
    items = [f.waypoint(i, n, e, 0.0, command=5001, param1=4.0) for i, (n, e) in enumerate(poly)]
    items.append(f.waypoint(4, 10.0, 5.0, 0.0, command=5004, param1=7.5))
    assert f.ap.upload(items, 1).ok
    zones = f.ap.fence_zones
    assert [z.inclusion for z in zones] == [True, False]
    home = f.sim.environment.home
    expected = [geodetic_to_ned(home, it.lat_deg, it.lon_deg, home.alt_m)[:2] for it in items[:4]]
    assert zones[0] == Zone(True, tuple(expected))
    assert zones[1].radius_m == 7.5 and math.dist(zones[1].centre, (10.0, 5.0)) < 0.02


def test_one_mode_table_decodes_names_and_custom_modes():
    assert Mode.decode(4, 3) is Mode.AUTO_LOITER and Mode.decode(4, 0) is Mode.AUTO_MISSION
    assert Mode.decode(3, 1) is Mode.POSCTL  # outside AUTO the sub mode is ignored, as PX4
    assert Mode.decode(4, 8) is Mode.AUTO_FOLLOW_TARGET
    with pytest.raises(UnsupportedMode, match="Precision land"):
        Mode.decode(4, 9)
    with pytest.raises(UnknownMode):
        Mode.decode(42, 0)
    assert Mode.from_name("HOLD") is Mode.from_name("AUTO_LOITER") is Mode.from_name("Hold") is Mode.AUTO_LOITER
    assert Mode.AUTO_RTL.short_name == "RTL" and Mode.from_name("nonsense") is None
    assert {m.custom_mode for m in Mode} < PX4_CUSTOM_MODES and len(PX4_CUSTOM_MODES) == 16

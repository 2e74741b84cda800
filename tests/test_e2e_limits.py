"""End to end, absurd but finite values (docs/limits.md): a real `sitl run` subprocess and a
raw-pymavlink ground station on loopback UDP. Takeoff, reposition, orbit and set home to 1e9 m
or beyond the envelope are DENIED with a STATUSTEXT; mission, fence and rally items out of range
get a MISSION_ACK naming the field; offboard position, velocity, acceleration and rate setpoints
out of range are rejected and counted. After each the vehicle has not moved. Values at the edge
(a waypoint at 500 m, a reposition 5 km away, a velocity above MPC_XY_VEL_MAX) are accepted.

The tests share one vehicle and run in file order: on the ground, then in Hold at 5 m, then in
Offboard. Position checks use GLOBAL_POSITION_INT over a few simulated seconds (the vehicle runs
at fake_qgc.SPEED times real time).
"""

from __future__ import annotations

import math
import re
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import HOLD, OFFBOARD, TAKEOFF, Gcs, connected_gcs, distance_m, is_, offset_deg, running_vehicle
from qgc_e2e_support import mission_download as download
from qgc_e2e_support import mission_upload as upload
from qgc_e2e_support import param_set

M = mavlink
NAN = math.nan
ABSURD_M = 1e9
STILL_S = 1.0  # wall seconds watched for movement (4 s simulated)
HORIZONTAL_TOLERANCE_M, VERTICAL_TOLERANCE_M = 0.5, 0.5
REAL32, INT32 = M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32
# SET_POSITION_TARGET type masks (bits set = ignored): MAVSDK's position, velocity, acceleration
MASK_POSITION, MASK_VELOCITY, MASK_ACCELERATION = 2552, 2503, 3135
MASK_VELOCITY_YAW_RATE = 1479  # velocity and yaw rate
AT_IGNORE_ATTITUDE = 128  # SET_ATTITUDE_TARGET: body rates + thrust

pytestmark = pytest.mark.timeout(150)

vehicle = pytest.fixture(scope="module", name="vehicle")(running_vehicle)
gcs = pytest.fixture(scope="module", name="gcs")(connected_gcs)


# ---------------------------------------------------------------------- helpers
def texts(gcs: Gcs, since: int) -> list[str]:
    """The STATUSTEXTs since a mark, chunked ones joined."""
    out, chunks = [], {}
    for m in gcs.collect(since):
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(m.text)
        else:
            chunks.setdefault(m.id, []).append(m.text)
    return out + ["".join(c) for c in chunks.values()]


def wait_text(gcs: Gcs, since: int, words: str, timeout: float = 1.5) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [t for t in texts(gcs, since) if words in t]
        if found:
            return found[0]
        time.sleep(0.05)
    raise AssertionError(f"no STATUSTEXT with {words!r}; got {texts(gcs, since)}")


def denied(gcs: Gcs, send, words: str) -> str:
    """send() returns a COMMAND_ACK: it must be DENIED and its reason announced."""
    since = gcs.mark()
    ack = send()
    assert ack.result == M.MAV_RESULT_DENIED, ack
    return wait_text(gcs, since, words)


def here(gcs: Gcs) -> tuple[float, float, float]:
    p = gcs.position()
    return p.lat / 1e7, p.lon / 1e7, p.relative_alt / 1000.0


def assert_still(gcs: Gcs, p0: tuple[float, float, float], seconds: float = STILL_S) -> None:
    """No GLOBAL_POSITION_INT from now for `seconds` is farther than the tolerance from p0."""
    since = gcs.mark()
    time.sleep(seconds)
    samples = [m for m in gcs.collect(since) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(samples) >= 3, "too few positions to judge"
    for m in samples:
        d = distance_m(p0[0], p0[1], m.lat / 1e7, m.lon / 1e7)
        dz = abs(m.relative_alt / 1000.0 - p0[2])
        assert d < HORIZONTAL_TOLERANCE_M and dz < VERTICAL_TOLERANCE_M, f"moved {d:.2f} m, {dz:.2f} m up/down"


def refused_upload(gcs: Gcs, items: list, mission_type: int, result: int, words: str) -> None:
    """The upload gets `result` and a STATUSTEXT with `words`; the stored list is unchanged."""
    before = download(gcs, mission_type)
    since = gcs.mark()
    ack = upload(gcs, items, mission_type)
    assert ack.type == result, f"MISSION_ACK {ack.type}, expected {result}"
    assert ack.mission_type == mission_type
    wait_text(gcs, since, words)
    assert download(gcs, mission_type) == before


def home_e7(gcs: Gcs) -> tuple[int, int, float]:
    h = gcs.last["HOME_POSITION"]
    return h.latitude, h.longitude, h.altitude / 1000.0


def e7(lat: float, lon: float) -> tuple[int, int]:
    return round(lat * 1e7), round(lon * 1e7)


def away_e7(gcs: Gcs, north_m: float, east_m: float) -> tuple[int, int]:
    lat, lon, _ = home_e7(gcs)
    return e7(*offset_deg(lat / 1e7, lon / 1e7, north_m, east_m))


# ---------------------------------------------------------------------- on the ground
@pytest.mark.parametrize("name, value", [("GF_MAX_HOR_DIST", 1e9), ("GF_MAX_VER_DIST", 2e4), ("MIS_DIST_1WP", 1e9)])
def test_limit_parameters_keep_their_range(gcs, name, value):
    before = param_set(gcs, name, NAN, REAL32).param_value  # NaN is refused: the echo is the value in force
    echo = param_set(gcs, name, value, REAL32)
    assert echo.param_value == before and echo.param_value != value, f"{name} = {echo.param_value} accepted"


def test_takeoff_to_1e9_m_is_denied(gcs):
    p0 = here(gcs)
    amsl = gcs.amsl()
    denied(gcs, lambda: gcs.command_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, amsl + ABSURD_M), "Takeoff")
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    ack = gcs.command_int(M.MAV_CMD_NAV_TAKEOFF, rel, -1, 0, 0, NAN, 0x7FFFFFFF, 0x7FFFFFFF, ABSURD_M)
    assert ack.result == M.MAV_RESULT_DENIED
    assert_still(gcs, p0)
    assert not gcs.armed() and gcs.mode() != TAKEOFF


def test_mission_item_at_1e9_m_is_refused_with_param7(gcs):
    lat, lon, _ = home_e7(gcs)
    x, y = away_e7(gcs, 30, 0)
    mission = [(6, 22, 0, lat, lon, 5.0), (6, 16, 0, x, y, ABSURD_M)]
    refused_upload(gcs, mission, 0, M.MAV_MISSION_INVALID_PARAM7, "item 1")
    amsl = [(6, 22, 0, lat, lon, 5.0), (5, 16, 0, x, y, -ABSURD_M)]  # AMSL, below any ground
    refused_upload(gcs, amsl, 0, M.MAV_MISSION_INVALID_PARAM7, "item 1")


def test_mission_waypoints_too_far_are_refused_with_param5_or_6(gcs):
    lat, lon, _ = home_e7(gcs)
    takeoff = (6, 22, 0, lat, lon, 5.0)
    north = [takeoff, (6, 16, 0, *away_e7(gcs, 20_000, 0), 20.0)]  # beyond MIS_DIST_1WP (10 km)
    refused_upload(gcs, north, 0, M.MAV_MISSION_INVALID_PARAM5_X, "first waypoint too far")
    east = [takeoff, (6, 16, 0, *away_e7(gcs, 0, 20_000), 20.0)]
    refused_upload(gcs, east, 0, M.MAV_MISSION_INVALID_PARAM6_Y, "first waypoint too far")
    far = [takeoff, (6, 16, 0, *away_e7(gcs, 100, 0), 20.0), (6, 16, 0, *away_e7(gcs, 150_000, 0), 20.0)]
    refused_upload(gcs, far, 0, M.MAV_MISSION_INVALID_PARAM5_X, "item 2")


def test_mission_at_the_edge_is_accepted(gcs):
    lat, lon, _ = home_e7(gcs)
    x, y = away_e7(gcs, 5_000, 0)
    mission = [(6, 22, 0, lat, lon, 5.0), (6, 16, 0, x, y, 500.0), (2, 20, 0, 0, 0, 0.0)]
    ack = upload(gcs, mission, 0)
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    assert [(c, z) for c, _, _, z in download(gcs, 0)] == [(22, 5.0), (16, 500.0), (20, 0.0)]


def test_absurd_fence_and_rally_points_are_refused(gcs):
    lat, lon, _ = home_e7(gcs)
    x, y = away_e7(gcs, 0, 150_000)
    polygon = [(0, 5001, 3, lat, lon, 0.0), (0, 5001, 3, *away_e7(gcs, 50, 0), 0.0), (0, 5001, 3, x, y, 0.0)]
    refused_upload(gcs, polygon, 1, M.MAV_MISSION_INVALID_PARAM6_Y, "item 2")
    refused_upload(gcs, [(0, 5003, ABSURD_M, lat, lon, 0.0)], 1, M.MAV_MISSION_INVALID_PARAM1, "radius")
    refused_upload(gcs, [(6, 5100, 0, lat, lon, ABSURD_M)], 2, M.MAV_MISSION_INVALID_PARAM7, "above home")
    refused_upload(gcs, [(6, 5100, 0, *away_e7(gcs, 150_000, 0), 10.0)], 2, M.MAV_MISSION_INVALID_PARAM5_X, "home")
    ack = upload(gcs, [(6, 5100, 0, *away_e7(gcs, 5_000, 0), 500.0)], 2)  # at the edge: fine
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack


# ---------------------------------------------------------------------- in Hold at 5 m
def test_take_off_to_5_m(gcs):
    amsl = gcs.amsl()
    ack = gcs.command_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, amsl + 5.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    gcs.wait_until(lambda: gcs.mode() == HOLD and abs(gcs.rel_alt() - 5.0) < 0.3, 40, "takeoff to 5 m, Hold")
    time.sleep(0.5)  # settle


def test_reposition_to_1e9_m_or_far_away_is_denied(gcs):
    p0 = here(gcs)
    amsl = gcs.amsl()
    lat, lon = p0[0], p0[1]
    rep = M.MAV_CMD_DO_REPOSITION
    denied(gcs, lambda: gcs.command_long(rep, -1, 1, 0, NAN, lat, lon, amsl + ABSURD_M), "Reposition denied")
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    denied(gcs, lambda: gcs.command_int(rep, rel, -1, 1, 0, NAN, *e7(lat, lon), ABSURD_M), "Reposition denied")
    denied(gcs, lambda: gcs.command_long(rep, -1, 1, 0, NAN, lat + 1.0, lon, amsl), "from home")  # 111 km
    far_lon = lon + 180.0 if lon < 0 else lon - 180.0  # the far side of the Earth
    denied(gcs, lambda: gcs.command_long(rep, -1, 1, 0, NAN, -lat, far_lon, amsl), "from home")
    denied(gcs, lambda: gcs.command_long(rep, 1e6, 1, 0, NAN, lat, lon, amsl), "speed")
    assert_still(gcs, p0)
    assert gcs.mode() == HOLD


def test_orbit_and_set_home_far_away_are_denied(gcs):
    p0 = here(gcs)
    amsl = gcs.amsl()
    home0 = home_e7(gcs)
    orbit = M.MAV_CMD_DO_ORBIT
    denied(gcs, lambda: gcs.command_long(orbit, 10.0, 1e6, 0, 0, NAN, NAN, NAN), "Orbit denied")
    denied(gcs, lambda: gcs.command_long(orbit, 10.0, 2.0, 0, 0, NAN, NAN, amsl + ABSURD_M), "Orbit denied")
    home = M.MAV_CMD_DO_SET_HOME
    denied(gcs, lambda: gcs.command_long(home, 0, 0, 0, 0, p0[0] + 2.0, p0[1], amsl), "Set home denied")
    denied(gcs, lambda: gcs.command_long(home, 0, 0, 0, 0, p0[0], p0[1], amsl + ABSURD_M), "Set home denied")
    ack = gcs.command_long(M.MAV_CMD_DO_CHANGE_SPEED, 1, 1e6, -1)
    assert ack.result == M.MAV_RESULT_DENIED
    assert_still(gcs, p0)
    assert gcs.mode() == HOLD
    gcs.send(gcs.mav.command_long_encode(gcs.V, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0))
    time.sleep(0.3)
    assert home_e7(gcs) == home0


def test_reposition_outside_the_geofence_is_denied(gcs):
    """GF_ACTION is Hold (its default): PX4 refuses a target outside the fence."""
    p0 = here(gcs)
    amsl = gcs.amsl()
    param_set(gcs, "GF_MAX_HOR_DIST", 100.0, REAL32)
    try:
        lat, lon = offset_deg(p0[0], p0[1], 300.0, 0.0)
        text = denied(gcs, lambda: gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, amsl), "geofence")
        assert "Reposition" in text
        x, y = e7(lat, lon)
        takeoff = (6, 22, 0, *home_e7(gcs)[:2], 5.0)
        refused_upload(gcs, [takeoff, (6, 16, 0, x, y, 5.0)], 0, M.MAV_MISSION_INVALID_PARAM5_X, "geofence")
        assert_still(gcs, p0, 0.5)
    finally:
        param_set(gcs, "GF_MAX_HOR_DIST", 0.0, REAL32)


def test_reposition_5_km_away_is_accepted(gcs):
    p0 = here(gcs)
    lat, lon = offset_deg(p0[0], p0[1], 5_000.0, 0.0)
    ack = gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, gcs.amsl())
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait_until(lambda: distance_m(p0[0], p0[1], *here(gcs)[:2]) > 2.0, 10, "on its way north")
    ack = gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, NAN)  # QGC's Pause
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait_until(lambda: math.hypot(gcs.position().vx, gcs.position().vy) < 10, 10, "stopped")
    time.sleep(1.5)


# ---------------------------------------------------------------------- in Offboard
def local_position(gcs: Gcs) -> tuple[float, float, float]:
    m = gcs.wait(is_("LOCAL_POSITION_NED"), 2.0, since=gcs.mark())
    return m.x, m.y, m.z


def position_target(gcs: Gcs, x: float, y: float, z: float) -> None:
    gcs.send(
        gcs.mav.set_position_target_local_ned_encode(
            0, gcs.V, 1, M.MAV_FRAME_LOCAL_NED, MASK_POSITION, x, y, z, 0, 0, 0, 0, 0, 0, 0.0, 0
        )
    )


def absurd_setpoints(gcs: Gcs) -> int:
    """One of each out-of-range setpoint; returns how many were sent."""
    V, lnd, mav, yr = gcs.V, M.MAV_FRAME_LOCAL_NED, gcs.mav, MASK_VELOCITY_YAW_RATE
    p = gcs.position()
    msgs = [
        mav.set_position_target_local_ned_encode(0, V, 1, lnd, MASK_POSITION, ABSURD_M, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, V, 1, lnd, MASK_POSITION, 0, 0, -ABSURD_M, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, V, 1, lnd, MASK_VELOCITY, 0, 0, 0, 1e6, 0, 0, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, V, 1, lnd, MASK_ACCELERATION, 0, 0, 0, 0, 0, 0, 1e6, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, V, 1, lnd, yr, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1e6),
        mav.set_position_target_global_int_encode(
            0, V, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MASK_POSITION, p.lat, p.lon, ABSURD_M, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        mav.set_attitude_target_encode(0, V, 1, AT_IGNORE_ATTITUDE, [1, 0, 0, 0], 1e6, 0.0, 0.0, 0.5),
    ]
    for m in msgs:
        gcs.send(m)
    return len(msgs)


def test_offboard_setpoints_out_of_range_are_rejected_and_counted(vehicle, gcs):
    param_set(gcs, "COM_OF_LOSS_T", 10.0, REAL32)  # rejected setpoints do not keep Offboard alive
    x, y, z = local_position(gcs)
    for _ in range(10):
        position_target(gcs, x, y, z)
        time.sleep(0.05)
    gcs.set_mode(OFFBOARD)
    for _ in range(20):
        position_target(gcs, x, y, z)
        time.sleep(0.05)
    p0 = here(gcs)
    since = gcs.mark()
    sent = 0
    t_end = time.monotonic() + 1.5  # 6 s simulated of nothing but absurd setpoints
    while time.monotonic() < t_end:
        sent += absurd_setpoints(gcs)
        time.sleep(0.05)
    samples = [m for m in gcs.collect(since) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(samples) >= 5
    for m in samples:
        d = distance_m(p0[0], p0[1], m.lat / 1e7, m.lon / 1e7)
        dz = abs(m.relative_alt / 1000.0 - p0[2])
        assert d < HORIZONTAL_TOLERANCE_M and dz < VERTICAL_TOLERANCE_M, f"moved {d:.2f} m, {dz:.2f} m"
    assert gcs.mode() == OFFBOARD
    time.sleep(0.3)
    counts = [int(n) for n in re.findall(r"\((\d+) out-of-range setpoints so far\)", vehicle.log())]
    assert counts and max(counts) <= sent and max(counts) > sent // 2, (counts, sent)
    gcs.state["sent"] = sent


def test_offboard_velocity_above_the_vehicle_maximum_is_flown_at_it(gcs):
    """30 m/s is within the bound (100 m/s): accepted, and flown at MPC_XY_VEL_MAX (12 m/s)."""
    p0 = here(gcs)
    fastest = 0.0
    for _ in range(40):  # 2 s wall, 8 s simulated
        gcs.send(
            gcs.mav.set_position_target_local_ned_encode(
                0, gcs.V, 1, M.MAV_FRAME_LOCAL_NED, MASK_VELOCITY, 0, 0, 0, 30.0, 0, 0, 0, 0, 0, 0.0, 0
            )
        )
        time.sleep(0.05)
        p = gcs.position()
        fastest = max(fastest, math.hypot(p.vx, p.vy) / 100.0)
    assert distance_m(p0[0], p0[1], *here(gcs)[:2]) > 20.0
    assert 8.0 < fastest < 13.0, fastest
    gcs.set_mode(HOLD)

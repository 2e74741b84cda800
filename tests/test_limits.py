"""The limits on setpoints (docs/limits.md): the pure checks of autopilot/limits.py at their
edges, mission_check.limit_problems' codes and exemptions, and the command service's side of a
refusal (sans-I/O, command_bench.py): the STATUSTEXT event, the out-of-range counter, the
setpoint kept and the rate-limited log. The end-to-end cases are in test_e2e_limits.py."""

import logging
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from command_bench import MASK_POSITION, MASK_VELOCITY, NAN, in_flight, take_off
from firmware_bridge.autopilot import limits as L
from firmware_bridge.autopilot.events import StatusText
from firmware_bridge.autopilot.mission import MissionItem, limit_problems
from sitl.geodesy import Home, ned_to_geodetic

M = mavlink
ORIGIN = Home(47.397742, 8.545594, 488.0)
HOME_NED = (10.0, -20.0, -2.0)  # home 2 m above the origin
ENV = L.envelope(HOME_NED, ORIGIN.alt_m)


def fence_params(action: int, hor: float = 100.0, ver: float = 50.0):
    return {"GF_ACTION": action, "GF_MAX_HOR_DIST": hor, "GF_MAX_VER_DIST": ver}.__getitem__


# ---------------------------------------------------------------------- positions
def test_horizontal_limit_is_measured_from_home_and_inclusive():
    n0, e0 = HOME_NED[0], HOME_NED[1]
    assert L.horizontal_problem(ENV, n0 + L.MAX_FROM_HOME_M, e0) is None
    assert "from home" in L.horizontal_problem(ENV, n0 + L.MAX_FROM_HOME_M + 1.0, e0)
    assert L.horizontal_problem(ENV, n0 + 75_000.0, e0 + 75_000.0) is not None  # 106 km: hypot, not per axis
    assert L.horizontal_problem(ENV, NAN, NAN) is None
    assert L.horizontal_problem(ENV, NAN, e0 + 2e5) is not None  # a given axis counts on its own
    assert L.horizontal_problem(ENV, math.inf, 0.0) is not None


def test_altitude_limits_above_home_and_amsl():
    home_alt = ENV.home_alt_m
    assert home_alt == ORIGIN.alt_m + 2.0
    down = ORIGIN.alt_m - (home_alt + L.MAX_ABOVE_HOME_M)
    assert L.altitude_problem(ENV, down) is None
    assert "above home" in L.altitude_problem(ENV, down - 1.0)
    assert L.altitude_problem(ENV, NAN) is None
    assert "AMSL" in L.altitude_problem(ENV, ORIGIN.alt_m - (L.MIN_ALT_AMSL_M - 1.0))
    mountain = L.envelope((0.0, 0.0, 0.0), 15_000.0)  # home 15 km AMSL: 10 km up would pass 20 km AMSL
    assert "AMSL" in L.altitude_problem(mountain, -6_000.0)
    assert L.altitude_problem(mountain, 15_400.0) is None  # 400 m below sea level, 15.4 km below home


def test_the_geofence_refuses_targets_only_when_its_action_acts():
    for action, acts in ((0, False), (1, False), (2, True), (3, True), (4, True), (5, True)):
        assert L.fence_refuses_targets(action) is acts
        env = L.envelope(HOME_NED, ORIGIN.alt_m, fence_params(action))
        far = (HOME_NED[0] + 150.0, HOME_NED[1], HOME_NED[2])
        high = (HOME_NED[0], HOME_NED[1], HOME_NED[2] - 60.0)
        for target in (far, high):
            why = L.position_problem(env, target)
            assert (why is not None) is acts, (action, target, why)
            assert L.position_problem(env, target, fence=False) is None
        assert L.position_problem(env, (HOME_NED[0] + 90.0, HOME_NED[1], HOME_NED[2] - 40.0)) is None
    off = L.envelope(HOME_NED, ORIGIN.alt_m, fence_params(2, hor=0.0, ver=0.0))  # 0: the cylinder is off
    assert not off.has_fence and L.position_problem(off, (1e4, 0.0, -1e3)) is None
    partial = L.position_problem(L.envelope(HOME_NED, ORIGIN.alt_m, fence_params(2)), (NAN, NAN, -500.0))
    assert partial is None  # the fence needs a whole target; the envelope alone passes this one


def test_first_waypoint_distance_as_px4():
    assert L.first_waypoint_problem(9_999.0, 10_000.0) is None
    assert "too far" in L.first_waypoint_problem(10_000.0, 10_000.0)  # PX4: must be closer
    assert L.first_waypoint_problem(1e9, 0.0) is None and L.first_waypoint_problem(1e9, -1.0) is None


# ---------------------------------------------------------------------- rates of change
def test_speed_acceleration_and_rate_bounds():
    assert L.speed_problem(L.MAX_SPEED_M_S) is None and L.speed_problem(-L.MAX_SPEED_M_S) is None
    assert L.speed_problem(L.MAX_SPEED_M_S + 0.1) is not None and L.speed_problem(math.inf) is not None
    assert L.speed_problem(NAN) is None
    assert L.velocity_problem((60.0, 60.0, 60.0)) is not None  # 104 m/s: the norm counts
    assert L.velocity_problem((60.0, 60.0, NAN)) is None
    assert L.acceleration_problem((0.0, 0.0, -L.MAX_ACCELERATION_M_S2)) is None
    assert L.acceleration_problem((1e6, 0.0, 0.0)) is not None
    assert L.rate_problem((L.MAX_RATE_RAD_S, -L.MAX_RATE_RAD_S, NAN)) is None
    assert "yaw rate" in L.rate_problem((1e6,), "yaw rate")


# ---------------------------------------------------------------------- mission, fence and rally lists
def item(seq, command, north_m, east_m, alt_m, frame=6, mission_type=0, **kw):
    lat, lon, _ = ned_to_geodetic(ORIGIN, HOME_NED[0] + north_m, HOME_NED[1] + east_m, 0.0)
    return MissionItem.at(seq, command, lat, lon, alt_m, frame=frame, mission_type=mission_type, **kw)


def at_zero(seq, command, alt_m, **kw):
    return MissionItem(seq=seq, frame=6, command=command, current=0, autocontinue=1, x=0, y=0, z=alt_m, **kw)


def codes(items, mission_type=0, env=ENV, start=(HOME_NED[0], HOME_NED[1]), mis=10_000.0):
    return [(p.seq, p.result) for p in limit_problems(items, mission_type, env, ORIGIN, start, mis)]


def test_mission_positions_get_the_code_of_the_field_at_fault():
    ok = [item(0, 22, 0, 0, 5.0), item(1, 16, 5_000, 0, 500.0), item(2, 21, 0, 0, 0.0)]
    assert codes(ok) == []
    assert codes([item(0, 16, 100, 0, 1e9)]) == [(0, M.MAV_MISSION_INVALID_PARAM7)]
    assert codes([item(0, 16, 100, 0, -1e9, frame=5)]) == [(0, M.MAV_MISSION_INVALID_PARAM7)]
    far = [item(0, 16, 100, 0, 20.0), item(1, 16, 150_000, 10, 20.0), item(2, 16, 10, -150_000, 20.0)]
    assert codes(far) == [(1, M.MAV_MISSION_INVALID_PARAM5_X), (2, M.MAV_MISSION_INVALID_PARAM6_Y)]
    speed = [MissionItem(seq=0, frame=2, command=178, current=0, autocontinue=1, param1=1, param2=1e6)]
    assert codes(speed) == [(0, M.MAV_MISSION_INVALID_PARAM2)]
    speed_keep = [MissionItem(seq=0, frame=2, command=178, current=0, autocontinue=1, param1=1, param2=-1)]
    assert codes(speed_keep) == []


def test_items_flown_where_the_vehicle_is_are_checked_only_for_altitude():
    """lat = lon = 0 (Null Island, 5,000 km from this home) means "here"; a takeoff climbs where it stands."""
    assert codes([at_zero(0, 22, 5.0), at_zero(1, 16, 20.0), at_zero(2, 21, 0.0)]) == []
    assert codes([item(0, 22, 300_000, 0, 5.0)]) == []  # takeoff: its lat/lon are not flown
    assert codes([at_zero(0, 22, 1e9)]) == [(0, M.MAV_MISSION_INVALID_PARAM7)]


def test_first_waypoint_is_checked_from_the_start_position_only():
    first_far = [item(0, 22, 0, 0, 5.0), item(1, 16, 0, 12_000, 20.0), item(2, 16, 0, 24_000, 20.0)]
    assert codes(first_far) == [(1, M.MAV_MISSION_INVALID_PARAM6_Y)]
    assert codes(first_far, start=(HOME_NED[0], HOME_NED[1] + 11_000.0)) == []  # the vehicle is out there
    assert codes(first_far, start=None) == [] and codes(first_far, mis=0.0) == []
    later_far = [item(0, 16, 100, 0, 20.0), item(1, 16, 12_000, 0, 20.0)]
    assert codes(later_far) == []  # only the first waypoint


def test_mission_against_the_geofence_set_home_aside():
    fenced = L.envelope(HOME_NED, ORIGIN.alt_m, fence_params(2))
    mission = [item(0, 16, 50, 0, 20.0), item(1, 16, 0, 150, 20.0), item(2, 16, 10, 0, 80.0)]
    assert codes(mission, env=fenced) == [(1, M.MAV_MISSION_INVALID_PARAM6_Y), (2, M.MAV_MISSION_INVALID_PARAM7)]
    assert codes(mission, env=ENV) == []
    home = [item(0, 179, 500, 0, 10.0, param1=0)]
    assert codes(home, env=fenced) == []
    assert codes([item(0, 179, 200_000, 0, 10.0, param1=0)]) == [(0, M.MAV_MISSION_INVALID_PARAM5_X)]
    assert codes([item(0, 179, 200_000, 0, 1e9, param1=1)]) == []  # "here": no position


def test_fence_and_rally_lists_get_the_envelope_only():
    fenced = L.envelope(HOME_NED, ORIGIN.alt_m, fence_params(2))
    polygon = [
        item(i, 5001, n, e, 1e9, frame=0, mission_type=1, param1=3)
        for i, (n, e) in enumerate(((0, 0), (500, 0), (0, 500)))
    ]
    assert codes(polygon, 1, env=fenced) == []  # a fence vertex has no altitude, and is not fenced in
    polygon[2] = item(2, 5001, 0, 150_000, 0.0, frame=0, mission_type=1, param1=3)
    assert codes(polygon, 1) == [(2, M.MAV_MISSION_INVALID_PARAM6_Y)]
    circle = [item(0, 5003, 0, 0, 0.0, frame=0, mission_type=1, param1=1e9)]
    assert codes(circle, 1) == [(0, M.MAV_MISSION_INVALID_PARAM1)]
    far = [item(0, 5003, 0, 9_000_000, 0.0, frame=0, mission_type=1, param1=10.0)]
    assert codes(far, 1) == [(0, M.MAV_MISSION_INVALID_PARAM6_Y)]
    empty = [item(0, 5003, 0, 9_000_000, 0.0, frame=0, mission_type=1, param1=0.0)]  # MAVSDK's "no circle"
    assert codes(empty, 1) == []  # holds no point, wherever it is
    assert codes([item(0, 5000, 0, 0, 1e9, mission_type=1)], 1) == [(0, M.MAV_MISSION_INVALID_PARAM7)]
    rally = [item(0, 5100, 300, 0, 20.0, mission_type=2), item(1, 5100, 0, 0, 1e9, mission_type=2)]
    assert codes(rally, 2, env=fenced) == [(1, M.MAV_MISSION_INVALID_PARAM7)]


# ---------------------------------------------------------------------- the command service's side
def test_a_denied_target_is_announced_and_changes_nothing():
    f, _, ctx, gcs = in_flight()
    take_off(f, gcs, 5.0)
    ap = f.ap
    n = len(ap.events)
    mode = ap.mode
    home = f.sim.environment.home
    assert gcs.long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, 0, NAN, NAN, home.alt_m + 1e9) == M.MAV_RESULT_DENIED
    texts = [e for e in list(ap.events)[n:] if isinstance(e, StatusText)]
    assert [t.severity for t in texts] == [M.MAV_SEVERITY_CRITICAL]
    assert texts[0].text.startswith("Takeoff denied: target 1e+09 m above home")
    f.run(0.5)
    assert ap.mode is mode
    # a refusal that is not about limits is only logged, as before
    n = len(ap.events)
    assert gcs.long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 91.0, 0.0, home.alt_m) == M.MAV_RESULT_DENIED
    assert not [e for e in list(ap.events)[n:] if isinstance(e, StatusText)]


def test_out_of_range_setpoints_are_counted_kept_out_and_logged_once_a_second(caplog):
    f, svc, ctx, gcs = in_flight()
    take_off(f, gcs, 5.0)
    ap = f.ap
    good = gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, MASK_POSITION, 1, 2, -5, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.send(good)
    kept, seen = ap.health.offboard_sp, ap.health.offboard_us
    caplog.set_level(logging.WARNING, logger="firmware_bridge.mavlink.services.setpoints")
    bad = [
        gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, MASK_POSITION, 1e9, 2, -5, 0, 0, 0, 0, 0, 0, 0, 0),
        gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, MASK_VELOCITY, 0, 0, 0, 0, 1e6, 0, 0, 0, 0, 0, 0),
        gcs.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.0, 1e6, 0.5),
        gcs.mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0.0, 0.0, 1e6, 0.5),  # yaw rate feed-forward
    ]
    for _ in range(25):
        for m in bad:
            gcs.send(m)
        f.run(0.02, 0.02)  # 100 setpoints in 0.5 s
    assert svc.setpoints.out_of_range == 100
    assert ap.health.offboard_sp is kept and ap.health.offboard_us == seen
    logged = [r.getMessage() for r in caplog.records if "out-of-range" in r.getMessage()]
    assert len(logged) == 1 and "(1 out-of-range setpoints so far)" in logged[0], logged
    f.run(1.0)
    gcs.send(bad[0])
    logged = [r.getMessage() for r in caplog.records if "out-of-range" in r.getMessage()]
    assert len(logged) == 2 and "(101 out-of-range" in logged[1]
    # at the edge of the envelope, and a velocity above MPC_XY_VEL_MAX: accepted
    edge = gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, MASK_VELOCITY, 0, 0, 0, 99.0, 0, 0, 0, 0, 0, 0, 0)
    gcs.send(edge)
    assert ap.health.offboard_sp is not kept and svc.setpoints.out_of_range == 101


def test_orbit_speed_is_bounded_then_clamped_to_the_maximum():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)
    assert gcs.long(M.MAV_CMD_DO_ORBIT, 10.0, 150.0, 0, 0, NAN, NAN, NAN) == M.MAV_RESULT_DENIED
    assert gcs.long(M.MAV_CMD_DO_ORBIT, 10.0, 50.0, 0, 0, NAN, NAN, NAN) == M.MAV_RESULT_ACCEPTED
    assert f.ap._task.speed == pytest.approx(f.ap.param("MPC_XY_VEL_MAX"))


def test_altitude_parameters_px4_leaves_unbounded_stop_at_the_envelope():
    from firmware_bridge.param_defs import SITL_MAXIMA, SetStatus, load_definitions
    from firmware_bridge.params import ParamStore

    store = ParamStore(load_definitions())
    for name in SITL_MAXIMA:
        before = store.get(name)
        refused = store.set(name, 1e9)
        assert refused.status is SetStatus.ABOVE_MAX, name
        assert store.get(name) == before, name  # a refusal changes nothing
        assert store.set(name, L.MAX_ABOVE_HOME_M).status is SetStatus.OK, name
        assert store.get(name) == L.MAX_ABOVE_HOME_M

"""Mission items, upload validation (MAV_MISSION_RESULT codes) and QGroundControl plan files."""

import itertools
import json
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as m

from firmware_bridge.autopilot.geofence import breach
from firmware_bridge.autopilot.mission import (
    FENCE,
    MISSION,
    RALLY,
    FenceCircle,
    FencePolygon,
    Handling,
    Mission,
    MissionError,
    MissionItem,
    PlanError,
    PlanFile,
    check_mission,
    fence_shapes,
    handling,
    parse_plan,
    to_plan,
    validate_mission,
)
from firmware_bridge.autopilot.mission_fence import fence_zones
from sitl.geodesy import Home

DATA = Path(__file__).parent / "data"
NAN = math.nan
LAT, LON = 47.3977419, 8.545594
REL = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def at(seq, command, lat=LAT, lon=LON, alt=10.0, frame=REL, **kw):
    return MissionItem.at(seq, command, lat, lon, alt, frame=frame, **kw)


def cmd(seq, command, *params, frame=m.MAV_FRAME_MISSION, z=0.0):
    p = dict(zip(("param1", "param2", "param3", "param4"), params))
    return MissionItem(seq, frame, command, z=z, **p)


def renumber(items, mission_type=MISSION):
    return [MissionItem(**{**it.__dict__, "seq": i, "mission_type": mission_type}) for i, it in enumerate(items)]


def codes(items, mission_type=MISSION):
    return [(p.seq, p.result) for p in validate_mission(items, mission_type)]


# ---- items ----
def test_item_helpers_and_nan_equality():
    a = at(0, m.MAV_CMD_NAV_WAYPOINT, param4=float("nan"))
    b = at(0, m.MAV_CMD_NAV_WAYPOINT, param4=NAN)
    assert a == b and hash(a) == hash(b)
    assert a.x == 473977419 and a.y == 85455940
    assert a.lat_deg == pytest.approx(LAT, abs=1e-9) and a.lon_deg == pytest.approx(LON, abs=1e-9)
    assert a.is_global and not a.alt_is_amsl and a.is_nav and a.handling is Handling.FLOWN
    assert at(0, 16, frame=m.MAV_FRAME_GLOBAL_INT).alt_is_amsl
    with pytest.raises(TypeError):
        MissionItem(0, REL, 16, x=47.39)  # degrees where degE7 belong


# ---- what validates ----
def full_mission():
    """Every flown command, and what QGroundControl / MAVSDK add that a PX4 quad ignores."""
    items = [
        at(0, m.MAV_CMD_NAV_TAKEOFF, alt=15.0, current=True, param4=NAN),
        cmd(0, m.MAV_CMD_DO_CHANGE_SPEED, 1, 6, -1, 0, z=NAN),  # MAVSDK: z NaN
        at(0, m.MAV_CMD_NAV_WAYPOINT, param1=2.0, param2=1.0, param4=90.0),
        at(0, m.MAV_CMD_NAV_WAYPOINT, frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT, param4=NAN),  # libcmavsdk 4.1
        at(0, m.MAV_CMD_NAV_WAYPOINT, frame=m.MAV_FRAME_GLOBAL, alt=510.0),  # AMSL
        at(0, m.MAV_CMD_NAV_WAYPOINT, frame=m.MAV_FRAME_GLOBAL_INT, alt=510.0),
        cmd(0, m.MAV_CMD_CONDITION_YAW, 90, 20, 1, 0),
        at(0, m.MAV_CMD_NAV_LOITER_TIME, param1=5.0),
        cmd(0, m.MAV_CMD_NAV_DELAY, 3, -1, -1, -1),  # MAVSDK loiter_time_s
        cmd(0, m.MAV_CMD_DO_JUMP, 2, 1),
        at(0, m.MAV_CMD_NAV_LOITER_UNLIM),
        cmd(0, m.MAV_CMD_DO_SET_HOME, 1),
        at(0, m.MAV_CMD_DO_SET_HOME, alt=0.0, param1=0),
        at(0, m.MAV_CMD_NAV_LAND, alt=0.0),
        cmd(0, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, NAN, NAN, NAN, NAN, z=NAN),
        # ignored: camera, video, gimbal, ROI, servo, VTOL, markers, unknown DO_
        cmd(0, m.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 0, z=NAN),
        cmd(0, m.MAV_CMD_IMAGE_STOP_CAPTURE, 0),
        cmd(0, m.MAV_CMD_VIDEO_START_CAPTURE, 0, 0),
        cmd(0, m.MAV_CMD_VIDEO_STOP_CAPTURE, 0),
        cmd(0, m.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 25, 0, 1),
        cmd(0, m.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL, 2, 0),
        cmd(0, m.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0),
        cmd(0, m.MAV_CMD_SET_CAMERA_MODE, 0, 1),
        cmd(0, m.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1),
        MissionItem(0, m.MAV_FRAME_MISSION, m.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, param1=-30, param2=0, x=12),
        cmd(0, m.MAV_CMD_DO_MOUNT_CONTROL, -45, 0, 0),
        at(0, m.MAV_CMD_DO_SET_ROI_LOCATION, frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT),
        cmd(0, m.MAV_CMD_DO_SET_ROI_NONE),
        cmd(0, m.MAV_CMD_DO_SET_SERVO, 9, 1500),
        cmd(0, m.MAV_CMD_DO_LAND_START),
        cmd(0, m.MAV_CMD_DO_VTOL_TRANSITION, 4, 0),
        cmd(0, m.MAV_CMD_DO_SET_PARAMETER, 1, 2),  # an unknown DO_: accepted (docs/qgc.md §6)
        cmd(0, m.MAV_CMD_DO_GRIPPER, 1, 0),
    ]
    return renumber(items)


def test_every_supported_command_validates():
    items = full_mission()
    assert validate_mission(items) == []
    check_mission(items)
    mission = Mission(items)
    flown = {it.command for it in items if it.handling is Handling.FLOWN}
    assert flown == {16, 17, 19, 20, 21, 22, 93, 115, 177, 178, 179}
    ignored = {it.command for it in items if it.handling is Handling.IGNORED}
    assert {2000, 2001, 2500, 2501, 206, 214, 203, 530, 1000, 1001, 205, 195, 197, 183, 189, 3000, 180, 211} == ignored
    assert [it.command for it in mission.nav_items()] == [22, 16, 16, 16, 16, 19, 93, 17, 21, 20]
    assert validate_mission([], MISSION) == validate_mission([], FENCE) == validate_mission([], RALLY) == []


def test_fence_and_rally_items_validate():
    fence = renumber(
        [
            *(
                at(0, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, lat, lon, 0.0, frame=m.MAV_FRAME_GLOBAL, param1=4)
                for lat, lon in ((47.399, 8.543), (47.399, 8.548), (47.396, 8.548), (47.396, 8.543))
            ),
            *(
                at(0, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, lat, lon, 0.0, frame=m.MAV_FRAME_GLOBAL, param1=3)
                for lat, lon in ((47.3980, 8.5450), (47.3981, 8.5452), (47.3979, 8.5452))
            ),
            at(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=m.MAV_FRAME_GLOBAL, param1=300.0),
            at(0, m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 47.3985, 8.546, frame=m.MAV_FRAME_GLOBAL, param1=10.0),
            at(0, m.MAV_CMD_NAV_FENCE_RETURN_POINT, frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT, alt=20.0),
        ],
        FENCE,
    )
    assert validate_mission(fence, FENCE) == []
    shapes = Mission(fence, FENCE).fence_shapes()
    assert [type(s) for s in shapes] == [FencePolygon, FencePolygon, FenceCircle, FenceCircle]
    assert shapes[0].inclusion and not shapes[1].inclusion and len(shapes[1].vertices_deg) == 3
    assert shapes[2].radius_m == 300.0 and shapes[3].center_deg == pytest.approx((47.3985, 8.546))
    rally = renumber(
        [
            at(0, m.MAV_CMD_NAV_RALLY_POINT, alt=30.0),
            at(0, m.MAV_CMD_NAV_RALLY_POINT, 47.4, 8.55, frame=m.MAV_FRAME_GLOBAL, alt=520.0),
        ],
        RALLY,
    )
    assert validate_mission(rally, RALLY) == []


# ---- what is refused, with which MAV_MISSION_RESULT ----
WP = m.MAV_CMD_NAV_WAYPOINT


def one(item):
    """A takeoff, then the item under test at seq 1."""
    return renumber([at(0, m.MAV_CMD_NAV_TAKEOFF), item])


@pytest.mark.parametrize(
    "item, result",
    [
        (at(0, m.MAV_CMD_NAV_LOITER_TURNS), m.MAV_MISSION_UNSUPPORTED),
        (at(0, m.MAV_CMD_NAV_LOITER_TO_ALT), m.MAV_MISSION_UNSUPPORTED),
        (at(0, m.MAV_CMD_NAV_SPLINE_WAYPOINT), m.MAV_MISSION_UNSUPPORTED),
        (at(0, m.MAV_CMD_NAV_VTOL_TAKEOFF), m.MAV_MISSION_UNSUPPORTED),
        (cmd(0, m.MAV_CMD_CONDITION_DELAY, 5), m.MAV_MISSION_UNSUPPORTED),
        (cmd(0, m.MAV_CMD_DO_JUMP_TAG, 1, 1), m.MAV_MISSION_UNSUPPORTED),
        (cmd(0, 31000), m.MAV_MISSION_UNSUPPORTED),
        (at(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=100.0), m.MAV_MISSION_UNSUPPORTED),
        (at(0, m.MAV_CMD_NAV_RALLY_POINT), m.MAV_MISSION_UNSUPPORTED),
        (at(0, WP, frame=m.MAV_FRAME_LOCAL_NED), m.MAV_MISSION_UNSUPPORTED_FRAME),
        (at(0, WP, frame=m.MAV_FRAME_GLOBAL_TERRAIN_ALT), m.MAV_MISSION_UNSUPPORTED_FRAME),
        (at(0, WP, frame=m.MAV_FRAME_MISSION), m.MAV_MISSION_UNSUPPORTED_FRAME),
        (cmd(0, m.MAV_CMD_DO_SET_HOME, 0), m.MAV_MISSION_UNSUPPORTED_FRAME),  # a location needs a global frame
        (cmd(0, m.MAV_CMD_DO_CHANGE_SPEED, 1, 5, frame=m.MAV_FRAME_BODY_FRD), m.MAV_MISSION_UNSUPPORTED_FRAME),
        (at(0, WP, lat=90.5), m.MAV_MISSION_INVALID_PARAM5_X),
        (at(0, WP, lat=-91.0), m.MAV_MISSION_INVALID_PARAM5_X),
        (at(0, WP, lon=180.5), m.MAV_MISSION_INVALID_PARAM6_Y),
        (at(0, m.MAV_CMD_NAV_LAND, lon=-200.0), m.MAV_MISSION_INVALID_PARAM6_Y),
        (at(0, WP, alt=NAN), m.MAV_MISSION_INVALID_PARAM7),
        (at(0, m.MAV_CMD_NAV_TAKEOFF, alt=math.inf), m.MAV_MISSION_INVALID_PARAM7),
        (at(0, WP, param1=-1.0), m.MAV_MISSION_INVALID_PARAM1),
        (at(0, WP, param2=NAN), m.MAV_MISSION_INVALID_PARAM2),
        (at(0, m.MAV_CMD_NAV_LOITER_TIME, param1=NAN), m.MAV_MISSION_INVALID_PARAM1),
        (cmd(0, m.MAV_CMD_NAV_DELAY, -1, 12, 0, 0), m.MAV_MISSION_INVALID_PARAM1),
        (cmd(0, m.MAV_CMD_DO_JUMP, 5, 1), m.MAV_MISSION_INVALID_PARAM1),  # beyond the 2 items
        (cmd(0, m.MAV_CMD_DO_JUMP, -1, 1), m.MAV_MISSION_INVALID_PARAM1),
        (cmd(0, m.MAV_CMD_DO_JUMP, 0.5, 1), m.MAV_MISSION_INVALID_PARAM1),
        (cmd(0, m.MAV_CMD_DO_JUMP, 1, 1), m.MAV_MISSION_INVALID_PARAM1),  # to itself
        (cmd(0, m.MAV_CMD_DO_JUMP, 0, -2), m.MAV_MISSION_INVALID_PARAM2),
        (cmd(0, m.MAV_CMD_DO_CHANGE_SPEED, 1, NAN), m.MAV_MISSION_INVALID_PARAM2),
        (cmd(0, m.MAV_CMD_CONDITION_YAW, NAN, 0, 0, 0), m.MAV_MISSION_INVALID_PARAM1),
        (cmd(0, m.MAV_CMD_CONDITION_YAW, 90, 0, 2, 0), m.MAV_MISSION_INVALID_PARAM3),
        (cmd(0, m.MAV_CMD_CONDITION_YAW, 90, 0, 1, 3), m.MAV_MISSION_INVALID_PARAM4),
    ],
)
def test_refusals_carry_their_result_code(item, result):
    items = one(item)
    assert codes(items) == [(1, result)]
    with pytest.raises(MissionError) as e:
        check_mission(items)
    assert (e.value.seq, e.value.result) == (1, result) and e.value.reason
    with pytest.raises(MissionError):
        Mission(items)


def test_result_codes_are_the_mavlink_enum():
    # the brief guessed some numbers; these are MAV_MISSION_RESULT's
    assert (m.MAV_MISSION_UNSUPPORTED_FRAME, m.MAV_MISSION_UNSUPPORTED, m.MAV_MISSION_NO_SPACE) == (2, 3, 4)
    assert (
        m.MAV_MISSION_INVALID_PARAM1,
        m.MAV_MISSION_INVALID_PARAM5_X,
        m.MAV_MISSION_INVALID_PARAM6_Y,
        m.MAV_MISSION_INVALID_PARAM7,
        m.MAV_MISSION_INVALID_SEQUENCE,
    ) == (6, 10, 11, 12, 13)


def test_sequence_numbers_must_run_0_to_n_minus_1():
    items = renumber([at(0, m.MAV_CMD_NAV_TAKEOFF), at(0, WP), at(0, WP)])
    bad = [items[0], items[2], items[1]]
    assert codes(bad) == [(1, m.MAV_MISSION_INVALID_SEQUENCE), (2, m.MAV_MISSION_INVALID_SEQUENCE)]


def test_too_many_items_is_no_space():
    items = renumber([at(0, WP)] * 2001)
    assert codes(items) == [(2000, m.MAV_MISSION_NO_SPACE)]
    assert validate_mission(items[:2000]) == []
    assert codes(renumber([at(0, m.MAV_CMD_NAV_RALLY_POINT)] * 65, RALLY), RALLY) == [(64, m.MAV_MISSION_NO_SPACE)]


def test_wrong_mission_type_is_refused():
    assert codes([at(0, WP)], FENCE) == [(0, m.MAV_MISSION_ERROR)]
    assert codes(renumber([at(0, WP)], FENCE), FENCE) == [(0, m.MAV_MISSION_UNSUPPORTED)]
    assert codes([], 7) == [(0, m.MAV_MISSION_UNSUPPORTED)]


def test_jump_loop_without_an_item_to_fly_is_refused():
    items = renumber([at(0, WP), cmd(0, m.MAV_CMD_DO_JUMP, 2, -1), cmd(0, m.MAV_CMD_DO_JUMP, 1, -1)])
    assert codes(items) == [(1, m.MAV_MISSION_INVALID_PARAM1), (2, m.MAV_MISSION_INVALID_PARAM1)]


def vertex(lat, lon, n, command=m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    return at(0, command, lat, lon, 0.0, frame=m.MAV_FRAME_GLOBAL, param1=n)


@pytest.mark.parametrize(
    "fence, bad_seq",
    [
        ([vertex(47.39, 8.54, 2), vertex(47.40, 8.54, 2)], 0),  # fewer than 3 vertices
        ([vertex(47.39, 8.54, 3.5)] * 3, 0),  # not a whole count
        ([vertex(47.39, 8.54, 4), vertex(47.40, 8.54, 4), vertex(47.40, 8.55, 3)], 2),  # count changes
        (
            [
                vertex(47.39, 8.54, 3),
                vertex(47.40, 8.54, 3),
                vertex(47.40, 8.55, 3, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION),
            ],
            2,
        ),  # type changes
        ([vertex(47.39, 8.54, 4), vertex(47.40, 8.54, 4), vertex(47.40, 8.55, 4)], 2),  # incomplete at the end
        ([at(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=m.MAV_FRAME_GLOBAL, param1=math.nan)], 0),
        ([at(0, m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, frame=m.MAV_FRAME_GLOBAL, param1=-5.0)], 0),
    ],
)
def test_malformed_fences_are_refused(fence, bad_seq):
    items = renumber(fence, FENCE)
    problems = validate_mission(items, FENCE)
    assert problems and problems[0].seq == bad_seq and problems[0].result == m.MAV_MISSION_INVALID_PARAM1
    with pytest.raises(MissionError):
        fence_shapes(items)


def test_a_zero_radius_fence_circle_is_taken_as_px4_takes_it_and_holds_no_point():
    """MAVSDK's geofence example uploads Circle(Point(0, 0), 0, INCLUSION) beside its polygon."""
    square = ((47.399, 8.543), (47.399, 8.548), (47.396, 8.548), (47.396, 8.543))
    fence = renumber(
        [
            *(
                at(0, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, lat, lon, 0.0, frame=m.MAV_FRAME_GLOBAL, param1=4)
                for lat, lon in square
            ),
            at(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, 0.0, frame=m.MAV_FRAME_GLOBAL, param1=0.0),
        ],
        FENCE,
    )
    assert validate_mission(fence, FENCE) == []
    shapes = fence_shapes(fence)
    assert isinstance(shapes[1], FenceCircle) and shapes[1].radius_m == 0.0
    zones = fence_zones(fence, Home(47.3975, 8.5455, 488.0))
    home = (0.0, 0.0, 0.0)
    assert breach((0.0, 0.0, -10.0), home, 0.0, 0.0, zones) is None  # inside the polygon: the empty circle adds nothing
    assert breach((500.0, 0.0, -10.0), home, 0.0, 0.0, zones) == "outside the inclusion fence"


def test_fence_vertex_outside_the_globe_is_refused():
    items = renumber([vertex(95.0, 8.54, 3), vertex(47.40, 8.54, 3), vertex(47.40, 8.55, 3)], FENCE)
    assert codes(items, FENCE) == [(0, m.MAV_MISSION_INVALID_PARAM5_X)]


# ---- DO_JUMP resolution ----
def test_flight_order_follows_px4_jump_semantics():
    items = renumber(
        [
            at(0, m.MAV_CMD_NAV_TAKEOFF),  # 0
            at(0, WP),  # 1
            at(0, WP),  # 2
            cmd(0, m.MAV_CMD_DO_JUMP, 2, 1),  # 3: inner loop, once more
            cmd(0, m.MAV_CMD_DO_JUMP, 1, 1),  # 4: outer loop, once more
            cmd(0, m.MAV_CMD_NAV_RETURN_TO_LAUNCH),  # 5
        ]
    )
    mission = Mission(items)
    # counts last for the run, as PX4: the inner loop is not re-armed by the outer one
    assert [it.seq for it in mission.flight_order()] == [0, 1, 2, 2, 1, 2, 5]
    assert mission.resolve(3, {}) == (2, {3: 1})
    assert mission.resolve(3, {3: 1}) == (1, {3: 1, 4: 1})
    assert mission.resolve(6, {}) == (None, {})
    forever = Mission(renumber([at(0, WP), at(0, WP), cmd(0, m.MAV_CMD_DO_JUMP, 0, -1)]))
    assert [it.seq for it in itertools.islice(forever.flight_order(), 7)] == [0, 1, 0, 1, 0, 1, 0]


# ---- QGroundControl plans ----
def test_square_plan_parses_into_items_fence_and_rally():
    plan = parse_plan(DATA / "square.plan")
    assert plan.home == (47.3977419, 8.545594, 487.989)
    rel = m.MAV_FRAME_GLOBAL_RELATIVE_ALT
    expected = [
        MissionItem.at(0, 22, 47.3977419, 8.545594, 15.0, frame=rel, current=True, param4=NAN),
        MissionItem(1, m.MAV_FRAME_MISSION, 178, param1=1, param2=6, param3=-1),
        MissionItem.at(2, 16, 47.3981, 8.5453, 20.0, frame=rel, param4=NAN),
        MissionItem.at(3, 16, 47.3981, 8.5461, 20.0, frame=rel, param1=2, param2=1.5, param4=90),
        MissionItem(4, m.MAV_FRAME_MISSION, 2000, param3=1),
        MissionItem.at(5, 16, 47.3974, 8.5461, 25.0, frame=rel, param4=NAN),
        MissionItem.at(6, 16, 47.3974, 8.5453, 25.0, frame=rel, param4=NAN),
        MissionItem(7, m.MAV_FRAME_MISSION, 177, param1=2, param2=1),  # doJumpId 3 -> seq 2
        MissionItem.at(8, 19, 47.3977, 8.5457, 20.0, frame=rel, param1=5, param4=NAN),
        MissionItem(9, m.MAV_FRAME_MISSION, 20),
    ]
    assert list(plan.mission) == expected
    assert [it.seq for it in Mission(plan.mission).flight_order()] == [0, 1, 2, 3, 4, 5, 6, 2, 3, 4, 5, 6, 8, 9]
    shapes = fence_shapes(plan.fence)
    assert shapes == (
        FencePolygon(True, ((47.399, 8.5438), (47.399, 8.5474), (47.3965, 8.5474), (47.3965, 8.5438)), 0),
        FenceCircle(False, (47.39795, 8.54485), 12.5, 4),
    )
    assert all(it.frame == m.MAV_FRAME_GLOBAL and it.mission_type == FENCE for it in plan.fence)
    assert [(it.command, it.lat_deg, it.lon_deg, it.z, it.frame) for it in plan.rally] == [
        (5100, 47.3985, 8.5448, 30.0, rel),
        (5100, 47.397, 8.5465, 30.0, rel),
    ]
    assert validate_mission(plan.rally, RALLY) == []


def test_survey_plan_expands_its_generated_items():
    plan = parse_plan(DATA / "survey.plan")
    cmds = [it.command for it in plan.mission]
    assert cmds == [22, 16, 206] + [16] * 11 + [206, 20]
    assert [it.seq for it in plan.mission] == list(range(16))
    transect = [it for it in plan.mission if it.command == 16]
    assert len(transect) == 12 and all(it.z == 40.0 and it.frame == 3 for it in transect)
    assert (transect[1].lat_deg, transect[1].lon_deg) == (47.3972, 8.5462)
    assert [it.param1 for it in plan.mission if it.command == 206] == [25.0, 0.0]  # camera: ignored in flight
    assert len(Mission(plan.mission).nav_items()) == 14
    assert plan.fence == () and plan.rally == ()


@pytest.mark.parametrize("name", ["square.plan", "survey.plan"])
def test_plan_round_trip(name, tmp_path):
    plan = parse_plan(DATA / name)
    out = tmp_path / "out.plan"
    text = to_plan(plan, out)
    assert out.read_text() == text
    again = parse_plan(out)
    assert again == plan
    doc = json.loads(text)
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["mission"]["version"] == 2
    items = doc["mission"]["items"]
    assert all(i["type"] == "SimpleItem" for i in items)
    assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
    if name == "square.plan":
        assert items[0]["params"][3] is None  # NaN is written as null, as QGroundControl does
        assert items[7]["command"] == 177 and items[7]["params"][0] == 3  # back to a doJumpId
        assert doc["geoFence"]["circles"][0]["circle"]["radius"] == 12.5
        assert doc["rallyPoints"]["points"][1] == [47.397, 8.5465, 30.0]


def test_plan_from_text_and_breach_return():
    doc = json.loads((DATA / "square.plan").read_text())
    doc["geoFence"]["breachReturn"] = [47.3979, 8.5452, 25]
    plan = parse_plan(json.dumps(doc))
    ret = plan.fence[-1]
    assert ret.command == m.MAV_CMD_NAV_FENCE_RETURN_POINT and ret.z == 25.0
    assert parse_plan(to_plan(plan)) == plan
    minimal = PlanFile(mission=(MissionItem.at(0, 22, 47.0, 8.0, 10.0, current=True),))
    again = parse_plan(to_plan(minimal))
    assert again.mission == minimal.mission and again.home == (47.0, 8.0, 0.0)


# ---- bad files ----
def edited(change):
    doc = json.loads((DATA / "square.plan").read_text())
    change(doc)
    return json.dumps(doc)


def item(doc, i):
    return doc["mission"]["items"][i]


@pytest.mark.parametrize(
    "change, where, result",
    [
        (lambda d: d.update(fileType="Mission"), "fileType", None),
        (lambda d: d.update(version=2), "version", None),
        (lambda d: d["mission"].update(version=1), "mission.version", None),
        (lambda d: d["mission"].pop("items"), "mission.items", None),
        (lambda d: item(d, 1).update(params=[1, 2, 3]), "mission.items[1].params", None),
        (lambda d: item(d, 1)["params"].__setitem__(2, "x"), "mission.items[1].params[2]", None),
        (lambda d: item(d, 2)["params"].__setitem__(4, None), "mission.items[2].params[4]", None),
        (lambda d: item(d, 2).update(command="16"), "mission.items[2].command", None),
        (lambda d: item(d, 2).update(type="Waypoint"), "mission.items[2].type", None),
        (lambda d: item(d, 3).update(doJumpId=2), "mission.items[3].doJumpId", None),
        (lambda d: item(d, 7)["params"].__setitem__(0, 42), "mission.items[7].params[0]", m.MAV_MISSION_INVALID_PARAM1),
        (lambda d: item(d, 2)["params"].__setitem__(4, 95.0), "mission.items[2]", m.MAV_MISSION_INVALID_PARAM5_X),
        (lambda d: item(d, 2).update(frame=10), "mission.items[2]", m.MAV_MISSION_UNSUPPORTED_FRAME),
        (lambda d: item(d, 2).update(command=18), "mission.items[2]", m.MAV_MISSION_UNSUPPORTED),
        (lambda d: d["mission"].update(plannedHomePosition=[47.0, 8.0]), "mission.plannedHomePosition", None),
        (
            lambda d: d["geoFence"]["polygons"][0]["polygon"].__delitem__(slice(2, None)),
            "geoFence.polygons[0].polygon[0]",
            m.MAV_MISSION_INVALID_PARAM1,
        ),
        (
            lambda d: d["geoFence"]["polygons"][0]["polygon"].__setitem__(1, [47.0]),
            "geoFence.polygons[0].polygon[1]",
            None,
        ),
        (
            lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=-1),
            "geoFence.circles[0].circle",
            m.MAV_MISSION_INVALID_PARAM1,
        ),
        (lambda d: d["geoFence"].update(version=1), "geoFence.version", None),
        (lambda d: d["rallyPoints"]["points"].__setitem__(0, [47.0, 8.0]), "rallyPoints.points[0]", None),
        (
            lambda d: d["rallyPoints"]["points"].__setitem__(1, [47.0, 190.0, 30.0]),
            "rallyPoints.points[1]",
            m.MAV_MISSION_INVALID_PARAM6_Y,
        ),
    ],
)
def test_bad_plans_name_the_file_and_the_json_path(change, where, result):
    with pytest.raises(PlanError) as e:
        parse_plan(edited(change), source="mine.plan")
    msg = str(e.value)
    assert msg.startswith("mine.plan: ") and (msg.startswith(f"mine.plan: {where}:") or f"'{where}'" in msg), msg
    assert e.value.result == result


def test_unsupported_complex_items_are_refused_clearly():
    def corridor(d):
        d["mission"]["items"][2] = {
            "type": "ComplexItem",
            "complexItemType": "CorridorScan",
            "version": 2,
            "TransectStyleComplexItem": {"Items": []},
            "polyline": [],
        }

    with pytest.raises(PlanError, match=r"mine.plan: mission.items\[2\]: complex item 'CorridorScan' is not supported"):
        parse_plan(edited(corridor), source="mine.plan")
    doc = json.loads((DATA / "survey.plan").read_text())
    doc["mission"]["items"][1]["TransectStyleComplexItem"]["Items"] = []
    with pytest.raises(PlanError, match=r"mission.items\[1\].TransectStyleComplexItem.Items: the survey holds no"):
        parse_plan(json.dumps(doc), source="mine.plan")


def test_unreadable_plans(tmp_path):
    with pytest.raises(PlanError, match="nothing.plan: cannot read"):
        parse_plan(tmp_path / "nothing.plan")
    bad = tmp_path / "bad.plan"
    bad.write_text('{"fileType": "Plan",')
    with pytest.raises(PlanError, match="bad.plan: not valid JSON"):
        parse_plan(bad)
    with pytest.raises(PlanError, match="file: expected a table"):
        parse_plan("[1, 2]", source="x")
    assert parse_plan(edited(lambda d: item(d, 2).update(command=18)), validate=False).mission[2].command == 18


def test_handling_table():
    assert handling(m.MAV_CMD_NAV_WAYPOINT) is Handling.FLOWN
    assert handling(m.MAV_CMD_DO_VTOL_TRANSITION) is Handling.IGNORED
    assert handling(m.MAV_CMD_NAV_VTOL_LAND) is Handling.UNSUPPORTED
    assert handling(m.MAV_CMD_NAV_FENCE_RETURN_POINT, FENCE) is Handling.STORED
    assert handling(m.MAV_CMD_NAV_RALLY_POINT, RALLY) is Handling.STORED
    assert handling(m.MAV_CMD_NAV_WAYPOINT, RALLY) is Handling.UNSUPPORTED

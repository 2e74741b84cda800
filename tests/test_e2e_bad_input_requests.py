"""End to end with bad requests that are well-formed MAVLink: a real `sitl run` subprocess
gets mission and fence uploads it must refuse (a count of 65535, a one-vertex polygon),
out-of-range and wrongly typed PARAM_SETs, and state-changing messages addressed to another
system; each gets the protocol's own refusal (or no reply) and changes nothing.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import (
    OTHER_SYSTEM,
    Gcs,
    connected_gcs,
    distance_m,
    int32_as_float,
    is_,
    offset_deg,
    param_raw,
    running_vehicle,
)
from qgc_e2e_support import mission_download, mission_upload

M = mavlink
SILENCE_S = 1.5  # "no reply": nothing within this

pytestmark = pytest.mark.timeout(150)

vehicle = pytest.fixture(scope="module", name="vehicle")(running_vehicle)


gcs = pytest.fixture(scope="module", name="gcs")(connected_gcs)


def _plan(gcs: Gcs) -> tuple[list, list]:
    home = gcs.last["HOME_POSITION"]
    hlat, hlon = home.latitude / 1e7, home.longitude / 1e7
    la, lo = offset_deg(hlat, hlon, 20, 0)
    mission = [
        (3, 22, 0, home.latitude, home.longitude, 5.0),
        (3, 16, 0, round(la * 1e7), round(lo * 1e7), 5.0),
        (2, 20, 0, 0, 0, 0.0),
    ]
    fence = [(0, 5003, 500.0, home.latitude, home.longitude, 0.0)]  # an inclusion circle of 500 m
    return mission, fence


def test_mission_count_65535_is_no_space(gcs):
    mission, fence = _plan(gcs)
    ack = mission_upload(gcs, mission, 0)
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    stored = mission_download(gcs, 0)
    since = gcs.mark()
    gcs.send(gcs.mav.mission_count_encode(gcs.V, 1, 65535, 0))
    ack = gcs.wait(lambda m: m.get_type() in ("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"), 1.5, since)
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_NO_SPACE and ack.mission_type == 0, ack
    assert mission_download(gcs, 0) == stored


def test_fence_of_one_polygon_vertex_is_refused(gcs):
    _, fence = _plan(gcs)
    ack = mission_upload(gcs, fence, 1)
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    stored = mission_download(gcs, 1)
    assert stored and stored[0][0] == 5003
    home = gcs.last["HOME_POSITION"]
    for vertices in (1.0, 4.0):  # a "polygon" of one point; a 4-vertex polygon cut after its first
        ack = mission_upload(gcs, [(0, 5001, vertices, home.latitude, home.longitude, 0.0)], 1)
        assert ack.type not in (M.MAV_MISSION_ACCEPTED,) and ack.mission_type == 1, ack
        assert mission_download(gcs, 1) == stored, "fence changed by a refused upload"


def read_param(gcs: Gcs, name: str) -> object:
    since = gcs.mark()
    gcs.send(gcs.mav.param_request_read_encode(gcs.V, 1, name.encode(), -1))
    return gcs.wait(is_("PARAM_VALUE", param_id=name), 1.0, since)


@pytest.mark.parametrize(
    "name, ptype, wire",
    [
        ("MPC_XY_CRUISE", M.MAV_PARAM_TYPE_REAL32, 100.0),  # max 20
        ("MPC_XY_CRUISE", M.MAV_PARAM_TYPE_REAL32, math.nan),
        ("COM_DL_LOSS_T", M.MAV_PARAM_TYPE_INT32, int32_as_float(1)),  # min 5
        ("COM_DL_LOSS_T", M.MAV_PARAM_TYPE_REAL32, 60.0),  # wrong type
    ],
)
def test_param_set_out_of_range_echoes_the_unchanged_value(gcs, name, ptype, wire):
    old = read_param(gcs, name)
    since = gcs.mark()
    gcs.send(gcs.mav.param_set_encode(gcs.V, 1, name.encode(), wire, ptype))
    echo = gcs.wait(is_("PARAM_VALUE", param_id=name), 1.0, since, f"PARAM_VALUE echo of {name}")
    assert param_raw(echo) == param_raw(old) and echo.param_type == old.param_type, (old, echo)
    assert (echo.param_index, echo.param_count) == (old.param_index, old.param_count)
    assert param_raw(read_param(gcs, name)) == param_raw(old)


def test_messages_for_another_system_get_no_reply(gcs):
    other = OTHER_SYSTEM
    mav = gcs.mav
    old = read_param(gcs, "MPC_XY_CRUISE")
    mission_before = mission_download(gcs, 0)
    mode, home0 = gcs.mode(), gcs.last["HOME_POSITION"]
    far = offset_deg(home0.latitude / 1e7, home0.longitude / 1e7, 300, 0)
    since = gcs.mark()
    for c in (1, 0):
        gcs.send(mav.command_long_encode(other, c, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        gcs.send(mav.command_long_encode(other, c, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
        lat, lon = round(far[0] * 1e7), round(far[1] * 1e7)
        gcs.send(mav.command_int_encode(other, c, 0, 179, 0, 0, 0, 0, 0, 0, lat, lon, 500))
        gcs.send(mav.param_set_encode(other, c, b"MPC_XY_CRUISE", 7.5, M.MAV_PARAM_TYPE_REAL32))
        gcs.send(mav.param_request_read_encode(other, c, b"MPC_XY_CRUISE", -1))
        gcs.send(mav.param_request_list_encode(other, c))
    gcs.send(mav.set_mode_encode(other, 1, 0x00030000))
    gcs.send(mav.mission_count_encode(other, 1, 2, 0))
    gcs.send(mav.mission_request_list_encode(other, 1, 0))
    gcs.send(mav.mission_clear_all_encode(other, 1, 255))
    gcs.send(mav.ping_encode(1, 7, other, 1))
    replies = ("COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT", "MISSION_ACK")
    assert gcs.no_message(
        lambda m: m.get_type() in replies or (m.get_type() == "PING" and m.seq == 7), SILENCE_S, since
    ), [m for m in gcs.collect(since) if m.get_type() in replies]
    assert not gcs.armed() and gcs.mode() == mode
    assert param_raw(read_param(gcs, "MPC_XY_CRUISE")) == param_raw(old)
    assert mission_download(gcs, 0) == mission_before
    home = gcs.last["HOME_POSITION"]
    assert distance_m(home.latitude / 1e7, home.longitude / 1e7, home0.latitude / 1e7, home0.longitude / 1e7) < 1.0


def test_vehicle_log_clean(vehicle, gcs):
    assert vehicle.alive()
    log = vehicle.log()
    assert "Traceback" not in log, log[-4000:]
    assert gcs.v1_frames == 0 and not gcs.foreign, gcs.foreign[:5]

"""Helpers of the QGroundControl end-to-end tests (test_e2e_qgc_connect.py,
test_e2e_qgc_flight.py): QGC's timeouts, its ACK check, and its parameter write and mission
download as QGC does them (docs/qgc.md §11), on a `fake_qgc.Gcs`.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import Gcs, int32_as_float

M = mavlink
ACK_TIMEOUT_S = 1.2  # QGC 5.1 command ack timeout (4.4/5.0: 3 s)
ARMED_WITHIN_S = 1.5  # start-mission / start-takeoff check of the armed bit
MODE_WITHIN_S = 1.3  # _setFlightModeAndValidate, per try
COMM_LOST_S = 3.5  # QGC declares comm lost after this long without a vehicle heartbeat
PARAM_FIRST_S, PARAM_GAP_S, PARAM_READ_S, PARAM_READ_TRIES = 5.0, 3.0, 1.0, 5
PARAM_SET_ECHO_S = 1.0
MISSION_COUNT_S, MISSION_ITEM_S, MISSION_REQUEST_S = 1.5, 0.25, 1.5
FLIGHT_S = 60.0  # bound on physical progress (climb, transit, landing), wall seconds


def ack_ok(ack, result=M.MAV_RESULT_ACCEPTED):
    assert ack.result == result, f"COMMAND_ACK({ack.command}) result {ack.result}, expected {result}"
    assert (ack.target_system, ack.target_component) == (255, 190), "ACK not addressed to the GCS"


def download(gcs: Gcs, mission_type: int) -> list:
    """QGC's PlanManager download: REQUEST_LIST (1.5 s), each REQUEST_INT (250 ms), final ACK."""
    V = gcs.V
    since = gcs.mark()
    gcs.send(gcs.mav.mission_request_list_encode(V, 1, mission_type))
    count = gcs.wait(
        lambda m: m.get_type() == "MISSION_COUNT" and m.get_srcComponent() == 1,
        MISSION_COUNT_S,
        since,
        f"MISSION_COUNT type {mission_type}",
    )
    assert count.mission_type == mission_type, "mission_type not echoed"
    assert (count.target_system, count.target_component) == (255, 190)
    items = []
    for seq in range(count.count):
        since = gcs.mark()
        gcs.send(gcs.mav.mission_request_int_encode(V, 1, seq, mission_type))
        item = gcs.wait(
            lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq,
            MISSION_ITEM_S,
            since,
            f"MISSION_ITEM_INT {seq} type {mission_type}",
        )
        assert item.mission_type == mission_type
        items.append(item)
    gcs.send(gcs.mav.mission_ack_encode(V, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return items


def param_set(gcs: Gcs, name: str, value: float, ptype: int) -> object:
    """QGC 5.1's write: PARAM_SET, an echo with the same name, type and value within 1 s, 3 tries."""
    wire = int32_as_float(int(value)) if ptype == M.MAV_PARAM_TYPE_INT32 else float(value)
    for _ in range(3):
        since = gcs.mark()
        gcs.send(gcs.mav.param_set_encode(gcs.V, 1, name.encode(), wire, ptype))
        try:
            return gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, PARAM_SET_ECHO_S, since)
        except AssertionError:
            continue
    raise AssertionError(f"no PARAM_VALUE echo for {name}")


def mission_upload(gcs: Gcs, items: list, mission_type: int) -> object:
    """Upload (frame, command, p1, x, y, z) items; returns the MISSION_ACK (which may come early)."""
    since = gcs.mark()
    gcs.send(gcs.mav.mission_count_encode(gcs.V, 1, len(items), mission_type))
    for seq, (frame, cmd, p1, x, y, z) in enumerate(items):
        m = gcs.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 1.5, since, f"request {seq}")
        if m.get_type() == "MISSION_ACK":
            return m
        assert m.seq == seq and m.mission_type == mission_type
        since = gcs.mark()
        gcs.send(
            gcs.mav.mission_item_int_encode(
                gcs.V, 1, seq, frame, cmd, int(seq == 0), 1, p1, 0, 0, math.nan, x, y, z, mission_type
            )
        )
    return gcs.wait(lambda m: m.get_type() == "MISSION_ACK", 1.5, since, "final MISSION_ACK")


def mission_download(gcs: Gcs, mission_type: int) -> list:
    since = gcs.mark()
    gcs.send(gcs.mav.mission_request_list_encode(gcs.V, 1, mission_type))
    n = gcs.wait(lambda m: m.get_type() == "MISSION_COUNT", 1.5, since).count
    items = []
    for seq in range(n):
        since = gcs.mark()
        gcs.send(gcs.mav.mission_request_int_encode(gcs.V, 1, seq, mission_type))
        items.append(gcs.wait(lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq, 0.5, since))
    gcs.send(gcs.mav.mission_ack_encode(gcs.V, 1, 0, mission_type))
    return [(i.command, i.x, i.y, round(i.z, 3)) for i in items]

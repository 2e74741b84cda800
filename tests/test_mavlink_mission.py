"""The mission microservice, message by message: upload, download, retries and timeouts
(mission_bench.py: a fake GCS, a fake clock, no sockets). Progress: test_mavlink_mission_progress.py."""

import pytest

from firmware_bridge.autopilot.mission import MissionItem
from firmware_bridge.mavlink.services.mission import RETRY_US, TIMEOUT_US
from mission_bench import QGC, SDK, Bench, M, as_downloaded, at, fence_items, five_items, rally_items


@pytest.fixture
def bench():
    return Bench()


# ---------------------------------------------------------------- upload and download
def test_upload_five_items_then_download_them(bench):
    g = bench.gcs()
    items = five_items()
    g.send("mission_count", 1, 1, 5, 0)
    seen = []
    for _ in range(5):
        out = bench.out()
        ((req, to),) = out
        assert req.get_type() == "MISSION_REQUEST_INT" and to == QGC
        seen.append(req.seq)
        g.item(items[req.seq])
    assert seen == [0, 1, 2, 3, 4]
    out = bench.out()
    assert [m.get_type() for m, _ in out] == ["MISSION_ACK", "MISSION_CURRENT"]
    ack, cur = out[0][0], out[1][0]
    assert (ack.type, ack.mission_type, ack.target_system, ack.target_component) == (0, 0, 255, 190)
    assert out[0][1] == QGC and out[1][1] is None  # MISSION_CURRENT goes to every peer
    assert (cur.seq, cur.total, cur.mission_state) == (0, 5, M.MISSION_STATE_NOT_STARTED)
    assert bench.ap.missions[0] == tuple(items)  # the autopilot holds the items as sent
    assert g.download() == as_downloaded(items)
    assert not bench.svc._downloads  # the final ACK ended the download


def test_fence_and_rally_round_trip_with_mission_type_echoed(bench):
    g = bench.gcs()
    fence, rally = fence_items(), rally_items()
    assert g.upload(fence, 1).type == M.MAV_MISSION_ACCEPTED
    ack = g.upload(rally, 2)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, 2)
    assert bench.ap.missions[1] == tuple(fence) and bench.ap.missions[2] == tuple(rally)
    assert len(bench.ap.fence_zones) == 2
    assert g.download(1) == as_downloaded(fence)
    assert g.download(2) == as_downloaded(rally)
    assert g.download(0) == []  # no mission: count 0, the GCS acks at once


def test_frame_3_and_6_uploads_are_both_reported_in_frame_6(bench):
    g = bench.gcs()
    for frame in (3, 6):
        items = [at(0, 22, 0, 0, 10, frame=frame, current=True), at(1, 16, 10, 0, 10, frame=frame)]
        assert g.upload(items).type == 0
        assert [it.frame for it in g.download()] == [6, 6]


def test_a_refused_item_answers_its_code_and_keeps_the_old_mission(bench):
    g = bench.gcs()
    good = five_items()
    assert g.upload(good).type == 0
    bench.out()
    bad = list(good)
    bad[2] = at(2, 18, 10, 10, 10)  # NAV_LOITER_TURNS: the path flown would differ
    ack = g.upload(bad)
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    assert bench.ap.missions[0] == tuple(good)
    local = list(good)
    local[1] = MissionItem(1, M.MAV_FRAME_LOCAL_NED, 16, x=10, y=0, z=-5)
    assert g.upload(local).type == M.MAV_MISSION_UNSUPPORTED_FRAME
    jump = list(good)
    jump[2] = MissionItem(2, 2, 177, param1=9, param2=1)  # DO_JUMP to an item that does not exist
    assert g.upload(jump).type == M.MAV_MISSION_INVALID_PARAM1
    assert bench.ap.missions[0] == tuple(good)
    assert g.download() == as_downloaded(good)


def test_refusal_reason_is_told_by_statustext(bench):
    g = bench.gcs()
    bad = five_items()
    bad[2] = at(2, 18, 10, 10, 10)
    g.send("mission_count", 1, 1, 5, 0)
    for it in bad:
        bench.out()
        g.item(it)
    out = bench.out()
    assert [m.get_type() for m, _ in out][0] == "MISSION_ACK"
    text = "".join(m.text for m, _ in out if m.get_type() == "STATUSTEXT")
    assert "item 2" in text and "LOITER_TURNS" in text


def test_count_above_the_limit_is_no_space(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 65535, 0)
    (ack,) = bench.sent()
    assert (ack.get_type(), ack.type, ack.mission_type) == ("MISSION_ACK", M.MAV_MISSION_NO_SPACE, 0)
    g.send("mission_count", 1, 1, 257, 1)  # the fence holds 256
    (ack,) = bench.sent()
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_NO_SPACE, 1)
    bench.tick(10)  # no transfer was started: nothing is requested later
    assert bench.sent("MISSION_REQUEST_INT") == []


def test_unknown_mission_type_is_unsupported(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 3, 7)
    (ack,) = bench.sent()
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_UNSUPPORTED, 7)


def test_fence_polygon_of_one_vertex_is_refused(bench):
    g = bench.gcs()
    assert g.upload(fence_items(), 1).type == 0
    one = [at(0, 5001, 0, 0, 0, frame=0, mission_type=1, param1=1.0)]
    ack = g.upload(one, 1)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_INVALID_PARAM1, 1)
    assert bench.ap.missions[1] == tuple(fence_items())
    short = fence_items()[:2] + [at(2, 5004, 0, 0, 0, frame=0, mission_type=1, param1=5.0)]
    assert g.upload(short, 1).type == M.MAV_MISSION_INVALID_PARAM1  # polygon cut after 2 of 4


def test_count_zero_clears_and_is_acked_at_once(bench):
    g = bench.gcs()
    assert g.upload(five_items()).type == 0
    assert g.upload(fence_items(), 1).type == 0
    bench.out()
    g.send("mission_count", 1, 1, 0, 1)
    (ack,) = bench.sent()
    assert (ack.type, ack.mission_type) == (0, 1)
    assert bench.ap.missions[1] == () and bench.ap.fence_zones == ()
    g.send("mission_count", 1, 1, 0, 0)
    ack, cur = bench.sent()
    assert ack.type == 0 and bench.ap.missions[0] == ()
    assert (cur.get_type(), cur.total, cur.mission_state) == ("MISSION_CURRENT", 65535, M.MISSION_STATE_NO_MISSION)


# ---------------------------------------------------------------- retries, timeouts, restarts
def test_a_missing_item_is_requested_again_on_the_sim_clock_then_cancelled(bench):
    g = bench.gcs()
    old = five_items()
    assert g.upload(old).type == 0
    bench.out()
    g.send("mission_count", 1, 1, 3, 0)
    assert [m.seq for m in bench.sent("MISSION_REQUEST_INT")] == [0]
    g.item(at(0, 22, 0, 0, 10, current=True))
    assert [m.seq for m in bench.sent("MISSION_REQUEST_INT")] == [1]
    bench.tick(0.1)
    assert bench.sent("MISSION_REQUEST_INT") == []  # not yet: 250 ms
    bench.tick(0.2)
    (again,) = bench.sent("MISSION_REQUEST_INT", to=QGC)
    assert (again.seq, again.mission_type) == (1, 0)
    requests = 1
    acks = []
    for _ in range(100):
        bench.tick(0.05)
        out = bench.out()
        requests += sum(1 for m, _ in out if m.get_type() == "MISSION_REQUEST_INT")
        acks += [(m, to) for m, to in out if m.get_type() == "MISSION_ACK"]
        texts = [m.text for m, _ in out if m.get_type() == "STATUSTEXT"]
        if acks:
            break
    ((ack, to),) = acks
    assert (ack.type, ack.mission_type, to) == (M.MAV_MISSION_OPERATION_CANCELLED, 0, QGC)
    assert "Operation timeout" in texts
    assert bench.t_us > TIMEOUT_US and 15 <= requests <= TIMEOUT_US // RETRY_US + 1
    assert bench.ap.missions[0] == tuple(old)  # nothing changed
    bench.tick(1.0)
    assert bench.sent("MISSION_REQUEST_INT") == []  # and the upload is over
    g.item(at(1, 16, 10, 0, 10))  # too late: no transfer
    (late,) = bench.sent("MISSION_ACK")
    assert late.type == M.MAV_MISSION_ERROR


def test_an_item_out_of_sequence_is_ignored_and_the_expected_one_asked_again(bench):
    g = bench.gcs()
    items = five_items()
    g.send("mission_count", 1, 1, 5, 0)
    bench.out()
    g.item(items[0])
    bench.out()
    g.item(items[2])  # skips 1
    assert bench.out() == []
    g.item(items[0])  # a duplicate of 0
    assert bench.out() == []
    bench.tick(0.3)
    (req,) = bench.sent("MISSION_REQUEST_INT")
    assert req.seq == 1
    for it in items[1:]:
        g.item(it)
    assert bench.sent("MISSION_ACK")[0].type == 0
    assert bench.ap.missions[0] == tuple(items)


def test_a_new_count_mid_upload_restarts_it(bench):
    g = bench.gcs()
    items = five_items()
    g.send("mission_count", 1, 1, 5, 0)
    for it in items[:3]:
        bench.out()
        g.item(it)
    bench.out()
    short = [at(0, 22, 0, 0, 20, current=True), at(1, 16, 50, 0, 20), at(2, 21, 50, 0, 0)]
    g.send("mission_count", 1, 1, 3, 0)
    (req,) = bench.sent("MISSION_REQUEST_INT")
    assert req.seq == 0  # from the start: the two lists cannot mix
    assert g.upload(short).type == 0
    assert bench.ap.missions[0] == tuple(short)


def test_a_lost_request_and_a_repeated_count_ask_for_item_0_again(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 5, 0)
    g.send("mission_count", 1, 1, 5, 0)  # MAVSDK resends its count until it hears a request
    assert [m.seq for m in bench.sent("MISSION_REQUEST_INT")] == [0, 0]
    for it in five_items():
        g.item(it)
    assert bench.sent("MISSION_ACK")[0].type == 0


def test_an_upload_from_another_peer_is_refused_while_one_runs(bench):
    qgc, sdk = bench.gcs(), bench.gcs(SDK, 245, 190)
    items = five_items()
    qgc.send("mission_count", 1, 1, 5, 0)
    bench.out()
    qgc.item(items[0])
    bench.out()
    sdk.send("mission_count", 1, 1, 2, 0)
    out = bench.out()
    assert [(m.get_type(), m.type, to) for m, to in out] == [("MISSION_ACK", M.MAV_MISSION_ERROR, SDK)]
    assert (out[0][0].target_system, out[0][0].target_component) == (245, 190)
    sdk.item(items[1])  # its items are not taken into the running upload
    assert bench.sent("MISSION_ACK", to=QGC) == []
    for it in items[1:]:
        qgc.item(it)
    assert bench.sent("MISSION_ACK", to=QGC)[0].type == 0
    assert bench.ap.missions[0] == tuple(items)


def test_a_download_by_another_peer_during_an_upload_gets_the_stored_mission(bench):
    qgc, sdk = bench.gcs(), bench.gcs(SDK, 245, 190)
    old = five_items()
    assert qgc.upload(old).type == 0
    new = [at(0, 22, 0, 0, 30, current=True), at(1, 21, 0, 0, 0)]
    qgc.send("mission_count", 1, 1, 2, 0)
    qgc.item(new[0])
    bench.out()
    assert sdk.download() == as_downloaded(old)
    qgc.item(new[1])
    assert bench.sent("MISSION_ACK", to=QGC)[0].type == 0
    assert sdk.download() == as_downloaded(new)


def test_a_download_keeps_its_snapshot_when_the_mission_changes(bench):
    qgc, sdk = bench.gcs(), bench.gcs(SDK, 245, 190)
    old = five_items()
    assert qgc.upload(old).type == 0
    sdk.send("mission_request_list", 1, 1, 0)
    assert bench.sent("MISSION_COUNT", to=SDK)[0].count == 5
    qgc.send("mission_clear_all", 1, 1, 0)
    bench.out()
    sdk.send("mission_request_int", 1, 1, 4, 0)
    (item,) = bench.sent("MISSION_ITEM_INT", to=SDK)
    assert item.command == 20


def test_a_request_beyond_the_count_ends_the_download_with_error(bench):
    g = bench.gcs()
    g.upload(five_items())
    g.send("mission_request_list", 1, 1, 0)
    bench.out()
    g.send("mission_request_int", 1, 1, 5, 0)
    (ack,) = bench.sent("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ERROR
    g.send("mission_request_int", 1, 1, 0, 0)  # no download any more: ignored, as PX4
    assert bench.sent() == []


def test_a_repeated_last_item_gets_the_final_ack_again(bench):
    g = bench.gcs()
    items = five_items()
    assert g.upload(items).type == 0
    bench.out()
    g.item(items[-1])  # the GCS did not hear our ACK
    (ack,) = bench.sent()
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", 0)


def test_the_gcs_can_cancel_an_upload(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 5, 0)
    bench.out()
    g.send("mission_ack", 1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0)
    bench.tick(1.0)
    assert bench.sent("MISSION_REQUEST_INT") == [] and bench.ap.missions[0] == ()

"""The mission microservice: float items, clear, set current, MISSION_CURRENT and
MISSION_ITEM_REACHED progress, and garbage (mission_bench.py: a fake GCS, a fake clock, no sockets)."""

import math

import pytest

from firmware_bridge.autopilot.events import ItemReached, MissionCurrent, MissionFinished, ModeChanged, StatusText
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.mavlink.services.mission import CURRENT_PERIOD_US, RETRY_US, TIMEOUT_US
from mission_bench import LAT, LON, QGC, Bench, M, fence_items, five_items, rally_items


@pytest.fixture
def bench():
    return Bench()


# ---------------------------------------------------------------- float messages
def test_float_mission_items_are_accepted_and_answered_in_kind(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 2, 0)
    assert bench.sent()[0].get_type() == "MISSION_REQUEST_INT"
    g.send("mission_item", 1, 1, 0, 3, 22, 1, 1, 0, 0, 0, math.nan, LAT, LON, 10.0, 0)
    (req,) = bench.sent()
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST", 1)  # PX4 follows the GCS to float
    g.send("mission_item", 1, 1, 1, 3, 16, 0, 1, 0, 0, 0, math.nan, LAT + 1e-3, LON, 12.0, 0)
    assert bench.sent("MISSION_ACK")[0].type == 0
    first = bench.ap.missions[0][0]
    assert abs(first.lat_deg - LAT) < 1e-5 and abs(first.lon_deg - LON) < 1e-5 and first.frame == 3
    g.send("mission_request_list", 1, 1, 0)
    bench.out()
    g.send("mission_request", 1, 1, 1, 0)
    (item,) = bench.sent()
    assert (item.get_type(), item.frame, item.command) == ("MISSION_ITEM", 3, 16)
    assert abs(item.x - (LAT + 1e-3)) < 1e-5


def test_float_items_in_int_frames_are_unsupported_frame(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 1, 0)
    g.send("mission_item", 1, 1, 0, 6, 16, 1, 1, 0, 0, 0, 0, LAT, LON, 10.0, 0)
    (ack,) = bench.sent("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_UNSUPPORTED_FRAME


def test_an_unsupported_ack_switches_the_request_format(bench):
    g = bench.gcs()
    g.send("mission_count", 1, 1, 1, 0)
    bench.out()
    g.send("mission_ack", 1, 1, M.MAV_MISSION_UNSUPPORTED, 0)
    assert bench.sent()[0].get_type() == "MISSION_REQUEST"
    g.send("mission_ack", 1, 1, M.MAV_MISSION_UNSUPPORTED, 0)
    assert bench.sent()[0].get_type() == "MISSION_REQUEST_INT"


# ---------------------------------------------------------------- clear, set current, progress
def test_clear_all(bench):
    g = bench.gcs()
    g.upload(five_items())
    g.upload(fence_items(), 1)
    g.upload(rally_items(), 2)
    bench.out()
    g.send("mission_clear_all", 1, 1, 2)
    (ack,) = bench.sent()
    assert (ack.get_type(), ack.type, ack.mission_type) == ("MISSION_ACK", 0, 2)
    assert bench.ap.missions[2] == () and bench.ap.missions[0] != ()
    g.send("mission_clear_all", 1, 1, 255)
    ack, cur = bench.sent()
    assert (ack.type, ack.mission_type) == (0, 255)
    assert all(bench.ap.missions[k] == () for k in (0, 1, 2))
    assert (cur.total, cur.mission_state) == (65535, M.MISSION_STATE_NO_MISSION)
    g.send("mission_clear_all", 1, 1, 9)
    assert bench.sent()[0].type == M.MAV_MISSION_UNSUPPORTED


def test_set_current(bench):
    g = bench.gcs()
    g.upload(five_items())
    bench.out()
    g.send("mission_set_current", 1, 1, 3)
    (cur,) = bench.sent()
    assert (cur.get_type(), cur.seq, cur.total) == ("MISSION_CURRENT", 3, 5)
    assert bench.ap.mission_current == 3
    assert MissionCurrent(3) in bench.ap.events
    g.send("mission_set_current", 1, 1, 5)  # out of range: nothing changes, PX4 sends no MISSION_CURRENT
    assert bench.sent("MISSION_CURRENT") == [] and bench.ap.mission_current == 3
    assert any(isinstance(e, StatusText) and "does not exist" in e.text for e in bench.ap.events)
    assert g.download()[3].current and not g.download()[0].current


def test_set_current_is_ignored_during_the_peers_upload(bench):
    g = bench.gcs()
    g.upload(five_items())
    g.send("mission_count", 1, 1, 2, 0)
    bench.out()
    g.send("mission_set_current", 1, 1, 2)
    assert bench.ap.mission_current == 0 and bench.sent("MISSION_CURRENT") == []


def test_mission_current_state_follows_mode_and_events(bench):
    ap, svc = bench.ap, bench.svc

    def current():
        bench.tick(CURRENT_PERIOD_US / 1e6)  # the 1 Hz one
        (m,) = bench.sent("MISSION_CURRENT")
        return m.seq, m.total, m.mission_state, m.mission_mode

    assert current() == (0, 65535, M.MISSION_STATE_NO_MISSION, 2)
    g = bench.gcs()
    g.upload(five_items())
    assert current() == (0, 5, M.MISSION_STATE_NOT_STARTED, 2)
    ap.mode = Mode.AUTO_MISSION  # the commander entered Mission mode
    svc.on_event(ModeChanged(ap.mode), bench.t_us)
    bench.tick(0.004)  # the next control tick
    (m,) = bench.sent("MISSION_CURRENT")
    assert (m.mission_state, m.mission_mode) == (M.MISSION_STATE_ACTIVE, 1)  # on change, not at 1 Hz
    svc.on_event(ItemReached(0), bench.t_us)
    svc.on_event(MissionCurrent(1), bench.t_us)
    bench.tick(0.004)
    out = bench.out()
    reached = [m for m, _ in out if m.get_type() == "MISSION_ITEM_REACHED"]
    assert [m.seq for m in reached] == [0]
    assert [m.seq for m, _ in out if m.get_type() == "MISSION_CURRENT"] == [1]
    ap.mode = Mode.AUTO_LOITER  # paused in Hold (the commander says so with an event)
    svc.on_event(ModeChanged(ap.mode), bench.t_us)
    bench.tick(0.01)
    (m,) = bench.sent("MISSION_CURRENT")
    assert (m.seq, m.mission_state, m.mission_mode) == (1, M.MISSION_STATE_PAUSED, 2)
    ap.mode = Mode.AUTO_MISSION
    svc.on_event(MissionCurrent(4), bench.t_us)
    svc.on_event(ItemReached(4), bench.t_us)
    svc.on_event(MissionFinished(), bench.t_us)
    ap.mode = Mode.AUTO_LOITER
    bench.out()
    assert current()[:3] == (4, 5, M.MISSION_STATE_COMPLETE)
    g.upload(five_items()[:4])  # a new mission starts afresh
    assert current()[2] == M.MISSION_STATE_NOT_STARTED


def test_mission_current_at_1_hz_and_item_reached_repeated(bench):
    g = bench.gcs()
    g.upload(five_items())
    bench.out()
    bench.svc.on_event(ItemReached(0), bench.t_us)
    assert len(bench.sent("MISSION_ITEM_REACHED")) == 1
    currents = reached = 0
    for _ in range(300):  # 15 s at 20 Hz
        bench.tick(0.05)
        out = bench.out()
        currents += sum(1 for m, _ in out if m.get_type() == "MISSION_CURRENT")
        reached += sum(1 for m, _ in out if m.get_type() == "MISSION_ITEM_REACHED")
    assert 14 <= currents <= 16
    assert reached == 10  # PX4 repeats the last reached item 10 times


def test_events_drive_mission_current_without_bursts_of_duplicates(bench):
    g = bench.gcs()
    g.upload(five_items())
    bench.out()
    for seq in (1, 2, 2, 3):
        bench.svc.on_event(MissionCurrent(seq), bench.t_us)
    bench.tick(0.004)
    bench.tick(0.004)
    assert [m.seq for m in bench.sent("MISSION_CURRENT")] == [3]


def test_the_end_of_a_mission_is_reported_complete_without_a_transient_pause(bench):
    g = bench.gcs()
    g.upload(five_items())
    bench.ap.mode = Mode.AUTO_MISSION
    bench.tick(0.004)
    bench.out()
    for event in (ItemReached(4), MissionFinished(), ModeChanged(Mode.AUTO_LOITER)):
        bench.svc.on_event(event, bench.t_us)
    bench.ap.mode = Mode.AUTO_LOITER
    bench.tick(0.004)
    assert [m.mission_state for m in bench.sent("MISSION_CURRENT")] == [M.MISSION_STATE_COMPLETE]


# ---------------------------------------------------------------- garbage
def test_messages_for_another_system_or_component_are_ignored(bench):
    g = bench.gcs()
    g.upload(five_items())
    bench.out()
    for target in ((2, 1), (0, 1), (1, 50)):
        g.send("mission_count", *target, 3, 0)
        g.send("mission_request_list", *target, 0)
        g.send("mission_clear_all", *target, 0)
        g.send("mission_set_current", *target, 2)
        g.item(five_items()[0], target=target)
        assert bench.sent() == []
    assert len(bench.ap.missions[0]) == 5 and bench.ap.mission_current == 0
    g.send("mission_request_list", 1, 190, 0)  # the mission planner component is fine (PX4)
    assert bench.sent("MISSION_COUNT")[0].count == 5


def test_handlers_survive_garbage(bench):
    g = bench.gcs()
    nan, inf = math.nan, math.inf
    # NaN everywhere a float goes: refused (for its altitude, then its hold time), never raised
    g.send("mission_count", 1, 1, 1, 0)
    g.send("mission_item_int", 1, 1, 0, 6, 16, 1, 1, nan, nan, nan, nan, 0, 0, nan, 0)
    assert bench.sent("MISSION_ACK")[0].type == M.MAV_MISSION_INVALID_PARAM7
    g.send("mission_count", 1, 1, 1, 0)
    g.send("mission_item_int", 1, 1, 0, 6, 16, 1, 1, nan, nan, nan, nan, 0, 0, 5.0, 0)
    assert bench.sent("MISSION_ACK")[0].type == M.MAV_MISSION_INVALID_PARAM1
    # a float item with NaN and infinite coordinates: refused, and stays encodable
    g.send("mission_count", 1, 1, 1, 0)
    g.send("mission_item", 1, 1, 0, 3, 16, 1, 1, 0, 0, 0, nan, nan, inf, 10.0, 0)
    assert bench.sent("MISSION_ACK")[0].type == M.MAV_MISSION_INVALID_PARAM5_X
    # a DO item in frame 2 with huge x/y and inf params is stored and downloaded intact
    g.send("mission_count", 1, 1, 1, 0)
    g.send("mission_item", 1, 1, 0, 2, 183, 1, 1, inf, -inf, 1e38, nan, 1e30, -1e30, nan, 0)
    assert bench.sent("MISSION_ACK")[0].type == 0
    g.download()
    # unknown commands, a mission type out of range, requests with nothing going on
    g.send("mission_count", 1, 1, 1, 200)
    g.send("mission_request_list", 1, 1, 200)
    g.send("mission_request_int", 1, 1, 60000, 0)
    g.send("mission_request", 1, 1, 3, 9)
    g.send("mission_ack", 1, 1, 99, 3)
    g.send("mission_set_current", 1, 1, 65535)
    g.send("mission_clear_all", 1, 1, 77)
    bench.out()
    # an item of another type mid-upload cancels it with ERROR
    g.send("mission_count", 1, 1, 2, 0)
    bench.out()
    g.item(rally_items()[0])
    assert bench.sent("MISSION_ACK")[0].type == M.MAV_MISSION_ERROR
    # things that are not messages at all
    for h in bench.svc.handlers.values():
        h(object(), QGC, bench.t_us)
        h(None, QGC, bench.t_us)
    bench.svc.on_event(object(), bench.t_us)  # type: ignore[arg-type]  (not an event at all)
    bench.tick(10)
    bench.out()  # everything still encodes


def test_service_shape():
    b = Bench()
    assert set(b.svc.handlers) == {
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
    }
    assert RETRY_US == 250_000 and TIMEOUT_US == 5_000_000

"""The mission microservice, message by message: a fake GCS, a fake clock, no sockets."""

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.events import ItemReached, MissionCurrent, MissionFinished, ModeChanged, StatusText
from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.mission import MissionItem
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.mission import (CURRENT_PERIOD_US, RETRY_US, TIMEOUT_US, MissionService)
from sitl.airframe import Airframe
from sitl.geodesy import Home

QGC = ("127.0.0.1", 14550)
SDK = ("127.0.0.1", 14540)
LAT, LON = 47.397742, 8.545594
M = mavlink


def _parser() -> mavlink.MAVLink:
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


class Bench:
    """One vehicle node (the mission service) and helpers to play GCSs against it."""

    def __init__(self):
        self.ap = Autopilot(Airframe.load("x500"), Home())
        self.ctx = NodeContext(new_encoder(1), self.ap)
        self.svc = MissionService(self.ctx)
        self.t_us = 0
        self._rx = _parser()

    def out(self):
        """What the vehicle sent since the last call, each packed and parsed again (so it is
        encodable on the wire): [(msg, to)]."""
        got = []
        for msg, to in self.ctx.outbox:
            (decoded,) = self._rx.parse_buffer(msg.pack(self.ctx.mav))
            got.append((decoded, to))
        self.ctx.outbox.clear()
        return got

    def sent(self, kind=None, to="any"):
        return [m for m, dest in self.out() if (kind is None or m.get_type() == kind) and (to == "any" or dest == to)]

    def tick(self, dt_s: float):
        self.t_us += round(dt_s * 1e6)
        self.svc.tick(self.t_us)

    def gcs(self, peer=QGC, sysid=255, compid=190):
        return Gcs(self, peer, sysid, compid)


class Gcs:
    def __init__(self, bench: Bench, peer, sysid, compid):
        self.b, self.peer = bench, peer
        self.mav = new_encoder(sysid, compid)
        self._rx = _parser()

    def send(self, name: str, *args):
        """Encode, pack and parse (as the transport would) and feed it to the handler."""
        msg = getattr(self.mav, name + "_encode")(*args)
        (decoded,) = self._rx.parse_buffer(msg.pack(self.mav))
        self.b.svc.handlers[decoded.get_type()](decoded, self.peer, self.b.t_us)

    def item(self, it: MissionItem, seq=None, target=(1, 1)):
        self.send("mission_item_int", *target, it.seq if seq is None else seq, it.frame, it.command, int(it.current),
                  int(it.autocontinue), it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                  it.mission_type)

    def upload(self, items, mission_type=0):
        """A whole upload as QGC does it; returns the vehicle's final MISSION_ACK."""
        self.send("mission_count", 1, 1, len(items), mission_type)
        for _ in range(len(items) + 1):
            out = self.b.sent(to=self.peer)
            acks = [m for m in out if m.get_type() == "MISSION_ACK"]
            if acks:
                return acks[-1]
            (req,) = [m for m in out if m.get_type() == "MISSION_REQUEST_INT"]
            assert req.mission_type == mission_type and (req.target_system, req.target_component) == (255, 190)
            self.item(items[req.seq])
        raise AssertionError("no MISSION_ACK")

    def download(self, mission_type=0):
        """A whole download as QGC does it: the items as MissionItems (frames as reported)."""
        self.send("mission_request_list", 1, 1, mission_type)
        (count,) = self.b.sent("MISSION_COUNT", to=self.peer)
        assert count.mission_type == mission_type
        got = []
        for seq in range(count.count):
            self.send("mission_request_int", 1, 1, seq, mission_type)
            (m,) = self.b.sent("MISSION_ITEM_INT", to=self.peer)
            assert m.seq == seq and m.mission_type == mission_type
            got.append(MissionItem(m.seq, m.frame, m.command, bool(m.current), bool(m.autocontinue), m.param1,
                                   m.param2, m.param3, m.param4, m.x, m.y, m.z, m.mission_type))
        self.send("mission_ack", 1, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        return got


def at(seq, command, dn_m, de_m, alt, frame=6, mission_type=0, **kw):
    return MissionItem.at(seq, command, LAT + dn_m / 111_111, LON + de_m / 75_000, alt, frame=frame,
                          mission_type=mission_type, **kw)


def five_items():
    nan = math.nan
    return [
        at(0, 22, 0, 0, 10, current=True, param4=nan),  # takeoff, frame 6
        at(1, 16, 30, 0, 15, frame=3, param2=1.0, param4=nan),  # waypoint in frame 3 (MAVSDK 4.1 / QGC)
        MissionItem(2, 2, 178, param1=1, param2=5.0, param3=-1, z=nan),  # DO_CHANGE_SPEED
        at(3, 16, 30, 30, 15, frame=0, param1=2.0, param4=90.0),  # waypoint AMSL (z small but valid)
        MissionItem(3 + 1, 2, 20, param1=nan, param2=nan, param3=nan, param4=nan, z=nan),  # RTL
    ]


def fence_items():
    poly = [(0, 0), (100, 0), (100, 100), (0, 100)]
    items = [at(i, 5001, n, e, 0, frame=0, mission_type=1, param1=4.0, autocontinue=False)
             for i, (n, e) in enumerate(poly)]
    items.append(at(4, 5004, 50, 50, 0, frame=0, mission_type=1, param1=10.0, autocontinue=False))
    items.append(at(5, 5000, 10, 10, 20, frame=3, mission_type=1, autocontinue=False))
    return items


def rally_items():
    return [at(i, 5100, 20 * i, -20, 30, frame=3, mission_type=2, autocontinue=False) for i in range(3)]


def as_downloaded(items):
    """What PX4 reports for uploaded items: frames 3/0 as 6/5, current on the current item."""
    frame = {3: 6, 0: 5}
    return [MissionItem(it.seq, frame.get(it.frame, it.frame), it.command, it.seq == 0 and it.mission_type == 0,
                        it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                        it.mission_type) for it in items]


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
        (req, to), = out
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
    (ack, to), = acks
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
    ap.mode = Mode.AUTO_LOITER  # paused in Hold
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
    bench.svc.on_event(ItemReached(-1), bench.t_us)  # a seq no mission has
    bench.svc.on_event(object(), bench.t_us)  # type: ignore[arg-type]  (not an event at all)
    bench.tick(10)
    bench.out()  # everything still encodes


def test_service_shape():
    b = Bench()
    assert set(b.svc.handlers) == {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                                   "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                                   "MISSION_SET_CURRENT"}
    assert RETRY_US == 250_000 and TIMEOUT_US == 5_000_000

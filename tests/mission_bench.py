"""A fake GCS against the mission service, message by message, on a fake clock (no sockets):
what test_mavlink_mission.py and test_mavlink_mission_progress.py share."""

import math

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.mission import MissionItem
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.mission import MissionService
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
        self.send(
            "mission_item_int",
            *target,
            it.seq if seq is None else seq,
            it.frame,
            it.command,
            int(it.current),
            int(it.autocontinue),
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            it.mission_type,
        )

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
            got.append(
                MissionItem(
                    m.seq,
                    m.frame,
                    m.command,
                    bool(m.current),
                    bool(m.autocontinue),
                    m.param1,
                    m.param2,
                    m.param3,
                    m.param4,
                    m.x,
                    m.y,
                    m.z,
                    m.mission_type,
                )
            )
        self.send("mission_ack", 1, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        return got


def at(seq, command, dn_m, de_m, alt, frame=6, mission_type=0, **kw):
    return MissionItem.at(
        seq, command, LAT + dn_m / 111_111, LON + de_m / 75_000, alt, frame=frame, mission_type=mission_type, **kw
    )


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
    items = [
        at(i, 5001, n, e, 0, frame=0, mission_type=1, param1=4.0, autocontinue=False) for i, (n, e) in enumerate(poly)
    ]
    items.append(at(4, 5004, 50, 50, 0, frame=0, mission_type=1, param1=10.0, autocontinue=False))
    items.append(at(5, 5000, 10, 10, 20, frame=3, mission_type=1, autocontinue=False))
    return items


def rally_items():
    return [at(i, 5100, 20 * i, -20, 30, frame=3, mission_type=2, autocontinue=False) for i in range(3)]


def as_downloaded(items):
    """What PX4 reports for uploaded items: frames 3/0 as 6/5, current on the current item."""
    frame = {3: 6, 0: 5}
    return [
        MissionItem(
            it.seq,
            frame.get(it.frame, it.frame),
            it.command,
            it.seq == 0 and it.mission_type == 0,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            it.mission_type,
        )
        for it in items
    ]

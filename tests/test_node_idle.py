"""An idle node skips the ticks of services with nothing due (docs/speed.md §6), yet whatever
hands a service work outside a message or an event still goes out at the next tick: a parameter
changed on board, a mission replaced through the autopilot's API, a stream rate set directly."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.mission_items import MissionItem
from firmware_bridge.mavlink.link import UdpLink
from firmware_bridge.mavlink.node import VehicleNode
from firmware_bridge.mavlink.services.telemetry import SYS_STATUS
from sitl.airframe import Airframe
from sitl.geodesy import Home

TICK_US = 4000


@pytest.fixture
def rig():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    ap = Autopilot(Airframe.load("x500"), Home())
    node = VehicleNode(ap, [UdpLink("gcs", ("127.0.0.1", 0), gcs.getsockname())])
    t = 0
    for _ in range(600):  # 2.4 s: every stream has started, the node is idle between messages
        node.tick(t)
        t += TICK_US
    _received(gcs)
    yield ap, node, gcs, t
    node.close()
    gcs.close()


def _received(sock: socket.socket) -> list:
    parser = mavlink.MAVLink(None)
    out = []
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return out
        out += parser.parse_buffer(data) or []


def test_a_parameter_changed_on_board_goes_out_at_the_next_tick(rig):
    ap, node, gcs, t = rig
    ap.params.set("MPC_XY_CRUISE", 6.5)
    node.tick(t)
    values = [m for m in _received(gcs) if m.get_type() == "PARAM_VALUE"]
    assert [(m.param_id, m.param_value) for m in values] == [("MPC_XY_CRUISE", 6.5)]


def test_a_mission_replaced_through_the_api_is_reported_at_the_next_tick(rig):
    ap, node, gcs, t = rig
    items = [MissionItem(0, 3, 16, current=True, x=473977420, y=85455940, z=10.0)]
    assert ap.upload(items).ok
    node.tick(t)
    current = [m for m in _received(gcs) if m.get_type() == "MISSION_CURRENT"]
    assert [m.total for m in current] == [1]


def test_a_stream_rate_set_directly_takes_effect_at_the_next_tick(rig):
    ap, node, gcs, t = rig
    assert node.telemetry.set_interval(SYS_STATUS, 20_000, None, t) == 0  # 50 Hz instead of 1 Hz
    kinds = []
    for k in range(25):  # 0.1 s
        node.tick(t + k * TICK_US)
        kinds += [m.get_type() for m in _received(gcs)]
    assert kinds.count("SYS_STATUS") == 5

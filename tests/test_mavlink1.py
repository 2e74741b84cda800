"""MAVLink 1 peers (docs/signing.md §7): a client heard only in MAVLink 1 gets MAVLink 1 replies
(and broadcasts) until it sends a MAVLink 2 frame, as PX4 does; a MAVLink 2 client beside it
keeps getting MAVLink 2. Real built-in vehicle, loopback UDP, pymavlink v1 and v2 clients."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from signing_support import KEY, Bench, Client, key_file

V1, V2 = 0xFE, 0xFD
REQUEST_MESSAGE, AUTOPILOT_VERSION, PROTOCOL_VERSION = 512, 148, 300


@pytest.fixture
def bench(tmp_path):
    b = Bench(tmp_path)
    yield b
    b.close()


def markers(client: Client) -> set[int]:
    client.drain()
    return {f[0] for f in client.frames}


def test_a_mavlink1_client_gets_a_mavlink1_command_ack(bench):
    v1 = Client(bench.addr, v1=True)
    v1.send(v1.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    bench.pump(10)
    (ack,) = v1.take("COMMAND_ACK")
    assert (ack.command, ack.result) == (REQUEST_MESSAGE, mavlink.MAV_RESULT_ACCEPTED)
    assert ack.get_msgbuf()[0] == V1 and v1.take("AUTOPILOT_VERSION")
    assert markers(v1) == {V1} and v1.bad == 0
    assert bench.node.peer_speaks_v1(v1.addr)


def test_a_mavlink1_ground_station_gets_its_broadcasts_in_mavlink1_and_nothing_it_cannot_read(bench, caplog):
    v1 = bench.client(v1=True)  # the port the vehicle broadcasts to
    v1.send(v1.mav.heartbeat_encode(6, 8, 0, 0, 4))
    bench.pump(2)
    v1.frames.clear()
    v1.send(v1.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, PROTOCOL_VERSION, 0, 0, 0, 0, 0, 0))
    bench.pump(300)  # streams, heartbeats; PROTOCOL_VERSION (id 300) has no MAVLink 1 form: skipped
    assert v1.take("HEARTBEAT") and v1.take("SYS_STATUS")
    assert markers(v1) == {V1} and v1.bad == 0
    assert not [r for r in caplog.records if r.levelname == "ERROR"]


def test_replies_switch_to_mavlink2_once_the_client_speaks_it(bench):
    v1 = Client(bench.addr, v1=True)
    v1.send(v1.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    bench.pump(10)
    assert v1.take("COMMAND_ACK")[0].get_msgbuf()[0] == V1
    v2 = Client(bench.addr, sock=v1.sock)  # the same address, now packing MAVLink 2
    v2.send(v2.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    bench.pump(10)
    (ack,) = v2.take("COMMAND_ACK")
    assert ack.get_msgbuf()[0] == V2 and not bench.node.peer_speaks_v1(v1.addr)
    v1.send(v1.mav.heartbeat_encode(6, 8, 0, 0, 4))  # v1 again later: stays v2, as PX4
    v1.send(v1.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    bench.pump(10)
    assert v2.take("COMMAND_ACK")[0].get_msgbuf()[0] == V2


def test_a_mavlink2_client_beside_a_mavlink1_one_keeps_mavlink2(bench):
    gcs = bench.client()  # the broadcast port, MAVLink 2
    v1 = Client(bench.addr, v1=True)
    gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
    v1.send(v1.mav.heartbeat_encode(6, 8, 0, 0, 4))
    bench.pump(300)
    gcs.send(gcs.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, PROTOCOL_VERSION, 0, 0, 0, 0, 0, 0))
    bench.pump(10)
    assert markers(gcs) == {V2} and gcs.take("HEARTBEAT")
    assert any(f[0] == V2 and f[7] | f[8] << 8 | f[9] << 16 == PROTOCOL_VERSION for f in gcs.frames)
    assert markers(v1) <= {V1}


def test_with_signing_enforced_a_mavlink1_command_is_dropped_but_its_heartbeat_passes(tmp_path):
    b = Bench(tmp_path, key_file=key_file(tmp_path))
    try:
        v1 = Client(b.addr, v1=True)
        v1.send(v1.mav.heartbeat_encode(6, 8, 0, 0, 4))
        v1.send(v1.mav.command_long_encode(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0))
        b.pump(10)
        c = b.node.signing.counters()
        assert (c.accepted_unsigned, c.rejected_unsigned) == (1, 1) and not b.armed
        signed = Client(b.addr, key=KEY, allow_unsigned=True)
        signed.arm()
        b.pump(10)
        assert [m.result for m in signed.take("COMMAND_ACK")] == [mavlink.MAV_RESULT_ACCEPTED]
    finally:
        b.close()

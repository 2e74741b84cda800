"""A link whose remote port is closed gets only HEARTBEATs (each a probe) until a client binds the
port, then the full streams again (firmware_bridge/mavlink/link.py, docs/speed.md §6)."""

from __future__ import annotations

import socket
import sys

import pytest

from sitl.loop import run_loop
from sitl_runtime.options import RunOptions
from sitl_runtime.root import BuiltinRun

pytestmark = [
    pytest.mark.timeout(120),
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ICMP errors of sends: Linux's IP_RECVERR"),
]


def _ids(sock: socket.socket) -> list[int]:
    out = []
    while True:
        try:
            frame = sock.recv(65535)
        except BlockingIOError:
            return out
        out.append(frame[7] | frame[8] << 8 | frame[9] << 16)


def test_a_closed_port_gets_heartbeats_until_someone_listens():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()
    opts = RunOptions(speed=None, gcs_bind_port=0, api_bind_port=0, gcs=gcs.getsockname(), api=closed)
    run = BuiltinRun(opts)
    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link = run.vehicles[0].node.links[1]
        sent: list[tuple[int, int]] = []  # (t_us, message id) of what went to the API remote
        send_to, sim = link.send_to, run.vehicles[0].sim
        link.send_to = lambda data, peers: (
            sent.extend([(sim.t_us, data[7] | data[8] << 8 | data[9] << 16)] * len(peers)),
            send_to(data, peers),
        )[1]
        run.part.stop_at(3_000_000)
        run_loop([run.part])
        heard = _ids(gcs)
        assert len(heard) > 300 and heard.count(105) >= 100, len(heard)  # the listening one gets every stream
        first = [i for t, i in sent if t <= 4000]
        assert 105 in first  # the first tick tried everything (HIGHRES_IMU among it)
        later = [(t, i) for t, i in sent if t > 4000]
        assert later == [(1_000_000, 0), (2_000_000, 0), (3_000_000, 0)], later  # then HEARTBEATs only
        api.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        api.bind(closed)
        api.setblocking(False)
        run.part.stop_at(6_000_000)
        run_loop([run.part])
        got = _ids(api)
        assert got.count(0) >= 2 and got.count(105) >= 90, got  # from the next HEARTBEAT on: everything
    finally:
        run.close()
        gcs.close()
        api.close()

"""The PX4 bridge's fast lockstep path and `sitl bench px4` (docs/speed.md §7).

At --speed max a running bridge reads PX4 itself (one poll and one recv a step) and hides its
sockets from the loop; a step's messages go out in one write. Here the bridge is driven by hand
in this thread and PX4's side is a raw TCP socket of the test (pymavlink frames), so no timing
is involved. The real-PX4 benchmark flight is opt-in: it runs only when SITL_PX4_BIN names a
build (PX4's ports are fixed per instance: run it where no other PX4 runs).
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from firmware_bridge.external import ExternalVehicle
from firmware_bridge.px4.bridge import Px4Bridge
from firmware_bridge.px4.link import Px4Connection
from sitl_cli.bench_px4 import fly_px4
from sitl_cli.main import main
from sitl_runtime.bridges import firmware_world
from sitl_runtime.options import RunOptions

pytestmark = pytest.mark.timeout(60)
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class RawPx4:
    """PX4's end of the simulator link, read and written only when the test says so."""

    def __init__(self, port: int):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.decoder = M.MAVLink(None)

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))

    def read(self) -> list:
        """The messages up to and including the next HIL_SENSOR (the end of a step's write)."""
        self.sock.settimeout(2.0)
        msgs: list = []
        while not any(m.get_type() == "HIL_SENSOR" for m in msgs):
            msgs += [m for m in self.decoder.parse_buffer(self.sock.recv(65536)) or [] if m.get_type() != "BAD_DATA"]
        return msgs

    def answer(self, msgs: list, u: float = 0.5) -> None:
        for m in msgs:
            if m.get_type() == "HIL_SENSOR":
                self.send(self.mav.hil_actuator_controls_encode(m.time_usec, [u] * 4 + [0.0] * 12, ARMED, 1))


def settle(bridge: Px4Bridge, readable) -> None:
    """What the loop does when a socket of the bridge is readable, once the data is there."""
    time.sleep(0.05)
    bridge.take_in(readable)


def test_at_max_speed_a_running_bridge_reads_px4_itself_and_still_takes_a_restart():
    opts = RunOptions(firmware="px4", speed=None)
    bridge = Px4Bridge(ExternalVehicle(index=0, make_world=firmware_world(opts, 0), port=0, speed=None))
    try:
        px4 = RawPx4(bridge.port)
        px4.send(px4.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 3))
        px4.send(px4.mav.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))  # truth at 200 Hz
        settle(bridge, [bridge.listener])
        assert bridge.conn is not None and list(bridge.sockets) == [bridge.conn, bridge.listener]
        settle(bridge, [bridge.conn])  # the heartbeat: the first step's messages go out
        assert bridge.heartbeat_seen and bridge.sockets == ()  # the loop selects on nothing of ours
        first = px4.read()
        assert [m.get_type() for m in first] == ["COMMAND_ACK", "HIL_SENSOR"] and first[1].time_usec == 4000
        px4.answer(first)
        times, truth_lag = [], []
        for _ in range(20):  # each advance waits for (or finds) the answer itself: lockstep, armed
            bridge.advance()
            msgs = px4.read()
            t = [m.time_usec for m in msgs if m.get_type() == "HIL_SENSOR"]
            times += t
            # the ground truth of the step before, written with this step's sensors (PX4's clock still there)
            truth_lag += [t[0] - m.time_usec for m in msgs if m.get_type() == "HIL_STATE_QUATERNION"]
            px4.answer(msgs)
        assert bridge.lockstep and bridge.armed and bridge.actuator_messages == 20
        assert times == [8000 + 4000 * i for i in range(20)] and bridge.lockstep_timeouts == 0
        assert 15 <= len(truth_lag) <= 17 and set(truth_lag) == {4000}  # 200 Hz, as PX4 asks at connect
        assert bridge.sockets == ()
        resets = bridge.resets
        again = RawPx4(bridge.port)  # PX4 restarted; the old connection stays half-open
        time.sleep(0.05)
        bridge.advance()  # no answer from the old PX4: the bounded wait sees the listener
        assert bridge.conn is not None and bridge.conn.peer[1] == again.sock.getsockname()[1]
        assert bridge.resets == resets + 1 and bridge.sim.t_us == 4000
        assert list(bridge.sockets) == [bridge.conn, bridge.listener]  # waiting for its heartbeat again
        px4.sock.close()
        again.sock.close()
    finally:
        bridge.close()


def test_queued_messages_go_out_in_one_write_at_flush():
    ours, theirs = socket.socketpair()
    with ours, theirs:
        mav = M.MAVLink(None, srcSystem=1, srcComponent=200)
        conn = Px4Connection(ours, ("local", 0), mav)
        conn.queue(mav.heartbeat_encode(M.MAV_TYPE_GENERIC, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        conn.queue(mav.hil_sensor_encode(4000, *([0.0] * 13), 7, 0))
        theirs.setblocking(False)
        with pytest.raises(BlockingIOError):
            theirs.recv(65536)  # nothing written yet
        assert conn.unsent_bytes > 0 and conn.flush() and conn.unsent_bytes == 0
        got = M.MAVLink(None).parse_buffer(theirs.recv(65536)) or []
        assert [m.get_type() for m in got] == ["HEARTBEAT", "HIL_SENSOR"]


def test_bench_px4_without_a_build_says_why_and_a_bad_path_is_an_error(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("SITL_PX4_BIN", raising=False)
    assert main(["bench", "px4"]) == 0
    assert "px4: skipped: no PX4 SITL build named (set SITL_PX4_BIN or --px4-bin" in capsys.readouterr().out
    assert main(["bench", "px4", "--px4-bin", str(tmp_path / "px4")]) == 2
    assert "no executable file there" in capsys.readouterr().out


def test_bench_px4_flies_real_px4_in_lockstep():
    """Opt-in (SITL_PX4_BIN): takeoff, 2 s hover, landing and disarm through the bridge at --speed max."""
    binary = os.environ.get("SITL_PX4_BIN")
    if not binary:
        pytest.skip("needs a PX4 SITL build: set SITL_PX4_BIN to build/px4_sitl_*/bin/px4")
    flight = fly_px4(Path(binary), hover_s=2.0)
    print(f"real PX4: {flight.lockstep_sim_s:.1f} s simulated at {flight.rtf:.1f}x real time; {flight.commands}")
    assert flight.landed and flight.max_alt_m > 1.5, flight.commands
    assert flight.steps * 0.004 >= flight.lockstep_sim_s - 0.1 and flight.rtf > 0

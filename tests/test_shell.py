"""The MAVLink shell, sans-I/O: SERIAL_CONTROL from a pymavlink encoder (as MAVSDK's shell plugin
and QGC's console send it), a real pack and parse both ways (docs/ftp_shell.md §4)."""

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.shell import CHUNK, CHUNKS_PER_TICK, MAX_LINE, ShellService
from sitl.airframe import Airframe
from sitl.geodesy import Home

PEER = ("127.0.0.1", 14540)
FLAGS = mavlink.SERIAL_CONTROL_FLAG_RESPOND | mavlink.SERIAL_CONTROL_FLAG_EXCLUSIVE | mavlink.SERIAL_CONTROL_FLAG_MULTI


class Console:
    def __init__(self, svc: ShellService, ctx: NodeContext):
        self.svc, self.ctx, self.mav, self.t_us = svc, ctx, new_encoder(245, 190), 0

    def type(self, text: str | bytes, device=mavlink.SERIAL_CONTROL_DEV_SHELL) -> str:
        data = text.encode() if isinstance(text, str) else text
        for i in range(0, max(len(data), 1), CHUNK):  # MAVSDK: 70-byte chunks
            part = data[i : i + CHUNK]
            msg = self.mav.serial_control_encode(device, FLAGS, 0, 0, len(part), list(part.ljust(CHUNK, b"\0")))
            parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(self.mav))[0]
            self.svc.handlers["SERIAL_CONTROL"](parsed, PEER, self.t_us)
        return self.read()

    def read(self, ticks: int = 2000) -> str:
        out = b""
        for _ in range(ticks):
            self.t_us += 4000
            self.svc.tick(self.t_us)
            sent = self.ctx.outbox
            assert len(sent) <= CHUNKS_PER_TICK  # paced
            for msg, to in sent:
                p = mavlink.MAVLink(None).parse_buffer(msg.pack(self.ctx.mav))[0]
                assert to == PEER and p.device == mavlink.SERIAL_CONTROL_DEV_SHELL
                assert p.flags == mavlink.SERIAL_CONTROL_FLAG_REPLY and p.count <= CHUNK
                out += bytes(p.data[: p.count])
            sent.clear()
            if out.endswith(b"nsh> ") and self.svc._job is None:
                break
        return out.decode()


@pytest.fixture
def console():
    ctx = NodeContext(new_encoder(1), Autopilot(Airframe.load("x500"), Home()))
    return Console(ShellService(ctx), ctx)


def test_commands_as_px4_prints_them(console):
    assert console.type("").endswith("nsh> ")  # MAVSDK/QGC open with an empty message: the prompt
    out = console.type("ver all\n")
    assert out.startswith("ver all\r\n") and "PX4 version: 1.15.0" in out and out.endswith("nsh> ")
    out = console.type("param show MPC_XY_VEL_MAX\n")
    assert "MPC_XY_VEL_MAX [" in out and "] : 12.0000" in out
    assert out.count("MPC_") == 2  # the echo and the one match
    assert "MPC_XY_VEL_MAX" in console.type("param show MPC_XY_*\n")
    out = console.type("param set MPC_XY_VEL_MAX 10.5\r\n")
    assert "+ MPC_XY_VEL_MAX: curr: 12.0000 -> new: 10.5000" in out
    assert console.svc.ctx.autopilot.params.get("MPC_XY_VEL_MAX") == 10.5
    out = console.type("param set MPC_XY_VEL_MAX 1e9\n")  # out of range: the store refuses
    assert "param: MPC_XY_VEL_MAX" in out and console.svc.ctx.autopilot.params.get("MPC_XY_VEL_MAX") == 10.5
    assert "not a valid float" in console.type("param set MPC_XY_VEL_MAX abc\n")
    assert "Parameter NOPE not found." in console.type("param set NOPE 1\n")
    assert "nsh: rm: command not found" in console.type("rm -rf /\n")
    assert "nsh: __import__('os').system('id'): command not found" in console.type("__import__('os').system('id')\n")
    assert "command not found" in console.type("$(id); `id` | sh\n")
    out = console.type("listener vehicle_status\n")
    assert "TOPIC: vehicle_status" in out and "arming_state: 1" in out
    assert "never published" in console.type("listener vehicle_attitude\n")  # no tick flown yet
    out = console.type("listener battery_status -n 3\n")
    assert out.count("TOPIC: battery_status") == 3 and out.endswith("nsh> ")
    assert "commander: takeoff denied" in console.type("commander takeoff\n")
    assert "usage: commander mode manual|" in console.type("commander mode bogus\n")
    assert "arming: DISARMED" in console.type("commander status\n")
    assert "autopilot" in console.type("top\n") and "listener" in console.type("help\n")
    assert "line too long" in console.type("x" * (MAX_LINE + 5) + "\n")
    assert console.type("ver all\n", device=0) == ""  # other serial devices: not ours


def test_random_lines_never_break_a_command(console, caplog):
    """Seeded random lines of the commands' own words and junk bytes: every one is answered with
    a prompt, no command raises (the service would print "command failed" and log it)."""
    import random

    rng = random.Random(11)
    words = "param set show get commander arm disarm -f mode auto:rtl takeoff land listener -n 999 0 -3"
    words += " vehicle_status battery_status sensor_combined ver all help top dmesg MPC_XY_VEL_MAX NAV_RCL_ACT"
    words += " 1e400 nan inf -1 0x10 * ? ''"
    vocab = words.split() + ["\x00", "\x7f", "\x08", "\t", "\xff", "é"]
    for _ in range(150):
        line = " ".join(rng.choice(vocab) for _ in range(rng.randrange(1, 5)))
        out = console.type(line + "\n")
        assert out.endswith("nsh> ") and "command failed" not in out, (line, out)
    assert not [r for r in caplog.records if r.levelname == "ERROR"]

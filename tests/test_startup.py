"""Start-up honesty and PREFLIGHT_REBOOT_SHUTDOWN (docs/running.md §2, §3), against real `sitl run`
subprocesses on free loopback ports with a raw-pymavlink ground station (fake_qgc).

A local port that is taken is an error naming it and the options that pick others, with a
non-zero exit and no traceback (also when the vehicles are split over worker processes, and
for the PX4 bridge's listener). A shutdown ends the run with status 0; a reboot brings the
vehicle back on the same ports, disarmed, with its boot time restarted and its parameters kept.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import NAN, ROOT, Gcs, VehicleProcess, free_port

M = mavlink
RUN_EXIT_S = 30.0  # a refused start must end well within this (wall seconds)
SUGGESTIONS = ("--instances", "--gcs", "--api", "--bind-ports")


def sitl_run(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "sitl_cli.main", "run", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=RUN_EXIT_S, stdin=subprocess.DEVNULL)


def peers() -> list[str]:
    """--gcs and --api on free ports nobody listens on (we only bind local ports)."""
    return ["--gcs", f"127.0.0.1:{free_port()}", "--api", f"127.0.0.1:{free_port()}"]


def assert_refused(r: subprocess.CompletedProcess[str], port: int, *words: str) -> None:
    assert r.returncode != 0, r.stderr
    assert f"127.0.0.1:{port}" in r.stderr and "in use" in r.stderr, r.stderr
    for w in words:
        assert w in r.stderr, f"{w!r} not in {r.stderr!r}"
    assert "Traceback" not in r.stderr, r.stderr


@pytest.fixture
def vehicle(request, tmp_path):
    """A vehicle on two free local ports (given, not ephemeral): (process, gcs, (gcs_port, api_port));
    indirect parameters: more `sitl run` arguments."""
    ports = (free_port(), free_port())
    extra = [str(tmp_path / "state") if a == "STATE" else a for a in getattr(request, "param", ())]
    v = VehicleProcess("--bind-ports", f"{ports[0]},{ports[1]}", *extra)
    g = Gcs(v.gcs_sock)
    try:
        g.wait_vehicle(timeout=20.0)
        g.send_heartbeat()
        yield v, g, ports
    finally:
        g.close()
        v.stop()
        v.cleanup()


@pytest.mark.timeout(90)
def test_second_run_on_taken_ports_exits_non_zero_naming_the_port(vehicle):
    v, g, (gcs_port, api_port) = vehicle
    assert g.vehicle is not None and g.vehicle[1] == gcs_port, "the vehicle sends from its given port"
    r = sitl_run("--bind-ports", f"{gcs_port},{api_port}", *peers(), "--duration", "5")
    assert_refused(r, gcs_port, "ground-station link of vehicle 1", *SUGGESTIONS)
    r = sitl_run("--bind-ports", f"{free_port()},{api_port}", *peers(), "--duration", "5")
    assert_refused(r, api_port, "API link of vehicle 1", *SUGGESTIONS)
    assert v.alive(), "the first vehicle keeps running"


@pytest.mark.timeout(90)
@pytest.mark.parametrize("processes", ["1", "2"])
def test_instance_two_port_taken_stops_the_whole_run(processes):
    """--instances 2 where vehicle 2's port is held: the run (and every worker) ends non-zero."""
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", 0))
    port2 = held.getsockname()[1]
    base = port2 - 1
    try:
        r = sitl_run("--instances", "2", "--processes", processes, "--bind-ports", f"{base},0", *peers())
    finally:
        held.close()
    assert_refused(r, port2, "ground-station link of vehicle 2", *SUGGESTIONS)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", base))  # vehicle 1's port is free again: no worker was left behind
    except OSError as e:
        if e.errno != 98 or processes == "2":
            raise
        pytest.skip(f"port {base} was taken by someone else")  # not ours to hold in the 1-process case
    finally:
        s.close()


@pytest.mark.timeout(60)
def test_px4_listener_port_taken():
    held = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    held.bind(("127.0.0.1", 0))
    held.listen(1)
    port = held.getsockname()[1]
    try:
        r = sitl_run("--firmware", "px4", "--px4-port", str(port))
    finally:
        held.close()
    assert_refused(r, port, "TCP", "PX4 simulator link of vehicle 1", "--px4-port", "--instances")


@pytest.mark.timeout(60)
def test_ardupilot_backend_port_taken():
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", 0))
    port = held.getsockname()[1]
    try:  # vehicle 2 of two: the one already built is closed, the run ends
        r = sitl_run("--firmware", "ardupilot", "--ardupilot-port", str(port - 10), "--instances", "2")
    finally:
        held.close()
    assert_refused(r, port, "UDP", "ArduPilot JSON backend of vehicle 2", "--ardupilot-port", "--instances")


@pytest.mark.timeout(60)
def test_shutdown_acks_then_the_run_exits_zero(vehicle):
    v, g, _ = vehicle
    armed = g.command_long(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 3)
    assert armed.result == M.MAV_RESULT_UNSUPPORTED, "no bootloader in SITL"
    ack = g.command_long(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    v.proc.wait(timeout=20)
    assert v.proc.returncode == 0, v.log()[-2000:]
    log = v.log()
    assert "vehicle 1: shut down" in log and "every vehicle shut down" in log, log[-2000:]
    assert "Traceback" not in log, log[-2000:]


def _param(g: Gcs, name: str) -> float:
    since = g.mark()
    g.send(g.mav.param_request_read_encode(g.V, 1, name.encode(), -1))
    return g.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 2.0, since, name).param_value


@pytest.mark.timeout(150)
@pytest.mark.parametrize("vehicle", [(), ("--state-dir", "STATE")], indirect=True, ids=["in-memory", "state-dir"])
def test_reboot_restarts_in_place_with_parameters_kept(vehicle):
    v, g, (gcs_port, _) = vehicle
    since = g.mark()
    g.send(g.mav.param_set_encode(g.V, 1, b"MIS_TAKEOFF_ALT", 4.5, M.MAV_PARAM_TYPE_REAL32))
    g.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT", 2.0, since)
    g.wait_until(lambda: g.position().time_boot_ms > 3000, 20, "3 s of boot time")
    before = g.position().time_boot_ms

    since = g.mark()
    ack = g.command_long(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    boot_ms = g.wait(
        lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms < before, 10.0, since, "the new boot's time"
    ).time_boot_ms
    assert boot_ms < 2000, f"time_boot_ms {boot_ms} after the reboot"
    after = g.mark()
    hb = g.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 5.0, after, "a HEARTBEAT")
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert g.vehicle is not None and g.vehicle[1] == gcs_port, "the same socket"
    assert _param(g, "MIS_TAKEOFF_ALT") == pytest.approx(4.5)
    assert "rebooted" in v.log()

    g.wait_until(lambda: g.last["GLOBAL_POSITION_INT"].lat != 0, 30, "a position again")
    for _ in range(60):  # the new estimator has to settle before the arming checks pass
        if g.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED:
            break
        time.sleep(0.5)
    else:
        raise AssertionError(f"never armed after the reboot ({g.summary()})")
    ack = g.command_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, 0, NAN, NAN, NAN)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    g.wait_until(lambda: g.rel_alt() > 3.5, 60, "the takeoff altitude after the reboot")
    refused = g.command_long(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    assert refused.result == M.MAV_RESULT_DENIED, "no reboot while armed"
    assert v.alive()


@pytest.mark.timeout(90)
def test_shutting_down_one_vehicle_leaves_the_others_flying(tmp_path):
    """--instances 2: vehicle 2 shut down goes silent, vehicle 1 keeps its heartbeats; the run ends
    (status 0) when vehicle 1 shuts down too."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    cmd = [sys.executable, "-m", "sitl_cli.main", "run", "--instances", "2", "--bind-ports", "0", "--speed", "4"]
    cmd += ["--gcs", f"127.0.0.1:{sock.getsockname()[1]}", "--api", f"127.0.0.1:{free_port()}"]
    err = open(tmp_path / "stderr.txt", "wb")
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = M.MAVLink(None)
    rx.robust_parsing = True
    addr: dict[int, tuple[str, int]] = {}

    def receive(seconds: float) -> list[tuple[float, object]]:
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, a = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    addr.setdefault(m.get_srcSystem(), a)
                out.append((time.monotonic(), m))
        return out

    def shut_down(sysid: int) -> float:
        sock.sendto(
            mav.command_long_encode(sysid, 1, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 2, 0, 0, 0, 0, 0, 0).pack(mav),
            addr[sysid],
        )
        for t, m in receive(3.0):
            if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == sysid:
                assert m.result == M.MAV_RESULT_ACCEPTED
                return t
        raise AssertionError(f"no COMMAND_ACK from vehicle {sysid}")

    try:
        deadline = time.monotonic() + 30
        while len(addr) < 2 and time.monotonic() < deadline:
            receive(0.5)
        assert set(addr) == {1, 2}, f"heartbeats from {sorted(addr)}"
        acked = shut_down(2)
        later = [(t, m) for t, m in receive(3.0) if t > acked + 0.5 and m.get_type() == "HEARTBEAT"]
        assert not [m for _, m in later if m.get_srcSystem() == 2], "vehicle 2 is still sending"
        assert len([m for _, m in later if m.get_srcSystem() == 1]) >= 4, "vehicle 1 stopped too"
        assert proc.poll() is None, "the run ended with one vehicle left"
        shut_down(1)
        assert proc.wait(timeout=20) == 0
        log = (tmp_path / "stderr.txt").read_text()
        assert "vehicle 2: shut down" in log and "every vehicle shut down" in log, log[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        sock.close()
        err.close()

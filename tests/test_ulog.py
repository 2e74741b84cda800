"""A short flight's .ulg (docs/ulog.md): made from arming to disarming under `sitl run --log`,
listed and fetched byte-exact over MAVLink's log protocol as QGroundControl's Log Download page
does (chunks of 512 x 90 bytes, re-requesting what was lost) and whole (count 0xFFFFFFFF), bad
requests answered as PX4, LOG_ERASE; then pyulog reads it and its topics match the truth CSV."""

from __future__ import annotations

import csv
import io
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pyulog import ULog

CHUNK_BINS, BIN = 512, 90  # QGC's LogDownloadController: kTableBins, LOG_DATA's data
TO_END = 0xFFFFFFFF


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Gcs:
    """A ground station on a real UDP socket: sends heartbeats, decodes what comes."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.vehicle: tuple[str, int] | None = None
        self._beat = 0.0

    def send(self, msg) -> None:
        assert self.vehicle is not None
        self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def messages(self, timeout_s: float):
        """Yield what arrives for timeout_s of wall time (a heartbeat goes out twice a second)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.vehicle is not None and time.monotonic() - self._beat > 0.5:
                self._beat = time.monotonic()
                self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 4))
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.vehicle = addr
            yield from self.mav.parse_buffer(data) or []

    def wait(self, kind: str, timeout_s: float, cond=lambda m: True):
        for m in self.messages(timeout_s):
            if m.get_type() == kind and cond(m):
                return m
        raise AssertionError(f"no {kind} within {timeout_s} s")

    def command(self, cmd: int, *params: float) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", 5, lambda m: m.command == cmd).result


def fly(gcs: Gcs) -> None:
    """Arm once the vehicle accepts it, take off to 2.5 m, land and wait for the auto-disarm."""
    gcs.wait("HEARTBEAT", 20)
    deadline = time.monotonic() + 30
    while gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavlink.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < deadline, "the vehicle never accepted arming"
        list(gcs.messages(0.2))
    assert gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), math.nan) == mavlink.MAV_RESULT_ACCEPTED
    gcs.wait("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 2200)
    assert gcs.command(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", 60, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def list_logs(gcs: Gcs) -> list:
    gcs.send(gcs.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    entries = {}
    for m in gcs.messages(5):
        if m.get_type() == "LOG_ENTRY":
            entries[m.id] = m
            if m.num_logs == 0 or len(entries) == m.num_logs:
                break
    return [entries[i] for i in sorted(entries)]


def qgc_download(gcs: Gcs, log_id: int, size: int, drop_every: int = 7) -> bytes:
    """QGC's sequence: one chunk of 512 bins at a time; once the asked range has come (or after
    a quiet spell) the first missing range is asked again (here every drop_every-th LOG_DATA of
    each chunk's first pass is lost)."""
    data = bytearray(size)
    for chunk_ofs in range(0, size, CHUNK_BINS * BIN):
        chunk_len = min(CHUNK_BINS * BIN, size - chunk_ofs)
        bins = set(range((chunk_len + BIN - 1) // BIN))
        gcs.send(gcs.mav.log_request_data_encode(1, 1, log_id, chunk_ofs, chunk_len))
        asked_last, first_pass, rounds, seen = max(bins), True, 0, 0
        while bins:
            for m in gcs.messages(0.5):
                if m.get_type() != "LOG_DATA" or m.id != log_id:
                    continue
                seen += 1
                b = (m.ofs - chunk_ofs) // BIN
                lost = first_pass and seen % drop_every == 0  # on the link
                if not lost and b in bins:
                    data[m.ofs : m.ofs + m.count] = bytes(m.data[: m.count])
                    bins.discard(b)
                if b >= asked_last:
                    break
            first_pass = False
            if bins:
                first = last = min(bins)
                while last + 1 in bins:
                    last += 1
                gcs.send(
                    gcs.mav.log_request_data_encode(1, 1, log_id, chunk_ofs + first * BIN, (last - first + 1) * BIN)
                )
                asked_last = last
                rounds += 1
                assert rounds < 200, "the download does not progress"
    return bytes(data)


def whole_download(gcs: Gcs, log_id: int, size: int) -> bytes:
    gcs.send(gcs.mav.log_request_data_encode(1, 1, log_id, 0, TO_END))
    data = bytearray(size)
    got = 0
    for m in gcs.messages(30):
        if m.get_type() == "LOG_DATA" and m.id == log_id:
            data[m.ofs : m.ofs + m.count] = bytes(m.data[: m.count])
            got += m.count
            if m.count < BIN:
                break
    assert got == size, f"{got} of {size} bytes streamed without loss"
    return bytes(data)


def truth_rows(log_dir: Path) -> dict[int, dict[str, float]]:
    (path,) = log_dir.glob("*-truth.csv")
    with open(path) as f:
        return {round(float(r["t_s"]) * 1e6): {k: float(v) for k, v in r.items()} for r in csv.DictReader(f)}


@pytest.mark.timeout(120)
def test_flight_ulog_served_and_matching_truth(tmp_path):
    gcs = Gcs()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_cli.main",
            "run",
            "--speed",
            "max",
            "--gcs",
            f"127.0.0.1:{gcs.port}",
            "--api",
            f"127.0.0.1:{free_port()}",
            "--bind-ports",
            "0",
            "--log",
            str(tmp_path),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        fly(gcs)
        (on_disk,) = (tmp_path / "ulog-vehicle1").glob("*/*.ulg")
        entries = list_logs(gcs)
        assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 1, 0)]
        assert entries[0].size == on_disk.stat().st_size > 10_000
        assert abs(entries[0].time_utc - time.time()) < 600
        blob = on_disk.read_bytes()
        assert qgc_download(gcs, 0, entries[0].size) == blob
        assert whole_download(gcs, 0, entries[0].size) == blob

        # bad requests: an unknown id gets nothing, an offset past the end one empty LOG_DATA
        gcs.send(gcs.mav.log_request_data_encode(1, 1, 7, 0, TO_END))
        assert not [m for m in gcs.messages(0.5) if m.get_type() == "LOG_DATA"]
        gcs.send(gcs.mav.log_request_data_encode(1, 1, 0, len(blob) + 900, 90))
        past = gcs.wait("LOG_DATA", 5)
        assert (past.id, past.ofs, past.count) == (0, len(blob) + 900, 0)
        gcs.send(gcs.mav.log_request_end_encode(1, 1))
        assert on_disk.read_bytes() == blob

        gcs.send(gcs.mav.log_erase_encode(1, 1))
        entries = list_logs(gcs)
        assert [(e.id, e.num_logs, e.size) for e in entries] == [(0, 0, 0)] and not on_disk.exists()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        gcs.sock.close()

    ulog = ULog(io.BytesIO(blob))
    assert ulog.msg_info_dict["sys_name"] == "PX4"
    assert "MPC_XY_VEL_MAX" in ulog.initial_parameters
    topics = {d.name: d.data for d in ulog.data_list}
    for name in ("vehicle_local_position", "vehicle_attitude", "vehicle_status", "sensor_combined", "actuator_outputs"):
        assert name in topics, f"{name} not logged"
    assert any("rm" in m.message.lower() for m in ulog.logged_messages), "no LOGGING line (Armed...)"
    status = topics["vehicle_status"]
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] in (1, 2)

    truth = truth_rows(tmp_path)
    lp, att = topics["vehicle_local_position"], topics["vehicle_attitude"]
    matched = 0
    for i, t in enumerate(lp["timestamp"]):
        row = truth.get(int(t))
        if row is None:
            continue
        matched += 1
        for ulog_field, col in (("x", "north_m"), ("y", "east_m"), ("z", "down_m")):
            assert abs(lp[ulog_field][i] - row[col]) < 0.5, (t, ulog_field, lp[ulog_field][i], row[col])
    assert matched > 50 and max(-z for z in lp["z"]) > 2.0
    for i, t in enumerate(att["timestamp"]):
        row = truth.get(int(t))
        if row is not None:
            q = [att[f"q[{k}]"][i] for k in range(4)]
            dot = abs(sum(a * row[c] for a, c in zip(q, ("qw", "qx", "qy", "qz"))))
            assert 2 * math.degrees(math.acos(min(1.0, dot))) < 5, (t, q)

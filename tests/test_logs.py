"""`sitl run --log DIR`: a .tlog that pymavlink's own reader replays (both directions) and a
truth CSV, flushed as the run goes."""

import csv
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(60)
def test_tlog_and_truth_csv_are_readable(tmp_path):
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    port = gcs.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_cli.main",
            "run",
            "--gcs",
            f"127.0.0.1:{port}",
            "--api",
            f"127.0.0.1:{free_port()}",
            "--speed",
            "2",
            "--duration",
            "4",
            "--log",
            str(tmp_path),
            "--bind-ports",
            "0",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    vehicle = None
    try:
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                _, vehicle = gcs.recvfrom(65535)
            except TimeoutError:
                pass
            if vehicle is not None:  # answer like a ground station once we know where it is
                gcs.sendto(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav), vehicle)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        gcs.close()
    assert proc.returncode == 0, proc.stderr.read().decode()
    (tlog,) = tmp_path.glob("*.tlog")
    reader = mavutil.mavlink_connection(str(tlog))
    sources = set()
    while (m := reader.recv_match(type="HEARTBEAT")) is not None:
        sources.add(m.get_srcSystem())
    assert {1, 255} <= sources  # what the vehicle sent and what it heard
    (truth,) = tmp_path.glob("*-truth.csv")
    rows = list(csv.DictReader(truth.open()))
    assert len(rows) >= 150 and float(rows[-1]["t_s"]) > 3.0  # 50 Hz of simulated time


def test_truth_csv_has_one_speed_column_per_rotor(tmp_path):
    """TruthCsv(path, n): w1..wn, each holding its rotor's speed."""
    from sitl import Airframe, Environment, SensorConfig, Simulation
    from sitl.truth_csv import TruthCsv

    af = Airframe.load("hex_x")
    sim = Simulation(af, Environment(), SensorConfig.noise_free())
    log = TruthCsv(tmp_path / "hexa.csv", af.num_rotors)
    commands = [0.1 * (i + 1) for i in range(6)]  # a different speed on each rotor
    for _ in range(100):
        sim.step(commands)
        log.write(sim)
    log.close()
    rows = list(csv.DictReader((tmp_path / "hexa.csv").open()))
    assert len(rows) == 5 and list(rows[0])[:2] == ["t_s", "north_m"]
    assert list(rows[0])[14:] == [f"w{i}_rad_s" for i in range(1, 7)] + ["on_ground"]
    speeds = [float(rows[-1][f"w{i}_rad_s"]) for i in range(1, 7)]
    assert speeds == sorted(speeds) and speeds[0] > af.speed_min_rad_s  # each rotor in its own column

"""`sitl bench link` at its smallest: every figure line is printed (values are not checked:
they are the machine's)."""

import re
import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(240)


def test_bench_link_prints_every_figure():
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sitl_cli.main",
            "bench",
            "link",
            "--commands",
            "20",
            "--stream-seconds",
            "2",
            "--flight-speeds",
            "max",
            "--flight-wall",
            "60",
            "--cpu-instances",
            "1",
            "--cpu-seconds",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=220,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = r.stdout
    num = r"[0-9.]+"
    # (a) command latency
    assert re.search(rf"p50 {num} ms  p99 {num} ms  max {num} ms  \(20 acked", out), out
    # (b) tick lateness and stream rates, at 1x and 10x
    for speed in ("1x", "10x"):
        assert f"run loop at {speed}:" in out, out
    assert len(re.findall(rf"tick lateness p50 {num} ms  p99 {num} ms  max {num} ms", out)) == 2, out
    assert len(re.findall(r"worst stream rate error [0-9.]+ %", out)) == 2, out
    for name in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "HIGHRES_IMU", "HOME_POSITION"):
        assert re.search(rf"{name} ({num}/{num} Hz \([-+][0-9.]+ %|-/{num} Hz \(window too short)", out), (name, out)
    assert re.search(rf"LOCAL_POSITION_NED {num}/30 Hz", out), out
    # (c) MAVSDK flight versus speed
    assert re.search(r"max: (passed|FAILED)", out), out
    assert "highest speed factor that passes:" in out, out
    # (d) CPU per vehicle
    assert re.search(rf"1 vehicles in 1 process: {num} % of one core = {num} % per vehicle .*; real time", out), out
    assert "target" in out and "Traceback" not in r.stderr

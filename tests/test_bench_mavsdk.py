"""`sitl bench mavsdk` once: MAVSDK flies the script against a `sitl run --speed max` child and
every figure line is printed (the times are the machine's, not checked)."""

import re
import subprocess
import sys

import pytest


@pytest.mark.timeout(200)
def test_bench_mavsdk_flies_and_prints_its_figures():
    r = subprocess.run(
        [sys.executable, "-m", "sitl_cli.main", "bench", "mavsdk", "--mavsdk-runs", "1"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = r.stdout
    num = r"[0-9.]+"
    assert re.search(rf"run 1: script {num} s wall \({num} s simulated", out), out
    for stage in ("arm, take off", "goto", "mission upload", "mission ", "return to launch, land, disarm"):
        assert re.search(rf"{stage}.* {num} s wall +{num} s simulated", out), (stage, out)
    assert re.search(rf"best script wall time {num} s .* target < 3.5 s \(PX4 SIH: 6.9 s\): (met|NOT met)", out), out

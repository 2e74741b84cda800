"""MAVProxy against a signing vehicle (docs/signing.md §8): `signing key` with the vehicle's
passphrase, or `signing setup` on a vehicle without a key, then a full parameter download.

MAVProxy runs as its own process, non-interactive, on a UDP port the vehicle broadcasts to; the
vehicle flies in this process at about real time on ephemeral ports. Skipped when MAVProxy is
not installed (it is in the test extra of pyproject.toml).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from firmware_bridge.mavlink.signing import KEY_FILE_NAME, key_from_passphrase
from signing_support import Bench, key_file

MAVPROXY = shutil.which("mavproxy.py", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install mavproxy)")
PASSPHRASE = "sitl-signing-test"  # MAVProxy takes the first word of `signing key ...`: no spaces
WALL_TIMEOUT_S = 60.0


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def mavproxy_reads_parameters(tmp_path: Path, bench: Bench, port: int, commands: str) -> tuple[bool, str]:
    """Start MAVProxy, type `commands` (one per line, as a user would) once it has detected the
    vehicle, and wait until it reports the whole parameter list (or the timeout)."""
    assert MAVPROXY is not None
    stop = threading.Event()
    flying = bench.run_in_background(stop)
    proc = subprocess.Popen(
        [MAVPROXY, f"--master=udpin:127.0.0.1:{port}", "--no-state", "--default-modules=signing,param"],
        cwd=tmp_path,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout or ()), daemon=True).start()
    count = bench.vehicle.autopilot.params.count
    deadline = time.monotonic() + WALL_TIMEOUT_S
    try:
        while time.monotonic() < deadline and not any("Detected vehicle" in ln for ln in lines):
            time.sleep(0.1)
        assert proc.stdin is not None
        proc.stdin.write("".join(f"{c.strip()}\n" for c in commands.split(";")))
        proc.stdin.flush()
        while time.monotonic() < deadline and not any(f"Received {count} parameters" in ln for ln in lines):
            time.sleep(0.1)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        stop.set()
        flying.join(timeout=5)
    return any(f"Received {count} parameters" in ln for ln in lines), "".join(lines)


def test_mavproxy_with_the_vehicles_key_reads_every_parameter(tmp_path):
    port = free_port()
    bench = Bench(tmp_path, key_file=key_file(tmp_path, PASSPHRASE + "\n"), gcs=("127.0.0.1", port))
    try:
        ok, out = mavproxy_reads_parameters(tmp_path, bench, port, f"signing key {PASSPHRASE}; param fetch")
        assert ok, out
        c = bench.node.signing.counters()
        assert c.accepted_signed > 0 and c.rejected_bad_signature == 0
    finally:
        bench.close()


def test_mavproxy_signing_setup_provisions_a_vehicle_without_a_key(tmp_path):
    port = free_port()
    bench = Bench(tmp_path, state_dir=tmp_path / "state", gcs=("127.0.0.1", port))
    try:
        ok, out = mavproxy_reads_parameters(tmp_path, bench, port, f"signing setup {PASSPHRASE}; param fetch")
        assert ok, out
        assert bench.node.signing.state.secret_key == key_from_passphrase(PASSPHRASE)
        assert (tmp_path / "state" / KEY_FILE_NAME).exists()
        assert bench.node.signing.counters().setup_accepted == 1
    finally:
        bench.close()

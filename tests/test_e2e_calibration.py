"""End to end: MAVSDK's calibration plugin calibrates the gyro, the accelerometer (six sides),
the magnetometer and the level horizon of a real `sitl run` subprocess over UDP, as it does PX4 SITL, and the
results are CAL_* / SENS_BOARD_* parameters a pymavlink client reads back (docs/calibration.md).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.plugins.calibration import Calibration  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from mavsdk_e2e_support import Drone, E2EError, Sitl, free_udp_ports  # noqa: E402

SPEED = 20.0


def calibrate(start, timeout_s: float) -> list:
    """Run one calibration to its end; (result name, progress, status text) of each callback."""
    seen: list = []
    done = threading.Event()

    def callback(result, data, user_data) -> None:
        seen.append((result.name, data.progress if data.has_progress else None, data.status_text or ""))
        if result.name != "NEXT":
            done.set()

    start(callback)
    if not done.wait(timeout_s):
        raise E2EError(f"calibration did not end within {timeout_s:g} s: {seen[-5:]}")
    return seen


def read_params(port: int, names: tuple[str, ...], timeout_s: float = 10.0) -> dict[str, float]:
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245)
    try:
        out: dict[str, float] = {}
        deadline = time.monotonic() + timeout_s
        while len(out) < len(names) and time.monotonic() < deadline:
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            for n in names:
                if n not in out:
                    m.mav.param_request_read_send(1, 1, n.encode(), -1)
            t_end = time.monotonic() + 0.5
            while time.monotonic() < t_end:
                msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if msg is not None and msg.param_id in names:
                    out[msg.param_id] = msg.param_value
        return out
    finally:
        m.close()


@pytest.mark.timeout(180)
def test_mavsdk_calibrates_gyro_accel_mag_and_level(tmp_path: Path):
    gcs, api = free_udp_ports(2)
    s = Sitl(api_port=api, gcs_port=gcs, log_dir=tmp_path / "log", state_dir=tmp_path / "state", speed=SPEED).start()
    d = None
    try:
        d = Drone(api, sitl=s)
        d.wait_healthy()
        cal = Calibration(d.system)
        gyro = calibrate(cal.calibrate_gyro_async, 30)
        assert gyro[-1][0] == "SUCCESS", gyro[-3:]
        progress = [p for _, p, _ in gyro if p is not None]
        assert progress[0] == 0.0 and progress[-1] == pytest.approx(1.0) and progress == sorted(progress)

        accel = calibrate(cal.calibrate_accelerometer_async, 60)
        assert accel[-1][0] == "SUCCESS", accel[-3:]
        texts = [t for _, _, t in accel if t]
        for side in ("back", "front", "left", "right", "up", "down"):
            assert f"Hold still, measuring {side} side" in texts
        assert max(p for _, p, _ in accel if p is not None) >= 1.0

        mag = calibrate(cal.calibrate_magnetometer_async, 60)
        assert mag[-1][0] == "SUCCESS", mag[-3:]

        level = calibrate(cal.calibrate_level_horizon_async, 30)
        assert level[-1][0] == "SUCCESS", level[-3:]
        cal.destroy()
        # the QGC link reads what MAVSDK's calibration wrote
        names = (
            "CAL_GYRO0_XOFF",
            "CAL_GYRO0_ID",
            "CAL_ACC0_XSCALE",
            "CAL_ACC0_ZOFF",
            "CAL_MAG0_ID",
            "SENS_BOARD_X_OFF",
        )
        values = read_params(gcs, names)
        assert set(values) == set(names)
        assert 0 < abs(values["CAL_GYRO0_XOFF"]) < 0.01  # the simulated gyro's small bias
        assert values["CAL_ACC0_XSCALE"] == pytest.approx(1.0, abs=0.01) and values["CAL_ACC0_ZOFF"] != 0.0
        assert abs(values["SENS_BOARD_X_OFF"]) < 1.0 and values["CAL_MAG0_ID"] != 0
        assert any("CAL_ACC0_XSCALE" in p.read_text() for p in (tmp_path / "state").rglob("parameters.tsv"))
    finally:
        if d is not None:
            d.close()
        s.stop()

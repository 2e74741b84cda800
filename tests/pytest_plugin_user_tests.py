"""A user's test file for tests/test_pytest_plugin.py's second run (copied into a folder outside
the repository, never collected here: its name does not start with test_).

test_fails_on_purpose reads the truth, changes the wind and injects failures, checking each
took effect, then fails; test_passes hears the vehicle with pymavlink where gcs_address says
and passes (its logs are kept with --sitl-keep-logs); the last two have markers the plugin refuses.
"""

import dataclasses
import time

import pytest
from pymavlink import mavutil


def wait_for(pred, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


@pytest.mark.sitl(seed=3, wind=(0.0, 1.0, 0.0))
def test_fails_on_purpose(sitl_vehicle):
    sitl_vehicle.wait_ready(timeout_s=30.0)
    truth = sitl_vehicle.truth
    assert truth.on_ground and not truth.armed and abs(truth.altitude_above_home_m) < 0.05
    assert truth.wind_ned_m_s == (0.0, 1.0, 0.0)
    assert abs(truth.lat_deg - 47.397742) < 1e-6 and abs(truth.alt_amsl_m - 488.0) < 0.05
    with pytest.raises(dataclasses.FrozenInstanceError):
        truth.t_s = 0.0
    sitl_vehicle.set_wind(4.0, -1.0, 0.0)
    sitl_vehicle.inject("motor2:off")
    sitl_vehicle.inject("gps:off")
    wait_for(lambda: sitl_vehicle.truth.wind_ned_m_s == (4.0, -1.0, 0.0))
    assert sitl_vehicle.truth.motors_failed == (False, True, False, False)
    wait_for(lambda: not sitl_vehicle.readiness.ready)
    assert any("GPS" in m for m in sitl_vehicle.readiness.missing), sitl_vehicle.readiness
    assert sitl_vehicle.truth.t_s > truth.t_s
    raise AssertionError("on purpose")


def test_passes(sitl_vehicle):
    assert sitl_vehicle.sysid == 1 and sitl_vehicle.mavsdk_url.startswith("udpin://127.0.0.1:")
    host, port = sitl_vehicle.gcs_address
    assert port != sitl_vehicle.api_address[1]
    gcs = mavutil.mavlink_connection(f"udpin:{host}:{port}")  # a pymavlink ground station
    try:
        heartbeat = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert heartbeat is not None and heartbeat.get_srcSystem() == sitl_vehicle.sysid
    finally:
        gcs.close()
    t0 = sitl_vehicle.truth.t_s
    wait_for(lambda: sitl_vehicle.truth.t_s > t0 + 1.0)


@pytest.mark.sitl(sped=2)
def test_bad_marker(sitl_vehicle):
    pass


@pytest.mark.sitl(firmware="betaflight")
def test_unknown_firmware(sitl_vehicle):
    pass

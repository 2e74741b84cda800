"""End to end: MAVSDK's follow_me plugin (native mavsdk 4.x) flies Follow Me on a real `sitl run`
as its follow_me example does on PX4 SITL: set_config (FLW_TGT_* parameters), start (DO_SET_MODE
4/8), a moving target through set_target_location (FOLLOW_TARGET), stop (Hold). docs/follow_me.md."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.plugins.follow_me import Config, FollowMe, TargetLocation  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

from mavsdk_e2e_support import Drone, Sitl, distance_m, free_udp_ports, in_thread, offset_lat_lon  # noqa: E402

SPEED = 4.0
TARGET_SPEED_M_S = 2.0  # simulated m/s, east


@pytest.mark.timeout(180)
def test_mavsdk_follow_me_config_start_follow_stop(tmp_path: Path):
    gcs, api = free_udp_ports(2)
    s = Sitl(api_port=api, gcs_port=gcs, log_dir=tmp_path / "log", state_dir=tmp_path / "state", speed=SPEED)
    s.start()
    d = None
    try:
        d = Drone(api, sitl=s)
        fm = d._plugin("follow_me", lambda: FollowMe(d.system))
        t = d.telemetry
        d.wait_healthy()
        # the example's set_config: every FLW_TGT_* parameter must take (else SET_CONFIG_FAILED)
        conf = Config(9.0, 5.0, 0.15, Config.FollowAltitudeMode.CONSTANT, 6.0, 180.0)
        in_thread(fm.set_config, conf, what="follow_me.set_config")
        assert in_thread(d.param.get_param_float, "FLW_TGT_DST") == pytest.approx(5.0)
        assert in_thread(d.param.get_param_float, "FLW_TGT_HT") == pytest.approx(9.0)
        assert in_thread(d.param.get_param_int, "FLW_TGT_ALT_M") == 0
        d.arm_and_takeoff(5.0)
        home = t.home()
        in_thread(fm.start, what="follow_me.start")
        d.wait(lambda: t.flight_mode() == FlightMode.FOLLOW_ME, 5.0, "FOLLOW_ME in the heartbeat")
        d.wait(lambda: fm.is_active(), 5.0, "follow_me active")
        # the target walks east on north = 8 m, on the vehicle's clock (ATTITUDE time_boot_ms: the
        # simulation may run slower than SPEED on a busy machine); set_target_location sends at once
        t0_us = t.attitude_euler().timestamp_us
        errors = []
        while (sim_s := (t.attitude_euler().timestamp_us - t0_us) * 1e-6) < 18.0:
            east = TARGET_SPEED_M_S * sim_s
            lat, lon = offset_lat_lon(home.latitude_deg, home.longitude_deg, 8.0, east)
            loc = TargetLocation(lat, lon, home.absolute_altitude_m, 0.0, TARGET_SPEED_M_S, 0.0)
            in_thread(fm.set_target_location, loc, what="follow_me.set_target_location")
            if sim_s > 11.0:  # converged: 5 m behind (west of) the target, 9 m up
                p = t.position()
                goal = offset_lat_lon(home.latitude_deg, home.longitude_deg, 8.0, east - 5.0)
                errors.append(round(distance_m(p.latitude_deg, p.longitude_deg, *goal), 2))
                assert p.relative_altitude_m == pytest.approx(9.0, abs=0.6)
            time.sleep(0.05)
        # within 3 m: the fixes and the telemetry each arrive a few ticks late at 2 m/s (the lockstep
        # test in test_follow_me.py holds the follow point within 1 m)
        assert errors and max(errors) < 3.0, f"follow errors (m): {errors}"
        yaw = t.heading().heading_deg
        assert abs(math.remainder(yaw - 90.0, 360.0)) < 15.0, yaw  # nose on the target (east)
        in_thread(fm.stop, what="follow_me.stop")
        d.wait(lambda: t.flight_mode() == FlightMode.HOLD, 5.0, "HOLD after follow_me.stop")
        assert not fm.is_active()
    finally:
        if d is not None:
            d.close()
        s.stop()

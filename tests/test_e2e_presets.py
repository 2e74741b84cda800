"""End to end on every preset airframe: the real `mavsdk` package takes off, flies a goto, a
mission and RTL through a real `sitl run --airframe NAME` subprocess over UDP, as a MAVSDK
script flies PX4 SITL. A new file in sitl/airframes/ joins these flights by itself.

Free ports, bounded waits, a speed factor (tests/mavsdk_e2e_support.py), as test_e2e_mavsdk.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

from mavsdk_e2e_support import Drone, Sitl, distance_m, free_udp_ports, in_thread, offset_lat_lon, ok  # noqa: E402
from sitl import presets  # noqa: E402

SPEED = 8.0


@pytest.mark.timeout(240)
@pytest.mark.parametrize("airframe", presets())
def test_preset_flies_takeoff_goto_mission_rtl(airframe: str, tmp_path: Path):
    gcs, api = free_udp_ports(2)
    s = Sitl(
        api_port=api,
        gcs_port=gcs,
        log_dir=tmp_path / "log",
        state_dir=tmp_path / "state",
        speed=SPEED,
        extra=("--airframe", airframe),
    ).start()
    d = None
    try:
        d = Drone(api, sitl=s)
        t = d.telemetry
        d.wait_healthy()
        home = d.wait(
            lambda: (h := t.home()) and h.latitude_deg != 0 and not math.isnan(h.latitude_deg) and h,
            15.0,
            "home position",
        )

        def h_dist(lat: float, lon: float) -> float:
            p = t.position()
            return distance_m(p.latitude_deg, p.longitude_deg, lat, lon)

        d.arm_and_takeoff(5.0)
        lat, lon = offset_lat_lon(home.latitude_deg, home.longitude_deg, 15.0, 10.0)
        ok(d.action.goto_location_async, lat, lon, home.absolute_altitude_m + 6.0, 0.0)
        d.wait(
            lambda: h_dist(lat, lon) < 1.0 and abs(t.position().relative_altitude_m - 6.0) < 0.7,
            40.0,
            f"{airframe}: arrival at the goto point",
        )

        corners = [(15.0, -5.0), (0.0, -5.0), (0.0, 10.0)]
        items = []
        for n, e in corners:
            la, lo = offset_lat_lon(home.latitude_deg, home.longitude_deg, n, e)
            items.append(
                MissionItem(
                    latitude_deg=la,
                    longitude_deg=lo,
                    relative_altitude_m=6.0,
                    speed_m_s=5.0,
                    is_fly_through=False,
                    acceptance_radius_m=1.0,
                )
            )
        ok(d.mission.upload_mission_async, MissionPlan(items), timeout_s=20.0)
        ok(d.mission.start_mission_async)
        d.wait(lambda: t.flight_mode() == FlightMode.MISSION, 5.0, "flight mode MISSION")
        d.wait(lambda: in_thread(d.mission.is_mission_finished), 90.0, f"{airframe}: mission finished", period_s=0.25)
        la, lo = offset_lat_lon(home.latitude_deg, home.longitude_deg, *corners[-1])
        assert h_dist(la, lo) < 2.0

        ok(d.action.return_to_launch_async)
        d.wait(lambda: t.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 5.0, "flight mode RETURN_TO_LAUNCH")
        d.wait_landed_disarmed(90.0)
        assert h_dist(home.latitude_deg, home.longitude_deg) < 1.5, f"{airframe} landed away from home"
        assert abs(t.position().relative_altitude_m) < 0.5
        s.check_alive()
    finally:
        if d is not None:
            d.close()
        s.stop()

"""A hexacopter through a real `sitl run --airframe FILE` subprocess and the real `mavsdk`
package: it takes off, MAVSDK's failure plugin stops motor 1 (MAV_CMD_INJECT_FAILURE), the
autopilot detects it from ESC telemetry and drops it from the allocation, and the hexa holds
its position and lands under control, as a MAVSDK script would see it on PX4 SITL.

The airframe is the inline x500-scale hexa X of inline_airframes (CA_FAILURE_MODE 1 in its [px4]).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.plugins.failure import Failure, FailureType, FailureUnit  # noqa: E402

from inline_airframes import write_hexa  # noqa: E402
from mavsdk_e2e_support import Drone, Sitl, distance_m, free_udp_ports, in_thread, ok  # noqa: E402

SPEED = 4.0


@pytest.mark.timeout(240)
def test_hexa_flies_on_five_motors_after_mavsdk_fails_one(tmp_path: Path):
    gcs, api = free_udp_ports(2)
    s = Sitl(
        api_port=api,
        gcs_port=gcs,
        log_dir=tmp_path / "log",
        state_dir=tmp_path / "state",
        speed=SPEED,
        extra=("--airframe", str(write_hexa(tmp_path))),
    ).start()
    d = None
    try:
        d = Drone(api, sitl=s)
        t = d.telemetry
        in_thread(d.param.set_param_int, "SYS_FAILURE_EN", 1)
        assert in_thread(d.param.get_param_int, "MAV_TYPE") == 13  # HEXAROTOR, from the rotor count
        assert in_thread(d.param.get_param_int, "CA_ROTOR_COUNT") == 6
        ok(t.set_rate_actuator_output_status_async, 5.0)
        d.wait_healthy()
        home = t.home()
        d.arm_and_takeoff(8.0)
        d.wait(lambda: (a := t.actuator_output_status()) and a.active == 6, 10.0, "six outputs")
        assert all(1000 <= v <= 2000 for v in t.actuator_output_status().actuator[:6])

        failure = d._plugin("failure", lambda: Failure(d.system))
        in_thread(failure.inject, FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        # motor 1 stopped by the allocator (PWM_MAIN_DIS 900 us), the other five flying
        d.wait(lambda: t.actuator_output_status().actuator[0] == 900, 5.0, "motor 1 removed from allocation")
        worst_m = worst_tilt = 0.0
        end = time.monotonic() + 8.0 / SPEED  # 8 s of simulated hold
        while time.monotonic() < end:
            p, a = t.position(), t.attitude_euler()
            worst_m = max(
                worst_m,
                distance_m(p.latitude_deg, p.longitude_deg, home.latitude_deg, home.longitude_deg),
                abs(p.relative_altitude_m - 8.0),
            )
            worst_tilt = max(
                worst_tilt,
                math.degrees(math.acos(math.cos(math.radians(a.roll_deg)) * math.cos(math.radians(a.pitch_deg)))),
            )
            time.sleep(0.02)
        assert t.in_air() and worst_m < 3.0 and worst_tilt < 20.0, (worst_m, worst_tilt)
        outputs = t.actuator_output_status().actuator[:6]
        assert outputs[0] == 900 and all(1000 <= v <= 2000 for v in outputs[1:])

        ok(d.action.land_async)
        fastest_down = 0.0
        deadline = time.monotonic() + 40.0
        while t.in_air() and time.monotonic() < deadline:
            fastest_down = max(fastest_down, t.position_velocity_ned().velocity.down_m_s)
            time.sleep(0.02)
        d.wait_landed_disarmed(30.0)
        p = t.position()
        assert distance_m(p.latitude_deg, p.longitude_deg, home.latitude_deg, home.longitude_deg) < 3.0
        assert fastest_down < 2.0  # a controlled descent, no fall
        s.check_alive()
    finally:
        if d is not None:
            d.close()
        s.stop()

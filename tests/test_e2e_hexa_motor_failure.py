"""scenarios/hexa_motor_failure.toml flown through the real MAVLink path (the scenario runner:
`sitl run`'s vehicle on loopback UDP, a pymavlink ground station, MAV_CMD_INJECT_FAILURE).

The scenario flies the hex_x preset (PX4 Gazebo-classic's Typhoon H480).
"""

from __future__ import annotations

from pathlib import Path

from scenarios import load_scenario
from scenarios.runner import run_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hexa_motor_failure.toml"


def test_hexa_motor_failure_scenario_holds_and_lands(tmp_path):
    sc = load_scenario(SCENARIO)
    assert sc.vehicle.airframe == "hex_x"
    r = run_scenario(sc)
    assert r.passed, r.failures
    assert not r.crashed and r.checks and all(c.passed for c in r.checks)
    assert any("Motor 1 failure detected" in t for t in r.statustexts)

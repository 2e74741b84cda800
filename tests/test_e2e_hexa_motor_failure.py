"""scenarios/hexa_motor_failure.toml flown through the real MAVLink path (the scenario runner:
`sitl run`'s vehicle on loopback UDP, a pymavlink ground station, MAV_CMD_INJECT_FAILURE).

The scenario names the hex_x preset; until that preset ships this flies it on the inline
x500-scale hexa X of hexa_support (the same geometry and motor order), and it says so.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from scenarios import load_scenario
from scenarios.runner import run_scenario
from sitl.airframe import presets

from hexa_support import write_hexa

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hexa_motor_failure.toml"


def test_hexa_motor_failure_scenario_holds_and_lands(tmp_path):
    sc = load_scenario(SCENARIO)
    assert sc.vehicle.airframe == "hex_x"
    if "hex_x" not in presets():  # the preset comes from another branch: fly the inline hexa X
        sc = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, airframe=str(write_hexa(tmp_path))))
    r = run_scenario(sc)
    assert r.passed, r.failures
    assert not r.crashed and r.checks and all(c.passed for c in r.checks)
    assert any("Motor 1 failure detected" in t for t in r.statustexts)

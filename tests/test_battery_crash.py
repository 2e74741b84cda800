"""A crash is reported (docs/battery.md §3): the real pack empties in a 15 m hover, the rotors
stop, the vehicle falls and hits the ground far faster than CRASH_IMPACT_SPEED_M_S. The
scenario verdict, the STATUSTEXT a pymavlink ground station reads and the log all say crash,
not landing (the issue's case: before, the log said only "Disarmed by auto disarm on land")."""

from __future__ import annotations

import logging

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.events import Crashed, StatusText
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.telemetry import TelemetryService
from scenarios import loads_scenario
from scenarios.runner import run_scenario
from short_flights import takeoff_then
from sitl import Airframe, Environment, SensorConfig, Simulation
from sitl.vehicle import CRASH_IMPACT_SPEED_M_S


# 8 % of the x500's 5000 mAh at hover: about 80 s; thresholds at PX4's lowest, so that the
# autopilot (COM_LOW_BAT_ACT 0: warn only) keeps hovering until the pack cuts off
def empty_pack_scenario(expect: str = "") -> str:
    return takeoff_then(
        "empty_pack",
        f"""
[[steps]]
action = "wait"
s = 250

[[expect]]
type = "statustext_seen"
text = "Crash detected: impact"
{expect}""",
        seed=3,
        alt_m=15.0,
        reached_m=14.0,
        time_limit_s=300,
        tables="""
[vehicle]
battery = "real"
battery_remaining = 0.08
params = { BAT_LOW_THR = 0.12, BAT_CRIT_THR = 0.05, BAT_EMERGEN_THR = 0.03 }
""",
    )


@pytest.fixture(scope="module")
def empty_pack():
    return run_scenario(loads_scenario(empty_pack_scenario('[[expect]]\ntype = "crash_detected"\n')))


def test_an_emptied_real_pack_ends_in_a_reported_crash(empty_pack):
    r = empty_pack
    assert r.passed, r.failures  # the crash_detected expectation
    assert r.crashed and r.crash_t_s is not None and 60.0 < r.crash_t_s < 200.0
    impact = float(r.crash_detail.split()[1])
    assert impact > 3 * CRASH_IMPACT_SPEED_M_S, r.crash_detail  # a fall from 15 m
    lowest = min(row[14] for row in r.trace)
    assert lowest == 0.0  # the pack emptied: that is what stopped the rotors
    crash = [text for t, text in r.statustexts if text.startswith("Crash detected")]
    assert crash and f"{impact:.1f} m/s" in crash[0], r.statustexts
    landed_before = [t for t, text in r.statustexts if "Disarmed" in text and t < r.crash_t_s]
    assert not landed_before


def test_without_the_expectation_the_crash_fails_the_scenario():
    r = run_scenario(loads_scenario(empty_pack_scenario()))
    assert not r.passed and r.crashed and "crashed" in r.reason, r.failures
    assert [c.passed for c in r.checks] == [True]  # the STATUSTEXT came all the same


def test_the_autopilot_learns_of_a_crash_only_from_the_world_report(caplog):
    """A vehicle dropped from 20 m with its motors stopped: the firmware gets one CrashReading,
    emits the STATUSTEXT and the Crashed event, and logs it as an error."""
    from firmware_bridge.autopilot.autopilot import Autopilot

    af = Airframe.load("x500")
    sim = Simulation(af, Environment(), SensorConfig.noise_free(), position_ned=(0.0, 0.0, -20.0))
    ap = Autopilot(af, sim.environment.home, estimator="truth")
    sim.attach(ap)
    with caplog.at_level(logging.ERROR):
        sim.advance(3.0)
    assert sim.vehicle.contact.crashed and len(sim.vehicle.crashes) == 1
    crashed = [e for e in ap.events if isinstance(e, Crashed)]
    assert len(crashed) == 1 and crashed[0].impact_speed_m_s > 15.0
    texts = [e for e in ap.events if isinstance(e, StatusText) and e.text.startswith("Crash detected")]
    assert len(texts) == 1 and texts[0].severity == 0
    assert any("crash at t=" in rec.getMessage() for rec in caplog.records)
    # the telemetry service sends it as an EMERGENCY STATUSTEXT
    ctx = NodeContext(new_encoder(1), ap)
    svc = TelemetryService(ctx)
    for e in list(ap.events):
        svc.on_event(e, sim.t_us)
    svc.tick(sim.t_us)
    sent = [m for m, _ in ctx.outbox if m.get_type() == "STATUSTEXT" and m.text.startswith("Crash detected")]
    assert len(sent) == 1 and sent[0].severity == mavlink.MAV_SEVERITY_EMERGENCY

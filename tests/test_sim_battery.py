"""PX4's simulated pack (sitl/sim_battery.py, docs/battery.md §1-2): it drains by time armed at
SIM_BAT_DRAIN, floors at SIM_BAT_MIN_PCT, is full again disarmed, follows a PARAM_SET at once,
never touches the motors; the autopilot estimates it from its voltage; the scenario key."""

from __future__ import annotations

import math

import pytest

from firmware_bridge.autopilot.battery_estimator import BatteryEstimator, sim_battery_settings
from scenarios import ScenarioError, loads_scenario
from scenarios.runner import run_scenario
from short_flights import takeoff_then
from sitl import Vehicle
from sitl.battery import Battery, BatteryConfig
from sitl.sensors import BatteryReading
from sitl.sim_battery import SimBattery, SimBatterySettings, drained, sim_voltage_v
from sitl.world import WorldSpec, build_world
from sitl_runtime.builtin import build_flight
from sitl_runtime.options import RunOptions


class Armed:
    """The armed() a firmware would give the pack."""

    def __init__(self, armed: bool = False):
        self.armed = armed

    def __call__(self) -> bool:
        return self.armed


def run(pack: SimBattery, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        pack.update(dt)


# ---- the model ----
def test_armed_it_drains_at_one_over_sim_bat_drain_and_floors_at_sim_bat_min_pct():
    s = SimBatterySettings(drain_s=100.0, min_fraction=0.3)
    pack = SimBattery(BatteryConfig(), settings=s)
    armed = Armed()
    pack.connect(armed)
    run(pack, 5.0)
    assert pack.soc == 1.0  # disarmed: nothing drains
    armed.armed = True
    pack.update(0.01)  # PX4 starts integrating at the first update armed
    run(pack, 20.0)
    assert pack.soc == pytest.approx(0.8, abs=1e-9)
    run(pack, 60.0)
    assert pack.soc == 0.3  # the floor, exactly
    assert pack.remaining == pack.soc and not pack.empty


def test_disarmed_it_is_full_again_and_its_voltage_follows_the_cells():
    s = SimBatterySettings(drain_s=10.0, min_fraction=0.0, cells=6, v_empty_cell=3.5, v_full_cell=4.1)
    pack = SimBattery(settings=s)
    armed = Armed(True)
    pack.connect(armed)
    run(pack, 5.01)
    assert pack.soc == pytest.approx(0.5, abs=1e-6)
    assert pack.voltage_v == pytest.approx(6 * (3.5 + pack.soc * 0.6))
    assert pack.cell_voltage_v == pytest.approx(3.5 + pack.soc * 0.6)
    run(pack, 10.0)
    assert pack.soc == 0.0 and pack.voltage_v == pytest.approx(6 * 3.5)
    armed.armed = False
    pack.update(0.01)
    assert pack.soc == 1.0 and pack.voltage_v == pytest.approx(6 * 4.1)


def test_a_new_floor_applies_at_once_and_disabled_it_holds_full():
    pack = SimBattery(settings=SimBatterySettings(drain_s=10.0, min_fraction=0.1))
    pack.connect(Armed(True))
    run(pack, 20.0)
    assert pack.soc == pytest.approx(0.1)
    pack.configure(SimBatterySettings(drain_s=10.0, min_fraction=0.8))
    assert pack.soc == 0.8  # in flight, as PX4's "regaining capacity" tip says
    pack.configure(SimBatterySettings(drain_s=10.0, min_fraction=0.0))
    run(pack, 3.0)
    assert pack.soc == pytest.approx(0.5, abs=1e-6)  # drains on from there
    pack.configure(SimBatterySettings(drain_s=10.0, min_fraction=0.0, enabled=False))
    run(pack, 3.0)
    assert pack.soc == 1.0  # SIM_BAT_ENABLE 0: a pack that never drains


def test_pure_functions_and_their_refusals():
    s = SimBatterySettings(drain_s=50.0, min_fraction=0.2)
    assert drained(0.9, 5.0, True, s) == pytest.approx(0.8)
    assert drained(0.21, 5.0, True, s) == 0.2
    assert drained(0.3, 5.0, False, s) == 1.0 and drained(0.3, 5.0, False, s, full=0.6) == 0.6
    assert sim_voltage_v(0.5, SimBatterySettings()) == pytest.approx(4 * (3.6 + 0.5 * 0.45))
    for bad in (dict(drain_s=0.0), dict(drain_s=math.inf), dict(min_fraction=1.5), dict(cells=0)):
        with pytest.raises(ValueError):
            SimBatterySettings(**bad)
    with pytest.raises(ValueError):
        SimBattery(soc=0.0)


def test_no_current_sensor_and_the_motors_never_cut(x500):
    # at its worst (SIM_BAT_MIN_PCT 0, drained to 0 %) the vehicle still has its full thrust
    pack = SimBattery(x500.battery, settings=SimBatterySettings(drain_s=1.0, min_fraction=0.0))
    pack.connect(Armed(True))
    veh = Vehicle(x500, position_ned=(0, 0, -100), rotor_speeds=[x500.hover_speed_rad_s] * 4, battery=pack)
    for _ in range(3000):
        veh.step(0.001, [1.0] * 4)
    assert pack.soc == 0.0 and pack.speed_scale == 1.0
    assert veh.thrust_n() == pytest.approx(x500.max_thrust_n, rel=1e-3)
    assert math.isnan(pack.current_a) and math.isnan(pack.consumed_mah)


# ---- what the autopilot makes of it ----
def test_the_estimate_is_the_voltage_at_every_reading_without_a_current():
    params = {
        "BAT1_N_CELLS": 4,
        "BAT1_V_EMPTY": 3.6,
        "BAT1_V_CHARGED": 4.05,
        "BAT1_R_INTERNAL": 0.02,
        "BAT1_CAPACITY": 5000.0,
        "SIM_BAT_DRAIN": 60.0,
        "SIM_BAT_MIN_PCT": 50.0,
        "SIM_BAT_ENABLE": 1,
        "BAT_LOW_THR": 0.15,
        "BAT_CRIT_THR": 0.07,
        "BAT_EMERGEN_THR": 0.05,
    }
    est = BatteryEstimator(params.__getitem__)
    s = sim_battery_settings(params.__getitem__)
    assert s == SimBatterySettings()  # PX4's defaults
    for charge in (1.0, 0.8, 0.55, 0.5):
        est.update(BatteryReading(0, sim_voltage_v(charge, s), math.nan, math.nan))
        assert est.remaining == pytest.approx(charge, abs=1e-9)
    assert est.level() == "none" and math.isnan(est.estimate().consumed_mah)


def test_build_flight_connects_the_pack_to_the_autopilot_and_its_parameters():
    sim, ap = build_flight(RunOptions(noise=False))
    pack = sim.vehicle.battery
    assert isinstance(pack, SimBattery) and pack.settings == SimBatterySettings(cells=4)
    assert ap.params.set("SIM_BAT_MIN_PCT", 70.0).ok and ap.params.set("SIM_BAT_DRAIN", 30.0).ok
    assert pack.settings.min_fraction == pytest.approx(0.7) and pack.settings.drain_s == 30.0
    real, _ = build_flight(RunOptions(noise=False, battery="real"))
    assert isinstance(real.vehicle.battery, Battery)


def test_the_world_refuses_an_unknown_pack():
    with pytest.raises(ValueError, match="sim, real"):
        WorldSpec(battery="lipo")
    from sitl import SensorConfig

    sim = build_world(WorldSpec(battery="sim", battery_remaining=0.6), sensors=SensorConfig.noise_free())
    assert isinstance(sim.vehicle.battery, SimBattery) and sim.vehicle.battery.soc == 0.6


# ---- the scenario key ----
@pytest.mark.parametrize(
    "vehicle, words",
    [
        ('battery = "lipo"', "expected one of 'sim', 'real'"),
        ("battery = 1", "string"),
        ("battery_remaining = 0.4", 'needs battery = "real"'),
    ],
)
def test_the_battery_key_is_checked(vehicle, words):
    text = f'[metadata]\nname = "t"\n[vehicle]\n{vehicle}\n[[steps]]\naction = "wait"\ns = 1\n'
    with pytest.raises(ScenarioError) as e:
        loads_scenario(text, "t.toml")
    msg = str(e.value)
    assert "t.toml" in msg and "vehicle.battery" in msg and words in msg, msg


def test_the_battery_key_loads():
    base = '[metadata]\nname = "t"\n[[steps]]\naction = "wait"\ns = 1\n'
    assert loads_scenario(base).vehicle.battery == "sim"
    sc = loads_scenario(base + '[vehicle]\nbattery = "real"\nbattery_remaining = 0.4\n')
    assert (sc.vehicle.battery, sc.vehicle.battery_remaining) == ("real", 0.4)


# ---- in flight, through the MAVLink path ----
def test_in_flight_it_drains_at_the_rate_floors_and_a_param_set_lifts_it():
    """SIM_BAT_DRAIN 40 s, SIM_BAT_MIN_PCT 70 %: 30 % of charge takes 12 s armed; a PARAM_SET of
    SIM_BAT_MIN_PCT 90 in flight gives 90 % at once; landed and disarmed it is full. The pack's
    charge from the trace, BATTERY_STATUS as the pymavlink ground station reads it."""
    text = takeoff_then(
        "sim_drain",
        """
[[steps]]
action = "wait"
s = 16
[[steps]]
action = "wait_message"
message = "BATTERY_STATUS"
field = "battery_remaining"
op = "=="
value = 70
timeout_s = 3
[[steps]]
action = "wait_message"
message = "BATTERY_STATUS"
field = "current_battery"
op = "=="
value = -1
timeout_s = 3
[[steps]]
action = "set_param"
name = "SIM_BAT_MIN_PCT"
value = 90.0
[[steps]]
action = "wait_message"
message = "BATTERY_STATUS"
field = "battery_remaining"
op = "=="
value = 90
timeout_s = 3
[[steps]]
action = "land"
[[steps]]
action = "wait_until"
condition = "disarmed"
timeout_s = 30
[[steps]]
action = "wait_message"
message = "BATTERY_STATUS"
field = "battery_remaining"
op = "=="
value = 100
timeout_s = 3
[[expect]]
type = "battery_above"
value = 0.7
""",
        alt_m=5.0,
        reached_m=4.5,
        tables="[vehicle]\nparams = { SIM_BAT_DRAIN = 40.0, SIM_BAT_MIN_PCT = 70.0 }\n",
    )
    r = run_scenario(loads_scenario(text))
    assert r.passed, r.failures
    charge = {round(row[0], 1): row[14] for row in r.trace}
    armed_at = next(t for t, text in r.statustexts if "Armed" in text)
    t0 = round(armed_at + 1.0, 1)
    assert charge[round(t0 + 5.0, 1)] - charge[round(t0 + 10.0, 1)] == pytest.approx(5.0 / 40.0, abs=1e-6)
    floored = [c for t, c in charge.items() if armed_at + 13.0 < t < armed_at + 16.0]
    assert floored and all(c == pytest.approx(0.7) for c in floored)
    assert max(charge.values()) == 1.0 and r.trace[-1][14] == 1.0  # full before arming and after disarming
    lifted = [c for t, c in charge.items() if c == pytest.approx(0.9)]
    assert lifted  # the PARAM_SET took effect (and BATTERY_STATUS said so: the wait_message steps)


# ---- the command line ----
def test_sitl_run_battery_option():
    from sitl_cli.main import build_parser, run_options

    def opts(*argv: str) -> RunOptions:
        return run_options(build_parser().parse_args(["run", *argv]))

    assert opts().battery == "sim" and opts("--battery", "real").battery == "real"
    assert opts("--battery", "real").world_spec().battery == "real"
    with pytest.raises(SystemExit):
        opts("--battery", "lipo")
    with pytest.raises(ValueError, match="--battery is for the built-in autopilot"):
        opts("--firmware", "px4", "--battery", "real")

"""The LiPo pack, the rotors' power draw, and the battery in the vehicle."""

import math

import pytest

from sitl import Environment, Simulation, Vehicle
from sitl.battery import Battery, BatteryConfig, rotor_power_w

X500_HOVER_ENDURANCE_MIN = 17.7  # calibrated: x500, 5000 mAh 4S, defaults (battery.py docstring)


def hold_altitude(
    veh: Vehicle, seconds: float, *, down_m: float = -10.0, dt: float = 0.01, until=lambda veh: False
) -> float:
    """Fly the four motors alike with a PID on height (the vehicle stays level); return the time flown."""
    af = veh.airframe
    integral = 0.0
    t = 0.0
    while t < seconds and not until(veh):
        s = veh.state
        e = s.position_ned[2] - down_m
        integral += e * dt
        u = af.hover_command + 0.05 * e + 0.1 * s.velocity_ned[2] + 0.02 * integral
        veh.step(dt, [u] * 4)
        t += dt
    return t


# ---- the pack ----
def test_open_circuit_voltage_follows_the_lipo_curve():
    cfg = BatteryConfig()
    assert cfg.open_circuit_voltage_v(1.0) == pytest.approx(16.8)
    assert cfg.open_circuit_voltage_v(0.0) == pytest.approx(14.0)
    assert cfg.open_circuit_voltage_v(0.5) == pytest.approx(4 * 3.84)
    assert cfg.open_circuit_voltage_v(0.525) == pytest.approx(4 * 3.845)  # interpolated
    socs = [i / 200 for i in range(201)]
    volts = [cfg.open_circuit_voltage_v(s) for s in socs]
    assert all(b >= a for a, b in zip(volts, volts[1:]))
    assert cfg.open_circuit_voltage_v(-1.0) == cfg.open_circuit_voltage_v(0.0)
    assert Battery(cfg).voltage_v == pytest.approx(16.8)


def test_voltage_sags_under_load_by_i_r():
    b = Battery(BatteryConfig(), soc=0.5)
    rest = b.voltage_v
    b.update(0.01, 30.0)
    assert b.current_a == 30.0
    assert b.voltage_v == pytest.approx(b.open_circuit_voltage_v - 30.0 * 0.02)
    assert b.voltage_v < rest - 0.59
    assert b.speed_scale == pytest.approx(b.voltage_v / 16.8)


def test_coulomb_counting_and_cut_off():
    b = Battery(BatteryConfig(capacity_mah=1000.0))
    b.update(1800.0, 1.0)  # 500 mAh
    assert b.consumed_mah == pytest.approx(500.0)
    assert b.soc == pytest.approx(0.5) and b.remaining == b.soc
    b.update(3600.0, 1.0)  # asks 1000 mAh, only 500 left
    assert b.consumed_mah == pytest.approx(1000.0)
    assert b.empty and b.soc == 0.0
    b.update(10.0, 5.0)  # the cut-off is open: nothing flows, no thrust
    assert b.current_a == 0.0 and b.consumed_mah == pytest.approx(1000.0)
    assert b.speed_scale == 0.0 and b.load_current_a(100.0) == 0.0


def test_load_current_delivers_the_power_asked():
    cfg = BatteryConfig()
    b = Battery(cfg, soc=0.3)
    i = b.load_current_a(250.0)
    i_m = i - cfg.avionics_current_a
    v = b.open_circuit_voltage_v - i * cfg.internal_resistance_ohm
    assert v * i_m == pytest.approx(250.0)
    assert b.load_current_a(0.0) == pytest.approx(cfg.avionics_current_a)
    # beyond the pack's maximum power it gives that maximum, not more
    huge = b.load_current_a(1e6)
    v0 = b.open_circuit_voltage_v - cfg.internal_resistance_ohm * cfg.avionics_current_a
    assert huge == pytest.approx(cfg.avionics_current_a + v0 / (2 * cfg.internal_resistance_ohm))


def test_bad_config_is_refused():
    for kwargs in (
        dict(capacity_mah=0.0),
        dict(cells=0),
        dict(cells=4.0),
        dict(internal_resistance_ohm=-1.0),
        dict(v_empty_cell=4.3),
        dict(motor_efficiency=1.5),
        dict(ocv_shape=(0.0, 0.7, 0.5, 1.0)),
    ):
        with pytest.raises(ValueError):
            BatteryConfig(**kwargs)
    with pytest.raises(ValueError):
        Battery(BatteryConfig(), soc=1.5)


# ---- calibration ----
def test_hover_drain_gives_the_calibrated_endurance_on_the_pack(x500):
    cfg = BatteryConfig()
    p = rotor_power_w(x500, cfg, [x500.hover_speed_rad_s] * 4)
    assert 200.0 < p < 300.0  # W, a 2 kg quad with 10-inch props
    b = Battery(cfg)
    t = 0.0
    while not b.empty:
        b.draw(0.1, p)
        t += 0.1
    assert t / 60 == pytest.approx(X500_HOVER_ENDURANCE_MIN, rel=0.02)


def test_x500_hovers_for_the_calibrated_endurance(x500):
    veh = Vehicle(
        x500,
        Environment(),
        position_ned=(0, 0, -10),
        rotor_speeds=[x500.hover_speed_rad_s] * 4,
        battery=BatteryConfig(),
    )
    assert veh.battery.soc == 1.0
    hold_altitude(veh, 120.0)
    amps_early = veh.battery.current_a
    assert 14.0 < amps_early < 18.0
    assert veh.battery.voltage_v < veh.battery.open_circuit_voltage_v - 0.25  # sag at hover
    t = 120.0 + hold_altitude(veh, 3600.0, until=lambda v: v.battery.empty)
    assert veh.battery.empty
    assert t / 60 == pytest.approx(X500_HOVER_ENDURANCE_MIN, rel=0.10)
    assert veh.battery.consumed_mah == pytest.approx(5000.0)


# ---- the battery in the vehicle ----
def test_sag_lowers_the_thrust_available(x500):
    def full_thrust(battery):
        veh = Vehicle(x500, position_ned=(0, 0, -100), rotor_speeds=[x500.hover_speed_rad_s] * 4, battery=battery)
        for _ in range(300):
            veh.step(0.001, [1.0] * 4)
        return veh.thrust_n()

    ideal = full_thrust(None)
    assert ideal == pytest.approx(x500.max_thrust_n, rel=1e-3)
    fresh = full_thrust(BatteryConfig())
    low = full_thrust(Battery(BatteryConfig(), soc=0.05))
    assert low < fresh < 0.97 * ideal
    assert low < 0.8 * ideal


def test_a_nearly_empty_battery_cannot_hold_hover(x500):
    veh = Vehicle(
        x500,
        position_ned=(0, 0, -10),
        rotor_speeds=[x500.hover_speed_rad_s] * 4,
        battery=Battery(BatteryConfig(), soc=0.002),
    )  # 10 mAh: about 2 s of hover
    hold_altitude(veh, 8.0)
    assert veh.battery.empty
    assert veh.thrust_n() < 1e-9 and max(veh.state.rotor_speeds) < 1e-6
    assert veh.contact.on_ground and veh.contact.crashed  # it fell 10 m


def test_motors_stopped_drain_only_the_avionics(x500):
    veh = Vehicle(x500, battery=BatteryConfig())
    for _ in range(100):
        veh.step(0.01, [math.nan] * 4)
    assert veh.battery.current_a == pytest.approx(0.5)
    assert veh.battery.consumed_mah == pytest.approx(0.5 * 0.99 / 3.6, rel=1e-6)  # 99 ticks after t = 0


def test_default_vehicle_has_an_ideal_supply(x500):
    veh = Vehicle(x500, position_ned=(0, 0, -100))
    assert veh.battery is None
    for _ in range(2000):
        veh.step(0.001, [0.5] * 4)
    for w in veh.state.rotor_speeds:
        assert w == pytest.approx(x500.speed_for_command(0.5), abs=1e-9)


def test_simulation_passes_the_battery_through(x500):
    sim = Simulation(x500, battery=BatteryConfig(capacity_mah=2200.0, cells=3))
    assert sim.vehicle.battery.config.cells == 3
    assert Simulation(x500).vehicle.battery is None

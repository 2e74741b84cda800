"""Ground contact: rest is exact, lift-off, touchdown, friction, crash detection."""

import math

import pytest

from sitl.environment import Environment
from sitl.vehicle import Vehicle
from sitl.wind import WindConfig

G = 9.80665


def test_resting_vehicle_stays_put_for_an_hour_even_in_wind(x500):
    env = Environment(wind=WindConfig(steady_ned_m_s=(5.0, 0.0, 0.0), turbulence="light"))
    v = Vehicle(x500, env, euler=(0.0, 0.0, 1.0), rotor_speeds=[x500.speed_min_rad_s] * 4)
    start = v.packed_state
    idle = [0.0] * 4  # armed, motors at idle
    for _ in range(3600 * 250):  # one hour of sim time at 250 Hz steps
        v.step(0.004, idle)
    s = v.packed_state
    assert v.state.t_us == 3_600_000_000
    assert s[:13] == start[:13]  # position, velocity, attitude and rates exactly unchanged
    assert v.state.on_ground and v.contact.touchdowns == 0


def test_level_accelerometer_at_rest_reads_minus_g(x500):
    v = Vehicle(x500, Environment())
    v.step(0.001, [math.nan] * 4)
    assert v.specific_force_frd() == (0.0, 0.0, -G)


def test_takes_off_when_thrust_exceeds_weight(x500):
    v = Vehicle(x500, Environment(), rotor_speeds=[x500.hover_speed_rad_s] * 4)
    for _ in range(500):
        v.step(0.001, [x500.hover_command - 0.01] * 4)  # just below hover: stays down
    assert v.state.position_ned[2] == 0.0 and v.state.on_ground
    for _ in range(1000):
        v.step(0.001, [x500.hover_command + 0.05] * 4)
    s = v.state
    assert not s.on_ground and s.position_ned[2] < -0.1 and s.velocity_ned[2] < 0


def drop(x500, height_m):
    v = Vehicle(x500, Environment(), position_ned=(0, 0, -height_m))
    lowest = -height_m
    for _ in range(3000):
        v.step(0.001, [math.nan] * 4)
        lowest = max(lowest, v.state.position_ned[2])
    return v, lowest


def test_touchdown_absorbs_vertical_speed_and_never_sinks(x500):
    v, lowest = drop(x500, 0.5)
    s = v.state
    assert lowest == 0.0  # never below the ground plane
    assert s.velocity_ned == (0.0, 0.0, 0.0) and s.on_ground
    c = v.contact
    assert c.touchdowns == 1 and not c.crashed
    assert c.last_impact_speed_m_s == pytest.approx(math.sqrt(2 * G * 0.5), rel=0.02)


def test_hard_impact_is_reported_as_crash(x500):
    v, _ = drop(x500, 5.0)
    assert v.contact.crashed and v.contact.last_impact_speed_m_s > 9


def test_friction_stops_a_sliding_vehicle(x500):
    env = Environment(ground_friction=0.5)
    v = Vehicle(x500, env, velocity_ned=(3.0, 0.0, 0.0))
    for _ in range(2000):
        v.step(0.001, [math.nan] * 4)
    s = v.state
    assert s.velocity_ned == (0.0, 0.0, 0.0)
    # Coulomb friction: stopping distance v^2 / (2 mu g), less the body drag's share
    assert 0.7 < s.position_ned[0] <= 3.0**2 / (2 * 0.5 * G) + 1e-3

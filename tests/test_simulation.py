"""The per-tick pipeline (vehicle + sensors) and the `sitl` command's physics parts."""

import math
import subprocess
import sys

import numpy as np
import pytest

from sitl import Airframe, Environment, Gust, SensorConfig, Simulation, WindConfig
from sitl.sensors import ImuReading
from sitl.simulation import ticks_per

G = 9.80665


def test_level_imu_at_rest_reads_minus_g_through_the_pipeline(x500):
    sim = Simulation(x500, Environment(), SensorConfig.noise_free())
    imu = [r for _ in range(100) for r in sim.step([math.nan] * 4) if isinstance(r, ImuReading)]
    assert len(imu) == 25  # 250 Hz on a 1 kHz loop, over 0.1 s
    assert all(r.accel_frd_m_s2 == (0.0, 0.0, -G) and r.gyro_frd_rad_s == (0.0, 0.0, 0.0) for r in imu)


def run(seed, x500):
    env = Environment(wind=WindConfig((3.0, 1.0, 0.0), "moderate", (Gust(0.2, 0.5, (2.0, 0.0, 0.0)),)))
    sim = Simulation(
        x500, env, SensorConfig(), seed=seed, position_ned=(0, 0, -30), rotor_speeds=[x500.hover_speed_rad_s] * 4
    )
    states, readings = [], []
    for k in range(2000):
        readings += sim.step([x500.hover_command + 0.02 * math.sin(k / 50)] * 4)
        states.append(sim.vehicle.packed_state)
    return np.array(states), [repr(r) for r in readings]


def test_same_seed_gives_identical_states_and_readings(x500):
    (s1, r1), (s2, r2) = run(3, x500), run(3, x500)
    assert np.array_equal(s1, s2) and r1 == r2 and len(r1) > 500
    s3, r3 = run(4, x500)
    assert r3 != r1


def test_rates_must_be_whole_numbers_of_physics_steps():
    assert ticks_per(250, 1000) == 4
    with pytest.raises(ValueError, match="300 Hz"):
        ticks_per(300, 1000)
    with pytest.raises(ValueError, match="physics_rate_hz"):
        Simulation(Airframe.load("x500"), physics_rate_hz=3000)


def sitl(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "sitl_cli.main", *args], capture_output=True, text=True, timeout=timeout
    )


def test_bench_physics_prints_steps_per_second():
    r = sitl("bench", "physics", "--seconds", "0.5")
    assert r.returncode == 0, r.stderr
    assert "steps/s" in r.stdout and "x real time" in r.stdout


def test_bad_airframe_is_a_clear_error_not_a_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[body]\nmass_kg = -2\n")
    r = sitl("run", "--airframe", str(bad), "--speed", "max")
    assert r.returncode == 2
    assert str(bad) in r.stderr and "Traceback" not in r.stderr


def test_bench_physics_steps_the_airframe_it_is_given(tmp_path):
    """`--airframe FILE`: a hexacopter file, six rotors stepped; a missing file is a clear error."""
    rotors = "".join(
        f"[[rotors]]\nposition_frd_m = [{0.25 * math.cos(math.radians(a)):.6f}, "
        f'{0.25 * math.sin(math.radians(a)):.6f}, 0.0]\nspin = "{s}"\n'
        for a, s in [(90, "cw"), (-90, "ccw"), (-30, "cw"), (150, "ccw"), (30, "ccw"), (-150, "cw")]
    )
    path = tmp_path / "hexa.toml"
    path.write_text(
        'name = "hexa"\n[body]\nmass_kg = 2.5\ninertia_kg_m2 = [0.03, 0.03, 0.055]\n[motors]\n'
        "thrust_coefficient_n_s2_rad2 = 8.54858e-6\nmoment_per_thrust_m = 0.016\nspeed_min_rad_s = 100.0\n"
        "speed_max_rad_s = 1000.0\ntime_constant_up_s = 0.0125\ntime_constant_down_s = 0.025\n" + rotors
    )
    r = sitl("bench", "physics", "--seconds", "0.2", "--airframe", str(path))
    assert r.returncode == 0, r.stderr
    assert f"{path} (6 rotors)" in r.stdout and "steps/s" in r.stdout
    bad = sitl("bench", "physics", "--seconds", "0.2", "--airframe", str(tmp_path / "none.toml"))
    assert bad.returncode == 2 and "no such airframe file" in bad.stderr

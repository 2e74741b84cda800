"""The sensors' fast paths (docs/speed.md §5) give exactly the values of the plain per-sample code."""

import dataclasses
import math

import numpy as np
import pytest

from sitl.geodesy import Home
from sitl.magnetic import MagneticField
from sitl.noise import BLOCK_SIZE, RunRandom
from sitl.readings import baro_reading, imu_reading, mag_reading
from sitl.rotation import euler_to_quat, ned_to_frd, quat_rotate_inverse
from sitl.sensor_errors import bias_and_white
from sitl.sensors import BaroReading, ImuReading, MagReading, SensorConfig, SensorSuite, Truth


def test_block_continues_the_stream():
    r = RunRandom(5).normal_stream("imu")
    ref = [r() for _ in range(3 * BLOCK_SIZE)]
    s = RunRandom(5).normal_stream("imu")
    got = [s() for _ in range(10)]
    got += s.block(BLOCK_SIZE).tolist()  # across the buffer's end
    got += s.take(7)
    got += s.block(5).tolist()  # inside a fresh block
    got += [s() for _ in range(3 * BLOCK_SIZE - len(got))]
    assert got == ref


@pytest.mark.parametrize("walk", [(1e-3, 2e-3), (0.0, 0.0)])  # zero walk: signed zeros kept too
def test_bias_and_white_is_the_per_sample_walk(walk):
    white = (0.5, 0.25, 0.125)
    ref_stream = RunRandom(9).normal_stream("mag")
    bias = [0.0, 0.0]
    expected = []
    for _ in range(50):  # the per-sample code: white draws, then the walk's, bias updated after use
        w = [s * ref_stream() for s in white]
        expected.append(repr(bias + w))
        bias = [b + k * ref_stream() for b, k in zip(bias, walk)]
    rows = bias_and_white(RunRandom(9).normal_stream("mag"), white, walk, block=7)  # several refills
    assert [repr(next(rows)) for _ in range(50)] == expected


def test_fast_constructors_build_the_records():
    a = imu_reading(4000, (1.0, 2.0, 3.0), None, 15.0)
    assert type(a) is ImuReading and a == ImuReading(4000, (1.0, 2.0, 3.0), None, 15.0)
    assert baro_reading(1, 2.0, 3.0, 4.0) == BaroReading(1, 2.0, 3.0, 4.0)
    assert mag_reading(1, (1e-6, 0.0, 2e-6)) == MagReading(1, (1e-6, 0.0, 2e-6))
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.t_us = 0  # type: ignore[misc]


def test_ned_to_frd_is_quat_rotate_inverse():
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = euler_to_quat(*(rng.uniform(-math.pi, math.pi, 3)))
        v = tuple(rng.normal(size=3))
        assert ned_to_frd(q, v) == quat_rotate_inverse(q, v)


def test_sample_state_gives_the_readings_of_sample():
    """Three suites of one seed on a tumbling, climbing truth: sample(Truth), sample_state(tuple)
    and sample_state(numpy array) give the same readings, bit for bit, all of Python floats."""
    suites = [SensorSuite(SensorConfig(), Home(), MagneticField(), RunRandom(4), 1000) for _ in range(3)]
    got: list[list[str]] = [[], [], []]
    for t in range(0, 3_000_000, 1000):
        s = t * 1e-6
        x = (s, -s, -5.0 - s, 1.0, -1.0, -1.0, *euler_to_quat(0.3 * s, -0.2 * s, 2.0 * s), 0.3, -0.2, 2.0)
        sf = (0.1 * s, 0.0, -9.8)
        truth = Truth(t, x[0:3], x[3:6], x[6:10], x[10:13], sf)  # type: ignore[arg-type]
        if t == 1_500_000:
            for suite in suites:
                suite.set_fault("gyro", "stuck")
        for i, suite in enumerate(suites):
            if t < suite.next_due_us:
                continue
            if i == 0:
                out = suite.sample(t, lambda truth=truth: truth)
            elif i == 1:
                out = suite.sample_state(t, x, lambda sf=sf: sf)
            else:  # rotor speeds follow the rigid state, as in dynamics.py's layout
                out = suite.sample_state(t, np.array([*x, 500.0, 500.0, 500.0, 500.0]), lambda sf=sf: np.array(sf))
            got[i] += [repr(r) for r in out]
    assert len(got[0]) > 1000 and "np.float64" not in "".join(got[2])
    assert got[1] == got[0] and got[2] == got[0]


class _Recorder:
    """A firmware that keeps every reading it is handed and flies a climb, then a descent."""

    def __init__(self, hover: float) -> None:
        self.hover, self.readings = hover, []

    def tick(self, t_us, readings, truth):
        self.readings += [repr(r) for r in readings]
        s = t_us * 1e-6
        return [self.hover * (1.2 if s < 0.8 else 0.5) + 0.01 * i for i in range(4)]


@pytest.mark.parametrize("imu_hz", [250.0, 1000.0])
def test_advance_hands_the_firmware_the_readings_of_tick_by_tick_steps(imu_hz):
    """Simulation.advance measures the IMU and updates the air inside its compiled stretches
    (flight_kernel.run): the firmware gets the same readings, bit for bit, and the vehicle flies
    the same, as stepped one tick at a time in Python, through faults, a touchdown and readings
    taken between the calls."""
    from sitl import Airframe, Environment, Gust, Simulation, WindConfig
    from sitl.sensors import ImuConfig

    af = Airframe.load("x500")
    env = Environment(wind=WindConfig((4.0, -1.0, 0.0), "moderate", (Gust(0.2, 0.4, (2.0, 0.0, 0.0)),)))
    runs = []
    for batched in (True, False):
        sim = Simulation(af, env, SensorConfig(imu=ImuConfig(rate_hz=imu_hz)), seed=5, position_ned=(0, 0, -1.0))
        fw = _Recorder(af.hover_command)
        sim.attach(fw)
        states = []
        for k in range(700):  # 2.8 s in 4 ms calls
            if k in (100, 150, 200):
                sim.sensors.set_fault("imu" if k < 200 else "accel", "stuck" if k == 100 else None)
            if k == 180:
                sim.sensors.set_fault("gyro", "off")
            if k == 300:  # a reading taken outside the simulation's own loop
                fw.readings += [repr(r) for r in sim.sensors.sample(sim.t_us, sim.truth)]
            if batched:
                sim.advance(0.004)
            else:
                for _ in range(4):
                    sim.step()
            states.append((sim.vehicle.packed_state, sim.vehicle.wind_ned_m_s, sim.vehicle.contact))
        runs.append((fw.readings, states))
    assert runs[0][1][-1][2].touchdowns >= 1  # it came back down
    assert len(runs[0][0]) > 500 and runs[0] == runs[1]


def test_the_configuration_api_imports_no_compiler():
    """`from sitl import Airframe, SensorConfig, WindConfig` and the sensor and wind modules stay
    light (docs/speed.md §1): the compiled stretch's array layouts are plain constants, and numba is
    imported only with the vehicle or the first wind sample."""
    import subprocess
    import sys

    code = "import sys, sitl, sitl.sensors, sitl.wind, sitl.stretch_layout; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"

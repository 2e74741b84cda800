"""The compiled rigid body, motors and ground fly the same numbers as the same code uncompiled
(SITL_JIT=0), and the same seed flies the same flight bit for bit (docs/speed.md §2, §3)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl import jit, physics_kernel
from sitl.airframe import Airframe
from sitl.environment import Environment
from sitl.sensors import SensorConfig
from sitl.simulation import Simulation
from sitl.vehicle import Vehicle
from sitl.wind import Gust, WindConfig

ROOT = Path(__file__).resolve().parent.parent


def fly() -> list[list[float]]:
    """1.6 s of an x500 in wind, turbulence and a gust: at rest on the ground, a climb on changing
    commands, a drop back to a touchdown, sensors on; the packed state every 20 ms."""
    env = Environment(wind=WindConfig((4.0, -2.0, 0.0), "moderate", (Gust(0.3, 0.5, (3.0, 0.0, 0.0)),)))
    af = Airframe.load("x500")
    sim = Simulation(af, env, SensorConfig(), seed=7, euler=(0.0, 0.0, 0.6))
    h, trace = af.hover_command, []
    for k in range(80):
        if k < 5:
            u = [math.nan] * 4  # resting, motors stopped
        elif k < 35:
            u = [min(1.0, h * 1.2 + 0.02 * math.sin(k + i)) for i in range(4)]
        else:
            u = [h * 0.3] * 4
        sim.step(u)  # one tick with its sensor samples, then the quiet ticks in batches
        sim.commands = u
        sim.advance(0.019)
        trace.append(
            [*sim.vehicle.packed_state, *sim.vehicle.specific_force_frd(), float(sim.vehicle.contact.touchdowns)]
        )
    return trace


def test_compiled_and_uncompiled_fly_the_same_and_a_seed_repeats_bit_for_bit() -> None:
    if not jit.ENABLED:
        pytest.skip("this process runs uncompiled (SITL_JIT=0)")
    assert hasattr(physics_kernel.advance, "signatures")  # a numba dispatcher: compiled
    compiled = np.array(fly())
    assert np.array_equal(compiled, np.array(fly()))  # same seed, same flight, bit for bit
    assert compiled[-1, -1] >= 1 and compiled[:, 2].min() < -0.5  # it climbed and came back down
    code = f"import json, runpy; print(json.dumps(runpy.run_path({str(Path(__file__))!r})['fly']()))"
    env = {**os.environ, "SITL_JIT": "0"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    uncompiled = np.array(json.loads(out.stdout))
    assert uncompiled.shape == compiled.shape
    assert np.abs(uncompiled - compiled).max() <= 1e-9


def test_a_resting_vehicle_skips_its_steps_and_flies_on_as_if_it_had_taken_them() -> None:
    """The idle fast path (physics_kernel.advance's S_FIXED) is exact: resting in turbulence, then
    a take-off, bit for bit as a vehicle made to take every step."""
    af = Airframe.load("x500")
    env = Environment(wind=WindConfig((2.0, 1.0, 0.0), "light"))
    fast, full = (Vehicle(af, env, euler=(0.0, 0.0, 0.4), seed=3) for _ in range(2))
    skipped = 0
    for k in range(400):
        u = [math.nan] * 4 if k < 300 else [af.hover_command * 1.3] * 4
        skipped += fast._st[physics_kernel.S_FIXED] != 0.0
        full._st[physics_kernel.S_FIXED] = 0.0  # no fast path: every step computed
        fast.step(0.001, u)
        full.step(0.001, u)
        assert fast.packed_state == full.packed_state and fast.specific_force_frd() == full.specific_force_frd()
    assert skipped > 200  # it rested on the fast path (one step in ten computed: the wind changes)
    assert fast.packed_state[2] < -0.01  # and took off

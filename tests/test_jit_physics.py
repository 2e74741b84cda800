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

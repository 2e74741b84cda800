"""The built-in autopilot's compiled steps (docs/speed.md §4) fly the same bits as the same
code uncompiled (SITL_JIT=0): one short flight per process, every motor command compared."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# takeoff, a leg north with a yaw and an attitude-setpoint stretch, on noisy sensors and the EKF:
# the position, attitude and rate controllers, the allocator, the thrust curve and the estimator's
# IMU step all run, compiled or not
FLIGHT = """
import json, sys
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.autopilot.types import AttitudeSetpoint, TrajectorySetpoint
from sitl import jit
from sitl_runtime.builtin import build_flight
from sitl_runtime.options import RunOptions

sim, ap = build_flight(RunOptions(seed=3), battery=None)
commands = []
tick = ap.tick
def logged(t_us, readings, truth=None):
    out = tick(t_us, readings, truth)
    commands.append([None if c != c else c for c in out])  # NaN: a stopped motor
    return out
ap.tick = logged
sim.attach(ap, 250)  # again, with the logging tick
sim.advance(1.0)
assert ap.arm().ok and ap.takeoff().ok
sim.advance(2.0)
ap.offboard_setpoint(TrajectorySetpoint(position_ned=(3.0, 0.0, -6.0), yaw_rad=0.5))
assert ap.set_mode(Mode.OFFBOARD).ok
sim.advance(0.8)
ap.offboard_setpoint(AttitudeSetpoint((0.999, 0.0, 0.04, 0.0), 0.55, 0.1))
sim.advance(0.3)
print(json.dumps({"jit": jit.ENABLED, "commands": commands, "position": list(ap.est.position_ned)}))
"""


def _fly(jit: bool) -> dict:
    env = {**os.environ, "SITL_JIT": "1" if jit else "0"}
    done = subprocess.run(
        [sys.executable, "-c", FLIGHT], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240, check=True
    )
    result: dict = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["jit"] is jit
    return result


def test_compiled_and_uncompiled_autopilot_fly_the_same_commands():
    compiled, plain = _fly(True), _fly(False)
    assert len(compiled["commands"]) == len(plain["commands"]) > 1000
    assert compiled["position"][2] < -1.0  # it flew
    pairs = [(a, b) for ca, cb in zip(compiled["commands"], plain["commands"], strict=True) for a, b in zip(ca, cb)]
    assert all((a is None) == (b is None) for a, b in pairs)
    worst = max(abs(a - b) for a, b in pairs if a is not None)
    assert worst <= 1e-9
    assert compiled["commands"] == plain["commands"]  # in fact to the bit: the same IEEE operations in order

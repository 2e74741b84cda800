"""Airframes written inline for the bridge and export tests: a hexacopter X at the x500's scale
(until a hexa preset exists) whose rotors are listed in an order of our own, not ArduCopter's.

Rotor i of HEXA_X sits at HEXA_BEARINGS_DEG[i] from the nose (right positive), 0.25 m out,
spinning HEXA_SPINS[i]: clockwise from the front right, alternating CCW / CW.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sitl import Airframe

HEXA_BEARINGS_DEG = (30, 90, 150, -150, -90, -30)
HEXA_SPINS = ("ccw", "cw", "ccw", "cw", "ccw", "cw")
ARM_M = 0.25
# ArduCopter's hexa X (AP_MotorsMatrix.cpp): motor k at (bearing, spin) -> our rotor:
#   1 (90, CW) -> 2, 2 (-90, CCW) -> 5, 3 (-30, CW) -> 6, 4 (150, CCW) -> 3, 5 (30, CCW) -> 1, 6 (-150, CW) -> 4
HEXA_ARDUPILOT_MAP = (1, 4, 5, 2, 0, 3)  # 0-based: ArduPilot's motor k + 1 drives our rotor MAP[k]


def hexa_x_toml(name: str = "hexa_test", extra: str = "") -> str:
    rotors = "".join(
        f"\n[[rotors]]\nposition_frd_m = [{ARM_M * math.cos(math.radians(b)):.6f}, "
        f"{ARM_M * math.sin(math.radians(b)):.6f}, 0.0]\nspin = \"{s}\"\n"
        for b, s in zip(HEXA_BEARINGS_DEG, HEXA_SPINS))
    return f'''name = "{name}"
description = "test hexacopter X, x500 motors on 0.25 m arms"

[body]
mass_kg = 2.8
inertia_kg_m2 = [0.035, 0.035, 0.060]
drag_linear_n_s_m = [0.10, 0.10, 0.20]

[motors]
thrust_coefficient_n_s2_rad2 = 8.54858e-6
moment_per_thrust_m = 0.016
speed_min_rad_s = 150.0
speed_max_rad_s = 1000.0
time_constant_up_s = 0.0125
time_constant_down_s = 0.025

[battery]
capacity_mah = 6000.0
cells = 6
{extra}{rotors}'''


def write_hexa_x(folder: Path, name: str = "hexa_test", extra: str = "") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(hexa_x_toml(name, extra))
    Airframe.load(path)  # valid, or the test is wrong
    return path


def _hexa_flies() -> bool:
    """Whether sitl's physics steps a 6-rotor vehicle (n-rotor dynamics arrive on the physics branch)."""
    from sitl import Environment, Vehicle
    try:
        v = Vehicle(Airframe.from_toml(hexa_x_toml()), Environment())
        v.step(0.001, [0.5] * 6)
    except (ValueError, IndexError, TypeError):
        return False
    return True


HEXA_FLIES = _hexa_flies()
needs_hexa_physics = pytest.mark.skipif(not HEXA_FLIES, reason="sitl's physics does not step 6 rotors yet")

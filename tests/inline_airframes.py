"""Hexacopters X written inline for the tests, at the x500's scale (the x500's motors and
propellers, six of them 0.25 m from the centre), so a test's vehicle does not change with a preset.

- `hexa_x_toml` / `write_hexa_x`: rotors listed in an order of our own, not ArduCopter's (the
  bridges must match them by bearing and spin): rotor i sits at HEXA_BEARINGS_DEG[i] from the
  nose (right positive), spinning HEXA_SPINS[i]: clockwise from the front right, alternating.
- `hexa_airframe` / `write_hexa`: rotors in PX4's hexa X motor order (airframe 6001: 1 right CW,
  2 left CCW, 3 front-left CW, 4 rear-right CCW, 5 front-right CCW, 6 rear-left CW), 2.5 kg with
  a 6000 mAh 4S pack, and CA_FAILURE_MODE 1 so the allocator removes a motor the failure
  detector reports, as the hex_x preset does.
"""

from __future__ import annotations

import math
from pathlib import Path

from sitl import Airframe

HEXA_BEARINGS_DEG = (30, 90, 150, -150, -90, -30)
HEXA_SPINS = ("ccw", "cw", "ccw", "cw", "ccw", "cw")
ARM_M = 0.25
# ArduCopter's hexa X (AP_MotorsMatrix.cpp): motor k at (bearing, spin) -> our rotor:
#   1 (90, CW) -> 2, 2 (-90, CCW) -> 5, 3 (-30, CW) -> 6, 4 (150, CCW) -> 3, 5 (30, CCW) -> 1, 6 (-150, CW) -> 4
HEXA_ARDUPILOT_MAP = (1, 4, 5, 2, 0, 3)  # 0-based: ArduPilot's motor k + 1 drives our rotor MAP[k]
# The x500's motors and propellers (sitl/airframes/x500.toml), for every test vehicle here
X500_MOTORS = """[motors]
thrust_coefficient_n_s2_rad2 = 8.54858e-6
moment_per_thrust_m = 0.016
speed_min_rad_s = 150.0
speed_max_rad_s = 1000.0
time_constant_up_s = 0.0125
time_constant_down_s = 0.025
"""


def hexa_x_toml(name: str = "hexa_test", extra: str = "") -> str:
    rotors = "".join(
        f"\n[[rotors]]\nposition_frd_m = [{ARM_M * math.cos(math.radians(b)):.6f}, "
        f'{ARM_M * math.sin(math.radians(b)):.6f}, 0.0]\nspin = "{s}"\n'
        for b, s in zip(HEXA_BEARINGS_DEG, HEXA_SPINS)
    )
    return f'''name = "{name}"
description = "test hexacopter X, x500 motors on 0.25 m arms"

[body]
mass_kg = 2.8
inertia_kg_m2 = [0.035, 0.035, 0.060]
drag_linear_n_s_m = [0.10, 0.10, 0.20]

{X500_MOTORS}
[battery]
capacity_mah = 6000.0
cells = 6
{extra}{rotors}'''


def write_hexa_x(folder: Path, name: str = "hexa_test", extra: str = "") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(hexa_x_toml(name, extra))
    Airframe.load(path)  # valid, or the test is wrong
    return path


def hexa_airframe() -> Airframe:
    """The PX4-order test hexa (module docstring)."""
    return Airframe.from_toml(hexa_px4_toml(), source="hexa_test.toml")


def write_hexa(folder: Path) -> Path:
    """The PX4-order test hexa as a file (for `sitl run --airframe FILE` and scenarios)."""
    path = Path(folder) / "hexa_test.toml"
    path.write_text(hexa_px4_toml())
    return path


def hexa_px4_toml() -> str:
    bearings_spins = ((90, "cw"), (-90, "ccw"), (-30, "cw"), (150, "ccw"), (30, "ccw"), (-150, "cw"))
    rotors = "".join(
        f"\n[[rotors]]\nposition_frd_m = [{ARM_M * math.cos(math.radians(b)):.6f}, "
        f'{ARM_M * math.sin(math.radians(b)):.6f}, 0.0]\nspin = "{sp}"\n'
        for b, sp in bearings_spins
    )
    return f"""name = "hexa_test"
description = "x500-scale hexacopter X in PX4's motor order (tests)"

[body]
mass_kg = 2.5
inertia_kg_m2 = [[0.033, 0.0, 0.0], [0.0, 0.033, 0.0], [0.0, 0.0, 0.060]]
drag_linear_n_s_m = [0.10, 0.10, 0.20]
drag_quadratic_n_s2_m2 = [0.02, 0.02, 0.05]

{X500_MOTORS}rotor_drag_n_s_m_rad = 8.06428e-5

[battery]
capacity_mah = 6000.0
cells = 4

[px4]
CA_FAILURE_MODE = 1
{rotors}"""

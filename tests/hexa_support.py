"""A hexacopter X airframe written inline, for the tests that fly or configure n = 6.

x500 scale: the x500's motors and propellers (x500.toml), six of them at 0.25 m from the centre
in PX4's hexa X motor order (airframe 6001: 1 right CW, 2 left CCW, 3 front-left CW,
4 rear-right CCW, 5 front-right CCW, 6 rear-left CW), 2.5 kg with a 6000 mAh 4S pack; inertia
scaled from the x500 by mass and arm. CA_FAILURE_MODE 1 so the allocator removes a motor the
failure detector reports, as the hexacopter preset does.
"""

from __future__ import annotations

from pathlib import Path

from sitl import Airframe

HEXA_X_TOML = """
name = "hexa_test"
description = "x500-scale hexacopter X (tests)"

[body]
mass_kg = 2.5
inertia_kg_m2 = [[0.033, 0.0, 0.0], [0.0, 0.033, 0.0], [0.0, 0.0, 0.060]]
drag_linear_n_s_m = [0.10, 0.10, 0.20]
drag_quadratic_n_s2_m2 = [0.02, 0.02, 0.05]

[motors]
thrust_coefficient_n_s2_rad2 = 8.54858e-6
moment_per_thrust_m = 0.016
speed_min_rad_s = 150.0
speed_max_rad_s = 1000.0
time_constant_up_s = 0.0125
time_constant_down_s = 0.025
rotor_drag_n_s_m_rad = 8.06428e-5

[battery]
capacity_mah = 6000.0
cells = 4

[[rotors]]   # 1 right
position_frd_m = [0.0, 0.25, 0.0]
spin = "cw"

[[rotors]]   # 2 left
position_frd_m = [0.0, -0.25, 0.0]
spin = "ccw"

[[rotors]]   # 3 front left
position_frd_m = [0.216506, -0.125, 0.0]
spin = "cw"

[[rotors]]   # 4 rear right
position_frd_m = [-0.216506, 0.125, 0.0]
spin = "ccw"

[[rotors]]   # 5 front right
position_frd_m = [0.216506, 0.125, 0.0]
spin = "ccw"

[[rotors]]   # 6 rear left
position_frd_m = [-0.216506, -0.125, 0.0]
spin = "cw"

[px4]
CA_FAILURE_MODE = 1
"""


def hexa_airframe() -> Airframe:
    return Airframe.from_toml(HEXA_X_TOML, source="hexa_test.toml")


def write_hexa(folder: Path) -> Path:
    """The airframe as a file (for `sitl run --airframe FILE` and scenarios)."""
    path = Path(folder) / "hexa_test.toml"
    path.write_text(HEXA_X_TOML)
    return path

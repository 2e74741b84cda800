"""Airframe files: presets load, derived values, and each kind of bad file is refused clearly."""

import math

import pytest

from sitl.airframe import Airframe, AirframeError, presets

GOOD = """
name = "t"
[body]
mass_kg = 1.0
inertia_kg_m2 = [0.01, 0.01, 0.02]
[motors]
thrust_coefficient_n_s2_rad2 = 8.5e-6
moment_per_thrust_m = 0.016
speed_min_rad_s = 100.0
speed_max_rad_s = 1000.0
time_constant_up_s = 0.01
time_constant_down_s = 0.02
""" + "".join(f"""
[[rotors]]
position_frd_m = [{x}, {y}, 0.0]
spin = "{s}"
""" for x, y, s in [(0.2, 0.2, "ccw"), (-0.2, -0.2, "ccw"), (0.2, -0.2, "cw"), (-0.2, 0.2, "cw")])


def test_presets_load():
    assert {"x500", "seed_plus"} <= set(presets())
    af = Airframe.load("x500")
    assert af.mass_kg == 2.064 and af.speed_max_rad_s == 1000.0
    assert af.hover_thrust_fraction == pytest.approx(0.592, abs=0.005)  # 'hover near 0.6 of full thrust'
    assert af.speed_for_command(af.hover_command) == pytest.approx(af.hover_speed_rad_s)
    assert af.speed_for_command(math.nan) == 0.0


def test_load_from_path(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(GOOD)
    assert Airframe.load(p).name == "t"
    assert Airframe.load(str(p)).source == str(p)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("mass_kg = 1.0", "mass_kg = 1.0\ncolour = 'red'"), "unknown key 'body.colour'"),
    (lambda t: t.replace("mass_kg = 1.0", "mass_kg = -1.0"), "body.mass_kg must be positive"),
    (lambda t: t.replace("mass_kg = 1.0", "mass_kg = 'heavy'"), "body.mass_kg: expected a finite number"),
    (lambda t: t.replace("[0.01, 0.01, 0.02]", "[[0.01, 0.02, 0], [0.02, 0.01, 0], [0, 0, 0.02]]"),
     "not positive definite"),
    (lambda t: t.replace("[0.01, 0.01, 0.02]", "[[0.01, 0.001, 0], [0.0, 0.01, 0], [0, 0, 0.02]]"), "symmetric"),
    (lambda t: t.replace("speed_max_rad_s = 1000.0", "speed_max_rad_s = 300.0"), "cannot hover"),
    (lambda t: t.replace('spin = "cw"', 'spin = "left"', 1), "rotors[2].spin: expected 'ccw' or 'cw'"),
    (lambda t: t[: t.rindex("[[rotors]]")], "no yaw authority"),  # three upright rotors
    (lambda t: t.replace("moment_per_thrust_m = 0.016\n", ""), "missing key 'motors.moment_per_thrust_m'"),
    (lambda t: t.replace('name = "t"', 'name = "t"\n[extra]\na = 1'), "unknown key 'extra'"),
    (lambda t: t + "\nthis is not toml", "not valid TOML"),
])
def test_bad_files_give_clear_errors(tmp_path, edit, message):
    p = tmp_path / "bad.toml"
    p.write_text(edit(GOOD))
    with pytest.raises(AirframeError) as e:
        Airframe.load(p)
    assert message in str(e.value) and str(p) in str(e.value)


def test_unknown_preset_lists_the_presets():
    with pytest.raises(AirframeError, match="presets are .*x500"):
        Airframe.load("x9000")

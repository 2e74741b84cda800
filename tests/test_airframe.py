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
""" + "".join(
    f"""
[[rotors]]
position_frd_m = [{x}, {y}, 0.0]
spin = "{s}"
"""
    for x, y, s in [(0.2, 0.2, "ccw"), (-0.2, -0.2, "ccw"), (0.2, -0.2, "cw"), (-0.2, 0.2, "cw")]
)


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


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("mass_kg = 1.0", "mass_kg = 1.0\ncolour = 'red'"), "unknown key 'body.colour'"),
        (lambda t: t.replace("mass_kg = 1.0", "mass_kg = -1.0"), "body.mass_kg must be positive"),
        (lambda t: t.replace("mass_kg = 1.0", "mass_kg = 'heavy'"), "body.mass_kg: expected a finite number"),
        (
            lambda t: t.replace("[0.01, 0.01, 0.02]", "[[0.01, 0.02, 0], [0.02, 0.01, 0], [0, 0, 0.02]]"),
            "not positive definite",
        ),
        (lambda t: t.replace("[0.01, 0.01, 0.02]", "[[0.01, 0.001, 0], [0.0, 0.01, 0], [0, 0, 0.02]]"), "symmetric"),
        (lambda t: t.replace("speed_max_rad_s = 1000.0", "speed_max_rad_s = 300.0"), "cannot hover"),
        (lambda t: t.replace('spin = "cw"', 'spin = "left"', 1), "rotors[2].spin: expected 'ccw' or 'cw'"),
        (lambda t: t[: t.rindex("[[rotors]]")], "no yaw authority"),  # three upright rotors
        (lambda t: t.replace("moment_per_thrust_m = 0.016\n", ""), "missing key 'motors.moment_per_thrust_m'"),
        (lambda t: t.replace('name = "t"', 'name = "t"\n[extra]\na = 1'), "unknown key 'extra'"),
        (lambda t: t + "\nthis is not toml", "not valid TOML"),
    ],
)
def test_bad_files_give_clear_errors(tmp_path, edit, message):
    p = tmp_path / "bad.toml"
    p.write_text(edit(GOOD))
    with pytest.raises(AirframeError) as e:
        Airframe.load(p)
    assert message in str(e.value) and str(p) in str(e.value)


def test_unknown_preset_lists_the_presets():
    with pytest.raises(AirframeError, match="presets are .*x500"):
        Airframe.load("x9000")


# ---- one refusal per bad-airframe case, each naming the file and the key ----


def frame(rotors, motors: dict | None = None, extra: str = "") -> str:
    """An airframe file: rotors are (x, y, spin) or (x, y, spin, axis); motors override GOOD's."""
    m = {
        "thrust_coefficient_n_s2_rad2": 8.5e-6,
        "moment_per_thrust_m": 0.016,
        "speed_min_rad_s": 100.0,
        "speed_max_rad_s": 1000.0,
        "time_constant_up_s": 0.01,
        "time_constant_down_s": 0.02,
        **(motors or {}),
    }
    text = 'name = "t"\n[body]\nmass_kg = 1.0\ninertia_kg_m2 = [0.01, 0.01, 0.02]\n[motors]\n'
    text += "".join(f"{k} = {v!r}\n" for k, v in m.items())
    for x, y, spin, *axis in rotors:
        text += f'[[rotors]]\nposition_frd_m = [{x!r}, {y!r}, 0.0]\nspin = "{spin}"\n'
        if axis:
            text += f"axis_frd = {list(axis[0])!r}\n"
    return text + extra


QUAD_X = [(0.2, 0.2, "ccw"), (-0.2, -0.2, "ccw"), (0.2, -0.2, "cw"), (-0.2, 0.2, "cw")]


def ring(n: int, arm_m: float = 0.25, spins=None):
    """n rotors evenly round a circle, alternating spins unless given."""
    return [
        (
            arm_m * math.cos(2 * math.pi * i / n + 0.3),
            arm_m * math.sin(2 * math.pi * i / n + 0.3),
            spins[i] if spins else ("ccw" if i % 2 else "cw"),
        )
        for i in range(n)
    ]


@pytest.mark.parametrize(
    "text, key, what",
    [
        pytest.param(frame(QUAD_X[:2]), "rotors", "3 to 8 [[rotors]], got 2", id="fewer-than-3"),
        pytest.param(frame(ring(9)), "rotors", "3 to 8 [[rotors]], got 9", id="more-than-8"),
        pytest.param(
            frame(QUAD_X + [(0.2, 0.2005, "cw")]),
            "rotors[4].position_frd_m",
            "rotors 1 and 5 coincide",
            id="coincident",
        ),
        pytest.param(
            frame([(0.3, 0.0, "ccw"), (0.1, 0.0, "cw"), (-0.1, 0.0, "ccw"), (-0.3, 0.0, "cw")]),
            "rotors.position_frd_m",
            "cannot make roll and pitch torque",
            id="all-in-a-line",
        ),
        pytest.param(frame([(x, y, "ccw") for x, y, _ in QUAD_X]), "rotors.spin", "no yaw authority", id="all-ccw"),
        # rank 4 but unbalanced: three CCW rotors near the middle and one CW far out at the rear
        # right. Yaw balance needs T4 = T1 + T2 + T3 = W/2, and its roll and pitch moment can only be
        # cancelled with a negative thrust on rotor 1 (T1 = -W/2 by hand).
        pytest.param(
            frame([(0.2, 0.2, "ccw"), (-0.2, -0.2, "ccw"), (0.2, -0.2, "ccw"), (-0.6, 0.6, "cw")]),
            "rotors[0].spin",
            "spin directions do not balance",
            id="unbalanced-quad",
        ),
        pytest.param(
            frame(ring(6, spins=["ccw"] * 5 + ["cw"])),
            "rotors[0].spin",
            "spin directions do not balance",
            id="unbalanced-hexa-5-ccw",
        ),
        # hover at 537 rad/s (sqrt(m g / (4 k_f))): below a 700 rad/s idle
        pytest.param(
            frame(QUAD_X, {"speed_min_rad_s": 700.0}),
            "motors.speed_min_rad_s",
            "hover throttle outside the motor range",
            id="hover-below-speed-min",
        ),
        pytest.param(
            frame(QUAD_X, {"speed_max_rad_s": 500.0}),
            "motors.speed_max_rad_s",
            "cannot hover",
            id="hover-above-speed-max",
        ),
        # front rotors 0.3 m ahead of the centre of mass, rear ones 0.1 m behind: the rear pair
        # carries 3/8 of the weight each, sqrt(3 m g / (8 k_f)) = 657.8 rad/s, above a 650 rad/s top
        # speed, though all four at full speed lift 14.4 N > 9.8 N
        pytest.param(
            frame(
                [(0.3, 0.2, "ccw"), (-0.1, -0.2, "ccw"), (0.3, -0.2, "cw"), (-0.1, 0.2, "cw")],
                {"speed_max_rad_s": 650.0},
            ),
            "motors.speed_max_rad_s",
            "rotor 2 hovers at 657.8 rad/s",
            id="one-rotor-hovers-above-speed-max",
        ),
        pytest.param(
            frame(QUAD_X[:3] + [(-0.2, 0.2, "cw", (0.0, 0.0, 1.0))]),
            "rotors[3].axis_frd",
            "upward (-Z) part",
            id="thrust-axis-down",
        ),
        pytest.param(
            frame(QUAD_X, extra="[battery]\ncolour = 1\n"), "battery.colour", "unknown key", id="battery-unknown-key"
        ),
        pytest.param(
            frame(QUAD_X, extra="[battery]\ncapacity_mah = -5.0\n"),
            "battery.capacity_mah",
            "must be a positive number",
            id="battery-bad-value",
        ),
        pytest.param(
            frame(QUAD_X, extra="[battery]\ncells = 4.5\n"),
            "battery.cells",
            "expected an integer",
            id="battery-cells-not-integer",
        ),
        pytest.param(
            frame(QUAD_X, extra="[px4]\nmc_rollrate_p = 0.1\n"),
            "px4.mc_rollrate_p",
            "expected a parameter name",
            id="px4-bad-name",
        ),
        pytest.param(
            frame(QUAD_X, extra="[px4]\nMC_ROLLRATE_P = 'high'\n"),
            "px4.MC_ROLLRATE_P",
            "expected a finite number",
            id="px4-value-not-a-number",
        ),
        pytest.param(
            frame(QUAD_X, extra="[px4]\nMC_ROLLRATE_P = true\n"),
            "px4.MC_ROLLRATE_P",
            "expected a finite number",
            id="px4-value-boolean",
        ),
    ],
)
def test_bad_airframe_is_refused_naming_file_and_key(tmp_path, text, key, what):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(AirframeError) as e:
        Airframe.load(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: ") and key in msg and what in msg, msg


def test_the_good_frames_behind_the_refusals_load():
    """Each refusal above is of its one defect: the frames it starts from are accepted."""
    for rotors in (QUAD_X, ring(6), ring(8)):
        af = Airframe.from_toml(frame(rotors))
        assert af.num_rotors == len(rotors) and len(af.hover_speeds_rad_s) == len(rotors)


@pytest.mark.parametrize("name", presets())
def test_every_preset_loads_and_hovers_in_range(name):
    af = Airframe.load(name)
    assert 3 <= af.num_rotors <= 8 and len(af.hover_speeds_rad_s) == af.num_rotors
    assert all(af.speed_min_rad_s < w < af.speed_max_rad_s for w in af.hover_speeds_rad_s)
    assert 0.0 < af.hover_command < 1.0 and 0.0 < af.hover_thrust_fraction < 1.0

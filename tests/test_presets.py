"""The shipped airframe presets: each loads, is what its comments say, and flies.

The seeds' '+' quad and the x500 must hover within 0.1 m RMS in still air (issue 11), flown
in-process in lockstep by the built-in autopilot on the real physics and sensors. The other
presets are checked for what their files claim (rotor count, PX4 motor order, derived PX4
parameters); they fly the scenario library (`sitl scenario run scenarios/ --airframe NAME`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from firmware_bridge.airframe_params import px4_defaults
from firmware_bridge.autopilot.autopilot import Autopilot
from sitl import Airframe, Environment, SensorConfig, Simulation
from sitl.airframe import AirframeError, presets

HOVER_ALT_M = 5.0


def test_every_preset_loads_and_its_px4_parameters_are_valid():
    assert {"x500", "seed_plus", "hex_x", "cf2"} <= set(presets())
    for name in presets():
        af = Airframe.load(name)
        values = px4_defaults(af)  # raises for an override PX4 does not know or out of range
        assert values["CA_ROTOR_COUNT"] == af.num_rotors
        assert af.name == name


def _angles_deg(af: Airframe) -> list[float]:
    return [math.degrees(math.atan2(r.position_frd_m[1], r.position_frd_m[0])) % 360 for r in af.rotors]


def test_hex_x_is_px4s_hexa_x_in_px4s_motor_order():
    af = Airframe.load("hex_x")
    # PX4 6001 / CA geometry 'Hexa X': right CW, left CCW, front-left CW, rear-right CCW,
    # front-right CCW, rear-left CW (bearing from the nose, clockwise seen from above)
    expected = [(90, -1), (270, 1), (330, -1), (150, 1), (30, 1), (210, -1)]
    for (bearing, spin), got, r in zip(expected, _angles_deg(af), af.rotors):
        assert abs((got - bearing + 180) % 360 - 180) < 2.0, (bearing, got)
        assert r.spin == spin
    d = px4_defaults(af)
    assert d["MAV_TYPE"] == 13 and d["CA_FAILURE_MODE"] == 1
    assert [d[f"CA_ROTOR{i}_KM"] > 0 for i in range(6)] == [False, True, False, True, True, False]
    # the hover thrust lies inside the motor range with room to spare on five motors
    assert af.hover_thrust_fraction * 6 / 5 < 0.5


def test_cf2_is_a_crazyflie_with_its_own_gains_and_pack():
    af = Airframe.load("cf2")
    assert af.num_rotors == 4 and af.mass_kg == pytest.approx(0.027)
    assert _angles_deg(af) == pytest.approx([45, 225, 315, 135])  # PX4 quad X order
    assert [r.spin for r in af.rotors] == [1, 1, -1, -1]
    assert af.battery.cells == 1 and af.battery.capacity_mah == 250
    d = px4_defaults(af)
    assert d["BAT1_N_CELLS"] == 1 and d["BAT1_CAPACITY"] == 250
    assert d["MC_YAWRATE_P"] < 0.05  # PX4's 0.2 makes its yaw loop unstable
    # thrust to weight of about 2.2 (14.5 g per rotor at 2500 rad/s for 27 g)
    assert af.max_thrust_n / (af.mass_kg * 9.80665) == pytest.approx(2.17, abs=0.05)


def _hover_rms_m(name: str, seed: int = 3) -> tuple[float, float]:
    """Take off to 5 m, settle 10 s, then the RMS of the 3-D position error over 20 s of
    hover (against the autopilot's held position setpoint), and the peak tilt (deg)."""
    af, env = Airframe.load(name), Environment()
    sim = Simulation(af, env, SensorConfig(), seed=seed)
    ap = Autopilot(af, env.home)
    sim.attach(ap)
    sim.advance(2.0)
    assert ap.arm().ok
    assert ap.takeoff(env.home.alt_m + HOVER_ALT_M).ok
    sim.advance(25.0)  # climb (about 5 s) and 10 s or more of settling
    assert ap.mode.name == "AUTO_LOITER" and not sim.vehicle.contact.crashed
    errors, tilt = [], 0.0
    for _ in range(200):
        sim.advance(0.1)
        s = sim.vehicle.state
        sp = np.array(ap.setpoint.position_ned)
        errors.append(float(np.sum((np.array(s.position_ned) - sp) ** 2)))
        roll, pitch, _ = s.euler
        tilt = max(tilt, math.degrees(math.acos(math.cos(roll) * math.cos(pitch))))
    assert -sim.vehicle.state.position_ned[2] == pytest.approx(HOVER_ALT_M, abs=0.5)
    return math.sqrt(sum(errors) / len(errors)), tilt


@pytest.mark.parametrize("name", ["x500", "seed_plus"])
def test_hovers_within_a_decimetre_rms_in_still_air(name):
    rms, tilt = _hover_rms_m(name)
    print(f"{name}: hover position error RMS {rms:.3f} m, peak tilt {tilt:.1f} deg")
    assert rms < 0.1
    assert tilt < 5.0


# ---------------------------------------------------------------------------- README's worked example
README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_example() -> str:
    text = README.read_text()
    start = text.index("### Add your own airframe")
    block = text[text.index("```toml\n", start) + len("```toml\n") :]
    return block[: block.index("```")]


def _readme_error_rows() -> list[tuple[str, str]]:
    text = README.read_text()
    table = text[text.index("| change | error |") :]
    rows = []
    for line in table.splitlines()[2:]:
        if not line.startswith("|"):
            break
        change, error = (cell.strip().strip("`") for cell in line.strip("|").split("|"))
        rows.append((change, error))
    return rows


def test_the_readme_example_loads_as_the_readme_says(tmp_path):
    f = tmp_path / "my_7inch.toml"
    f.write_text(_readme_example())
    af = Airframe.load(f)
    assert af.num_rotors == 4 and round(af.hover_speed_rad_s) == 1051
    d = px4_defaults(af)
    assert d["MPC_THR_HOVER"] == 0.16 and d["CA_ROTOR0_KM"] == 0.012 and d["MC_PITCHRATE_P"] == 0.05


# each README row's change, applied to the example text
CHANGES = {
    'the 3rd rotor `spin = "ccw"': lambda t: _nth_replace(t, 'spin = "cw"', 'spin = "ccw"', 1),
    'every rotor `"ccw"': lambda t: t.replace('"cw"', '"ccw"'),
    "rotor 4 at `[0.111, 0.111, 0.005]": lambda t: t.replace("[-0.111, 0.111, 0.0]", "[0.111, 0.111, 0.005]"),
    "mass_kg = 5.0": lambda t: t.replace("mass_kg = 0.80", "mass_kg = 5.0"),
    "speed_min_rad_s = 1100.0": lambda t: t.replace("speed_min_rad_s = 200.0", "speed_min_rad_s = 1100.0"),
    "mass = 1` in `[body]": lambda t: t.replace("mass_kg = 0.80", "mass_kg = 0.80\nmass = 1"),
    "MC_ROLRATE_P = 0.05` in `[px4]": lambda t: t.replace("[px4]\n", "[px4]\nMC_ROLRATE_P = 0.05\n"),
}


def _nth_replace(text: str, old: str, new: str, n: int) -> str:
    i = -1
    for _ in range(n):
        i = text.index(old, i + 1)
    return text[:i] + new + text[i + len(old) :]


def test_every_error_in_the_readme_is_the_error_a_user_gets(tmp_path):
    rows = _readme_error_rows()
    assert len(rows) == len(CHANGES)
    for change, error in rows:
        f = tmp_path / "my_7inch.toml"
        f.write_text(CHANGES[change](_readme_example()))
        with pytest.raises(AirframeError) as e:
            px4_defaults(Airframe.load(f))
        assert str(e.value) == error.replace("my_7inch.toml", str(f)), change


def test_the_readme_example_hovers_within_a_decimetre(tmp_path):
    f = tmp_path / "my_7inch.toml"
    f.write_text(_readme_example())
    rms, tilt = _hover_rms_m(str(f))
    assert rms < 0.1 and tilt < 5.0


@pytest.mark.parametrize("motor", [1, 3])  # a side motor (yaw authority left one way) and a corner one
def test_hex_x_holds_position_after_losing_a_motor(motor):
    """CA_FAILURE_MODE 1 of hex_x: 10 s after motor `motor` stops in a 10 m
    hover it is still in the air within a few metres of where it was."""
    af, env = Airframe.load("hex_x"), Environment()
    sim = Simulation(af, env, SensorConfig(), seed=2)
    ap = Autopilot(af, env.home)
    sim.attach(ap)  # with ESC telemetry, the failure detector's input
    sim.advance(2.0)
    assert ap.arm().ok and ap.takeoff(env.home.alt_m + 10.0).ok
    sim.advance(15.0)
    before = np.array(sim.vehicle.state.position_ned)
    sim.vehicle.motor_failed[motor - 1] = True
    worst = 0.0
    for _ in range(100):
        sim.advance(0.1)
        assert not sim.vehicle.contact.crashed
        worst = max(worst, float(np.linalg.norm(np.array(sim.vehicle.state.position_ned) - before)))
    assert ap.control.failed_motors == (motor - 1,)
    assert worst < 3.0, worst

"""`sitl airframe export`: the PX4 px4-rc.params and the ArduPilot .parm follow from the airframe file
alone, and the shipped firmware_bridge/airframes/* are exactly what the command writes."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_bridge.airframe_params import derived_px4_params
from firmware_bridge.ardupilot.frames import FRAMES, match_frame
from firmware_bridge.ardupilot.params import hover_throttle, thrust_expo
from firmware_bridge.external import motor_map
from firmware_bridge.px4.params_file import hover_endurance_s
from inline_airframes import HEXA_ARDUPILOT_MAP, X500_MOTORS, write_hexa_x
from sitl import Airframe
from sitl.airframe import presets
from sitl_cli.airframe_cli import export_text

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "firmware_bridge" / "airframes"
SITL = [sys.executable, "-m", "sitl_cli.main"]


def sitl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*SITL, *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def px4_values(text: str) -> dict[str, float]:
    """The `param set NAME VALUE` lines, as PX4's shell runs them (a later line wins)."""
    out = {}
    for line in text.splitlines():
        if line.startswith("param set "):
            _, _, name, value = line.split()
            out[name] = float(value)
    return out


def parm_values(text: str) -> dict[str, float]:
    """NAME VALUE lines, '#' comments, as ArduPilot's defaults-file reader takes them."""
    out = {}
    for raw in text.splitlines():
        words = raw.split("#", 1)[0].split()
        if words:
            name, value = words
            out[name] = float(value)
    return out


def known_px4_params() -> set[str]:
    return {
        line.split("\t")[0]
        for f in ("px4_params.tsv", "px4_params_extra.tsv")
        for line in (ROOT / "firmware_bridge" / f).read_text().splitlines()
        if not line.startswith("#")
    }


# --------------------------------------------------------------------------- the shipped files


def shipped() -> list[tuple[Path, str, str]]:
    files = [(p, p.stem.removeprefix("px4_"), "px4") for p in sorted(SHIPPED.glob("px4_*.params"))]
    files += [(p, p.stem.removeprefix("ardupilot_"), "ardupilot") for p in sorted(SHIPPED.glob("ardupilot_*.parm"))]
    return files


@pytest.mark.parametrize("path,name,firmware", shipped(), ids=lambda v: v.name if isinstance(v, Path) else None)
def test_every_shipped_file_is_what_the_command_writes(path, name, firmware):
    assert name in presets(), f"{path.name}: no preset {name!r}"
    assert path.read_text() == export_text(name, firmware), (
        f"{path.relative_to(ROOT)} is stale: run `sitl airframe export {name} --{firmware} -o {path.relative_to(ROOT)}`"
    )


def test_every_preset_ships_its_files():
    for name in presets():
        assert (SHIPPED / f"px4_{name}.params").is_file(), f"no px4_{name}.params: sitl airframe export {name} --px4"
        try:
            match_frame(Airframe.load(name))
        except ValueError:
            assert not (SHIPPED / f"ardupilot_{name}.parm").exists()  # no ArduCopter frame: none shipped
        else:
            assert (SHIPPED / f"ardupilot_{name}.parm").is_file(), f"sitl airframe export {name} --ardupilot"


def test_the_command_writes_to_a_file_or_stdout(tmp_path):
    out = tmp_path / "px4-rc.params"
    r = sitl("airframe", "export", "x500", "--px4", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_text() == (SHIPPED / "px4_x500.params").read_text()
    r = sitl("airframe", "export", "x500", "--ardupilot")
    assert r.returncode == 0 and r.stdout == (SHIPPED / "ardupilot_x500.parm").read_text()
    r = sitl("airframe", "list")
    assert r.returncode == 0
    rows = {line.split()[0]: line for line in r.stdout.splitlines()[1:]}
    assert set(rows) == set(presets()) and "1/1 quad X" in rows["x500"] and "PX4 only" in rows["seed_plus"]


def test_bad_requests_are_clear_errors(tmp_path):
    r = sitl("airframe", "export", "seed_plus", "--ardupilot")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "airframe seed_plus (sitl/airframes/seed_plus.toml) matches no ArduCopter frame" in r.stderr
    assert "spins the other way from FRAME_CLASS 1, FRAME_TYPE 0" in r.stderr  # the '+' seed is a mirrored plus
    r = sitl("airframe", "export", "nosuch", "--px4")
    assert r.returncode == 2 and "unknown airframe 'nosuch'" in r.stderr
    bad = write_hexa_x(tmp_path, "hexa_bad", extra="[px4]\nMC_ROLLRATE_P = 99.0\n")
    r = sitl("airframe", "export", str(bad), "--px4")
    assert r.returncode == 2 and "px4.MC_ROLLRATE_P" in r.stderr and str(bad) in r.stderr
    r = sitl("airframe", "export", "x500")
    assert r.returncode == 2 and "--px4" in r.stderr  # one of --px4 / --ardupilot is required


# --------------------------------------------------------------------------- the values


def check_px4_file(af: Airframe, text: str) -> dict[str, float]:
    p = px4_values(text)
    assert {n for n in p if not n.startswith("PWM_MAIN_FUNC")} <= known_px4_params()
    derived = derived_px4_params(af)
    overrides = dict(af.px4_params)
    for name, value in derived.items():  # geometry, MAV_TYPE, pack: the built-in autopilot's own values
        if name != "MPC_THR_HOVER":
            assert p[name] == pytest.approx(overrides.get(name, value), abs=5e-7), name
    n = af.num_rotors
    assert p["CA_ROTOR_COUNT"] == n and f"CA_ROTOR{n}_PX" not in p
    for i, r in enumerate(af.rotors):
        assert p[f"CA_ROTOR{i}_PX"] == pytest.approx(r.position_frd_m[0], abs=1e-6)
        assert p[f"CA_ROTOR{i}_KM"] == pytest.approx(r.spin * af.moment_per_thrust_m)
        assert p[f"CA_ROTOR{i}_CT"] == pytest.approx(af.max_thrust_n / n, abs=0.001)
    assert [p[f"PWM_MAIN_FUNC{k + 1}"] for k in range(8)] == [101 + k if k < n else 0 for k in range(8)]
    f, u = p["THR_MDL_FAC"], af.hover_command
    a = af.speed_min_rad_s / af.speed_max_rad_s
    for x in (0.0, 0.25, 0.5, 0.75, 1.0):  # PX4's thrust curve is ours within 2.5 % of full thrust
        assert abs((1 - f) * x + f * x * x - (a + (1 - a) * x) ** 2) < 0.025
    if "MPC_THR_HOVER" not in overrides:
        assert p["MPC_THR_HOVER"] == pytest.approx((1 - f) * u + f * u * u, abs=0.005)  # on PX4's curve
        assert p["MPC_THR_HOVER"] == pytest.approx(af.hover_thrust_fraction, abs=0.015)
    assert p["SIM_BAT_DRAIN"] == pytest.approx(hover_endurance_s(af), abs=5.01)
    return p


def check_parm_file(af: Airframe, text: str) -> dict[str, float]:
    p = parm_values(text)
    frame, mapping = match_frame(af)
    assert (p["FRAME_CLASS"], p["FRAME_TYPE"]) == (frame.frame_class, frame.frame_type)
    n = af.num_rotors
    assert [p[f"SERVO{k + 1}_FUNCTION"] for k in range(n)] == [33 + k for k in range(n)]
    assert f"SERVO{n + 1}_FUNCTION" not in p
    assert 0 < p["MOT_SPIN_ARM"] <= p["MOT_SPIN_MIN"] < p["MOT_SPIN_MAX"] <= 1
    expo, rms = thrust_expo(af, p["MOT_SPIN_MIN"], p["MOT_SPIN_MAX"])
    assert p["MOT_THST_EXPO"] == pytest.approx(expo, abs=0.005) and rms < 0.02
    assert p["MOT_THST_HOVER"] == pytest.approx(
        hover_throttle(af, expo, p["MOT_SPIN_MIN"], p["MOT_SPIN_MAX"]), abs=0.005
    )
    pack = af.battery
    assert p["BATT_CAPACITY"] == pack.capacity_mah and p["SIM_BATT_CAP_AH"] == pack.capacity_mah / 1000
    assert p["SIM_BATT_VOLTAGE"] == pytest.approx(pack.cells * pack.v_full_cell)
    assert p["BATT_CRT_VOLT"] == pytest.approx(pack.cells * pack.v_empty_cell)
    assert p["BATT_CRT_VOLT"] < p["BATT_LOW_VOLT"] < p["SIM_BATT_VOLTAGE"]
    return p


@pytest.mark.parametrize("name", presets())
def test_shipped_files_describe_their_airframe(name):
    af = Airframe.load(name)
    check_px4_file(af, (SHIPPED / f"px4_{name}.params").read_text())
    parm = SHIPPED / f"ardupilot_{name}.parm"
    if parm.exists():
        check_parm_file(af, parm.read_text())


def test_x500_values_are_the_ones_flown_before():
    """The x500's numbers as the hand-written files had them (real PX4 and ArduCopter flew those)."""
    p = px4_values((SHIPPED / "px4_x500.params").read_text())
    assert (p["THR_MDL_FAC"], p["MPC_THR_HOVER"], p["SIM_BAT_DRAIN"], p["BAT1_CAPACITY"]) == (0.67, 0.6, 1060, 5000)
    assert p["CA_ROTOR0_CT"] == pytest.approx(8.55, abs=0.002) and p["MAV_TYPE"] == 2
    a = parm_values((SHIPPED / "ardupilot_x500.parm").read_text())
    assert (a["FRAME_CLASS"], a["FRAME_TYPE"], a["MOT_THST_EXPO"], a["MOT_THST_HOVER"]) == (1, 1, 0.6, 0.6)
    assert (a["BATT_LOW_VOLT"], a["BATT_CRT_VOLT"], a["SIM_BATT_VOLTAGE"]) == (14.4, 14.0, 16.8)


def test_a_hexa_x_file_exports_its_own_frame_and_tuning(tmp_path):
    path = write_hexa_x(
        tmp_path,
        extra="[px4]\nMC_ROLLRATE_P = 0.12\nMPC_THR_HOVER = 0.5\n\n"
        "[ardupilot]\nATC_RAT_RLL_P = 0.11\nMOT_SPIN_MIN = 0.05\n",
    )
    af = Airframe.load(path)
    r = sitl("airframe", "export", str(path), "--px4")
    assert r.returncode == 0, r.stderr
    p = check_px4_file(af, r.stdout)
    assert p["MAV_TYPE"] == 13 and p["CA_ROTOR_COUNT"] == 6 and p["PWM_MAIN_FUNC6"] == 106
    assert (p["MC_ROLLRATE_P"], p["MPC_THR_HOVER"]) == (0.12, 0.5)
    assert r.stdout.count("param set MPC_THR_HOVER") == 1  # the [px4] value replaces the derived line
    r = sitl("airframe", "export", str(path), "--ardupilot")
    assert r.returncode == 0, r.stderr
    a = check_parm_file(af, r.stdout)
    assert (a["FRAME_CLASS"], a["FRAME_TYPE"]) == (2, 1)
    assert a["ATC_RAT_RLL_P"] == 0.11 and a["MOT_SPIN_MIN"] == 0.05 and r.stdout.count("\nMOT_SPIN_MIN ") == 1
    for k, rotor in enumerate(HEXA_ARDUPILOT_MAP):  # the comment tells which of our rotors each motor is
        after = r.stdout.split(f"motor {k + 1}:")[1][:40]
        assert f"motor {k + 1}:" in r.stdout and f"= our rotor {rotor + 1}\n" in after


# --------------------------------------------------------------------------- ArduCopter's tables


def test_arducopter_frames_match_themselves_and_each_order_of_rotors():
    """An airframe built from each ArduCopter table, its rotors listed in reverse, is that frame."""
    for frame in FRAMES:
        n = len(frame.motors)
        rotors = "".join(
            f"\n[[rotors]]\nposition_frd_m = [{0.3 * math.cos(math.radians(s.bearing_deg)):.6f}, "
            f"{0.3 * math.sin(math.radians(s.bearing_deg)):.6f}, 0.0]\n"
            f'spin = "{"ccw" if s.spin > 0 else "cw"}"\n'
            for s in reversed(frame.motors)
        )
        af = Airframe.from_toml(
            f"""name = "t"
[body]
mass_kg = {0.5 * n}
inertia_kg_m2 = [0.03, 0.03, 0.05]
{X500_MOTORS}{rotors}""",
            source=f"<{frame.name}>",
        )
        got, mapping = match_frame(af)
        assert got == frame and mapping == tuple(range(n - 1, -1, -1)), frame.name
        assert motor_map(af, frame.motors) == mapping


@pytest.mark.skipif(
    not os.environ.get("SITL_PX4_PARAMETERS_JSON"),
    reason="set SITL_PX4_PARAMETERS_JSON to a PX4 SITL build's build/<target>/parameters.json",
)
def test_every_exported_px4_parameter_exists_in_a_real_build(tmp_path):
    """Opt-in: each `param set` of the shipped files and of a hexa is a parameter of that build, in its range."""
    import json

    meta = {p["name"]: p for p in json.loads(Path(os.environ["SITL_PX4_PARAMETERS_JSON"]).read_text())["parameters"]}
    texts = [p.read_text() for p in SHIPPED.glob("px4_*.params")]
    texts.append(export_text(str(write_hexa_x(tmp_path)), "px4"))
    for text in texts:
        for name, value in px4_values(text).items():
            assert name in meta, name
            lo, hi = meta[name].get("min"), meta[name].get("max")
            assert (lo is None or value >= lo) and (hi is None or value <= hi), (name, value, lo, hi)

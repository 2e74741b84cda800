"""`sitl scenario run --airframe`: a library re-flown on another airframe, and the scenarios
that declare an airframe out of scope ([metadata.not_for]) reported as skipped, never silently."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from scenarios.schema import ScenarioError, load_scenario, loads_scenario, not_applicable
from short_flights import takeoff_then
from sitl import Airframe
from sitl_cli.scenario_cli import run_cli

ROOT = Path(__file__).resolve().parents[1]
HOVER_BRIEFLY = """
[[steps]]
action = "wait"
s = 3

[[expect]]
type = "altitude_band"
min_m = 2.0
max_m = 4.0
from_s = 5
"""
NOT_FOR_CF2 = '[metadata.not_for]\ncf2 = "a 27 g quad cannot carry the 1 kg payload"\n'


def _write(folder: Path, name: str, text: str) -> Path:
    f = folder / f"{name}.toml"
    f.write_text(text)
    return f


def _short(name: str, tables: str = "") -> str:
    # [metadata.not_for] must follow [metadata]: takeoff_then puts `tables` right after it
    return takeoff_then(name, HOVER_BRIEFLY, tables=tables, time_limit_s=60)


def test_not_for_loads_with_its_reasons_and_matches_name_or_rotor_count():
    sc = loads_scenario(_short("s", NOT_FOR_CF2 + '"rotors:6" = "a quad failure scenario"\n'))
    assert sc.metadata.not_for == (
        ("cf2", "a 27 g quad cannot carry the 1 kg payload"),
        ("rotors:6", "a quad failure scenario"),
    )
    assert not_applicable(sc, Airframe.load("cf2")) == "not for cf2: a 27 g quad cannot carry the 1 kg payload"
    assert not_applicable(sc, Airframe.load("hex_x")) == "not for hex_x: a quad failure scenario"
    assert not_applicable(sc, Airframe.load("x500")) is None


@pytest.mark.parametrize(
    "entry, key, words",
    [
        ('cf2 = ""', "metadata.not_for.cf2", "reason"),
        ("cf2 = 3", "metadata.not_for.cf2", "expected a string"),
        ('"rotors:9" = "x"', "metadata.not_for.rotors:9", "rotor count 3..8"),
        ('"my frame" = "x"', "metadata.not_for.my frame", "airframe name"),
    ],
)
def test_a_bad_not_for_entry_is_refused(entry, key, words):
    with pytest.raises(ScenarioError) as e:
        loads_scenario(_short("s", f"[metadata.not_for]\n{entry}\n"), "s.toml")
    assert f"s.toml: {key}:" in str(e.value) and words in str(e.value)


def test_the_library_flown_on_another_airframe_skips_what_it_declares_out_of_scope(tmp_path):
    flies = _write(tmp_path, "flies", _short("flies"))
    skipped = _write(tmp_path, "skipped", _short("skipped", NOT_FOR_CF2.replace("cf2", "seed_plus")))
    out, report = io.StringIO(), tmp_path / "report"
    assert run_cli([str(flies), str(skipped)], report=report, out=out, airframe="seed_plus") == 0
    text = out.getvalue()
    assert "airframe: seed_plus for every scenario" in text
    assert "PASS flies" in text and "SKIP skipped" in text and "1 passed, 0 failed, 1 skipped" in text
    row = next(line for line in text.splitlines() if line.startswith("skipped "))
    assert "seed_plus" in row and "skip" in row and "cannot carry the 1 kg payload" in row
    assert not (report / "skipped").exists()  # nothing flew
    suite = ET.parse(report / "junit.xml").getroot()
    assert suite.get("name") == "scenarios on seed_plus"
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("2", "0", "1")
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert cases["flies"].find("skipped") is None and cases["flies"].find("failure") is None
    assert "cannot carry the 1 kg payload" in cases["skipped"].find("skipped").get("message")
    # flown on the override
    assert any(line.startswith("flies ") and "seed_plus" in line for line in text.splitlines())


def test_an_airframe_file_overrides_the_scenarios_and_a_bad_one_is_refused_before_flying(tmp_path, capsys):
    f = _write(tmp_path, "flies", _short("flies"))
    bad = tmp_path / "two_rotors.toml"
    text = (ROOT / "sitl" / "airframes" / "seed_plus.toml").read_text()
    bad.write_text(text[: text.index("[[rotors]]   # 3")])
    assert run_cli([str(f)], out=io.StringIO(), airframe=str(bad)) == 2
    err = capsys.readouterr().err
    assert "--airframe" in err and "two_rotors.toml" in err and "rotors" in err
    assert run_cli([str(f)], out=io.StringIO(), airframe="no_such_frame") == 2
    assert "unknown airframe 'no_such_frame'" in capsys.readouterr().err


def test_a_motor_the_airframe_lacks_is_refused_on_its_own_airframe_and_skipped_on_an_override(tmp_path, capsys):
    fail_motor6 = takeoff_then(
        "motor6",
        """
[[steps]]
action = "inject_failure"
unit = "motor"
instance = 6
""",
        tables='[vehicle]\nairframe = "x500"\nparams = { SYS_FAILURE_EN = 1 }\n',
    )
    f = _write(tmp_path, "motor6", fail_motor6)
    assert load_scenario(f).steps[-1].get("instance") == 6  # 1..8 in the file: any rotor count
    assert run_cli([str(f)], out=io.StringIO()) == 2
    assert "steps[4].instance: motor 6, but airframe x500 has 4 motors" in capsys.readouterr().err
    out = io.StringIO()
    assert run_cli([str(f)], out=out, airframe="cf2") == 0
    assert "SKIP motor6" in out.getvalue() and "instance: motor 6, but airframe cf2 has 4 motors" in out.getvalue()


def test_main_passes_airframe_to_scenario_run():
    from sitl_cli.main import build_parser

    args = build_parser().parse_args(["scenario", "run", "scenarios/", "--airframe", "cf2"])
    assert args.airframe == "cf2" and args.paths == ["scenarios/"]


def test_the_librarys_not_for_entries_name_a_preset_or_a_rotor_count():
    """A misspelt airframe name would never match, and the scenario would fly and fail."""
    from sitl.airframe import presets

    for f in sorted((ROOT / "scenarios").glob("*.toml")):
        for selector, reason in load_scenario(f).metadata.not_for:
            assert selector in presets() or selector.startswith("rotors:"), (f.name, selector)
            assert len(reason) > 20, (f.name, reason)  # a reason a reader can act on

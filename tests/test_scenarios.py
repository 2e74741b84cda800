"""Scenario files: every scenarios/*.toml flies and passes; the loader refuses bad files with
the file and key; failing flights fail for the right reason; JUnit XML; determinism."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from scenarios import ScenarioError, load_scenario, loads_scenario
from scenarios.runner import check_determinism, run_scenario
from sitl_cli.scenario_cli import run_cli, write_junit

ROOT = Path(__file__).resolve().parents[1]

FILES = sorted((ROOT / "scenarios").glob("*.toml"))

MINIMAL = """
[metadata]
name = "t"

[[steps]]
action = "wait"
s = 1
"""


def test_the_library_has_the_five_scenarios():
    names = {f.stem for f in FILES}
    assert {"hover", "takeoff_land", "goto", "square_mission", "rtl"} <= names


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_scenario_passes(path):
    r = run_scenario(load_scenario(path))
    assert r.passed, f"{path.name}: {r.failures}"
    assert r.checks and all(c.passed for c in r.checks)
    assert r.trace and not r.crashed


# ---------------------------------------------------------------------------- loader
def _refused(tmp_path, text: str) -> str:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert str(f) in msg
    return msg


def test_minimal_file_loads_with_defaults():
    sc = loads_scenario(MINIMAL)
    assert sc.metadata.seed == 0 and sc.vehicle.airframe == "x500" and sc.environment.turbulence == "none"
    assert sc.steps[0].action == "wait" and sc.expect == ()


def test_unknown_key_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL.replace('name = "t"', 'name = "t"\ncolour = "red"'))
    assert "metadata.colour" in msg and "unknown key" in msg


def test_unknown_key_in_a_step_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL + '\n[[steps]]\naction = "takeoff"\naltitude = 5\n')
    assert "steps[1].altitude" in msg


def test_wrong_type_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL.replace("s = 1", 's = "one"'))
    assert "steps[0].s" in msg and "number" in msg
    msg = _refused(tmp_path, MINIMAL.replace('name = "t"', 'name = "t"\nseed = 1.5'))
    assert "metadata.seed" in msg and "integer" in msg


def test_unknown_step_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL.replace('action = "wait"', 'action = "do_a_flip"'))
    assert "steps[0].action" in msg and "do_a_flip" in msg and "wait_until" in msg


def test_unknown_condition_and_mode_are_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL + '\n[[steps]]\naction = "wait_until"\ncondition = "happy"\n')
    assert "steps[1].condition" in msg
    msg = _refused(tmp_path, MINIMAL + '\n[[steps]]\naction = "set_mode"\nmode = "FLY"\n')
    assert "steps[1].mode" in msg


def test_unknown_expectation_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL + '\n[[expect]]\ntype = "looks_nice"\n')
    assert "expect[0].type" in msg and "looks_nice" in msg and "reach" in msg


def test_unknown_parameter_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL + '\n[vehicle]\nparams = { NOT_A_PARAM = 1 }\n')
    assert "vehicle.params.NOT_A_PARAM" in msg


# ---------------------------------------------------------------------------- failing flights
FAILING = """
[metadata]
name = "{name}"
seed = 1

[[steps]]
action = "wait_ready"

[[steps]]
action = "arm"

[[steps]]
action = "takeoff"
alt_m = 5.0

[[steps]]
action = "wait_until"
condition = "altitude > 4.5"
timeout_s = 20
{extra_steps}
{expect}
"""


def _write(tmp_path, name, extra_steps="", expect=""):
    f = tmp_path / f"{name}.toml"
    f.write_text(FAILING.format(name=name, extra_steps=extra_steps, expect=expect))
    return f


def test_a_failed_expectation_fails_for_its_reason(tmp_path):
    f = _write(tmp_path, "too_low", expect='[[expect]]\ntype = "reach"\nnorth_m = 0\neast_m = 0\nalt_m = 50\n')
    r = run_scenario(load_scenario(f))
    assert not r.passed and not r.reason
    assert len(r.failures) == 1 and r.failures[0].startswith("reach") and "closest" in r.failures[0]


def test_a_wait_until_timeout_fails_the_scenario(tmp_path):
    f = _write(tmp_path, "never", extra_steps='[[steps]]\naction = "wait_until"\ncondition = "mode == MISSION"\n'
                                              'timeout_s = 2\n')
    r = run_scenario(load_scenario(f))
    assert not r.passed
    assert "steps[4]" in r.reason and "mode == MISSION" in r.reason and "not within 2 s" in r.reason


def test_a_denied_command_fails_the_scenario(tmp_path):
    # a mission start with no mission uploaded is refused by the vehicle
    f = _write(tmp_path, "denied", extra_steps='[[steps]]\naction = "start_mission"\n')
    r = run_scenario(load_scenario(f))
    assert not r.passed and "start_mission" in r.reason
    assert any(w in r.reason for w in ("DENIED", "FAILED", "UNSUPPORTED", "TEMPORARILY_REJECTED"))


def test_a_motor_failure_crash_is_an_outcome_not_an_exception(tmp_path, monkeypatch):
    import scenarios.runner as runner
    real = runner.Client.run_step

    def run_step(self, step):
        if step.action == "wait":  # the 'wait' step: cut all four motors instead of waiting idly
            for i in range(4):
                self.veh.sim.vehicle.motor_failed[i] = True
        yield from real(self, step)

    monkeypatch.setattr(runner.Client, "run_step", run_step)
    f = _write(tmp_path, "crash", extra_steps='[[steps]]\naction = "wait"\ns = 10\n')
    r = run_scenario(load_scenario(f))
    assert not r.passed and r.crashed and "crashed" in r.reason


# ---------------------------------------------------------------------------- CLI, JUnit, determinism
def test_cli_report_and_junit(tmp_path, capsys):
    good = ROOT / "scenarios" / "takeoff_land.toml"
    bad = _write(tmp_path, "too_low", expect='[[expect]]\ntype = "reach"\nnorth_m = 0\neast_m = 0\nalt_m = 50\n')
    report = tmp_path / "report"
    code = run_cli([str(good), str(bad)], report)
    out = capsys.readouterr().out
    assert code == 1
    assert "PASS takeoff_land" in out and "FAIL too_low" in out and "1 passed, 1 failed" in out
    suite = ET.parse(report / "junit.xml").getroot()
    assert suite.tag == "testsuite" and suite.get("tests") == "2" and suite.get("failures") == "1"
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert cases["takeoff_land"].find("failure") is None
    assert "reach" in cases["too_low"].find("failure").get("message")
    assert (report / "takeoff_land" / "trace.csv").read_text().startswith("t_s,north_m")
    assert list((report / "takeoff_land").glob("*.tlog"))


def test_cli_refuses_a_bad_file_before_flying(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(MINIMAL.replace('action = "wait"', 'action = "do_a_flip"'))
    assert run_cli([str(ROOT / "scenarios" / "hover.toml"), str(f)]) == 2
    captured = capsys.readouterr()
    assert "steps[0].action" in captured.err and "PASS" not in captured.out


def test_main_has_the_scenario_subcommand(tmp_path):
    from sitl_cli.main import build_parser
    args = build_parser().parse_args(["scenario", "run", "a.toml", "--report", str(tmp_path), "--check-determinism"])
    assert args.paths == ["a.toml"] and args.report == tmp_path and args.check_determinism


def test_junit_counts_failures(tmp_path):
    from scenarios.runner import ScenarioResult
    rs = [ScenarioResult("a", "a.toml", True), ScenarioResult("b", "b.toml", False, reason="boom"),
          ScenarioResult("c", "c.toml", False, reason="bang")]
    write_junit(tmp_path / "j.xml", rs)
    suite = ET.parse(tmp_path / "j.xml").getroot()
    assert suite.get("tests") == "3" and suite.get("failures") == "2"
    assert [c.find("failure") is not None for c in suite.iter("testcase")] == [False, True, True]


def test_determinism_two_runs_identical():
    ok, detail = check_determinism(load_scenario(ROOT / "scenarios" / "takeoff_land.toml"))
    assert ok, detail


def test_a_qgc_plan_file_is_uploaded_and_flown(tmp_path):
    from firmware_bridge.autopilot.mission import NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT, MissionItem, PlanFile, to_plan
    from sitl.geodesy import Home, ned_to_geodetic
    home = Home()
    lat, lon, _ = ned_to_geodetic(home, 15.0, 0.0, 0.0)
    items = (MissionItem.at(0, NAV_TAKEOFF, home.lat_deg, home.lon_deg, 8.0, param4=float("nan")),
             MissionItem.at(1, NAV_WAYPOINT, lat, lon, 8.0, param4=float("nan")),
             MissionItem.at(2, NAV_LAND, lat, lon, 0.0, param4=float("nan")))
    to_plan(PlanFile(mission=items, home=(home.lat_deg, home.lon_deg, home.alt_m)), tmp_path / "out_and_land.plan")
    f = tmp_path / "plan.toml"
    f.write_text("""
[metadata]
name = "plan"
[[steps]]
action = "wait_ready"
[[steps]]
action = "upload_mission"
plan = "out_and_land.plan"
[[steps]]
action = "arm"
[[steps]]
action = "start_mission"
[[steps]]
action = "wait_until"
condition = "disarmed"
timeout_s = 120
[[expect]]
type = "reach"
north_m = 15
east_m = 0
alt_m = 8
[[expect]]
type = "mission_finished"
[[expect]]
type = "modes_sequence"
modes = ["MISSION"]
""")
    r = run_scenario(load_scenario(f))
    assert r.passed, r.failures
    assert r.trace[-1][10] and abs(r.trace[-1][1] - 15.0) < 2.0  # landed at the last item


def test_a_missing_plan_file_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL + '\n[[steps]]\naction = "upload_mission"\nplan = "nope.plan"\n')
    assert "steps[1].plan" in msg

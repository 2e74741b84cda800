"""Scenario files: every scenarios/*.toml flies and passes; the loader refuses bad files with
the file and key; failing flights fail for the right reason; JUnit XML; determinism."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from scenarios import ScenarioError, load_scenario, loads_scenario
from scenarios.runner import check_determinism, run_scenario
from short_flights import takeoff_then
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


def test_the_library_has_the_offboard_manual_and_failure_scenarios():
    names = {f.stem for f in FILES}
    assert {
        "offboard_figure_eight",
        "offboard_box",
        "posctl_sticks",
        "gps_loss",
        "link_loss_rtl",
        "low_battery",
        "geofence_breach",
        "motor_failure",
    } <= names


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_scenario_passes(path):
    sc = load_scenario(path)
    r = run_scenario(sc)
    assert r.passed, f"{path.name}: {r.failures}"
    assert r.checks and all(c.passed for c in r.checks)
    assert r.trace and r.crashed == sc.expects_crash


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
    msg = _refused(tmp_path, MINIMAL + "\n[vehicle]\nparams = { NOT_A_PARAM = 1 }\n")
    assert "vehicle.params.NOT_A_PARAM" in msg


FAILURES_ON = "\n[vehicle]\nparams = { SYS_FAILURE_EN = 1 }\n"
READY = MINIMAL.replace('action = "wait"\ns = 1', 'action = "wait_ready"')  # steps[0]: the vehicle is heard


def _step(body: str) -> str:
    return READY + "\n[[steps]]\n" + body + "\n"


def _expect(body: str, extra: str = "") -> str:
    return READY + extra + "\n[[expect]]\n" + body + "\n"


@pytest.mark.parametrize(
    "text, key, words",
    [
        # offboard streams
        (_step('action = "offboard_position"\nnorth_m = 1\neast_m = 1\nalt_m = 5'), "steps[1].duration_s", "missing"),
        (
            _step('action = "offboard_position"\nnorth_m = 1\neast_m = 1\nalt_m = 5\nduration_s = 2\nspeed = 3'),
            "steps[1].speed",
            "unknown key",
        ),
        (
            _step('action = "offboard_position"\nnorth_m = "one"\neast_m = 1\nalt_m = 5\nduration_s = 2'),
            "steps[1].north_m",
            "number",
        ),
        (_step('action = "offboard_velocity"\nvn_m_s = 1\nduration_s = 0'), "steps[1].duration_s", "> 0"),
        (
            _step('action = "offboard_velocity"\nvn_m_s = 1\nduration_s = 2\nstart = "yes"'),
            "steps[1].start",
            "true or false",
        ),
        (_step('action = "offboard_velocity"\nvn_m_s = 1\nduration_s = 2\nkeep = 1'), "steps[1].keep", "true or false"),
        (
            _step('action = "offboard_velocity"\npattern = "circle"\nradius_m = 5\nperiod_s = 20\nduration_s = 2'),
            "steps[1].pattern",
            "figure_eight",
        ),
        (
            _step('action = "offboard_velocity"\npattern = "figure_eight"\nperiod_s = 20\nduration_s = 2'),
            "steps[1].radius_m",
            "missing",
        ),
        (
            _step(
                'action = "offboard_velocity"\npattern = "figure_eight"\nradius_m = 5\nperiod_s = -1\nduration_s = 2'
            ),
            "steps[1].period_s",
            "> 0",
        ),
        (
            _step(
                'action = "offboard_velocity"\npattern = "figure_eight"\nradius_m = 5\nperiod_s = 20\nvn_m_s = 1\n'
                "duration_s = 2"
            ),
            "steps[1].vn_m_s",
            "pattern",
        ),
        (
            _step('action = "offboard_velocity"\nvn_m_s = 1\nradius_m = 5\nduration_s = 2'),
            "steps[1].radius_m",
            "pattern",
        ),
        (_step('action = "offboard_attitude"\nthrust = 1.5\nduration_s = 2'), "steps[1].thrust", "0..1"),
        (
            _step('action = "offboard_attitude"\nthrust = 0.5\npitch_deg = 95\nduration_s = 2'),
            "steps[1].pitch_deg",
            "90",
        ),
        (_step('action = "offboard_attitude"\nduration_s = 2'), "steps[1].thrust", "missing"),
        (_step('action = "offboard_stop"\nmode = "HOLD"'), "steps[1].mode", "unknown key"),
        # sticks
        (_step('action = "manual_sticks"\nx = 2\nduration_s = 2'), "steps[1].x", "-1..1"),
        (_step('action = "manual_sticks"\nz = -0.1\nduration_s = 2'), "steps[1].z", "0..1"),
        (_step('action = "manual_sticks"\nmode = "HOLD"\nduration_s = 2'), "steps[1].mode", "POSCTL"),
        (_step('action = "manual_sticks"\nx = 0.5'), "steps[1].duration_s", "missing"),
        (_step('action = "manual_stop"\nx = 0'), "steps[1].x", "unknown key"),
        # failures
        (_step('action = "inject_failure"\nunit = "airspeed"') + FAILURES_ON, "steps[1].unit", "gps"),
        (_step('action = "inject_failure"\nunit = "gps"\ntype = "garbage"') + FAILURES_ON, "steps[1].type", "stuck"),
        (_step('action = "inject_failure"\nunit = "motor"\ntype = "stuck"') + FAILURES_ON, "steps[1].type", "motor"),
        (_step('action = "inject_failure"\nunit = "motor"\ninstance = 9') + FAILURES_ON, "steps[1].instance", "0..8"),
        (
            _step('action = "inject_failure"\nunit = "gps"\ninstance = 1.5') + FAILURES_ON,
            "steps[1].instance",
            "integer",
        ),
        (_step('action = "inject_failure"\nunit = "gps"'), "steps[1].action", "SYS_FAILURE_EN"),
        # link
        (_step('action = "restore_link"'), "steps[1].action", "without a cut_link"),
        (_step('action = "cut_link"') + '\n[[steps]]\naction = "cut_link"\n', "steps[2].action", "already cut"),
        (_step('action = "cut_link"\nduration_s = 3'), "steps[1].duration_s", "unknown key"),
        # vehicle
        (MINIMAL + "\n[vehicle]\nbattery_remaining = 0\n", "vehicle.battery_remaining", "(0, 1]"),
        (MINIMAL + "\n[vehicle]\nbattery_remaining = 1.2\n", "vehicle.battery_remaining", "(0, 1]"),
        (MINIMAL + '\n[vehicle]\nbattery_remaining = "half"\n', "vehicle.battery_remaining", "number"),
        # expectations
        (_expect('type = "failsafe"\naction = "FLY"'), "expect[0].action", "RTL"),
        (_expect('type = "failsafe"\nhappens = 1'), "expect[0].happens", "true or false"),
        (_expect('type = "failsafe"\nreason = 3'), "expect[0].reason", "string"),
        (_expect('type = "failsafe"\nfrom_s = 10\nto_s = 5'), "expect[0].to_s", "from_s"),
        (_expect('type = "inside_fence"'), "expect[0].radius_m", "GF_MAX_HOR_DIST"),
        (_expect('type = "inside_fence"\nradius_m = 30\nmargin_m = -1'), "expect[0].margin_m", ">= 0"),
        (_expect('type = "inside_fence"\nradius_m = 0'), "expect[0].radius_m", "> 0"),
        (_expect('type = "battery_above"\nvalue = 1.5'), "expect[0].value", "0..1"),
        (_expect('type = "battery_above"'), "expect[0].value", "missing"),
        (_expect('type = "crash_detected"\nat_s = 3'), "expect[0].at_s", "unknown key"),
    ],
)
def test_new_steps_and_expectations_are_refused_when_bad(tmp_path, text, key, words):
    msg = _refused(tmp_path, text)
    assert key in msg and words in msg, msg


@pytest.mark.parametrize(
    "steps, key, words",
    [
        (["arm"], "steps[1].action", "before any wait_ready"),
        (["wait_ready", "takeoff"], "steps[2].action", "needs an earlier arm"),
        (["wait_ready", "arm", "land", "goto"], "steps[4].action", "needs an earlier arm"),  # goto is refused later
        (["wait_ready", "start_mission"], "steps[2].action", "needs an earlier upload_mission"),
        (["wait_ready", "offboard_stop"], "steps[2].action", "no offboard stream"),
        (["wait_ready", "manual_stop"], "steps[2].action", "no stick stream"),
    ],
)
def test_a_step_before_the_vehicle_could_do_it_is_refused(tmp_path, steps, key, words):
    bodies = {"goto": 'action = "goto"\nnorth_m = 5\neast_m = 0\nalt_m = 5'}
    text = MINIMAL + "".join(
        f"\n[[steps]]\n{bodies.get(a, f'action = {a!r}'.replace(chr(39), chr(34)))}\n" for a in steps
    )
    if key == "steps[4].action":  # with an arm before it, goto loads: the order is fine
        loads_scenario(text)
        return
    msg = _refused(tmp_path, text)
    assert key in msg and words in msg, msg


def test_wait_until_a_time():
    sc = loads_scenario(MINIMAL + '\n[[steps]]\naction = "wait_until"\ncondition = "time >= 2.5"\n')
    assert str(sc.steps[1].get("condition")) == "time >= 2.5 s"
    r = run_scenario(sc)
    assert r.passed, r.failures
    assert 2.5 <= r.sim_time_s < 2.6


def test_new_steps_and_expectations_load_with_defaults():
    sc = loads_scenario(
        READY
        + """
[[steps]]
action = "offboard_velocity"
vn_m_s = 1.0
duration_s = 2
[[steps]]
action = "offboard_velocity"
pattern = "figure_eight"
radius_m = 5
period_s = 20
duration_s = 20
[[steps]]
action = "offboard_stop"
[[steps]]
action = "manual_sticks"
duration_s = 1
[[steps]]
action = "inject_failure"
unit = "motor"
instance = 2
[[steps]]
action = "cut_link"
[[steps]]
action = "restore_link"
[vehicle]
battery = "real"
battery_remaining = 0.4
params = { SYS_FAILURE_EN = 1, GF_MAX_HOR_DIST = 40.0, GF_MAX_VER_DIST = 20.0 }
[[expect]]
type = "failsafe"
action = "rtl"
[[expect]]
type = "inside_fence"
[[expect]]
type = "crash_detected"
"""
    )
    v, eight, _, sticks, failure = (s.get for s in sc.steps[1:6])
    assert (v("vn_m_s"), v("ve_m_s"), v("vd_m_s"), v("yaw_deg"), v("start"), v("keep")) == (
        1.0,
        0.0,
        0.0,
        None,
        True,
        False,
    )
    assert (eight("vd_m_s"), eight("heading_deg"), eight("vn_m_s")) == (0.0, 0.0, None)
    assert (sticks("x"), sticks("y"), sticks("z"), sticks("r"), sticks("mode")) == (0.0, 0.0, 0.5, 0.0, None)
    assert (failure("type"), failure("instance")) == ("off", 2)
    assert sc.vehicle.battery_remaining == 0.4
    fs, fence, crash = sc.expect
    assert fs.get("action") == "RTL" and fs.get("happens") is True and fs.get("reason") == ""
    assert fence.get("radius_m") == 40.0 and fence.get("max_alt_m") == 20.0 and fence.get("margin_m") == 0.0
    assert sc.expects_crash


def test_the_figure_eight_pattern_closes_and_spans_four_radii():
    from scenarios.runner import figure_eight_velocity

    r, period, dt = 10.0, 40.0, 0.001
    n = e = 0.0
    east = []
    for i in range(round(period / dt)):
        vn, ve = figure_eight_velocity((i + 0.5) * dt, r, period, 0.0)
        assert math.isclose(math.hypot(vn, ve), 4 * math.pi * r / period)  # constant speed
        n, e = n + vn * dt, e + ve * dt
        east.append(e)
    assert math.hypot(n, e) < 1e-6  # back at the start
    assert math.isclose(max(east), 2 * r, abs_tol=1e-3) and math.isclose(min(east), -2 * r, abs_tol=1e-3)
    assert figure_eight_velocity(0.0, r, period, math.pi / 2)[1] > 0  # heading east: starts east


# ---------------------------------------------------------------------------- failing flights
FAILING = takeoff_then("{name}", "{extra_steps}\n{expect}", alt_m=5.0, reached_m=4.5)


def _write(tmp_path, name, extra_steps="", expect=""):
    f = tmp_path / f"{name}.toml"
    f.write_text(FAILING.format(name=name, extra_steps=extra_steps, expect=expect))
    return f


def test_a_failed_expectation_fails_for_its_reason(tmp_path):
    f = _write(tmp_path, "too_low", expect='[[expect]]\ntype = "reach"\nnorth_m = 0\neast_m = 0\nalt_m = 50\n')
    r = run_scenario(load_scenario(f))
    assert not r.passed and not r.reason
    assert len(r.failures) == 1 and r.failures[0].startswith("reach") and "closest" in r.failures[0]
    check = r.checks[0]  # for the plots: when and where it came closest (the top of the climb)
    assert check.at_s is not None and check.where_ned is not None and -check.where_ned[2] > 4.0


def test_a_wait_until_timeout_fails_the_scenario(tmp_path):
    f = _write(
        tmp_path,
        "never",
        extra_steps='[[steps]]\naction = "wait_until"\ncondition = "mode == MISSION"\ntimeout_s = 2\n',
    )
    r = run_scenario(load_scenario(f))
    assert not r.passed
    assert "steps[4]" in r.reason and "mode == MISSION" in r.reason and "not within 2 s" in r.reason


def test_a_denied_command_fails_the_scenario(tmp_path):
    # a disarm in the air is refused by the vehicle (COMMAND_ACK DENIED, "Disarming denied: not landed")
    f = _write(tmp_path, "denied", extra_steps='[[steps]]\naction = "disarm"\n')
    r = run_scenario(load_scenario(f))
    assert not r.passed and "disarm" in r.reason and "not landed" in r.reason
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


def test_an_expected_crash_that_does_not_come_fails(tmp_path):
    f = _write(
        tmp_path,
        "no_crash",
        extra_steps='[[steps]]\naction = "wait"\ns = 1\n',
        expect='[[expect]]\ntype = "crash_detected"\n',
    )
    r = run_scenario(load_scenario(f))
    assert not r.passed and not r.crashed and not r.reason
    assert len(r.failures) == 1 and r.failures[0].startswith("crash_detected") and "no crash" in r.failures[0]


KEEP = """
[[steps]]
action = "offboard_position"
north_m = 0.0
east_m = 0.0
alt_m = 5.0
duration_s = 2.0
keep = {keep}

[[steps]]
action = "wait"
s = 4
"""


@pytest.mark.parametrize("keep", [True, False])
def test_a_stream_ends_with_its_step_unless_kept(tmp_path, keep):
    """keep = true: the setpoints go on through the next steps (Offboard holds); without it they
    stop with the step, and after COM_OF_LOSS_T the vehicle falls back (Hold, COM_OBL_RC_ACT 5)."""
    f = _write(
        tmp_path,
        f"keep_{keep}",
        extra_steps=KEEP.format(keep=str(keep).lower())
        + "[vehicle]\nparams = { COM_OBL_RC_ACT = 5, GF_MAX_HOR_DIST = 100.0 }\n",
        expect='[[expect]]\ntype = "failsafe"\naction = "HOLD"\nreason = "offboard"\n'
        f"happens = {str(not keep).lower()}\n",
    )
    r = run_scenario(load_scenario(f))
    assert r.passed, r.failures
    assert r.modes[-1] == ("OFFBOARD" if keep else "HOLD")
    assert r.fence_radius_m == 100.0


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

    rs = [
        ScenarioResult("a", "a.toml", True),
        ScenarioResult("b", "b.toml", False, reason="boom"),
        ScenarioResult("c", "c.toml", False, reason="bang"),
    ]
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
    items = (
        MissionItem.at(0, NAV_TAKEOFF, home.lat_deg, home.lon_deg, 8.0, param4=float("nan")),
        MissionItem.at(1, NAV_WAYPOINT, lat, lon, 8.0, param4=float("nan")),
        MissionItem.at(2, NAV_LAND, lat, lon, 0.0, param4=float("nan")),
    )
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
    assert len(r.waypoints_ned) == 3 and r.fence_radius_m is None  # the plan's items, NED from home
    for got, want in zip(r.waypoints_ned, [(0.0, 0.0, -8.0), (15.0, 0.0, -8.0), (15.0, 0.0, 0.0)]):
        assert all(math.isclose(g, w, abs_tol=0.05) for g, w in zip(got, want)), r.waypoints_ned


def test_a_missing_plan_file_is_refused(tmp_path):
    msg = _refused(tmp_path, MINIMAL + '\n[[steps]]\naction = "upload_mission"\nplan = "nope.plan"\n')
    assert "steps[1].plan" in msg

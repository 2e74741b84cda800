"""The two steps added as one class each: set_param mid-flight (steps/params.py) and
wait_message on a MAVLink field (steps/wait_message.py), each flown through the real runner."""

from __future__ import annotations

import pytest

from scenarios import ScenarioError, loads_scenario
from scenarios.runner import run_scenario
from short_flights import takeoff_then


def test_set_param_mid_flight_is_confirmed_by_its_param_value():
    # GF_MAX_HOR_DIST set in the air: the runner's fence radius is what the vehicle confirmed
    text = takeoff_then(
        "set_param",
        '[[steps]]\naction = "set_param"\nname = "GF_MAX_HOR_DIST"\nvalue = 80\n'
        '\n[[steps]]\naction = "set_param"\nname = "MPC_XY_VEL_MAX"\nvalue = 4.5\n'
        '\n[[steps]]\naction = "land"\n'
        '\n[[steps]]\naction = "wait_until"\ncondition = "landed"\ntimeout_s = 30\n',
        time_limit_s=60,
    )
    r = run_scenario(loads_scenario(text))
    assert r.passed, r.failures
    assert r.fence_radius_m == 80.0


def test_set_param_is_refused_for_an_unknown_parameter():
    with pytest.raises(ScenarioError, match="unknown PX4 parameter 'NOT_A_PARAM'"):
        loads_scenario(takeoff_then("bad", '[[steps]]\naction = "set_param"\nname = "NOT_A_PARAM"\nvalue = 1\n'))


def _wait_message(
    op: str, value: float, timeout_s: float = 30, message: str = "GLOBAL_POSITION_INT", field: str = "relative_alt"
) -> str:
    return (
        f'[[steps]]\naction = "wait_message"\nmessage = "{message}"\nfield = "{field}"\nop = "{op}"\n'
        f"value = {value}\ntimeout_s = {timeout_s}\n"
    )


def test_wait_message_waits_for_the_field_to_hold():
    # climbing to 6 m: the step ends (and with it the flight) once relative_alt (mm) shows > 5500
    text = takeoff_then("wait_message", _wait_message(">", 5500), alt_m=6.0, reached_m=1.0, time_limit_s=60)
    r = run_scenario(loads_scenario(text))
    assert r.passed, r.failures
    first_above = next(row[0] for row in r.trace if -row[3] > 5.5)
    assert first_above - 1.0 < r.sim_time_s < first_above + 1.0, (first_above, r.sim_time_s)
    assert 5.0 < -r.trace[-1][3] < 6.2


def test_wait_message_that_never_holds_fails_the_step_with_the_last_value():
    text = takeoff_then("never", _wait_message(">", 50_000, timeout_s=2), time_limit_s=60)
    r = run_scenario(loads_scenario(text))
    assert not r.passed
    assert "steps[4] (wait_message) failed" in r.reason
    assert "GLOBAL_POSITION_INT.relative_alt > 50000: not within 2 s" in r.reason and "last relative_alt =" in r.reason


@pytest.mark.parametrize(
    "kw, key, words",
    [
        ({"message": "NO_SUCH_MESSAGE"}, "message", "unknown MAVLink message"),
        ({"field": "altitude"}, "field", "no numeric field 'altitude'"),
        ({"message": "STATUSTEXT", "field": "text"}, "field", "no numeric field 'text'"),
        ({"op": "~"}, "op", "expected one of > >= < <= == !="),
    ],
)
def test_wait_message_is_refused_when_bad(kw, key, words):
    with pytest.raises(ScenarioError) as e:
        loads_scenario(takeoff_then("bad", _wait_message(kw.pop("op", ">"), 1, **kw)))
    assert f"steps[4].{key}" in str(e.value) and words in str(e.value)

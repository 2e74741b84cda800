"""The step and expectation registries: the README's tables are what the classes render,
every class documents itself, the loader and the runner find every registered kind, and the
scenario side reads PX4's modes from the one mode table (firmware_bridge.autopilot.modes)."""

from __future__ import annotations

import pytest

from firmware_bridge.autopilot.modes import MANUAL_MODES, Mode
from scenarios import ScenarioError, loads_scenario, readme
from scenarios.expectations import EXPECTS, ExpectationKind
from scenarios.expectations import register as register_expectation
from scenarios.ground import MODE_NAMES
from scenarios.keys import MODES
from scenarios.steps import STEPS, StepKind, register
from scenarios.steps.streams import MANUAL_MODE_NAMES


def test_the_readme_tables_are_what_the_registries_render():
    text = readme.README.read_text(encoding="utf-8")
    assert readme.render(text) == text, "scenarios/README.md is out of date: run python -m scenarios.readme"
    assert readme.main(["--check"]) == 0


def test_render_replaces_a_stale_table_and_refuses_missing_markers():
    begin, _ = readme.MARKERS["steps"]
    stale = readme.README.read_text(encoding="utf-8").replace("| `wait_ready` |", "| `wait_ready_old` |")
    assert readme.render(stale) != stale and "wait_ready_old" not in readme.render(stale)
    with pytest.raises(ValueError, match="markers of the steps table"):
        readme.render(stale.replace(begin, ""))


def test_every_step_and_expectation_has_its_readme_row():
    rows = readme.steps_table() + readme.expect_table()
    for action, kind in STEPS.items():
        assert f"`{action}`" in rows
        assert kind.row_with or kind.doc, f"step {action} has no README text"
        assert kind.row_with in ("", *STEPS), f"{action}.row_with names no step"
    for kind_name, kind in EXPECTS.items():
        assert f"| `{kind_name}` |" in rows and kind.doc


def test_a_kind_registers_once():
    with pytest.raises(ValueError, match="registered twice"):

        @register
        class Again(StepKind):
            action = "wait"

    with pytest.raises(ValueError, match="registered twice"):

        @register_expectation
        class AgainToo(ExpectationKind):
            type = "reach"


def test_the_loader_knows_every_registered_step():
    for action in STEPS:
        text = f'[metadata]\nname = "t"\n\n[[steps]]\naction = "{action}"\n'
        try:
            loads_scenario(text)
        except ScenarioError as e:  # missing keys or an order rule, never 'unknown step'
            assert "unknown step" not in str(e), str(e)


def test_the_scenario_side_uses_the_one_mode_table():
    assert tuple(m.short_name for m in Mode) == MODES
    assert {m.custom_mode: m.short_name for m in Mode} == MODE_NAMES
    assert Mode.from_short_name("HOLD") is Mode.AUTO_LOITER and Mode.from_short_name("nope") is None
    assert {Mode.from_short_name(n) for n in MANUAL_MODE_NAMES} == MANUAL_MODES  # manual_sticks' modes
    msg = _refused('[[steps]]\naction = "set_mode"\nmode = "LOITER"\n')
    assert "unknown mode 'LOITER'" in msg and ", ".join(MODES) in msg


def _refused(steps: str) -> str:
    with pytest.raises(ScenarioError) as e:
        loads_scenario(f'[metadata]\nname = "t"\n\n[[steps]]\naction = "wait_ready"\n\n{steps}')
    return str(e.value)

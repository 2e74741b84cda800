"""Regression flights as TOML files, flown through the real MAVLink path in lockstep."""

from .schema import Expectation, Scenario, ScenarioError, Step, load_scenario, loads_scenario

__all__ = [
    "Expectation",
    "Scenario",
    "ScenarioError",
    "Step",
    "load_scenario",
    "loads_scenario",
    "run_scenario",
    "ScenarioResult",
    "check_determinism",
]


def __getattr__(name: str):
    if name in ("run_scenario", "ScenarioResult", "check_determinism"):
        from . import runner

        return getattr(runner, name)
    raise AttributeError(name)

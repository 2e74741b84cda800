"""Scenario steps: one class per action (registry.StepKind), all in STEPS.

Adding a step is one class with @register in a new module of this package (and its test):
the package imports every module in it, and schema.py, the runner's Client and the README's
step table (python -m scenarios.readme) pick the class up.
"""

import importlib
import pkgutil

from .registry import STEPS, StepFailed, StepKind, Ticks, Timeline, param_value, register

# the families first, in the order of the README's table and of the error messages ...
FAMILIES = (
    "vehicle",  # wait_ready, arm, disarm, takeoff, goto
    "mission",  # upload_mission, start_mission
    "flight",  # hold, rtl, land, set_mode
    "params",  # set_param
    "waits",  # wait, wait_until
    "streams",  # offboard_*, manual_*, follow_*
    "faults",
)  # inject_failure, cut_link, restore_link
# ... then every other module of the package, by name
for _name in (*FAMILIES, *sorted(m.name for m in pkgutil.iter_modules(__path__))):
    if _name != "registry":
        importlib.import_module(f"{__name__}.{_name}")

__all__ = ["FAMILIES", "STEPS", "StepFailed", "StepKind", "Ticks", "Timeline", "param_value", "register"]

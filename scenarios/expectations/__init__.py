"""Scenario expectations: one class per type (registry.ExpectationKind), all in EXPECTS;
`evaluate` gives an expectation's verdict on a flown ScenarioResult.

Adding an expectation is one class with @register in a new module of this package (and its test).
"""

import importlib
import pkgutil

from .registry import EXPECTS, TRACE_FIELDS, ExpectationKind, evaluate, register

# the families first, in the order of the README's table and of the error messages ...
FAMILIES = (
    "motion",  # reach, altitude_band, max_tilt_deg, max_speed_m_s, land_near_home
    "record",  # final_disarmed, mission_finished, statustext_seen, modes_sequence, failsafe
    "limits",
)  # inside_fence, battery_above, crash_detected
# ... then every other module of the package, by name
for _name in (*FAMILIES, *sorted(m.name for m in pkgutil.iter_modules(__path__))):
    if _name != "registry":
        importlib.import_module(f"{__name__}.{_name}")

__all__ = ["EXPECTS", "FAMILIES", "TRACE_FIELDS", "ExpectationKind", "evaluate", "register"]

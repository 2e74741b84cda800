"""Scenario steps: one class per action (registry.StepKind), one module per family, all in STEPS.

Adding a step is one class with @register in a module imported here (and its test); schema.py,
the runner's Client and the README's step table (python -m scenarios.readme) pick it up.
"""

# the families register in this order, the order of the README's table and of the error messages
from . import vehicle  # noqa: F401  (wait_ready, arm, disarm, takeoff, goto)
from . import mission  # noqa: F401  (upload_mission, start_mission)
from . import flight  # noqa: F401  (hold, rtl, land, set_mode)
from . import params  # noqa: F401  (set_param)
from . import waits  # noqa: F401  (wait, wait_until)
from . import streams  # noqa: F401  (offboard_*, manual_*)
from . import faults  # noqa: F401  (inject_failure, cut_link, restore_link)
from .registry import STEPS, StepFailed, StepKind, Ticks, Timeline, param_value, register

__all__ = ["STEPS", "StepFailed", "StepKind", "Ticks", "Timeline", "param_value", "register"]

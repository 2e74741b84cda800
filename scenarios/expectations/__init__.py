"""Scenario expectations: one class per type (registry.ExpectationKind), one module per family,
all in EXPECTS; `evaluate` gives an expectation's verdict on a flown ScenarioResult."""

# the families register in this order, the order of the README's table and of the error messages
from . import motion  # noqa: F401  (reach, altitude_band, max_tilt_deg, max_speed_m_s, land_near_home)
from . import record  # noqa: F401  (final_disarmed, mission_finished, statustext_seen, modes_sequence, failsafe)
from . import limits  # noqa: F401  (inside_fence, battery_above, crash_detected)
from .record import failsafes
from .registry import EXPECTS, TRACE_FIELDS, ExpectationKind, evaluate, register

__all__ = ["EXPECTS", "TRACE_FIELDS", "ExpectationKind", "evaluate", "failsafes", "register"]

"""The expectation table: one class per `[[expect]] type`, registered with @register.

An expectation class carries its keys (TOML schema) and their checks (`check`, `complete` for
defaults that come from the rest of the scenario), its verdict on the flight record (`verdict`:
the truth trace, the modes and STATUSTEXTs the ground station recorded) and its row of the
README's expectation table (`doc_keys`, `doc`). schema.py parses with EXPECTS, the runner
evaluates with `evaluate`, scenarios.readme renders the table.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from sitl.strict_toml import Table

from ..keys import Keys, read_keys
from ..results import CheckResult, ScenarioResult

if TYPE_CHECKING:
    from ..schema import Expectation, Scenario
    from ..steps import Timeline

# trace row layout (indices are used by the expectations and plots): truth, then the autopilot's
# position setpoint (NaN where free) and the pack's remaining charge (0..1, NaN without a battery)
TRACE_FIELDS = (
    "t_s",
    "north_m",
    "east_m",
    "down_m",
    "vn_m_s",
    "ve_m_s",
    "vd_m_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "on_ground",
    "sp_north_m",
    "sp_east_m",
    "sp_down_m",
    "battery_remaining",
)


class ExpectationKind:
    """One expectation type. Subclasses set the class attributes and override `verdict`."""

    type: ClassVar[str]
    keys: ClassVar[Keys] = {}
    doc_keys: ClassVar[str] = ""  # README: the keys column
    doc: ClassVar[str] = ""  # README: the 'passes when' column
    crash_is_outcome: ClassVar[bool] = False  # a crash is what the scenario expects, not a failure

    def parse(self, t: Table) -> dict[str, Any]:
        a = read_keys(t, self.keys)
        t.done()
        if "radius_m" in a and a["radius_m"] is not None and a["radius_m"] <= 0:
            raise t.fail("radius_m", "expected a radius > 0 m")
        a = self.check(t, a)
        for key in ("from_s", "to_s", "by_s"):
            if a.get(key) is not None and a[key] < 0:
                raise t.fail(key, f"expected a time >= 0 s, got {a[key]!r}")
        if a.get("to_s") is not None and a["to_s"] < a.get("from_s", 0.0):
            raise t.fail("to_s", "expected to_s >= from_s")
        return a

    def check(self, t: Table, a: dict[str, Any]) -> dict[str, Any]:
        """Checks across the keys; may return resolved values (same keys, same order)."""
        return a

    def complete(self, e: Expectation, tl: Timeline) -> Expectation:
        """The expectation with defaults that depend on the scenario's steps filled in."""
        return e

    def verdict(self, e: Expectation, result: ScenarioResult, sc: Scenario) -> CheckResult:
        raise NotImplementedError


EXPECTS: dict[str, ExpectationKind] = {}


def register(cls: type[ExpectationKind]) -> type[ExpectationKind]:
    """Class decorator: add the expectation type to EXPECTS (README order)."""
    if cls.type in EXPECTS:
        raise ValueError(f"expectation {cls.type!r} registered twice")
    EXPECTS[cls.type] = cls()
    return cls


def evaluate(e: Expectation, result: ScenarioResult, sc: Scenario) -> CheckResult:
    kind = EXPECTS.get(e.type)
    if kind is None:
        return CheckResult(e.describe(), False, f"unknown expectation {e.type!r}")
    return kind.verdict(e, result, sc)


# ---------------------------------------------------------------------------- trace helpers
def window(trace: list[tuple], e: Expectation) -> list[tuple]:
    """The samples between the expectation's from_s and to_s."""
    t0 = e.get("from_s", 0.0) or 0.0
    t1 = e.get("to_s")
    return [r for r in trace if r[0] >= t0 and (t1 is None or r[0] <= t1)]


def where(r: tuple) -> tuple[float, float, float]:
    return (r[1], r[2], r[3])


def row_at(trace: list[tuple], t_s: float) -> tuple | None:
    """The last trace sample at or before t_s (the first one if none)."""
    best = None
    for r in trace:
        if r[0] > t_s:
            break
        best = r
    return best if best is not None else (trace[0] if trace else None)


def where_at(trace: list[tuple], t_s: float | None) -> tuple[float, float, float] | None:
    r = row_at(trace, t_s) if t_s is not None else None
    return where(r) if r is not None else None

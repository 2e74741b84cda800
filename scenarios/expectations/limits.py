"""Expectations on limits and outcomes: inside_fence, battery_above, crash_detected."""

from __future__ import annotations

import math
from typing import ClassVar

from ..keys import REQ, Keys, ScenarioError, in_range
from ..results import CheckResult
from .registry import ExpectationKind, register, where, where_at, window


@register
class InsideFence(ExpectationKind):
    type = "inside_fence"
    keys: ClassVar[Keys] = {
        "radius_m": ("number", None),
        "max_alt_m": ("number", None),
        "margin_m": ("number", 0.0),
        "from_s": ("number", 0.0),
        "to_s": ("number", None),
    }
    doc_keys = (
        "`radius_m` (unset: the scenario's GF_MAX_HOR_DIST, which must then be > 0), `max_alt_m` "
        "(unset: GF_MAX_VER_DIST when > 0, else not checked), `margin_m` (0), `from_s` (0), `to_s` (end)"
    )
    doc = (
        "the truth never went farther than `radius_m + margin_m` from home horizontally, nor higher than "
        "`max_alt_m + margin_m`"
    )

    def check(self, t, a):
        if a["margin_m"] < 0:
            raise t.fail("margin_m", f"expected a margin >= 0 m, got {a['margin_m']!r}")
        if a["max_alt_m"] is not None and a["max_alt_m"] <= 0:
            raise t.fail("max_alt_m", "expected an altitude > 0 m")
        return a

    def complete(self, e, tl):
        """The fence from the scenario's GF_MAX_HOR_DIST / GF_MAX_VER_DIST where the keys are unset."""
        a = dict(e.args)
        if a["radius_m"] is None:
            r = tl.param("GF_MAX_HOR_DIST", before=False)
            if r is None or r <= 0:
                raise ScenarioError(
                    f"{tl.source}: {e.where}.radius_m: expected radius_m, or GF_MAX_HOR_DIST > 0 "
                    f"set in [vehicle] params or a set_param step"
                )
            a["radius_m"] = float(r)
        if a["max_alt_m"] is None:
            v = tl.param("GF_MAX_VER_DIST", before=False)
            a["max_alt_m"] = float(v) if v is not None and v > 0 else None
        return type(e)(e.type, tuple((k, a[k]) for k, _ in e.args), e.where)

    def verdict(self, e, result, sc) -> CheckResult:
        desc = e.describe()
        rows = window(result.trace, e)
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        radius, top, margin = e.get("radius_m"), e.get("max_alt_m"), e.get("margin_m")

        def outside(r: tuple) -> float:
            over = math.hypot(r[1], r[2]) - radius
            return max(over, -r[3] - top) if top is not None else over

        worst = max(rows, key=outside)
        excess = outside(worst)
        dist = math.hypot(worst[1], worst[2])
        detail = (
            f"farthest {dist:.2f} m from home, altitude {-worst[3]:.2f} m at t={worst[0]:.1f} s: "
            + (f"{excess:.2f} m outside" if excess > 0 else "inside")
            + f" (fence {radius:g} m"
            + (f", {top:g} m up" if top is not None else "")
            + f", margin {margin:g} m)"
        )
        return CheckResult(desc, excess <= margin, detail, worst[0], where(worst))


@register
class BatteryAbove(ExpectationKind):
    type = "battery_above"
    keys: ClassVar[Keys] = {"value": ("number", REQ), "from_s": ("number", 0.0), "to_s": ("number", None)}
    doc_keys = "`value` (required, 0..1), `from_s` (0), `to_s` (end)"
    doc = "the pack's true state of charge (the trace's `battery_remaining`) never went below it"

    def check(self, t, a):
        in_range(t, "value", a["value"], 0.0, 1.0, "a charge fraction in 0..1")
        return a

    def verdict(self, e, result, sc) -> CheckResult:
        desc = e.describe()
        rows = [r for r in window(result.trace, e) if len(r) > 14 and r[14] == r[14]]
        if not rows:
            return CheckResult(desc, False, "no battery charge in the trace (an ideal supply?)")
        low = min(rows, key=lambda r: r[14])
        return CheckResult(
            desc, low[14] >= e.get("value"), f"lowest {low[14]:.3f} at t={low[0]:.1f} s", low[0], where(low)
        )


@register
class CrashDetected(ExpectationKind):
    type = "crash_detected"
    keys: ClassVar[Keys] = {"from_s": ("number", 0.0), "by_s": ("number", None)}
    doc_keys = "`from_s` (0), `by_s` (unset)"
    doc = "the vehicle crashed, between `from_s` and `by_s`"
    crash_is_outcome = True

    def verdict(self, e, result, sc) -> CheckResult:
        desc, by = e.describe(), e.get("by_s")
        t = result.crash_t_s
        if not result.crashed or t is None:
            return CheckResult(desc, False, "no crash", result.sim_time_s)
        ok = t >= e.get("from_s") and (by is None or t <= by)
        return CheckResult(
            desc,
            ok,
            f"crashed at t={t:.1f} s ({result.crash_detail}); the flight stopped there",
            t,
            where_at(result.trace, t),
        )

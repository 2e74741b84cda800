"""Expectations on the truth trace's motion: reach, altitude_band, max_tilt_deg, max_speed_m_s, land_near_home."""

from __future__ import annotations

import math
from typing import ClassVar

from ..keys import REQ, Keys
from ..results import CheckResult
from .registry import ExpectationKind, register, where, window

_WINDOW = {"from_s": ("number", 0.0), "to_s": ("number", None)}


@register
class Reach(ExpectationKind):
    type = "reach"
    keys: ClassVar[Keys] = {
        "north_m": ("number", REQ),
        "east_m": ("number", REQ),
        "alt_m": ("number", None),
        "radius_m": ("number", 2.0),
        "by_s": ("number", None),
    }
    doc_keys = (
        "`north_m`, `east_m` (required), `alt_m` (unset: horizontal only), `radius_m` (2), `by_s` (unset: any time)"
    )
    doc = "the vehicle came within `radius_m` of the point"

    def verdict(self, e, result, sc) -> CheckResult:
        desc, by = e.describe(), e.get("by_s")
        n0, e0, alt = e.get("north_m"), e.get("east_m"), e.get("alt_m")
        best, closest = math.inf, None
        for r in result.trace:
            if by is not None and r[0] > by:
                break
            d2 = (r[1] - n0) ** 2 + (r[2] - e0) ** 2 + ((-r[3] - alt) ** 2 if alt is not None else 0.0)
            if d2 < best:
                best, closest = d2, r
            if d2 <= e.get("radius_m") ** 2:
                return CheckResult(desc, True, f"within {math.sqrt(d2):.2f} m at t={r[0]:.1f} s", r[0], where(r))
        when = closest[0] if closest is not None else None
        return CheckResult(
            desc,
            False,
            f"closest {math.sqrt(best):.2f} m"
            + (f" at t={when:.1f} s" if when else "")
            + f", radius {e.get('radius_m'):g} m"
            + (f", by {by:g} s" if by is not None else ""),
            when,
            where(closest) if closest is not None else None,
        )


@register
class AltitudeBand(ExpectationKind):
    type = "altitude_band"
    keys: ClassVar[Keys] = {"min_m": ("number", REQ), "max_m": ("number", REQ), **_WINDOW}
    doc_keys = "`min_m`, `max_m` (required), `from_s` (0), `to_s` (end)"
    doc = "the altitude above home stayed within [min, max] in the window"

    def check(self, t, a):
        if a["min_m"] > a["max_m"]:
            raise t.fail("max_m", "expected max_m >= min_m")
        return a

    def verdict(self, e, result, sc) -> CheckResult:
        desc = e.describe()
        rows = window(result.trace, e)
        bad = [r for r in rows if not e.get("min_m") <= -r[3] <= e.get("max_m")]
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        if bad:
            worst = max(bad, key=lambda r: max(e.get("min_m") + r[3], -r[3] - e.get("max_m")))
            return CheckResult(
                desc,
                False,
                f"altitude {-worst[3]:.2f} m at t={worst[0]:.1f} s ({len(bad)} of {len(rows)} samples outside)",
                worst[0],
                where(worst),
            )
        lo, hi = min(-r[3] for r in rows), max(-r[3] for r in rows)
        return CheckResult(desc, True, f"altitude {lo:.2f}..{hi:.2f} m")


class _Peak(ExpectationKind):
    """The peak of a per-sample value in the window must not exceed `value`."""

    unit = ""

    def sample(self, r: tuple) -> float:
        raise NotImplementedError

    def verdict(self, e, result, sc) -> CheckResult:
        desc = e.describe()
        rows = window(result.trace, e)
        if not rows:
            return CheckResult(desc, False, "no samples in the window")
        peak, when, i = max((self.sample(r), r[0], i) for i, r in enumerate(rows))
        return CheckResult(
            desc, peak <= e.get("value"), f"peak {peak:.2f} {self.unit} at t={when:.1f} s", when, where(rows[i])
        )


@register
class MaxTilt(_Peak):
    type = "max_tilt_deg"
    keys: ClassVar[Keys] = {"value": ("number", REQ), **_WINDOW}
    doc_keys = "`value` (required, degrees), `from_s` (0), `to_s` (end)"
    doc = "the tilt (angle of body z from vertical) never exceeded it"
    unit = "deg"

    def sample(self, r: tuple) -> float:
        return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r[7]) * math.cos(r[8])))))


@register
class MaxSpeed(_Peak):
    type = "max_speed_m_s"
    keys: ClassVar[Keys] = {"value": ("number", REQ), **_WINDOW}
    doc_keys = "`value` (required), `from_s` (0), `to_s` (end)"
    doc = "the 3-D ground speed never exceeded it"
    unit = "m/s"

    def sample(self, r: tuple) -> float:
        return math.sqrt(r[4] ** 2 + r[5] ** 2 + r[6] ** 2)


@register
class LandNearHome(ExpectationKind):
    type = "land_near_home"
    keys: ClassVar[Keys] = {"radius_m": ("number", 2.0), "by_s": ("number", None)}
    doc_keys = "`radius_m` (2), `by_s` (unset)"
    doc = "on the ground at the end, after having flown, within `radius_m` of home horizontally, touched down by `by_s`"

    def verdict(self, e, result, sc) -> CheckResult:
        desc, by, trace = e.describe(), e.get("by_s"), result.trace
        if not trace or not trace[-1][10]:
            return CheckResult(
                desc,
                False,
                "not on the ground at the end",
                trace[-1][0] if trace else None,
                where(trace[-1]) if trace else None,
            )
        i = len(trace) - 1
        while i > 0 and trace[i - 1][10]:
            i -= 1
        if i == 0:
            return CheckResult(desc, False, "never took off")
        r = trace[-1]
        dist = math.hypot(r[1], r[2])
        landed_t = trace[i][0]
        ok = dist <= e.get("radius_m") and (by is None or landed_t <= by)
        return CheckResult(desc, ok, f"landed {dist:.2f} m from home at t={landed_t:.1f} s", landed_t, where(r))

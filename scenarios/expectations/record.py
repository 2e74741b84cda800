"""Expectations on what the ground station recorded: final_disarmed, mission_finished,
statustext_seen, modes_sequence, failsafe."""

from __future__ import annotations

from collections.abc import Iterator
from typing import ClassVar

from ..keys import REQ, Keys
from ..results import CheckResult
from .registry import ExpectationKind, register, where_at

# the autopilot's failsafe actions (firmware_bridge.autopilot.failsafe.Action), as expectations name them
FAILSAFE_ACTIONS = ("ANY", "WARN", "HOLD", "RTL", "LAND", "TERMINATE", "DISARM", "POSCTL", "ALTCTL", "MANUAL")


def failsafes(statustexts: list[tuple[float, str]]) -> list[tuple[float, str, str]]:
    """(t_s, reason, ACTION) of the autopilot's failsafe STATUSTEXTs: 'Failsafe: <reason>, <action>'
    and 'Failsafe warning: <reason>' (action WARN)."""
    out = []
    for t, text in statustexts:
        if text.startswith("Failsafe warning: "):
            out.append((t, text.removeprefix("Failsafe warning: "), "WARN"))
        elif text.startswith("Failsafe: "):
            reason, _, action = text.removeprefix("Failsafe: ").rpartition(", ")
            out.append((t, reason, action.upper()))
    return out


@register
class FinalDisarmed(ExpectationKind):
    type = "final_disarmed"
    doc = "the last HEARTBEAT shows disarmed"

    def verdict(self, e, result, sc) -> CheckResult:
        desc, gcs = e.describe(), getattr(result, "_gcs", None)
        if gcs is None or "HEARTBEAT" not in gcs.last:
            return CheckResult(desc, False, "no HEARTBEAT received", result.sim_time_s)
        armed = gcs.armed()
        return CheckResult(
            desc, not armed, "still armed" if armed else "disarmed", result.sim_time_s if armed else None
        )


@register
class MissionFinished(ExpectationKind):
    type = "mission_finished"
    keys: ClassVar[Keys] = {"by_s": ("number", None)}
    doc_keys = "`by_s` (unset)"
    doc = "MISSION_CURRENT reported MISSION_STATE_COMPLETE (by `by_s`)"

    def verdict(self, e, result, sc) -> CheckResult:
        desc, by, gcs = e.describe(), e.get("by_s"), getattr(result, "_gcs", None)
        t = gcs.mission_complete_t if gcs is not None else None
        if t is None:
            return CheckResult(desc, False, "MISSION_CURRENT never reported MISSION_STATE_COMPLETE")
        return CheckResult(desc, by is None or t <= by, f"complete at t={t:.1f} s", t, where_at(result.trace, t))


@register
class StatustextSeen(ExpectationKind):
    type = "statustext_seen"
    keys: ClassVar[Keys] = {"text": ("text", REQ), "by_s": ("number", None)}
    doc_keys = "`text` (required; substring, case-insensitive), `by_s` (unset)"
    doc = "a STATUSTEXT contained it"

    def verdict(self, e, result, sc) -> CheckResult:
        desc, by = e.describe(), e.get("by_s")
        want = e.get("text").lower()
        for t, text in result.statustexts:
            if want in text.lower() and (by is None or t <= by):
                return CheckResult(desc, True, f"{text!r} at t={t:.1f} s", t, where_at(result.trace, t))
        return CheckResult(desc, False, f"not seen; texts: {[x for _, x in result.statustexts][-5:]}", by)


@register
class ModesSequence(ExpectationKind):
    type = "modes_sequence"
    keys: ClassVar[Keys] = {"modes": ("modes", REQ)}
    doc_keys = "`modes` (required, list of mode names)"
    doc = "the modes from HEARTBEAT custom_mode, repeats collapsed, contain the list in order (others may come between)"

    def verdict(self, e, result, sc) -> CheckResult:
        want = list(e.get("modes"))
        it: Iterator[str] = iter(result.modes)
        missing = next((m for m in want if not any(x == m for x in it)), None)
        return CheckResult(
            e.describe(),
            missing is None,
            f"modes {' > '.join(result.modes)}" + (f"; {missing} missing from {' > '.join(want)}" if missing else ""),
        )


@register
class Failsafe(ExpectationKind):
    type = "failsafe"
    keys: ClassVar[Keys] = {
        "action": ("text", "ANY"),
        "reason": ("text", ""),
        "happens": ("bool", True),
        "from_s": ("number", 0.0),
        "to_s": ("number", None),
    }
    doc_keys = (
        f'`action` (`ANY`; `{" ".join(FAILSAFE_ACTIONS[1:])}`, any case), `reason` (`""`; substring, '
        "case-insensitive, e.g. `data link`, `battery critical`, `geofence`, `no position estimate`, "
        "`offboard`), `happens` (true), `from_s` (0), `to_s` (end)"
    )
    doc = (
        "`happens = true`: a failsafe matching the action and reason was announced in the window; `false`: "
        "none was (with `ANY`: no failsafe at all, warnings included)"
    )

    def check(self, t, a):
        action = a["action"].upper()
        if action not in FAILSAFE_ACTIONS:
            raise t.fail(
                "action", f"unknown failsafe action {a['action']!r}; expected one of {', '.join(FAILSAFE_ACTIONS)}"
            )
        return {**a, "action": action}

    def verdict(self, e, result, sc) -> CheckResult:
        desc = e.describe()
        t0, t1 = e.get("from_s"), e.get("to_s")
        action, reason = e.get("action"), e.get("reason").lower()
        seen = failsafes(result.statustexts)
        hits = [
            (t, why, act)
            for t, why, act in seen
            if t >= t0 and (t1 is None or t <= t1) and (action == "ANY" or act == action) and reason in why.lower()
        ]
        listed = "; ".join(f"{why}, {act} at t={t:.1f} s" for t, why, act in seen) or "none"
        if hits:
            t, why, act = hits[0]
            return CheckResult(desc, e.get("happens"), f"{why}, {act} at t={t:.1f} s", t, where_at(result.trace, t))
        return CheckResult(desc, not e.get("happens"), f"no matching failsafe; failsafes seen: {listed}")

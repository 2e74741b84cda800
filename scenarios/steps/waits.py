"""Steps that only wait: wait (a time) and wait_until (a condition on the received telemetry)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from ..keys import MODES, REQ, Keys
from .registry import StepFailed, StepKind, Ticks, register

_COND_RE = re.compile(
    r"^\s*(?:(landed|in_air|armed|disarmed|mission_finished)"
    r"|mode\s*==\s*([A-Z_]+)"
    r"|altitude\s*(>|<|above|below)\s*(-?[0-9.]+)"
    r"|time\s*>=?\s*([0-9.]+))\s*$"
)


@dataclass(frozen=True)
class Condition:
    kind: str  # landed, in_air, armed, disarmed, mission_finished, mode, altitude_above, altitude_below, time
    mode: str = ""
    value_m: float = 0.0

    def __str__(self) -> str:
        if self.kind == "mode":
            return f"mode == {self.mode}"
        if self.kind.startswith("altitude"):
            return f"altitude {self.kind.split('_')[1]} {self.value_m:g} m"
        if self.kind == "time":
            return f"time >= {self.value_m:g} s"
        return self.kind

    def holds(self, gcs) -> bool:
        """On the ground station's live view (scenarios.ground.GroundStation)."""
        if self.kind == "landed":
            return gcs.landed_state() == mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.kind == "in_air":
            return gcs.landed_state() == mavlink.MAV_LANDED_STATE_IN_AIR
        if self.kind == "armed":
            return "HEARTBEAT" in gcs.last and gcs.armed()
        if self.kind == "disarmed":
            return "HEARTBEAT" in gcs.last and not gcs.armed()
        if self.kind == "mission_finished":
            return gcs.mission_complete_live
        if self.kind == "mode":
            return gcs.mode() == self.mode
        if self.kind == "time":
            return gcs.t_s >= self.value_m
        alt = gcs.rel_alt_m()
        if alt is None:
            return False
        return alt > self.value_m if self.kind == "altitude_above" else alt < self.value_m


def parse_condition(text: str) -> Condition | None:
    m = _COND_RE.match(text)
    if m is None:
        return None
    if m.group(1):
        return Condition(m.group(1))
    if m.group(2):
        return Condition("mode", mode=m.group(2)) if m.group(2) in MODES else None
    if m.group(5):
        try:
            return Condition("time", value_m=float(m.group(5)))  # value: seconds of simulated time
        except ValueError:
            return None
    try:
        v = float(m.group(4))
    except ValueError:
        return None
    return Condition("altitude_above" if m.group(3) in (">", "above") else "altitude_below", value_m=v)


@register
class Wait(StepKind):
    action = "wait"
    keys: ClassVar[Keys] = {"s": ("number", REQ)}
    doc_keys = "`s` (required)"
    doc = "nothing for `s` seconds"
    silent = True

    def run(self, client, step) -> Ticks:
        end = client.t_us + round(step.get("s") * 1e6)
        while client.t_us < end:
            yield


@register
class WaitUntil(StepKind):
    action = "wait_until"
    keys: ClassVar[Keys] = {"condition": ("text", REQ), "timeout_s": ("number", 60.0)}
    doc_keys = "`condition` (required), `timeout_s` (60)"
    doc = "polls the received telemetry each control tick"
    silent = True

    def check(self, t, a, base):
        cond = parse_condition(a["condition"])
        if cond is None:
            raise t.fail(
                "condition",
                "expected landed, in_air, armed, disarmed, mission_finished, "
                f"'mode == NAME', 'altitude > M' / 'altitude < M' or 'time >= S', "
                f"got {a['condition']!r}",
            )
        return {**a, "condition": cond}

    def run(self, client, step) -> Ticks:
        cond: Condition = step.get("condition")
        deadline = client.t_us + round(step.get("timeout_s") * 1e6)
        while not client.gcs.holds(cond):
            if client.t_us >= deadline:
                raise StepFailed(f"wait_until {cond}: not within {step.get('timeout_s'):g} s ({client.gcs.summary()})")
            yield

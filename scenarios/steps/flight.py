"""Steps that change what the vehicle flies: hold, rtl, land, set_mode."""

from __future__ import annotations

from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from ..keys import MODES, REQ, Keys
from .registry import StepKind, Ticks, register


@register
class Hold(StepKind):
    action = "hold"
    doc = "DO_SET_MODE Hold"

    def run(self, client, step) -> Ticks:
        yield from client.set_mode("HOLD")


@register
class Rtl(StepKind):
    action = "rtl"
    doc = "NAV_RETURN_TO_LAUNCH"

    def run(self, client, step) -> Ticks:
        yield from client.command("rtl", mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, ())


@register
class Land(StepKind):
    action = "land"
    doc = "NAV_LAND"

    def run(self, client, step) -> Ticks:
        yield from client.command("land", mavlink.MAV_CMD_NAV_LAND, ())


@register
class SetMode(StepKind):
    action = "set_mode"
    keys: ClassVar[Keys] = {"mode": ("text", REQ)}
    doc_keys = "`mode` (required)"
    doc = f"DO_SET_MODE; one of `{' '.join(MODES)}`"

    def check(self, t, a, base):
        if a["mode"] not in MODES:
            raise t.fail("mode", f"unknown mode {a['mode']!r}; expected one of {', '.join(MODES)}")
        return a

    def run(self, client, step) -> Ticks:
        yield from client.set_mode(step.get("mode"))

"""set_param: a PX4 parameter set mid-flight, confirmed by its PARAM_VALUE."""

from __future__ import annotations

from typing import ClassVar

from ..keys import REQ, Keys, check_param
from .registry import StepKind, Ticks, register


@register
class SetParam(StepKind):
    action = "set_param"
    keys: ClassVar[Keys] = {"name": ("text", REQ), "value": ("any", REQ)}
    doc_keys = "`name`, `value` (required)"
    doc = "PARAM_SET, then PARAM_VALUE must show the value (INT32 byte-wise)"

    def check(self, t, a, base):
        check_param(t, a["name"], a["value"], "name")
        return a

    def run(self, client, step) -> Ticks:
        yield from client.set_param(step.get("name"), step.get("value"))

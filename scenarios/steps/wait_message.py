"""wait_message: wait until a field of a MAVLink message the vehicle sends satisfies a comparison."""

from __future__ import annotations

import operator
from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from ..keys import REQ, Keys
from .registry import StepFailed, StepKind, Ticks, register

OPS = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le, "==": operator.eq, "!=": operator.ne}
MESSAGES = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}  # the common dialect's, by name
NUMERIC = frozenset(
    {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t", "float", "double"}
)


def _numeric_fields(cls) -> list[str]:
    return [
        name for name, kind, n in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths) if kind in NUMERIC and n == 0
    ]


@register
class WaitMessage(StepKind):
    action = "wait_message"
    keys: ClassVar[Keys] = {
        "message": ("text", REQ),
        "field": ("text", REQ),
        "op": ("text", REQ),
        "value": ("any", REQ),
        "timeout_s": ("number", 60.0),
    }
    doc_keys = (
        "`message`, `field` (required: a MAVLink message of the common dialect and one of its numeric "
        f"fields), `op` (required: `{' '.join(OPS)}`), `value` (required, in the field's MAVLink units, "
        "e.g. mm for GLOBAL_POSITION_INT's relative_alt), `timeout_s` (60)"
    )
    doc = (
        "until `message.field op value` holds on the last message of that name received, or one received "
        "after it; polled each control tick"
    )
    silent = True

    def check(self, t, a, base):
        cls = MESSAGES.get(a["message"])
        if cls is None:
            raise t.fail(
                "message", f"unknown MAVLink message {a['message']!r} (a common dialect name, e.g. GLOBAL_POSITION_INT)"
            )
        fields = _numeric_fields(cls)
        if a["field"] not in fields:
            raise t.fail(
                "field", f"{a['message']} has no numeric field {a['field']!r}; expected one of {', '.join(fields)}"
            )
        if a["op"] not in OPS:
            raise t.fail("op", f"expected one of {' '.join(OPS)}, got {a['op']!r}")
        return a

    def run(self, client, step) -> Ticks:
        name, field, value = step.get("message"), step.get("field"), step.get("value")
        op = OPS[step.get("op")]

        def holds(m) -> bool:
            return m.get_type() == name and op(getattr(m, field), value)

        gcs = client.gcs
        gcs.watch({name})  # every one that comes goes to the inbox, not only the latest to the live view
        gcs.inbox.clear()  # from here on: the latest message, then every one that comes
        last = gcs.last.get(name)
        if last is not None and holds(last):
            return
        timeout_s = step.get("timeout_s")
        if (yield from client._wait_for(holds, round(timeout_s * 1e6))) is None:
            seen = gcs.last.get(name)
            got = f"last {field} = {getattr(seen, field)!r}" if seen is not None else f"no {name} received"
            raise StepFailed(
                f"wait_message {name}.{field} {step.get('op')} {value:g}: not within {timeout_s:g} s "
                f"({got}; {gcs.summary()})"
            )

"""Failure steps: inject_failure (MAV_CMD_INJECT_FAILURE) and the link cut (cut_link, restore_link)."""

from __future__ import annotations

from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from sitl.airframe import MAX_ROTORS

from ..keys import REQ, Keys
from .registry import StepKind, Ticks, register

# MAV_CMD_INJECT_FAILURE p1 / p2 (MAVLink FAILURE_UNIT / FAILURE_TYPE) that the simulator applies
FAILURE_UNITS = {"gyro": 0, "accel": 1, "mag": 2, "baro": 3, "gps": 4, "motor": 101}
FAILURE_TYPES = {"ok": 0, "off": 1, "stuck": 2}
MOTORS = MAX_ROTORS  # motor instances 1..n (0: all); checked against the airframe's n (schema.check_airframe)


@register
class InjectFailure(StepKind):
    action = "inject_failure"
    keys: ClassVar[Keys] = {"unit": ("text", REQ), "type": ("text", "off"), "instance": ("integer", 0)}
    doc_keys = (
        "`unit` (required: `gps gyro accel mag baro motor`), `type` (`off`; `off stuck ok`, motors "
        "`off ok`), `instance` (0: all; motors 1..n in the airframe's (PX4's) order, n its rotor count)"
    )
    doc = (
        "COMMAND_LONG INJECT_FAILURE (MAVSDK's `failure.inject`): p1 FAILURE_UNIT, p2 FAILURE_TYPE, p3 "
        "instance; the vehicle's FaultInjector applies it to the simulated sensor or motor"
    )

    def check(self, t, a, base):
        unit, kind, instance = a["unit"], a["type"], a["instance"]
        if unit not in FAILURE_UNITS:
            raise t.fail(
                "unit", f"unknown or unsimulated failure unit {unit!r}; expected one of {', '.join(FAILURE_UNITS)}"
            )
        if kind not in FAILURE_TYPES:
            raise t.fail(
                "type", f"unknown or unsimulated failure type {kind!r}; expected one of {', '.join(FAILURE_TYPES)}"
            )
        if unit == "motor" and kind == "stuck":
            raise t.fail("type", "a motor can only be failed 'off' or restored 'ok'")
        hi = MOTORS if unit == "motor" else 255
        if not 0 <= instance <= hi:
            raise t.fail("instance", f"expected an instance in 0..{hi} (0: all), got {instance!r}")
        return a

    def on_timeline(self, tl, st) -> None:
        if tl.param("SYS_FAILURE_EN") != 1:
            raise tl.fail(
                st,
                "inject_failure needs SYS_FAILURE_EN = 1 (the vehicle refuses "
                "MAV_CMD_INJECT_FAILURE otherwise, as PX4): set it in [vehicle] params",
            )

    def run(self, client, step) -> Ticks:
        unit, kind = step.get("unit"), step.get("type")
        yield from client.command(
            f"inject_failure {unit} {kind}",
            mavlink.MAV_CMD_INJECT_FAILURE,
            (FAILURE_UNITS[unit], FAILURE_TYPES[kind], step.get("instance")),
        )


@register
class CutLink(StepKind):
    action = "cut_link"
    doc = "the ground station goes silent and deaf (below), then back"
    silent = True

    def on_timeline(self, tl, st) -> None:
        if tl.state.get("cut"):
            raise tl.fail(st, "the link is already cut")
        tl.state["cut"] = True

    def run(self, client, step) -> Ticks:
        client.gcs.cut = True
        return
        yield


@register
class RestoreLink(StepKind):
    action = "restore_link"
    row_with = "cut_link"
    silent = True

    def on_timeline(self, tl, st) -> None:
        if not tl.state.get("cut"):
            raise tl.fail(st, "restore_link without a cut_link before it")
        tl.state["cut"] = False

    def run(self, client, step) -> Ticks:
        client.gcs.cut = False
        return
        yield

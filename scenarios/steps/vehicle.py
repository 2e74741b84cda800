"""Steps that command the vehicle: wait_ready, arm, disarm, takeoff, goto."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink

from ..keys import NAN, REQ, Keys, position_given
from .registry import StepFailed, StepKind, Ticks, register


@register
class WaitReady(StepKind):
    action = "wait_ready"
    keys: ClassVar[Keys] = {"timeout_s": ("number", 60.0)}
    doc_keys = "`timeout_s` (60)"
    doc = "until HEARTBEAT, HOME_POSITION, GLOBAL_POSITION_INT and a 3D GPS fix are seen"
    silent = True

    def run(self, client, step) -> Ticks:
        deadline = client.t_us + round(step.get("timeout_s") * 1e6)
        while not self.ready(client.gcs.last):
            if client.t_us >= deadline:
                raise StepFailed(f"wait_ready: not ready within {step.get('timeout_s'):g} s ({client.gcs.summary()})")
            yield

    @staticmethod
    def ready(g: Mapping[str, Any]) -> bool:
        gps = g.get("GPS_RAW_INT")
        return (
            "HEARTBEAT" in g
            and "HOME_POSITION" in g
            and "GLOBAL_POSITION_INT" in g
            and gps is not None
            and gps.fix_type >= 3
        )


@register
class Arm(StepKind):
    action = "arm"
    doc = "COMMAND_LONG COMPONENT_ARM_DISARM"

    def run(self, client, step) -> Ticks:
        yield from client.command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))


@register
class Disarm(StepKind):
    action = "disarm"
    row_with = "arm"

    def run(self, client, step) -> Ticks:
        yield from client.command("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,))


@register
class Takeoff(StepKind):
    action = "takeoff"
    keys: ClassVar[Keys] = {"alt_m": ("number", NAN)}
    doc_keys = "`alt_m` (unset: MIS_TAKEOFF_ALT)"
    doc = "NAV_TAKEOFF, p7 AMSL; returns at the ACK (MAVSDK `takeoff()`)"
    needs = (("arm",), "the vehicle refuses NAV_TAKEOFF while disarmed")

    def run(self, client, step) -> Ticks:
        alt = step.get("alt_m")
        yield from client.command(
            "takeoff",
            mavlink.MAV_CMD_NAV_TAKEOFF,
            (NAN, 0, 0, NAN, NAN, NAN, NAN if math.isnan(alt) else client.home.alt_m + alt),
        )


@register
class Goto(StepKind):
    action = "goto"
    keys: ClassVar[Keys] = {
        "north_m": ("number", None),
        "east_m": ("number", None),
        "lat": ("number", None),
        "lon": ("number", None),
        "alt_m": ("number", REQ),
        "speed_m_s": ("number", NAN),
    }
    doc_keys = "`north_m` + `east_m`, or `lat` + `lon`; `alt_m` (required); `speed_m_s` (unset: cruise)"
    doc = "COMMAND_INT DO_REPOSITION with CHANGE_MODE (switches to Hold), frame GLOBAL; returns at the ACK"
    needs = (("arm",), "the vehicle refuses DO_REPOSITION while it is not flying")

    def check(self, t, a, base):
        if not position_given(a["north_m"], a["east_m"], a["lat"], a["lon"]):
            raise t.fail("north_m", "expected north_m and east_m, or lat and lon")
        if a["north_m"] is not None and a["lat"] is not None:
            raise t.fail("lat", "expected north_m/east_m or lat/lon, not both")
        return a

    def run(self, client, step) -> Ticks:
        c = mavlink
        lat, lon = client._latlon(step.get("north_m"), step.get("east_m"), step.get("lat"), step.get("lon"))
        yield from client.command(
            "goto",
            c.MAV_CMD_DO_REPOSITION,
            (
                step.get("speed_m_s"),
                c.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                0,
                NAN,
                0,
                0,
                client.home.alt_m + step.get("alt_m"),
            ),
            frame=c.MAV_FRAME_GLOBAL,
            x=round(lat * 1e7),
            y=round(lon * 1e7),
        )

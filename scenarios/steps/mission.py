"""Mission steps: upload_mission (items in the scenario or a QGC .plan file) and start_mission."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, cast

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import geodetic_to_ned
from sitl.strict_toml import Table

from ..keys import Keys, position_given, read_keys
from .registry import StepFailed, StepKind, Ticks, register

MISSION_TIMEOUT_US = 2_000_000
ITEM_COMMANDS = ("waypoint", "takeoff", "land", "rtl", "loiter_time")
# mission commands that carry a position (x/y lat/lon): the waypoints of the plots
POSITION_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_NAV_WAYPOINT,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        mavlink.MAV_CMD_NAV_LOITER_TURNS,
        mavlink.MAV_CMD_NAV_LOITER_TIME,
        mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_NAV_LOITER_TO_ALT,
        mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT,
    }
)
AMSL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


@dataclass(frozen=True)
class MissionItemSpec:
    command: str = "waypoint"
    north_m: float | None = None
    east_m: float | None = None
    lat: float | None = None
    lon: float | None = None
    alt_m: float = 10.0  # above home
    hold_s: float = 0.0
    acceptance_radius_m: float = 0.0  # 0: the autopilot's default


def _item(t: Table) -> MissionItemSpec:
    command = t.text("command", "waypoint")
    if command not in ITEM_COMMANDS:
        raise t.fail("command", f"expected one of {', '.join(ITEM_COMMANDS)}, got {command!r}")
    north = t.number("north_m") if t.has("north_m") else None
    east = t.number("east_m") if t.has("east_m") else None
    lat = t.number("lat") if t.has("lat") else None
    lon = t.number("lon") if t.has("lon") else None
    t.used.update({"north_m", "east_m", "lat", "lon"})
    if command in ("waypoint", "loiter_time") and not position_given(north, east, lat, lon):
        raise t.fail("north_m", "expected north_m and east_m, or lat and lon")
    if (north is None) != (east is None) or (lat is None) != (lon is None) or (north is not None and lat is not None):
        raise t.fail("north_m", "expected north_m and east_m, or lat and lon (not both, not half)")
    item = MissionItemSpec(
        command,
        north,
        east,
        lat,
        lon,
        t.number("alt_m", 10.0),
        t.number("hold_s", 0.0),
        t.number("acceptance_radius_m", 0.0),
    )
    t.done()
    return item


@register
class UploadMission(StepKind):
    action = "upload_mission"
    keys: ClassVar[Keys] = {"items": ("items", None), "plan": ("text", None)}
    doc_keys = '`items = [ ... ]` or `plan = "file.plan"` (relative to the scenario file)'
    doc = "MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK"

    def read(self, t, base):
        if t.has("items"):
            items = tuple(_item(it) for it in t.tables("items"))
            if not items:
                raise t.fail("items", "expected at least one item")
        else:
            t.used.add("items")
            items = None
        return {"items": items, **read_keys(t, {"plan": self.keys["plan"]})}

    def check(self, t, a, base):
        if (a["items"] is None) == (a["plan"] is None):
            raise t.fail("items", "expected either items = [...] or plan = 'file.plan'")
        if a["plan"] is not None:
            plan = Path(a["plan"])
            if not plan.is_absolute() and base is not None:
                plan = base / plan
            from firmware_bridge.autopilot.mission import PlanError, parse_plan

            try:
                parse_plan(plan)
            except PlanError as e:
                raise t.fail("plan", f"bad plan file: {e}") from None
            a = {**a, "plan": str(plan)}
        return a

    def run(self, client, step) -> Ticks:
        yield from upload(client, step)


@register
class StartMission(StepKind):
    action = "start_mission"
    doc = "MISSION_START"
    needs = (("upload_mission",), "there is no mission to start")

    def run(self, client, step) -> Ticks:
        yield from client.command("start_mission", mavlink.MAV_CMD_MISSION_START, (0, 0))


def mission_items(client, step) -> list[Any]:
    from firmware_bridge.autopilot.mission import MissionItem, parse_plan

    if step.get("plan") is not None:
        return list(parse_plan(Path(step.get("plan"))).mission)
    out = []
    cmds = {
        "waypoint": mavlink.MAV_CMD_NAV_WAYPOINT,
        "takeoff": mavlink.MAV_CMD_NAV_TAKEOFF,
        "land": mavlink.MAV_CMD_NAV_LAND,
        "rtl": mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        "loiter_time": mavlink.MAV_CMD_NAV_LOITER_TIME,
    }
    it: MissionItemSpec
    for seq, it in enumerate(step.get("items")):
        cmd = cmds[it.command]
        if it.command == "rtl":
            out.append(MissionItem(seq, mavlink.MAV_FRAME_MISSION, cmd))
            continue
        lat, lon = client._latlon(it.north_m, it.east_m, it.lat, it.lon)
        p1 = it.hold_s if it.command in ("waypoint", "loiter_time") else 0.0
        p2 = it.acceptance_radius_m if it.command == "waypoint" else 0.0
        nan = float("nan")
        if lat is None:
            lat_i, lon_i = 0, 0
        else:
            lat_i, lon_i = round(lat * 1e7), round(lon * 1e7)
        out.append(
            MissionItem(
                seq,
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                cmd,
                param1=p1,
                param2=p2,
                param4=nan,
                x=lat_i,
                y=lon_i,
                z=it.alt_m,
            )
        )
    return out


def waypoints_ned(home, items: list[Any]) -> list[tuple[float, float, float]]:
    """The items that carry a position, NED metres from home (altitude frames as the autopilot reads them)."""
    out = []
    for it in items:
        if it.command not in POSITION_COMMANDS or (it.x == 0 and it.y == 0):
            continue
        if it.frame in AMSL_FRAMES:
            amsl = it.z
        elif it.frame in RELATIVE_FRAMES:
            amsl = home.alt_m + it.z
        else:  # terrain frames: the terrain is flat at home
            amsl = home.alt_m + it.z
        out.append(cast("tuple[float, float, float]", tuple(geodetic_to_ned(home, it.x / 1e7, it.y / 1e7, amsl))))
    return out


def upload(client, step) -> Ticks:
    items = mission_items(client, step)
    client.waypoints_ned = waypoints_ned(client.home, items)
    mav = client.gcs.mav
    client.gcs.inbox.clear()
    client.gcs.send(mav.mission_count_encode(client.target, 1, len(items), 0))
    last_count_resend = 0
    while True:
        m = yield from client._wait_for(
            lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), MISSION_TIMEOUT_US
        )
        if m is None:
            if last_count_resend < 2:
                last_count_resend += 1
                client.gcs.send(mav.mission_count_encode(client.target, 1, len(items), 0))
                continue
            raise StepFailed("upload_mission: the vehicle stopped asking for items")
        if m.get_type() == "MISSION_ACK":
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                e = mavlink.enums["MAV_MISSION_RESULT"].get(m.type)
                raise StepFailed(f"upload_mission: {e.name if e else m.type}")
            return
        if not 0 <= m.seq < len(items):
            raise StepFailed(f"upload_mission: the vehicle asked for item {m.seq} of {len(items)}")
        it = items[m.seq]
        client.gcs.send(
            mav.mission_item_int_encode(
                client.target,
                1,
                it.seq,
                it.frame,
                it.command,
                int(it.seq == 0),
                int(it.autocontinue),
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                0,
            )
        )

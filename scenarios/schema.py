"""Scenario files: strict TOML (sitl.strict_toml) into frozen dataclasses.

Everything is checked before flying: an unknown key, a wrong type, a value out of its range,
an unknown step action, wait_until condition, mode, failure or expectation type, and steps
that cannot work in their order (an inject_failure without SYS_FAILURE_EN = 1, a
restore_link without a cut) are refused with '<file>: <key>: what was expected'. The
schema is documented in scenarios/README.md.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sitl.airframe import MAX_ROTORS, MIN_ROTORS, Airframe
from sitl.geodesy import Home
from sitl.strict_toml import ConfigError, Table, parse
from sitl.wind import Gust


class ScenarioError(ConfigError):
    """A bad scenario file; the message names the file and the key."""


# PX4 mode names a scenario may use -> (main, sub) of firmware_bridge.autopilot.modes.Mode
MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "ORBIT": (3, 1), "READY": (4, 1),
    "TAKEOFF": (4, 2), "HOLD": (4, 3), "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6),
    "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
MODE_BY_CUSTOM = {(main << 16) | (sub << 24): name for name, (main, sub) in MODES.items()}


def custom_mode(name: str) -> int:
    main, sub = MODES[name]
    return (main << 16) | (sub << 24)


_NAN = float("nan")
_REQ = object()
# action -> {key: (kind, default)}; kinds: number, integer, text, any (number/bool), items
STEPS: dict[str, dict[str, tuple[str, Any]]] = {
    "wait_ready": {"timeout_s": ("number", 60.0)},
    "arm": {},
    "disarm": {},
    "takeoff": {"alt_m": ("number", _NAN)},
    "goto": {"north_m": ("number", None), "east_m": ("number", None), "lat": ("number", None),
             "lon": ("number", None), "alt_m": ("number", _REQ), "speed_m_s": ("number", _NAN)},
    "upload_mission": {"items": ("items", None), "plan": ("text", None)},
    "start_mission": {},
    "hold": {},
    "rtl": {},
    "land": {},
    "set_mode": {"mode": ("text", _REQ)},
    "set_param": {"name": ("text", _REQ), "value": ("any", _REQ)},
    "wait": {"s": ("number", _REQ)},
    "wait_until": {"condition": ("text", _REQ), "timeout_s": ("number", 60.0)},
    # streams (sent at STREAM_RATE_HZ of simulated time by the runner, see README)
    "offboard_position": {"north_m": ("number", _REQ), "east_m": ("number", _REQ), "alt_m": ("number", _REQ),
                          "yaw_deg": ("number", None), "duration_s": ("number", _REQ), "start": ("bool", True),
                          "keep": ("bool", False)},
    "offboard_velocity": {"vn_m_s": ("number", None), "ve_m_s": ("number", None), "vd_m_s": ("number", None),
                          "yaw_deg": ("number", None), "pattern": ("text", None), "radius_m": ("number", None),
                          "period_s": ("number", None), "heading_deg": ("number", None),
                          "duration_s": ("number", _REQ), "start": ("bool", True), "keep": ("bool", False)},
    "offboard_attitude": {"roll_deg": ("number", 0.0), "pitch_deg": ("number", 0.0), "yaw_deg": ("number", 0.0),
                          "thrust": ("number", _REQ), "duration_s": ("number", _REQ), "start": ("bool", True),
                          "keep": ("bool", False)},
    "offboard_stop": {},
    "manual_sticks": {"x": ("number", 0.0), "y": ("number", 0.0), "z": ("number", 0.5), "r": ("number", 0.0),
                      "duration_s": ("number", _REQ), "mode": ("text", None), "keep": ("bool", False)},
    "manual_stop": {},
    "inject_failure": {"unit": ("text", _REQ), "type": ("text", "off"), "instance": ("integer", 0)},
    "cut_link": {},
    "restore_link": {},
}
STREAM_ACTIONS = ("offboard_position", "offboard_velocity", "offboard_attitude", "manual_sticks")
PATTERNS = ("figure_eight",)
MANUAL_MODE_NAMES = ("MANUAL", "STABILIZED", "ACRO", "ALTCTL", "POSCTL")
# MAV_CMD_INJECT_FAILURE p1 / p2 (MAVLink FAILURE_UNIT / FAILURE_TYPE) that the simulator applies
FAILURE_UNITS = {"gyro": 0, "accel": 1, "mag": 2, "baro": 3, "gps": 4, "motor": 101}
FAILURE_TYPES = {"ok": 0, "off": 1, "stuck": 2}
MOTORS = MAX_ROTORS  # motor instances 1..n (0: all); checked against the airframe's n (check_airframe)
# the autopilot's failsafe actions (firmware_bridge.autopilot.failsafe.Action), as expectations name them
FAILSAFE_ACTIONS = ("ANY", "WARN", "HOLD", "RTL", "LAND", "TERMINATE", "DISARM", "POSCTL", "ALTCTL", "MANUAL")
ITEM_COMMANDS = ("waypoint", "takeoff", "land", "rtl", "loiter_time")
# type -> {key: (kind, default)}
EXPECTS: dict[str, dict[str, tuple[str, Any]]] = {
    "reach": {"north_m": ("number", _REQ), "east_m": ("number", _REQ), "alt_m": ("number", None),
              "radius_m": ("number", 2.0), "by_s": ("number", None)},
    "altitude_band": {"min_m": ("number", _REQ), "max_m": ("number", _REQ), "from_s": ("number", 0.0),
                      "to_s": ("number", None)},
    "max_tilt_deg": {"value": ("number", _REQ), "from_s": ("number", 0.0), "to_s": ("number", None)},
    "max_speed_m_s": {"value": ("number", _REQ), "from_s": ("number", 0.0), "to_s": ("number", None)},
    "land_near_home": {"radius_m": ("number", 2.0), "by_s": ("number", None)},
    "final_disarmed": {},
    "mission_finished": {"by_s": ("number", None)},
    "statustext_seen": {"text": ("text", _REQ), "by_s": ("number", None)},
    "modes_sequence": {"modes": ("modes", _REQ)},
    "failsafe": {"action": ("text", "ANY"), "reason": ("text", ""), "happens": ("bool", True),
                 "from_s": ("number", 0.0), "to_s": ("number", None)},
    "inside_fence": {"radius_m": ("number", None), "max_alt_m": ("number", None), "margin_m": ("number", 0.0),
                     "from_s": ("number", 0.0), "to_s": ("number", None)},
    "battery_above": {"value": ("number", _REQ), "from_s": ("number", 0.0), "to_s": ("number", None)},
    "crash_detected": {"from_s": ("number", 0.0), "by_s": ("number", None)},
}
_COND_RE = re.compile(r"^\s*(?:(landed|in_air|armed|disarmed|mission_finished)"
                      r"|mode\s*==\s*([A-Z_]+)"
                      r"|altitude\s*(>|<|above|below)\s*(-?[0-9.]+)"
                      r"|time\s*>=?\s*([0-9.]+))\s*$")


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


@dataclass(frozen=True)
class Step:
    action: str
    args: tuple[tuple[str, Any], ...] = ()
    where: str = ""  # 'steps[3]' for messages

    def get(self, key: str, default: Any = None) -> Any:
        return dict(self.args).get(key, default)

    def describe(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.args
                          if v is not None and not (isinstance(v, float) and math.isnan(v)) and k != "items")
        return f"{self.where} {self.action}" + (f" ({shown})" if shown else "")


@dataclass(frozen=True)
class Expectation:
    type: str
    args: tuple[tuple[str, Any], ...] = ()
    where: str = ""

    def get(self, key: str, default: Any = None) -> Any:
        return dict(self.args).get(key, default)

    def describe(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.args if v is not None)
        return f"{self.type}" + (f" ({shown})" if shown else "")


@dataclass(frozen=True)
class Metadata:
    name: str
    description: str = ""
    tags: tuple[str, ...] = ()
    seed: int = 0
    time_limit_s: float = 600.0
    # airframes this scenario does not apply to: (selector, reason); a selector is an airframe
    # name or 'rotors:N' (every airframe with N rotors). See not_applicable().
    not_for: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class VehicleSpec:
    airframe: str = "x500"
    home: Home = field(default_factory=Home)
    params: tuple[tuple[str, float | int], ...] = ()
    battery_remaining: float = 1.0  # the simulated pack's state of charge at the start, (0, 1]


@dataclass(frozen=True)
class EnvironmentSpec:
    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str | float = "none"
    gusts: tuple[Gust, ...] = ()


@dataclass(frozen=True)
class Scenario:
    metadata: Metadata
    vehicle: VehicleSpec
    environment: EnvironmentSpec
    steps: tuple[Step, ...]
    expect: tuple[Expectation, ...]
    source: str = "<memory>"

    @property
    def name(self) -> str:
        return self.metadata.name

    @property
    def expects_crash(self) -> bool:
        """A crash_detected expectation makes a crash the expected outcome, not a failure."""
        return any(e.type == "crash_detected" for e in self.expect)


# ---------------------------------------------------------------------------- reading
def _value(t: Table, key: str, kind: str, default: Any) -> Any:
    if not t.has(key):
        if default is _REQ:
            t.raw(key)  # raises 'missing key'
        t.used.add(key)
        return default
    if kind == "number":
        return t.number(key)
    if kind == "integer":
        return t.integer(key)
    if kind == "text":
        return t.text(key)
    if kind == "bool":
        return t.boolean(key)
    if kind == "any":
        v = t.raw(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise t.fail(key, f"expected a finite number, got {v!r}")
        return v
    if kind == "modes":
        v = t.raw(key)
        if not isinstance(v, list) or not v or not all(isinstance(m, str) and m in MODES for m in v):
            raise t.fail(key, f"expected a non-empty list of mode names ({', '.join(MODES)}), got {v!r}")
        return tuple(v)
    raise AssertionError(kind)


def _item(t: Table) -> MissionItemSpec:
    command = t.text("command", "waypoint")
    if command not in ITEM_COMMANDS:
        raise t.fail("command", f"expected one of {', '.join(ITEM_COMMANDS)}, got {command!r}")
    north = t.number("north_m") if t.has("north_m") else None
    east = t.number("east_m") if t.has("east_m") else None
    lat = t.number("lat") if t.has("lat") else None
    lon = t.number("lon") if t.has("lon") else None
    t.used.update({"north_m", "east_m", "lat", "lon"})
    if command in ("waypoint", "loiter_time") and not _position_given(north, east, lat, lon):
        raise t.fail("north_m", "expected north_m and east_m, or lat and lon")
    if (north is None) != (east is None) or (lat is None) != (lon is None) or (north is not None and lat is not None):
        raise t.fail("north_m", "expected north_m and east_m, or lat and lon (not both, not half)")
    item = MissionItemSpec(command, north, east, lat, lon, t.number("alt_m", 10.0), t.number("hold_s", 0.0),
                           t.number("acceptance_radius_m", 0.0))
    t.done()
    return item


def _position_given(north, east, lat, lon) -> bool:
    return (north is not None and east is not None) or (lat is not None and lon is not None)


def _step(t: Table, base: Path | None) -> Step:
    action = t.text("action")
    spec = STEPS.get(action)
    if spec is None:
        raise t.fail("action", f"unknown step {action!r}; expected one of {', '.join(STEPS)}")
    args: list[tuple[str, Any]] = []
    for key, (kind, default) in spec.items():
        if kind == "items":
            if t.has(key):
                items = tuple(_item(it) for it in t.tables(key))
                if not items:
                    raise t.fail(key, "expected at least one item")
                args.append((key, items))
            else:
                t.used.add(key)
                args.append((key, None))
            continue
        args.append((key, _value(t, key, kind, default)))
    t.done()
    a = dict(args)
    if action == "goto":
        if not _position_given(a["north_m"], a["east_m"], a["lat"], a["lon"]):
            raise t.fail("north_m", "expected north_m and east_m, or lat and lon")
        if a["north_m"] is not None and a["lat"] is not None:
            raise t.fail("lat", "expected north_m/east_m or lat/lon, not both")
    if action == "upload_mission":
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
            args = [(k, str(plan) if k == "plan" else v) for k, v in args]
    if action == "set_mode" and a["mode"] not in MODES:
        raise t.fail("mode", f"unknown mode {a['mode']!r}; expected one of {', '.join(MODES)}")
    if action == "wait_until":
        cond = parse_condition(a["condition"])
        if cond is None:
            raise t.fail("condition", "expected landed, in_air, armed, disarmed, mission_finished, "
                                      f"'mode == NAME', 'altitude > M' / 'altitude < M' or 'time >= S', got {a['condition']!r}")
        args = [(k, cond if k == "condition" else v) for k, v in args]
    if action == "set_param":
        _check_param(t, a["name"], a["value"], "name")
    for key in ("timeout_s", "s"):
        if key in a and a[key] is not None and a[key] < 0:
            raise t.fail(key, f"expected a duration >= 0 s, got {a[key]!r}")
    if action in STREAM_ACTIONS:
        args = _stream_args(t, action, args)
    if action == "inject_failure":
        _check_failure(t, a)
    return Step(action, tuple(args), t.where)


def _in_range(t: Table, key: str, v: float, lo: float, hi: float, what: str, open_: bool = False) -> None:
    ok = lo < v < hi if open_ else lo <= v <= hi
    if not ok:
        raise t.fail(key, f"expected {what}, got {v!r}")


def _stream_args(t: Table, action: str, args: list) -> list:
    """Range checks of a stream step; offboard_velocity's defaults resolved by whether it has a pattern."""
    a = dict(args)
    if not a["duration_s"] > 0:
        raise t.fail("duration_s", f"expected a duration > 0 s, got {a['duration_s']!r}")
    if action == "manual_sticks":
        for key in ("x", "y", "r"):
            _in_range(t, key, a[key], -1.0, 1.0, "a stick position in -1..1")
        _in_range(t, "z", a["z"], 0.0, 1.0, "a throttle in 0..1 (0.5: centre)")
        if a["mode"] is not None and a["mode"] not in MANUAL_MODE_NAMES:
            raise t.fail("mode", f"expected a manual mode ({', '.join(MANUAL_MODE_NAMES)}), got {a['mode']!r}")
    elif action == "offboard_attitude":
        for key in ("roll_deg", "pitch_deg"):
            _in_range(t, key, a[key], -90.0, 90.0, "an angle between -90 and 90 degrees (exclusive)", open_=True)
        _in_range(t, "thrust", a["thrust"], 0.0, 1.0, "a collective thrust in 0..1")
    elif action == "offboard_velocity":
        if a["pattern"] is None:
            for key in ("radius_m", "period_s", "heading_deg"):
                if a[key] is not None:
                    raise t.fail(key, "only with a pattern (pattern = 'figure_eight')")
            a.update({k: a[k] if a[k] is not None else 0.0 for k in ("vn_m_s", "ve_m_s", "vd_m_s")})
        else:
            if a["pattern"] not in PATTERNS:
                raise t.fail("pattern", f"unknown pattern {a['pattern']!r}; expected one of {', '.join(PATTERNS)}")
            for key in ("vn_m_s", "ve_m_s"):
                if a[key] is not None:
                    raise t.fail(key, "not with a pattern: the pattern gives the horizontal velocity")
            for key in ("radius_m", "period_s"):
                if a[key] is None:
                    t.raw(key)  # raises 'missing key'
                if not a[key] > 0:
                    raise t.fail(key, f"expected a value > 0, got {a[key]!r}")
            a["vd_m_s"] = a["vd_m_s"] if a["vd_m_s"] is not None else 0.0
            a["heading_deg"] = a["heading_deg"] if a["heading_deg"] is not None else 0.0
    return [(k, a[k]) for k, _ in args]


def _check_failure(t: Table, a: dict) -> None:
    unit, kind, instance = a["unit"], a["type"], a["instance"]
    if unit not in FAILURE_UNITS:
        raise t.fail("unit", f"unknown or unsimulated failure unit {unit!r}; "
                             f"expected one of {', '.join(FAILURE_UNITS)}")
    if kind not in FAILURE_TYPES:
        raise t.fail("type", f"unknown or unsimulated failure type {kind!r}; "
                             f"expected one of {', '.join(FAILURE_TYPES)}")
    if unit == "motor" and kind == "stuck":
        raise t.fail("type", "a motor can only be failed 'off' or restored 'ok'")
    hi = MOTORS if unit == "motor" else 255
    if not 0 <= instance <= hi:
        raise t.fail("instance", f"expected an instance in 0..{hi} (0: all), got {instance!r}")


def _check_param(t: Table, name: str, value: Any, key: str) -> None:
    from firmware_bridge.params import SITL_DEFAULTS, load_definitions
    defs = {d.name: d for d in load_definitions(SITL_DEFAULTS)}
    if name not in defs:
        raise t.fail(key, f"unknown PX4 parameter {name!r}")
    if defs[name].type == "INT32" and (isinstance(value, float) and not value.is_integer()):
        raise t.fail(key, f"{name} is an INT32 parameter, got {value!r}")


def _expect(t: Table) -> Expectation:
    kind = t.text("type")
    spec = EXPECTS.get(kind)
    if spec is None:
        raise t.fail("type", f"unknown expectation {kind!r}; expected one of {', '.join(EXPECTS)}")
    args = tuple((key, _value(t, key, k, d)) for key, (k, d) in spec.items())
    t.done()
    a = dict(args)
    if kind == "altitude_band" and a["min_m"] > a["max_m"]:
        raise t.fail("max_m", "expected max_m >= min_m")
    if "radius_m" in a and a["radius_m"] is not None and a["radius_m"] <= 0:
        raise t.fail("radius_m", "expected a radius > 0 m")
    if kind == "failsafe":
        action = a["action"].upper()
        if action not in FAILSAFE_ACTIONS:
            raise t.fail("action", f"unknown failsafe action {a['action']!r}; expected one of "
                                   f"{', '.join(FAILSAFE_ACTIONS)}")
        args = tuple((k, action if k == "action" else v) for k, v in args)
    if kind == "inside_fence":
        if a["margin_m"] < 0:
            raise t.fail("margin_m", f"expected a margin >= 0 m, got {a['margin_m']!r}")
        if a["max_alt_m"] is not None and a["max_alt_m"] <= 0:
            raise t.fail("max_alt_m", "expected an altitude > 0 m")
    if kind == "battery_above":
        _in_range(t, "value", a["value"], 0.0, 1.0, "a charge fraction in 0..1")
    for key in ("from_s", "to_s", "by_s"):
        if a.get(key) is not None and a[key] < 0:
            raise t.fail(key, f"expected a time >= 0 s, got {a[key]!r}")
    if a.get("to_s") is not None and a["to_s"] < a.get("from_s", 0.0):
        raise t.fail("to_s", "expected to_s >= from_s")
    return Expectation(kind, args, t.where)


def _param_value(params: tuple, steps: tuple, name: str, before: int | None = None) -> float | None:
    """The last value the scenario gives parameter `name` ([vehicle.params], then set_param
    steps, those before step index `before` only if given); None if it never sets it."""
    value = dict(params).get(name)
    for i, st in enumerate(steps):
        if before is not None and i >= before:
            break
        if st.action == "set_param" and st.get("name") == name:
            value = st.get("value")
    return value


# steps that talk to the vehicle: it must have been heard first (the ground station learns its address)
_SILENT_STEPS = frozenset({"wait", "wait_until", "wait_ready", "cut_link", "restore_link"})
# step -> (an earlier step it needs, one of them, and why)
_NEEDS: dict[str, tuple[tuple[str, ...], str]] = {
    "takeoff": (("arm",), "the vehicle refuses NAV_TAKEOFF while disarmed"),
    "goto": (("arm",), "the vehicle refuses DO_REPOSITION while it is not flying"),
    "start_mission": (("upload_mission",), "there is no mission to start"),
    "offboard_stop": (("offboard_position", "offboard_velocity", "offboard_attitude"), "no offboard stream was started"),
    "manual_stop": (("manual_sticks",), "no stick stream was started"),
}


def _check_order(source: str, st: Step, seen: set[str]) -> None:
    """Refuse a step the vehicle could not do at that point of the timeline."""
    if st.action not in _SILENT_STEPS and "wait_ready" not in seen:
        raise ScenarioError(f"{source}: {st.where}.action: {st.action} before any wait_ready step "
                            f"(the ground station has not heard the vehicle yet)")
    needs = _NEEDS.get(st.action)
    if needs is not None and not seen.intersection(needs[0]):
        raise ScenarioError(f"{source}: {st.where}.action: {st.action} needs an earlier {' or '.join(needs[0])} "
                            f"step ({needs[1]})")


def _check_timeline(source: str, vehicle: VehicleSpec, steps: tuple, expect: tuple) -> tuple:
    """Checks across steps and expectations; returns the expectations with the fence defaults filled in."""
    cut = False
    seen: set[str] = set()
    for i, st in enumerate(steps):
        _check_order(source, st, seen)
        seen.add(st.action)
        if st.action == "inject_failure" and _param_value(vehicle.params, steps, "SYS_FAILURE_EN", i) != 1:
            raise ScenarioError(f"{source}: {st.where}.action: inject_failure needs SYS_FAILURE_EN = 1 (the vehicle "
                                f"refuses MAV_CMD_INJECT_FAILURE otherwise, as PX4): set it in [vehicle] params")
        if st.action == "cut_link":
            if cut:
                raise ScenarioError(f"{source}: {st.where}.action: the link is already cut")
            cut = True
        if st.action == "restore_link":
            if not cut:
                raise ScenarioError(f"{source}: {st.where}.action: restore_link without a cut_link before it")
            cut = False
    out = []
    for e in expect:
        if e.type == "inside_fence":
            a = dict(e.args)
            if a["radius_m"] is None:
                r = _param_value(vehicle.params, steps, "GF_MAX_HOR_DIST")
                if r is None or r <= 0:
                    raise ScenarioError(f"{source}: {e.where}.radius_m: expected radius_m, or GF_MAX_HOR_DIST > 0 "
                                        f"set in [vehicle] params or a set_param step")
                a["radius_m"] = float(r)
            if a["max_alt_m"] is None:
                v = _param_value(vehicle.params, steps, "GF_MAX_VER_DIST")
                a["max_alt_m"] = float(v) if v is not None and v > 0 else None
            e = Expectation(e.type, tuple((k, a[k]) for k, _ in e.args), e.where)
        out.append(e)
    return tuple(out)


_AIRFRAME_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
_ROTORS_RE = re.compile(r"^rotors:([0-9]+)$")


def _not_for(t: Table) -> tuple[tuple[str, str], ...]:
    """[metadata.not_for]: selector = "reason", the reason required and non-empty."""
    out = []
    for key in list(t.data):
        m = _ROTORS_RE.match(key)
        if m is not None:
            if not MIN_ROTORS <= int(m.group(1)) <= MAX_ROTORS:
                raise t.fail(key, f"expected a rotor count {MIN_ROTORS}..{MAX_ROTORS} in 'rotors:N'")
        elif not _AIRFRAME_NAME_RE.match(key):
            raise t.fail(key, "expected an airframe name (its file's `name`) or 'rotors:N'")
        reason = t.text(key)
        if not reason.strip():
            raise t.fail(key, "expected the reason why the scenario does not apply to this airframe")
        out.append((key, reason.strip()))
    t.done()
    return tuple(out)


def not_applicable(sc: "Scenario", af: Airframe) -> str | None:
    """Why `sc` does not apply to airframe `af` (its [metadata.not_for] entry for the airframe's
    name or its rotor count), or None when it applies."""
    for selector, reason in sc.metadata.not_for:
        if selector == af.name or selector == f"rotors:{af.num_rotors}":
            return f"not for {af.name}: {reason}"
    return None


def motor_instances(sc: "Scenario") -> list[tuple[Step, int]]:
    """The inject_failure steps on one motor (instance > 0), with the motor number (1-based)."""
    return [(st, st.get("instance")) for st in sc.steps
            if st.action == "inject_failure" and st.get("unit") == "motor" and st.get("instance")]


def with_airframe(sc: "Scenario", airframe: str) -> "Scenario":
    """The scenario flown on another airframe (`sitl scenario run --airframe`)."""
    return replace(sc, vehicle=replace(sc.vehicle, airframe=airframe))


def load_airframe(ref: str, where: str) -> Airframe:
    """The airframe `ref` (preset or file) with the PX4 parameters it implies checked, so a bad
    file or [px4] override is refused before anything flies; ScenarioError says `where`."""
    from firmware_bridge.airframe_params import px4_defaults
    try:
        af = Airframe.load(ref)
        px4_defaults(af)
    except (ConfigError, ValueError) as e:
        raise ScenarioError(f"{where}: {e}") from None
    return af


def missing_motor(sc: "Scenario", af: Airframe) -> str | None:
    """What an inject_failure step of `sc` asks of a motor `af` does not have, or None."""
    for st, motor in motor_instances(sc):
        if motor > af.num_rotors:
            return f"{st.where}.instance: motor {motor}, but airframe {af.name} has {af.num_rotors} motors"
    return None


def check_airframe(sc: "Scenario", key: str = "vehicle.airframe") -> Airframe:
    """Load the scenario's own airframe (load_airframe) and check its motor failures against the
    rotor count. ScenarioError names the scenario file and `key`."""
    af = load_airframe(sc.vehicle.airframe, f"{sc.source}: {key}")
    missing = missing_motor(sc, af)
    if missing is not None:
        raise ScenarioError(f"{sc.source}: {missing}")
    return af


def _turbulence(t: Table) -> str | float:
    v = t.raw("turbulence", "none")
    if isinstance(v, str) and v in ("none", "light", "moderate", "severe"):
        return v
    if not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and v >= 0:
        return float(v)
    raise t.fail("turbulence", f"expected none, light, moderate, severe or W20 in m/s, got {v!r}")


def load_scenario(path: str | Path) -> Scenario:
    """Read and check one scenario file (ScenarioError naming the file and key)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read: {e}") from None
    return loads_scenario(text, str(path), base=path.parent)


def loads_scenario(text: str, source: str = "<string>", base: Path | None = None) -> Scenario:
    return _scenario(parse(text, source, ScenarioError), source, base)


def scenario_from_data(data: dict, source: str = "<data>", base: Path | None = None) -> Scenario:
    """The same checks on an already-parsed TOML document (campaigns vary keys of a file's data)."""
    return _scenario(Table(data, source, "", ScenarioError), source, base)


def read_scenario_data(path: str | Path) -> dict:
    """A scenario file's TOML document, unchecked (ScenarioError if it is not TOML)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None


def _scenario(top: Table, source: str, base: Path | None) -> Scenario:
    m = top.table("metadata")
    tags = m.raw("tags", [])
    if not isinstance(tags, list) or not all(isinstance(x, str) for x in tags):
        raise m.fail("tags", f"expected a list of strings, got {tags!r}")
    not_for = _not_for(m.table("not_for")) if m.has("not_for") else ()
    m.used.add("not_for")
    meta = Metadata(m.text("name"), m.text("description", ""), tuple(tags), m.integer("seed", 0),
                    m.number("time_limit_s", 600.0), not_for)
    if meta.time_limit_s <= 0:
        raise m.fail("time_limit_s", "expected a time > 0 s")
    m.done()

    v = top.table("vehicle", {})
    airframe = v.text("airframe", "x500")
    home = Home()
    if v.has("home"):
        h = v.table("home")
        try:
            home = Home(h.number("lat", home.lat_deg), h.number("lon", home.lon_deg), h.number("alt", home.alt_m))
        except ValueError as e:
            raise h.fail("lat", str(e)) from None
        h.done()
    params: list[tuple[str, Any]] = []
    if v.has("params"):
        p = v.table("params")
        for name in list(p.data):
            value = _value(p, name, "any", _REQ)
            _check_param(p, name, value, name)
            params.append((name, value))
        p.done()
    battery_remaining = v.number("battery_remaining", 1.0)
    if not 0.0 < battery_remaining <= 1.0:
        raise v.fail("battery_remaining", f"expected a state of charge in (0, 1], got {battery_remaining!r}")
    v.done()
    vehicle = VehicleSpec(airframe, home, tuple(params), battery_remaining)

    e = top.table("environment", {})
    steady, turbulence, gusts = (0.0, 0.0, 0.0), "none", []
    if e.has("wind"):
        w = e.table("wind")
        steady = w.vec3("steady_ned_m_s", (0.0, 0.0, 0.0))
        if w.has("steady_m_s") or w.has("from_deg"):  # speed and the direction it comes from, as a forecast
            if w.has("steady_ned_m_s"):
                raise w.fail("steady_m_s", "expected steady_ned_m_s or steady_m_s/from_deg, not both")
            speed, from_deg = w.number("steady_m_s", 0.0), w.number("from_deg", 0.0)
            if speed < 0:
                raise w.fail("steady_m_s", f"expected a speed >= 0 m/s, got {speed!r}")
            toward = math.radians(from_deg) + math.pi
            steady = (speed * math.cos(toward), speed * math.sin(toward), 0.0)
        turbulence = _turbulence(w)
        for g in (w.tables("gusts") if w.has("gusts") else []):
            try:
                gusts.append(Gust(g.number("start_s"), g.number("duration_s"), g.vec3("peak_ned_m_s")))
            except ValueError as err:
                if isinstance(err, ConfigError):
                    raise
                raise g.fail("duration_s", str(err)) from None
            g.done()
        w.used.add("gusts")
        w.done()
    e.done()
    environment = EnvironmentSpec(steady, turbulence, tuple(gusts))

    steps = tuple(_step(s, base) for s in top.tables("steps"))
    if not steps:
        raise top.fail("steps", "expected at least one [[steps]]")
    expect = tuple(_expect(x) for x in (top.tables("expect") if top.has("expect") else []))
    top.used.add("expect")
    top.done()
    expect = _check_timeline(source, vehicle, steps, expect)
    return Scenario(meta, vehicle, environment, steps, expect, source)

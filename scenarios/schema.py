"""Scenario files: strict TOML (sitl.strict_toml) into frozen dataclasses.

Everything is checked before flying: an unknown key, a wrong type, a value out of its range,
an unknown step action, wait_until condition, mode, failure or expectation type, and steps
that cannot work in their order (an inject_failure without SYS_FAILURE_EN = 1, a
restore_link without a cut) are refused with '<file>: <key>: what was expected'. Each step
and expectation type is a class of scenarios.steps / scenarios.expectations (its keys, its
checks, its README row); this module holds the dataclasses and reads the file's tables.
The schema is documented in scenarios/README.md.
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
from sitl.world import PACKS

from .expectations import EXPECTS
from .keys import MODES, REQ, ScenarioError, check_param, read_value
from .steps import STEPS, Timeline
from .steps.faults import FAILURE_TYPES, FAILURE_UNITS
from .steps.mission import MissionItemSpec
from .steps.waits import Condition, parse_condition

__all__ = [
    "EXPECTS",
    "FAILURE_TYPES",
    "FAILURE_UNITS",
    "MODES",
    "STEPS",
    "Condition",
    "Expectation",
    "Metadata",
    "MissionItemSpec",
    "Scenario",
    "ScenarioError",
    "Step",
    "VehicleSpec",
    "check_airframe",
    "load_airframe",
    "load_scenario",
    "loads_scenario",
    "missing_motor",
    "motor_instances",
    "not_applicable",
    "parse_condition",
    "read_scenario_data",
    "scenario_from_data",
    "with_airframe",
]


@dataclass(frozen=True)
class Step:
    action: str
    args: tuple[tuple[str, Any], ...] = ()
    where: str = ""  # 'steps[3]' for messages

    def get(self, key: str, default: Any = None) -> Any:
        return dict(self.args).get(key, default)

    def describe(self) -> str:
        shown = ", ".join(
            f"{k}={v!r}"
            for k, v in self.args
            if v is not None and not (isinstance(v, float) and math.isnan(v)) and k != "items"
        )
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
    battery: str = "sim"  # the pack: "sim" (PX4's simulated, never drops the vehicle) or "real" (docs/battery.md)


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
        return any(EXPECTS[e.type].crash_is_outcome for e in self.expect)


# ---------------------------------------------------------------------------- reading
def _step(t: Table, base: Path | None) -> Step:
    action = t.text("action")
    kind = STEPS.get(action)
    if kind is None:
        raise t.fail("action", f"unknown step {action!r}; expected one of {', '.join(STEPS)}")
    return Step(action, tuple(kind.parse(t, base).items()), t.where)


def _expect(t: Table) -> Expectation:
    type_ = t.text("type")
    kind = EXPECTS.get(type_)
    if kind is None:
        raise t.fail("type", f"unknown expectation {type_!r}; expected one of {', '.join(EXPECTS)}")
    return Expectation(type_, tuple(kind.parse(t).items()), t.where)


def _check_timeline(source: str, vehicle: VehicleSpec, steps: tuple, expect: tuple) -> tuple:
    """Checks across steps and expectations: every step where it stands (heard the vehicle
    first, its `needs` before it, its own on_timeline); returns the expectations completed."""
    tl = Timeline(source, vehicle.params, steps)
    seen: set[str] = set()
    for i, st in enumerate(steps):
        kind = STEPS[st.action]
        tl.index = i
        if not kind.silent and "wait_ready" not in seen:
            raise tl.fail(
                st, f"{st.action} before any wait_ready step (the ground station has not heard the vehicle yet)"
            )
        if kind.needs is not None and not seen.intersection(kind.needs[0]):
            raise tl.fail(st, f"{st.action} needs an earlier {' or '.join(kind.needs[0])} step ({kind.needs[1]})")
        seen.add(st.action)
        kind.on_timeline(tl, st)
    return tuple(EXPECTS[e.type].complete(e, tl) for e in expect)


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


def not_applicable(sc: Scenario, af: Airframe) -> str | None:
    """Why `sc` does not apply to airframe `af` (its [metadata.not_for] entry for the airframe's
    name or its rotor count), or None when it applies."""
    for selector, reason in sc.metadata.not_for:
        if selector == af.name or selector == f"rotors:{af.num_rotors}":
            return f"not for {af.name}: {reason}"
    return None


def motor_instances(sc: Scenario) -> list[tuple[Step, int]]:
    """The inject_failure steps on one motor (instance > 0), with the motor number (1-based)."""
    return [
        (st, st.get("instance"))
        for st in sc.steps
        if st.action == "inject_failure" and st.get("unit") == "motor" and st.get("instance")
    ]


def with_airframe(sc: Scenario, airframe: str) -> Scenario:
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


def missing_motor(sc: Scenario, af: Airframe) -> str | None:
    """What an inject_failure step of `sc` asks of a motor `af` does not have, or None."""
    for st, motor in motor_instances(sc):
        if motor > af.num_rotors:
            return f"{st.where}.instance: motor {motor}, but airframe {af.name} has {af.num_rotors} motors"
    return None


def check_airframe(sc: Scenario, key: str = "vehicle.airframe") -> Airframe:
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
    meta = Metadata(
        m.text("name"),
        m.text("description", ""),
        tuple(tags),
        m.integer("seed", 0),
        m.number("time_limit_s", 600.0),
        not_for,
    )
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
            value = read_value(p, name, "any", REQ)
            check_param(p, name, value, name)
            params.append((name, value))
        p.done()
    battery = v.text("battery", "sim")
    if battery not in PACKS:
        raise v.fail("battery", f"expected one of {', '.join(repr(p) for p in PACKS)}, got {battery!r}")
    battery_remaining = v.number("battery_remaining", 1.0)
    if not 0.0 < battery_remaining <= 1.0:
        raise v.fail("battery_remaining", f"expected a state of charge in (0, 1], got {battery_remaining!r}")
    if battery_remaining != 1.0 and battery != "real":
        raise v.fail(
            "battery_remaining",
            'a part-drained pack needs battery = "real" (the simulated pack is full again at every '
            "disarm; lower SIM_BAT_MIN_PCT in params to let it drain further)",
        )
    v.done()
    vehicle = VehicleSpec(airframe, home, tuple(params), battery_remaining, battery)

    env = top.table("environment", {})
    steady, gusts = (0.0, 0.0, 0.0), []
    turbulence: str | float = "none"
    if env.has("wind"):
        w = env.table("wind")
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
        for g in w.tables("gusts") if w.has("gusts") else []:
            try:
                gusts.append(Gust(g.number("start_s"), g.number("duration_s"), g.vec3("peak_ned_m_s")))
            except ValueError as err:
                if isinstance(err, ConfigError):
                    raise
                raise g.fail("duration_s", str(err)) from None
            g.done()
        w.used.add("gusts")
        w.done()
    env.done()
    environment = EnvironmentSpec(steady, turbulence, tuple(gusts))

    steps = tuple(_step(s, base) for s in top.tables("steps"))
    if not steps:
        raise top.fail("steps", "expected at least one [[steps]]")
    expect = tuple(_expect(x) for x in (top.tables("expect") if top.has("expect") else []))
    top.used.add("expect")
    top.done()
    expect = _check_timeline(source, vehicle, steps, expect)
    return Scenario(meta, vehicle, environment, steps, expect, source)

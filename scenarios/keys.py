"""The key readers that step and expectation classes declare their TOML keys with.

A kind's keys are `{key: (kind, default)}`; kinds: number, integer, text, bool, any (a finite
number, for parameter values), modes (a non-empty list of mode names). REQ as a default makes
the key required. Errors are the strict TOML ones: '<file>: <key>: what was expected'.
"""

from __future__ import annotations

import math
from typing import Any

from firmware_bridge.autopilot.modes import BY_SHORT_NAME
from sitl.strict_toml import ConfigError, Table

NAN = float("nan")
REQ = object()  # the default of a required key
Keys = dict[str, tuple[str, Any]]
MODES = tuple(BY_SHORT_NAME)  # the mode names a scenario may use, in PX4's order (modes.Mode)


class ScenarioError(ConfigError):
    """A bad scenario file; the message names the file and the key."""


def read_value(t: Table, key: str, kind: str, default: Any) -> Any:
    """The value of `key` of table `t` as `kind` (see the module docstring), `default` if absent."""
    if not t.has(key):
        if default is REQ:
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


def read_keys(t: Table, keys: Keys) -> dict[str, Any]:
    """Every declared key in declaration order (the order of Step.args / Expectation.args)."""
    return {key: read_value(t, key, kind, default) for key, (kind, default) in keys.items()}


def in_range(t: Table, key: str, v: float, lo: float, hi: float, what: str, open_: bool = False) -> None:
    ok = lo < v < hi if open_ else lo <= v <= hi
    if not ok:
        raise t.fail(key, f"expected {what}, got {v!r}")


def position_given(north, east, lat, lon) -> bool:
    return (north is not None and east is not None) or (lat is not None and lon is not None)


def check_param(t: Table, name: str, value: Any, key: str) -> None:
    """`name` must be a PX4 parameter of the simulator, and an INT32 one gets a whole number."""
    from firmware_bridge.param_defs import SITL_DEFAULTS, load_definitions

    defs = {d.name: d for d in load_definitions(SITL_DEFAULTS)}
    if name not in defs:
        raise t.fail(key, f"unknown PX4 parameter {name!r}")
    if defs[name].type == "INT32" and (isinstance(value, float) and not value.is_integer()):
        raise t.fail(key, f"{name} is an INT32 parameter, got {value!r}")

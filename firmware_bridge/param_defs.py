"""PX4's parameter definitions: the packaged tables (TSV), their parsing, and the check of a
value against a definition.

Why it looks like this: QGroundControl and MAVSDK only cope with a vehicle whose parameter list
is fixed and typed, and which refuses a bad PARAM_SET by echoing the old value. So every
parameter is declared once, with PX4's facts (type, default, range, unit, enum values), in
px4_params.tsv and px4_params_extra.tsv, and `check_value` is the one place that decides
whether a value is legal; the store (params.py) holds values and never re-decides.
"""

from __future__ import annotations

import math
import numbers
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import Enum
from importlib import resources
from types import MappingProxyType
from typing import Any, Literal

ParamType = Literal["INT32", "REAL32"]
Value = int | float

MAX_NAME_LENGTH = 16  # MAVLink param_id is char[16], unterminated when full
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
MAV_PARAM_TYPES: Mapping[str, int] = MappingProxyType({"INT32": MAV_PARAM_TYPE_INT32, "REAL32": MAV_PARAM_TYPE_REAL32})

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
FLOAT32_MAX = 3.4028234663852886e38

DEFINITION_FILES = ("px4_params.tsv", "px4_params_extra.tsv")

_TSV_TYPES: Mapping[str, ParamType] = MappingProxyType(
    {"Int32": "INT32", "INT32": "INT32", "Float": "REAL32", "REAL32": "REAL32"}
)
_NO_VALUES: Mapping[int, str] = MappingProxyType({})

# What PX4's SITL startup (init.d-posix/rcS) and rc.mc_defaults set for every simulated
# multicopter, so ground stations see a configured vehicle: a known airframe (QGC wants
# SYS_AUTOSTART != 0), sensor ids of the simulated IMU and mag (QGC wants CAL_*_ID != 0) and
# joystick-only input (COM_RC_IN_MODE 1: no RC calibration needed). Left out on purpose:
# RTL_RETURN_ALT 30 / RTL_DESCEND_ALT 10 (px4_params.tsv's defaults win, as its header says),
# CAL_MAG1_ID (one simulated magnetometer), SDLOG_* (no logger), SENS_*_OFF (save-forcing hacks).
SITL_DEFAULTS: Mapping[str, Value] = MappingProxyType(
    {
        "SYS_AUTOSTART": 4001,
        "CAL_ACC0_ID": 1310988,  # DRV_IMU_DEVTYPE_SIM, bus 1, address 1, SIMULATION
        "CAL_GYRO0_ID": 1310988,
        "CAL_MAG0_ID": 197388,
        "COM_RC_IN_MODE": 1,
        "COM_CPU_MAX": -1.0,  # no CPU load to report
        "BAT1_N_CELLS": 4,
        "IMU_INTEG_RATE": 250,
        "IMU_GYRO_RATEMAX": 800,
        "NAV_ACC_RAD": 2.0,
        "NAV_DLL_ACT": 2,  # return on data-link loss (PX4's x500 airframe sets it)
    }
)
# What an airframe implies (rotor geometry, MAV_TYPE, hover thrust, pack) and its own overrides
# come on top of these: firmware_bridge.airframe_params.px4_defaults.


class ParamDefinitionError(ValueError):
    """A bad definition or override; the message names the file and line or the parameter."""


def _f32(x: float) -> float:
    """x rounded to float32, as PX4 holds it (OverflowError if it does not fit)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _looks_like_bitmask(values: Mapping[int, str]) -> bool:
    """True for value lists that name bits (1, 2, 4, 8, ...): any combination is legal there.

    PX4 metadata lists a bitmask's bits apart from enum values, and px4_params.tsv leaves them
    out, so this only guards against a future table that lists bits as values.
    """
    nonzero = [k for k in values if k != 0]
    return len(nonzero) >= 3 and all(k > 0 and k & (k - 1) == 0 for k in nonzero)


def _coerce(value: Any, param_type: str, what: str) -> Value:
    """A definition number in its parameter's Python type (int for INT32, float for REAL32)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamDefinitionError(f"{what}: {value!r} is not a number")
    if param_type == "REAL32":
        return float(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    f = float(value)
    if not f.is_integer():
        raise ParamDefinitionError(f"{what}: {value!r} is not an integer")
    return int(f)


@dataclass(frozen=True)
class ParamDef:
    """One parameter as PX4 declares it. min/max None means unbounded; values names enum members."""

    name: str
    type: ParamType
    default: Value
    min: Value | None = None
    max: Value | None = None
    unit: str = ""
    description: str = ""
    values: Mapping[int, str] = field(default_factory=lambda: _NO_VALUES, hash=False)
    group: str = ""

    def __post_init__(self) -> None:
        n = self.name
        if not isinstance(n, str) or not 0 < len(n) <= MAX_NAME_LENGTH:
            raise ParamDefinitionError(f"{n!r}: a name must be 1..{MAX_NAME_LENGTH} characters")
        if not (n.isascii() and n.isprintable()) or any(c.isspace() for c in n):
            raise ParamDefinitionError(f"{n!r}: a name must be printable ASCII without spaces")
        if self.type not in MAV_PARAM_TYPES:
            raise ParamDefinitionError(f"{n}: type {self.type!r} is not INT32 or REAL32")
        for attr in ("default", "min", "max"):
            v = getattr(self, attr)
            if v is not None or attr == "default":
                object.__setattr__(self, attr, _coerce(v, self.type, f"{n} {attr}"))
        object.__setattr__(
            self, "values", MappingProxyType({int(k): str(label) for k, label in dict(self.values).items()})
        )
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ParamDefinitionError(f"{n}: min {self.min} is above max {self.max}")
        _, _, reason = check_value(self, self.default)
        if reason:
            raise ParamDefinitionError(f"{n}: bad default: {reason}")

    @property
    def mav_param_type(self) -> int:
        """MAV_PARAM_TYPE number for PARAM_VALUE / PARAM_SET (INT32 = 6, REAL32 = 9)."""
        return MAV_PARAM_TYPES[self.type]

    @property
    def enforces_values(self) -> bool:
        """Whether a value must be one of `values`: plain enums yes, bitmasks and no list no."""
        return bool(self.values) and not _looks_like_bitmask(self.values)


class SetStatus(Enum):
    """Outcome of ParamStore.set; every refusal leaves the store unchanged."""

    OK = "ok"
    UNKNOWN_NAME = "unknown name"
    WRONG_TYPE = "wrong type"
    NOT_FINITE = "not finite"
    NOT_INTEGRAL = "not integral"
    BELOW_MIN = "below min"
    ABOVE_MAX = "above max"
    NOT_IN_VALUES = "not one of the values"

    @property
    def mav_param_error(self) -> int:
        """MAV_PARAM_ERROR for a PARAM_ERROR reply: 0 none, 1 does not exist, 2 out of range."""
        if self is SetStatus.OK:
            return 0
        return 1 if self is SetStatus.UNKNOWN_NAME else 2


def check_value(d: ParamDef, value: Any) -> tuple[SetStatus, Value | None, str]:
    """(status, value in the parameter's Python type, reason) for a candidate value of `d`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return SetStatus.WRONG_TYPE, None, f"{value!r} is not a number"
    if d.type == "INT32":
        if isinstance(value, numbers.Integral):
            v: Value = int(value)
        else:
            f = float(value)
            if not f.is_integer():
                return SetStatus.NOT_INTEGRAL, None, f"{value!r} is not an integer (INT32)"
            v = int(f)
        lo = INT32_MIN if d.min is None else d.min
        hi = INT32_MAX if d.max is None else d.max
        if v < lo:
            return SetStatus.BELOW_MIN, None, f"{v} is below min {lo}"
        if v > hi:
            return SetStatus.ABOVE_MAX, None, f"{v} is above max {hi}"
    else:
        v = float(value)
        if not math.isfinite(v) or abs(v) > FLOAT32_MAX:
            return SetStatus.NOT_FINITE, None, f"{value!r} is not a finite float32 (REAL32)"
        # Compare as float32: a ground station sends the float32 nearest the limit, which as a
        # double may sit just outside it (0.8f > 0.8).
        if d.min is not None and _f32(v) < _f32(d.min):
            return SetStatus.BELOW_MIN, None, f"{v} is below min {d.min}"
        if d.max is not None and _f32(v) > _f32(d.max):
            return SetStatus.ABOVE_MAX, None, f"{v} is above max {d.max}"
    if d.enforces_values and v not in d.values:
        return SetStatus.NOT_IN_VALUES, None, f"{v} is not one of {sorted(d.values)}"
    return SetStatus.OK, v, ""


def _parse_number(text: str, param_type: str, what: str) -> Value | None:
    if text == "":
        return None
    try:
        f = float(text)
    except ValueError:
        raise ParamDefinitionError(f"{what}: {text!r} is not a number") from None
    return _coerce(f, param_type, what)


def _parse_values(text: str, what: str) -> dict[int, str]:
    values: dict[int, str] = {}
    for item in filter(None, text.split(";")):
        key, sep, label = item.partition("=")
        try:
            values[int(key)] = label
        except ValueError:
            raise ParamDefinitionError(f"{what}: bad enum item {item!r}") from None
        if not sep:
            raise ParamDefinitionError(f"{what}: bad enum item {item!r}")
    return values


def parse_tsv(text: str, source: str = "<string>") -> tuple[ParamDef, ...]:
    """Definitions from a px4_params.tsv-style table, in file order.

    '#' lines are comments; the first other line names the columns (name, type, default, min,
    max, unit, group, values, optionally description); type is Int32/INT32 or Float/REAL32.
    """
    header: list[str] | None = None
    defs: list[ParamDef] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        cells = line.split("\t")
        if header is None:
            header = [c.strip() for c in cells]
            missing = {"name", "type", "default"} - set(header)
            if missing:
                raise ParamDefinitionError(f"{source}:{lineno}: header lacks {sorted(missing)}")
            continue
        where = f"{source}:{lineno}"
        if len(cells) > len(header):
            raise ParamDefinitionError(f"{where}: {len(cells)} columns, header has {len(header)}")
        row = dict(zip(header, (c.strip() for c in cells)))
        name = row["name"]
        param_type = _TSV_TYPES.get(row["type"])
        if param_type is None:
            raise ParamDefinitionError(f"{where}: {name}: unknown type {row['type']!r}")
        what = f"{where}: {name}"
        default = _parse_number(row["default"], param_type, f"{what} default")
        if default is None:
            raise ParamDefinitionError(f"{what}: no default")
        lo = _parse_number(row.get("min", ""), param_type, f"{what} min")
        hi = _parse_number(row.get("max", ""), param_type, f"{what} max")
        values = _parse_values(row.get("values", ""), what)
        try:
            defs.append(
                ParamDef(
                    name=name,
                    type=param_type,
                    default=default,
                    min=lo,
                    max=hi,
                    unit=row.get("unit", ""),
                    description=row.get("description", ""),
                    values=values,
                    group=row.get("group", ""),
                )
            )
        except ParamDefinitionError as e:
            raise ParamDefinitionError(f"{where}: {e}") from None
    return tuple(defs)


# Altitudes PX4 leaves without a maximum, bounded by the simulator's envelope of 10 km above home
# (autopilot/limits.py MAX_ABOVE_HOME_M, docs/limits.md §5): a PARAM_SET above it is refused as any
# out-of-range value, so a Return or a default takeoff can never climb without end.
SITL_MAXIMA: Mapping[str, Value] = MappingProxyType(
    {"RTL_RETURN_ALT": 10_000.0, "RTL_DESCEND_ALT": 10_000.0, "MIS_TAKEOFF_ALT": 10_000.0}
)


def load_definitions(overrides: Mapping[str, Value] | None = None) -> tuple[ParamDef, ...]:
    """Every packaged definition, sorted by name (so indices are stable), with `overrides`
    replacing defaults (e.g. airframe_params.px4_defaults). An unknown or out-of-range override raises."""
    by_name: dict[str, ParamDef] = {}
    package = resources.files("firmware_bridge")
    for filename in DEFINITION_FILES:
        for d in parse_tsv((package / filename).read_text(encoding="utf-8"), filename):
            if d.name in by_name:
                raise ParamDefinitionError(f"{filename}: {d.name} is defined twice")
            by_name[d.name] = d
    for name, hi in SITL_MAXIMA.items():
        if by_name[name].max is None:
            by_name[name] = replace(by_name[name], max=hi)
    for name, value in (overrides or {}).items():
        if name not in by_name:
            raise ParamDefinitionError(f"override of unknown parameter {name!r}")
        by_name[name] = replace(by_name[name], default=value)
    return tuple(by_name[n] for n in sorted(by_name))

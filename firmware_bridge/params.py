"""The emulated PX4 autopilot's parameter store: definitions, values, validation, persistence.

Why it looks like this: QGroundControl and MAVSDK only cope with a vehicle whose parameter list
is fixed, typed and indexed (param_index 0..count-1, unchanged while connected), which refuses a
bad PARAM_SET by echoing the old value, and which sends INT32 values byte-wise. So definitions
are declared once (PX4's facts, from the packaged TSVs), sorted by name for stable indices, and
every value is checked against them. This module does not speak MAVLink (the param service
does); it only provides the two wire encodings that service needs.

Values keep PX4's units (deg, deg/s, norm, ...), because they are the wire contract; `bind`
turns them into typed SI config objects for control code.

State file format: UTF-8 text, one parameter per line, tab separated, holding only values that
differ from the default (as PX4's `param save`, so a later change of default still applies):

    # firmware_bridge parameters v1: name<TAB>type<TAB>value, non-default values only
    COM_RC_IN_MODE<TAB>INT32<TAB>1
    MPC_XY_VEL_MAX<TAB>REAL32<TAB>10.5

Blank lines and '#' lines are ignored. REAL32 values are written with repr(), so they read back
bit-exact. On load, a line with an unknown name, a type that no longer matches, or a value that
`set` would refuse is skipped with a warning; an unreadable file leaves every default. Each
successful change rewrites the file atomically (temp file in the same folder + os.replace).
"""

from __future__ import annotations

import logging
import math
import numbers
import os
import struct
import tempfile
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from enum import Enum
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, TypeVar

logger = logging.getLogger(__name__)

ParamType = Literal["INT32", "REAL32"]
Value = int | float

MAX_NAME_LENGTH = 16  # MAVLink param_id is char[16], unterminated when full
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
MAV_PARAM_TYPES: Mapping[str, int] = MappingProxyType({"INT32": MAV_PARAM_TYPE_INT32, "REAL32": MAV_PARAM_TYPE_REAL32})

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
FLOAT32_MAX = 3.4028234663852886e38
DEG = math.pi / 180.0  # scale for `bind`: a deg or deg/s parameter times DEG is rad or rad/s

DEFINITION_FILES = ("px4_params.tsv", "px4_params_extra.tsv")
STATE_FILE_HEADER = "# firmware_bridge parameters v1: name<TAB>type<TAB>value, non-default values only"

_TSV_TYPES: Mapping[str, str] = MappingProxyType(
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
        _, _, reason = _check(self, self.default)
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


@dataclass(frozen=True)
class SetResult:
    """What a set did. `value` is the value in force afterwards (the old one after a refusal,
    which is what the PARAM_VALUE echo should carry); None for an unknown name."""

    status: SetStatus
    name: str
    value: Value | None
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.status is SetStatus.OK


def _check(d: ParamDef, value: Any) -> tuple[SetStatus, Value | None, str]:
    """(status, value in the parameter's Python type, reason) for a candidate value."""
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
                    max=hi,  # type: ignore[arg-type]
                    unit=row.get("unit", ""),
                    description=row.get("description", ""),
                    values=values,
                    group=row.get("group", ""),
                )
            )
        except ParamDefinitionError as e:
            raise ParamDefinitionError(f"{where}: {e}") from None
    return tuple(defs)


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
    for name, value in (overrides or {}).items():
        if name not in by_name:
            raise ParamDefinitionError(f"override of unknown parameter {name!r}")
        by_name[name] = replace(by_name[name], default=value)
    return tuple(by_name[n] for n in sorted(by_name))


@dataclass(frozen=True, eq=False)
class _Subscription:
    callback: Callable[[str, Value], None]
    names: frozenset[str] | None


class ParamStore:
    """Parameter values by name and index, validated on set, persisted, observed.

    Indices follow the name-sorted definitions and never change for a store. Thread-safe:
    set() may come from a MAVLink thread while control code reads. Subscribers run after the
    change is stored and saved, outside the lock, in subscription order; an exception in one
    is logged and does not stop the others or fail the set.
    """

    def __init__(self, definitions: Iterable[ParamDef], state_file: Path | str | None = None):
        defs = tuple(sorted(definitions, key=lambda d: d.name))
        self._index = {d.name: i for i, d in enumerate(defs)}
        if len(self._index) != len(defs):
            dup = sorted(n for n, k in Counter(d.name for d in defs).items() if k > 1)
            raise ParamDefinitionError(f"parameters defined twice: {dup}")
        self._defs = defs
        self._values: list[Value] = [d.default for d in defs]
        self._state_file = None if state_file is None else Path(state_file)
        self._subscriptions: list[_Subscription] = []
        self._lock = threading.RLock()
        if self._state_file is not None:
            self._load_state(self._state_file)

    # --- lookup -------------------------------------------------------------------------------
    @property
    def count(self) -> int:
        """param_count on the wire."""
        return len(self._defs)

    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    @property
    def definitions(self) -> tuple[ParamDef, ...]:
        return self._defs

    @property
    def state_file(self) -> Path | None:
        return self._state_file

    def index_of(self, name: str) -> int:
        """param_index of `name` (KeyError if unknown)."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def definition(self, name_or_index: str | int) -> ParamDef:
        """The definition by name (KeyError) or by param_index 0..count-1 (IndexError)."""
        if isinstance(name_or_index, str):
            return self._defs[self.index_of(name_or_index)]
        if isinstance(name_or_index, bool) or not isinstance(name_or_index, numbers.Integral):
            raise TypeError(f"a name or an index, not {name_or_index!r}")
        i = int(name_or_index)
        if not 0 <= i < len(self._defs):
            raise IndexError(f"parameter index {i} not in 0..{len(self._defs) - 1}")
        return self._defs[i]

    def get(self, name: str) -> Value:
        """The current value: int for INT32, float for REAL32 (KeyError if unknown)."""
        i = self.index_of(name)
        with self._lock:
            return self._values[i]

    def items(self) -> tuple[tuple[str, Value], ...]:
        """(name, value) for every parameter in index order, as one consistent snapshot."""
        with self._lock:
            return tuple((d.name, v) for d, v in zip(self._defs, self._values))

    def snapshot(self, names: Iterable[str] | None = None) -> dict[str, Value]:
        """Current values of `names` (all if None) taken together, so they are mutually consistent."""
        with self._lock:
            if names is None:
                return {d.name: v for d, v in zip(self._defs, self._values)}
            return {n: self._values[self.index_of(n)] for n in names}

    # --- change -------------------------------------------------------------------------------
    def set(self, name: str, value: Value) -> SetResult:
        """Validate and store a value; a refusal changes nothing and notifies no one.

        Setting the value already in force succeeds without saving or notifying (as PX4, which
        publishes parameter_update only on a change). A failed save is logged; the new value
        stays in force for this run.
        """
        i = self._index.get(name)
        if i is None:
            return SetResult(SetStatus.UNKNOWN_NAME, name, None, f"unknown parameter {name!r}")
        d = self._defs[i]
        with self._lock:
            old = self._values[i]
            status, new, reason = _check(d, value)
            if status is not SetStatus.OK:
                logger.info("refused %s = %r: %s", name, value, reason)
                return SetResult(status, name, old, f"{name}: {reason}")
            assert new is not None
            if new == old and type(new) is type(old):
                return SetResult(SetStatus.OK, name, old)
            self._values[i] = new
            if self._state_file is not None:
                self._save_state(self._state_file)
            subscribers = [s for s in self._subscriptions if s.names is None or name in s.names]
        for s in subscribers:
            try:
                s.callback(name, new)
            except Exception:
                logger.exception("parameter subscriber %r failed on %s", s.callback, name)
        return SetResult(SetStatus.OK, name, new)

    def subscribe(
        self, callback: Callable[[str, Value], None], names: Iterable[str] | None = None
    ) -> Callable[[], None]:
        """Call callback(name, new_value) after each successful change of `names` (all if None).
        Returns a function that unsubscribes. Unknown names raise KeyError at once."""
        wanted = None if names is None else frozenset(names)
        for n in wanted or ():
            self.index_of(n)
        sub = _Subscription(callback, wanted)
        with self._lock:
            self._subscriptions.append(sub)

        def unsubscribe() -> None:
            with self._lock:
                if sub in self._subscriptions:
                    self._subscriptions.remove(sub)

        return unsubscribe

    # --- persistence --------------------------------------------------------------------------
    def _load_state(self, path: Path) -> None:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return
        except (OSError, UnicodeDecodeError) as e:
            logger.warning("%s: cannot read saved parameters (%s); using defaults", path, e)
            return
        loaded = 0
        for lineno, line in enumerate(text.splitlines(), 1):
            if not line.strip() or line.startswith("#"):
                continue
            where = f"{path}:{lineno}"
            cells = line.strip().split("\t")
            if len(cells) != 3:
                logger.warning("%s: ignored, not name<TAB>type<TAB>value: %r", where, line[:80])
                continue
            name, param_type, raw = cells
            i = self._index.get(name)
            if i is None:
                logger.warning("%s: ignored unknown parameter %r", where, name)
                continue
            d = self._defs[i]
            if param_type != d.type:
                logger.warning("%s: ignored %s saved as %s, defined as %s", where, name, param_type, d.type)
                continue
            try:
                value: Value = int(raw) if d.type == "INT32" else float(raw)
            except ValueError:
                logger.warning("%s: ignored %s, bad value %r", where, name, raw)
                continue
            status, v, reason = _check(d, value)
            if status is not SetStatus.OK or v is None:
                logger.warning("%s: ignored %s: %s", where, name, reason)
                continue
            self._values[i] = v
            loaded += 1
        logger.info("%s: loaded %d saved parameter(s)", path, loaded)

    def _save_state(self, path: Path) -> None:
        """Rewrite the state file atomically with every non-default value (caller holds the lock)."""
        lines = [STATE_FILE_HEADER]
        for d, v in zip(self._defs, self._values):
            if v != d.default:
                lines.append(f"{d.name}\t{d.type}\t{v if d.type == 'INT32' else repr(float(v))}")
        tmp = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write("\n".join(lines) + "\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
            tmp = None
        except OSError as e:
            logger.error("%s: cannot save parameters (%s); the change holds for this run only", path, e)
        finally:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass


# --- typed views for control code ---------------------------------------------------------
C = TypeVar("C")


def bind(store: ParamStore, config_type: Callable[..., C], mapping: Mapping[str, str | tuple[str, float]]) -> C:
    """A typed config object built from one consistent snapshot of the store.

    `mapping` maps each field of `config_type` to a parameter name, or to (name, scale) to
    convert PX4 units to SI, e.g. {"rate_max_rad_s": ("MC_ROLLRATE_MAX", DEG),
    "hover_thrust": "MPC_THR_HOVER"}. Rebuild it from a subscribe() callback on
    `param_names(mapping)` to follow changes.
    """
    values = store.snapshot(param_names(mapping))
    kwargs: dict[str, Value] = {}
    for field_name, spec in mapping.items():
        name, scale = (spec, None) if isinstance(spec, str) else spec
        kwargs[field_name] = values[name] if scale is None else values[name] * scale
    return config_type(**kwargs)


def param_names(mapping: Mapping[str, str | tuple[str, float]]) -> tuple[str, ...]:
    """The parameter names a `bind` mapping reads."""
    return tuple(spec if isinstance(spec, str) else spec[0] for spec in mapping.values())


# --- MAVLink PARAM_ENCODE_BYTEWISE ----------------------------------------------------------
def param_type_from_mav(mav_param_type: int) -> ParamType:
    """'INT32' or 'REAL32' for MAV_PARAM_TYPE 6 or 9 (ValueError otherwise: PX4 uses no other)."""
    for name, number in MAV_PARAM_TYPES.items():
        if number == mav_param_type:
            return name  # type: ignore[return-value]
    raise ValueError(f"MAV_PARAM_TYPE {mav_param_type} is not INT32 (6) or REAL32 (9)")


def encode_bytewise_bytes(value: Value, param_type: str) -> bytes:
    """The 4 little-endian bytes of param_value: an INT32's own bytes, or the float32."""
    if param_type == "INT32":
        if isinstance(value, bool) or not float(value).is_integer():
            raise ValueError(f"INT32 needs an integer, not {value!r}")
        try:
            return struct.pack("<i", int(value))
        except struct.error:
            raise ValueError(f"{value!r} does not fit INT32") from None
    if param_type == "REAL32":
        try:
            return struct.pack("<f", float(value))
        except OverflowError:
            raise ValueError(f"{value!r} does not fit REAL32") from None
    raise ValueError(f"type {param_type!r} is not INT32 or REAL32")


def decode_bytewise_bytes(raw: bytes, param_type: str) -> Value:
    """The value of a 4-byte little-endian param_value field."""
    if len(raw) != 4:
        raise ValueError(f"param_value is 4 bytes, not {len(raw)}")
    if param_type == "INT32":
        return struct.unpack("<i", raw)[0]
    if param_type == "REAL32":
        return struct.unpack("<f", raw)[0]
    raise ValueError(f"type {param_type!r} is not INT32 or REAL32")


def encode_bytewise(value: Value, param_type: str) -> float:
    """param_value as the float a MAVLink library packs (PX4/QGC/MAVSDK byte-wise encoding):
    an INT32's 4 bytes read as a float32 (4001 -> 5.6e-42, not 4001.0); a REAL32 as itself.

    Exact for every value except INT32s whose bytes form a signalling NaN (0x7F800001..
    0x7FBFFFFF and 0xFF800001..0xFFBFFFFF): a float round trip may set their quiet bit. Use
    the *_bytes functions where the raw payload is reachable.
    """
    return struct.unpack("<f", encode_bytewise_bytes(value, param_type))[0]


def decode_bytewise(float_value: float, param_type: str) -> Value:
    """The parameter value carried by a received param_value float (inverse of encode_bytewise)."""
    try:
        raw = struct.pack("<f", float_value)
    except OverflowError:
        raise ValueError(f"{float_value!r} is not a float32") from None
    return decode_bytewise_bytes(raw, param_type)

"""The emulated PX4 autopilot's parameter store: values by name and index, set with
validation, persisted, observed; typed views for control code; the MAVLink byte-wise encoding.

Why it looks like this: ground stations need param_index 0..count-1 unchanged while connected,
a refused PARAM_SET answered with the old value, and INT32 values sent byte-wise. So the store
indexes the definitions (param_defs.py) sorted by name, every set goes through their
`check_value`, and a refusal reports the value still in force. This module does not speak
MAVLink (the param service does); it only provides the two wire encodings that service needs.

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
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from .param_defs import MAV_PARAM_TYPES, ParamDef, ParamDefinitionError, ParamType, SetStatus, Value, check_value

logger = logging.getLogger(__name__)

DEG = math.pi / 180.0  # scale for `bind`: a deg or deg/s parameter times DEG is rad or rad/s
STATE_FILE_HEADER = "# firmware_bridge parameters v1: name<TAB>type<TAB>value, non-default values only"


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
            status, new, reason = check_value(d, value)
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
            status, v, reason = check_value(d, value)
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

"""Strict reading of TOML tables: typed getters, and unknown keys rejected.

Airframe and scenario files share this so every config error reads the same way:
'<file>: <dotted.key>: what was expected'.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any


class ConfigError(ValueError):
    """A bad config file; the message names the file and the key."""


_REQUIRED = object()


def parse(text: str, source: str, error: type[ConfigError] = ConfigError) -> Table:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{source}: not valid TOML: {e}") from None
    return Table(data, source, "", error)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class Table:
    """One TOML table. Read every key with a getter, then call done()."""

    def __init__(self, data: Any, source: str, where: str = "", error: type[ConfigError] = ConfigError):
        self.error = error
        if not isinstance(data, dict):
            raise error(f"{source}: {where or 'file'}: expected a table")
        self.data, self.source, self.where = data, source, where
        self.used: set[str] = set()

    def key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, what: str) -> ConfigError:
        return self.error(f"{self.source}: {self.key(key)}: {what}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(f"{self.source}: missing key '{self.key(key)}'")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _REQUIRED) -> float:
        v = self.raw(key, default)
        if not _is_number(v):
            raise self.fail(key, f"expected a finite number, got {v!r}")
        return float(v)

    def integer(self, key: str, default: Any = _REQUIRED) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"expected an integer, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.fail(key, f"expected true or false, got {v!r}")
        return v

    def text(self, key: str, default: Any = _REQUIRED) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.fail(key, f"expected a string, got {v!r}")
        return v

    def vec(self, key: str, n: int, default: Any = _REQUIRED) -> tuple[float, ...]:
        v = self.raw(key, default)
        if not isinstance(v, (list, tuple)) or len(v) != n or not all(_is_number(x) for x in v):
            raise self.fail(key, f"expected {n} finite numbers, got {v!r}")
        return tuple(float(x) for x in v)

    def vec3(self, key: str, default: Any = _REQUIRED) -> tuple[float, float, float]:
        return self.vec(key, 3, default)  # type: ignore[return-value]

    def matrix3(self, key: str) -> tuple[tuple[float, float, float], ...]:
        """A 3x3 matrix, or its diagonal as 3 numbers."""
        v = self.raw(key)
        if isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v):
            v = [[v[0], 0.0, 0.0], [0.0, v[1], 0.0], [0.0, 0.0, v[2]]]
        if (
            not isinstance(v, list)
            or len(v) != 3
            or not all(isinstance(r, list) and len(r) == 3 and all(_is_number(x) for x in r) for r in v)
        ):
            raise self.fail(key, "expected a 3x3 matrix of finite numbers or 3 diagonal values")
        return tuple((float(r[0]), float(r[1]), float(r[2])) for r in v)

    def table(self, key: str, default: Any = _REQUIRED) -> Table:
        v = self.raw(key, default)
        return Table(v, self.source, self.key(key), self.error)

    def tables(self, key: str, default: Any = _REQUIRED) -> list[Table]:
        v = self.raw(key, default)
        if not isinstance(v, list):
            raise self.fail(key, f"expected an array of tables [[{key}]]")
        return [Table(item, self.source, f"{self.key(key)}[{i}]", self.error) for i, item in enumerate(v)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.error(f"{self.source}: unknown key '{self.key(extra[0])}'")

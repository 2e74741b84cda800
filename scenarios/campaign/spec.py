"""`--vary KEY=SPEC`: a dotted scenario key and the values it takes.

SPEC is a range `start:stop:step` (stop included when the steps land on it, computed in
decimal so 0:1:0.1 ends at 1.0 exactly; integers stay integers), a list `3,5,8` (items are
integers, numbers, true/false or strings), or a distribution `normal(mu,sigma)` /
`uniform(a,b)`: alone it draws one value per flight from the flight's seed; with `xN`
(`normal(5,1)x10`) it draws N values once from the seed base, which become grid points.
"""

from __future__ import annotations

import random
import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Any

ALIASES = {"seed": "metadata.seed"}
MAX_VALUES = 10_000
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
_NUM = r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*"
_DIST = re.compile(rf"^(normal|uniform)\({_NUM},{_NUM}\)(?:x(\d+))?$")
_INT = re.compile(r"^[-+]?\d+$")
EXPECTED = "expected a range start:stop:step, a list a,b,c, or normal(mu,sigma) / uniform(a,b) with an optional xN"


class CampaignError(ValueError):
    """Refused campaign input; the message names the key or option."""


@dataclass(frozen=True)
class Axis:
    key: str  # canonical dotted key (aliases resolved)
    spec: str  # as given, stripped
    values: tuple[Any, ...] = ()  # grid values; () for a per-flight distribution
    dist: tuple[str, float, float] | None = None  # (name, p1, p2) when drawn per flight

    @property
    def per_flight(self) -> bool:
        return self.dist is not None and not self.values

    @property
    def text(self) -> str:
        return f"{self.key}={self.spec}"

    def draw(self, seed: int) -> Any:
        """This axis's value for the flight with `seed` (per-flight distributions)."""
        assert self.dist is not None
        return _draw(self.dist, random.Random(f"campaign:{self.key}:{seed}"))


def parse_key(key: str) -> list[str | int]:
    """'steps[3].s' -> ['steps', 3, 's'] (CampaignError if malformed)."""
    key = ALIASES.get(key, key)
    path: list[str | int] = []
    for seg in key.split("."):
        m = _SEGMENT.match(seg)
        if m is None:
            raise CampaignError(
                f"--vary {key}: expected a dotted scenario key such as environment.wind.steady_m_s or steps[2].s"
            )
        path.append(m.group(1))
        path.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return path


def parse_vary(text: str, seed_base: int = 0) -> Axis:
    """One --vary argument into an Axis (CampaignError naming the key and what was expected)."""
    key, eq, spec = text.partition("=")
    key, spec = key.strip(), spec.strip()
    if not eq or not key:
        raise CampaignError(f"--vary {text!r}: expected KEY=SPEC, e.g. environment.wind.steady_m_s=0:10:2")
    parse_key(key)
    key = ALIASES.get(key, key)
    if not spec:
        raise CampaignError(f"--vary {key}: no values; {EXPECTED}")
    if "(" in spec:
        return _distribution(key, spec, seed_base)
    values = _range(key, spec) if ":" in spec else _list(key, spec)
    if len(set(map(repr, values))) != len(values):
        raise CampaignError(f"--vary {key}: repeated values in {spec!r}; expected each value once")
    return Axis(key, spec, values)


def _range(key: str, spec: str) -> tuple[Any, ...]:
    parts = [p.strip() for p in spec.split(":")]
    bad = CampaignError(
        f"--vary {key}: expected a range start:stop:step of numbers with a step that "
        f"goes from start toward stop, got {spec!r}"
    )
    if len(parts) != 3:
        raise bad
    try:
        start, stop, step = (Decimal(p) for p in parts)
    except InvalidOperation:
        raise bad from None
    if not all(d.is_finite() for d in (start, stop, step)) or step == 0 or (stop - start) / step < 0:
        raise bad
    n = int((stop - start) / step) + 1
    if n > MAX_VALUES:
        raise CampaignError(f"--vary {key}: {n} values in {spec!r}; expected at most {MAX_VALUES}")
    as_int = all(_INT.match(p) for p in parts)
    return tuple(int(start + i * step) if as_int else float(start + i * step) for i in range(n))


def _list(key: str, spec: str) -> tuple[Any, ...]:
    items = [s.strip() for s in spec.split(",")]
    if any(not s for s in items):
        raise CampaignError(f"--vary {key}: an empty item in {spec!r}; {EXPECTED}")
    return tuple(_scalar(s) for s in items)


def _scalar(s: str) -> Any:
    if _INT.match(s):
        return int(s)
    if s in ("true", "false"):
        return s == "true"
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
        return s[1:-1]
    try:
        v = float(s)
    except ValueError:
        return s
    return v if v == v and abs(v) != float("inf") else s


def _distribution(key: str, spec: str, seed_base: int) -> Axis:
    m = _DIST.match(spec.replace(" ", ""))
    if m is None:
        raise CampaignError(
            f"--vary {key}: expected normal(mu,sigma) or uniform(a,b), optionally followed "
            f"by xN for N grid values, got {spec!r}"
        )
    name, p1, p2, count = m.group(1), float(m.group(2)), float(m.group(3)), m.group(4)
    if name == "normal" and p2 < 0:
        raise CampaignError(f"--vary {key}: expected sigma >= 0 in {spec!r}")
    if name == "uniform" and p2 < p1:
        raise CampaignError(f"--vary {key}: expected a <= b in uniform(a,b), got {spec!r}")
    dist = (name, p1, p2)
    if count is None:
        return Axis(key, spec, (), dist)
    n = int(count)
    if not 1 <= n <= MAX_VALUES:
        raise CampaignError(f"--vary {key}: expected 1 <= N <= {MAX_VALUES} in xN, got {spec!r}")
    rng = random.Random(f"campaign:{key}:grid:{seed_base}")
    values = tuple(_draw(dist, rng) for _ in range(n))
    if len(set(values)) != n:
        raise CampaignError(f"--vary {key}: {spec!r} drew a value twice; expected distinct values")
    return Axis(key, spec, values, dist)


def _draw(dist: tuple[str, float, float], rng: random.Random) -> float:
    name, p1, p2 = dist
    v = rng.gauss(p1, p2) if name == "normal" else rng.uniform(p1, p2)
    return float(f"{v:.6g}")  # six significant digits: readable rows and ids


def set_key(data: dict, key: str, value: Any) -> None:
    """Set the dotted `key` in a TOML document (missing tables are made; the schema then judges)."""
    path = parse_key(key)
    node: Any = data
    for i, seg in enumerate(path[:-1]):
        here = ".".join(str(s) for s in path[: i + 1])
        if isinstance(seg, int):
            if not isinstance(node, list) or not -len(node) <= seg < len(node):
                size = len(node) if isinstance(node, list) else 0
                raise CampaignError(f"--vary {key}: index [{seg}] is out of range ({size} entries in the file)")
            node = node[seg]
        else:
            if not isinstance(node, dict):
                raise CampaignError(f"--vary {key}: {here} is not a table in the file")
            node = node.setdefault(seg, {} if not isinstance(path[i + 1], int) else [])
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or not 0 <= last < len(node):
            raise CampaignError(f"--vary {key}: index [{last}] is out of range")
        node[last] = value
    elif not isinstance(node, dict):
        raise CampaignError(f"--vary {key}: its parent is not a table in the file")
    else:
        node[last] = value


def fmt(value: Any) -> str:
    """A grid value as written in rows.csv and row ids."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)

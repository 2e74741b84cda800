"""A campaign: one scenario file, its varied keys, and the flights they make.

The grid is the cartesian product of the grid axes (in --vary order); each point flies
--runs times with seeds S, S+1, ... A flight is named by its grid values and seed
(`row_id`, e.g. `environment.wind.steady_m_s=5,seed=3`); per-flight distributions are
drawn from that seed, so they add columns, not identity. Every flight's document is
checked by the scenario schema before anything is submitted.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..schema import ScenarioError, read_scenario_data, scenario_from_data
from .spec import Axis, CampaignError, fmt, parse_vary, set_key

SEED_KEY = "metadata.seed"
MAX_FLIGHTS = 100_000


@dataclass(frozen=True)
class Flight:
    row_id: str
    point: tuple[Any, ...]  # grid values, in the order of Campaign.grid_axes
    seed: int
    drawn: tuple[Any, ...]  # per-flight draws, in the order of Campaign.drawn_axes
    data: dict = field(compare=False, repr=False)


@dataclass
class Campaign:
    file: Path
    axes: list[Axis]
    runs: int
    seed_base: int
    scenario_sha256: str
    base_data: dict = field(repr=False)
    expectations: list[str] = field(default_factory=list)  # 'expect[i].type' of the file
    flights: list[Flight] = field(default_factory=list)

    @property
    def grid_axes(self) -> list[Axis]:
        return [a for a in self.axes if not a.per_flight and a.key != SEED_KEY]

    @property
    def drawn_axes(self) -> list[Axis]:
        return [a for a in self.axes if a.per_flight]

    @property
    def value_keys(self) -> list[str]:
        return [a.key for a in self.grid_axes] + [a.key for a in self.drawn_axes]

    def definition(self) -> dict:
        """What identifies the campaign (stored in the report's campaign.json)."""
        return {
            "scenario_sha256": self.scenario_sha256,
            "vary": [a.text for a in self.axes],
            "runs": self.runs,
            "seed_base": self.seed_base,
        }

    @property
    def tag(self) -> str:
        """A short hash of the definition (prefix of the Dask task keys)."""
        return hashlib.sha1(json.dumps(self.definition(), sort_keys=True).encode()).hexdigest()[:10]


def build_campaign(file: str | Path, vary: list[str], runs: int = 1, seed_base: int | None = None) -> Campaign:
    """Parse and check everything; CampaignError (or ScenarioError) before anything flies."""
    file = Path(file)
    if runs < 1:
        raise CampaignError(f"--runs: expected at least 1 flight per grid point, got {runs}")
    try:
        text = file.read_bytes()
    except OSError as e:
        raise CampaignError(f"{file}: cannot read: {e}") from None
    data = read_scenario_data(file)
    base_sc = scenario_from_data(copy.deepcopy(data), str(file), file.parent)  # the file itself is valid
    if seed_base is None:
        seed_base = base_sc.metadata.seed
    axes = [parse_vary(v, seed_base) for v in vary]
    keys = [a.key for a in axes]
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise CampaignError(f"--vary {dup}: given twice; expected each key once")
    seed_axis = next((a for a in axes if a.key == SEED_KEY), None)
    if seed_axis is not None and (seed_axis.per_flight or runs != 1):
        raise CampaignError(
            f"--vary {SEED_KEY}: the seed is varied by its list or range, so expected --runs 1 "
            f"and no per-flight distribution of it"
        )
    c = Campaign(
        file,
        axes,
        runs,
        seed_base,
        hashlib.sha256(text).hexdigest(),
        data,
        [f"expect[{i}].{e.type}" for i, e in enumerate(base_sc.expect)],
    )
    seeds = list(seed_axis.values) if seed_axis is not None else [seed_base + i for i in range(runs)]
    grid = [a.values for a in c.grid_axes]
    total = len(seeds) * _product_size(grid)
    if total > MAX_FLIGHTS:
        raise CampaignError(f"--vary: {total} flights; expected at most {MAX_FLIGHTS}")
    for point in itertools.product(*grid):
        for seed in seeds:
            c.flights.append(_flight(c, point, seed))
    return c


def _product_size(grid: list[tuple]) -> int:
    n = 1
    for values in grid:
        n *= len(values)
    return n


def _flight(c: Campaign, point: tuple, seed: Any) -> Flight:
    data = copy.deepcopy(c.base_data)
    drawn = tuple(a.draw(seed) if isinstance(seed, int) else None for a in c.drawn_axes)
    assignments = (
        list(zip([a.key for a in c.grid_axes], point))
        + [(SEED_KEY, seed)]
        + list(zip([a.key for a in c.drawn_axes], drawn))
    )
    for key, value in assignments:
        set_key(data, key, value)
    row_id = row_id_of([a.key for a in c.grid_axes], point, seed)
    try:
        scenario_from_data(copy.deepcopy(data), str(c.file), c.file.parent)
    except ScenarioError as e:
        shown = ", ".join(f"{'seed' if k == SEED_KEY else k}={fmt(v)}" for k, v in assignments)
        raise CampaignError(f"--vary: the flight {shown} is refused: {e}") from None
    return Flight(row_id, point, seed, drawn, data)


_UNSAFE = re.compile(r"[^A-Za-z0-9_.=,+\-\[\]]")


def row_id_of(keys: list[str], point: tuple, seed: Any) -> str:
    """'k1=v1,k2=v2,seed=S': a flight's name in rows.csv and logs/ (filesystem-safe)."""
    parts = [f"{k}={fmt(v)}" for k, v in zip(keys, point)] + [f"seed={fmt(seed)}"]
    return _UNSAFE.sub("_", ",".join(parts))

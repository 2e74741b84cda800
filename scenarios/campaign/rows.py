"""Result rows: the columns, the resumable rows.csv writer and campaign.json.

rows.csv is appended one flushed line per flight as it arrives. A rerun reads the row ids
already there (dropping a last line cut short by a kill) and flies only the others;
campaign.json holds the campaign's definition and a rerun with another one is refused.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
from pathlib import Path
from typing import Any

from .grid import Campaign, Flight
from .spec import CampaignError, fmt
from .task import METRICS

FIXED = ("passed", "reason", "crashed", "landed", *METRICS, "sim_time_s", "wall_time_s", "worker")
# columns that differ between two runs of the same flight (the rest is deterministic)
UNSTABLE = ("wall_time_s", "worker")


def columns(c: Campaign) -> list[str]:
    out = ["row_id", *c.value_keys, "seed", *FIXED]
    for name in c.expectations:
        out += [name, f"{name}.value", f"{name}.detail"]
    return out


def flight_values(c: Campaign, f: Flight) -> dict[str, Any]:
    """The flight's identity columns, values as in its row id."""
    values = {k: fmt(v) for k, v in zip(c.value_keys, f.point + f.drawn)}
    return {"row_id": f.row_id, **values, "seed": fmt(f.seed)}


def cell(v: Any) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.7g}"
    return "" if v is None else " ".join(fmt(v).splitlines())  # one line per row


class RowWriter:
    """Append rows to DIR/rows.csv, one flushed line each; knows which ids are in already.
    The file is locked while open: a second sweep on the same report is refused."""

    def __init__(self, report: Path, c: Campaign):
        report.mkdir(parents=True, exist_ok=True)
        self.columns = columns(c)
        check_definition(report, c)
        self.path = report / "rows.csv"
        self.done: dict[str, dict[str, str]] = {}
        raw = open(self.path, "a+b")
        try:
            fcntl.flock(raw, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raw.close()
            raise CampaignError(f"{self.path}: another sweep is writing this report") from None
        raw.seek(0)
        content = raw.read()
        if content and not content.endswith(b"\n"):  # a line cut short by a kill: drop it, it flies again
            content = content[: content.rfind(b"\n") + 1]
            raw.truncate(len(content))
        self._f = io.TextIOWrapper(raw, encoding="utf-8", newline="")
        self._w = csv.writer(self._f)
        records = list(csv.reader(io.StringIO(content.decode("utf-8"), newline="")))
        if not records:
            self._w.writerow(self.columns)
            self._f.flush()
        elif records[0] != self.columns:
            self._f.close()
            raise CampaignError(f"{self.path}: its columns are not this campaign's; use another --report")
        for r in records[1:]:
            if len(r) == len(self.columns):
                self.done.setdefault(r[0], dict(zip(self.columns, r)))

    def write(self, row: dict[str, Any]) -> bool:
        """Append the row unless its flight is in already; False if skipped."""
        if row["row_id"] in self.done:
            return False
        cells = [cell(row.get(k)) for k in self.columns]
        self._w.writerow(cells)
        self._f.flush()
        self.done[row["row_id"]] = dict(zip(self.columns, cells))
        return True

    def close(self) -> None:
        self._f.close()


def check_definition(report: Path, c: Campaign) -> None:
    """Write DIR/campaign.json, or refuse when it holds another campaign."""
    path = report / "campaign.json"
    mine = {**c.definition(), "scenario": str(c.file)}
    if path.exists():
        try:
            theirs = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise CampaignError(f"{path}: unreadable ({e}); use another --report") from None
        diff = [k for k in c.definition() if theirs.get(k) != mine[k]]
        if diff:
            shown = "; ".join(f"{k}: {theirs.get(k)!r} there, {mine[k]!r} here" for k in diff)
            raise CampaignError(
                f"{path}: the report holds another campaign ({shown}); "
                f"rerun the same command to resume, or use another --report"
            )
        return
    path.write_text(json.dumps(mine, indent=2) + "\n", encoding="utf-8")


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def pass_rates(c: Campaign, rows: list[dict[str, str]]) -> list[tuple[tuple[str, ...], int, int]]:
    """(grid values, flights, passed) per grid point, in grid order (points with rows only)."""
    keys = [a.key for a in c.grid_axes]
    order: dict[tuple[str, ...], list[int]] = {}
    for f in c.flights:
        order.setdefault(tuple(fmt(v) for v in f.point), [0, 0])
    for r in rows:
        k = tuple(r[key] for key in keys)
        if k in order:
            order[k][0] += 1
            order[k][1] += r["passed"] == "1"
    return [(k, n, p) for k, (n, p) in order.items() if n]

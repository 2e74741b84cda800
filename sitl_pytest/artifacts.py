"""A failed test's plot, from its truth CSV (sitl/truth_csv.py's columns): the track seen from
above (east right, north up, equal aspect) and the altitude above home over simulated time, in
one PNG beside the CSV (docs/pytest_plugin.md §3).

Matplotlib's Agg renderer on a bare Figure: no pyplot, no display, no global state.
"""

from __future__ import annotations

import csv
from pathlib import Path

from matplotlib.figure import Figure

DPI = 100


def read_track(truth_csv: Path) -> tuple[list[float], list[float], list[float], list[float]]:
    """(t_s, north_m, east_m, altitude above home m) of every row of a truth CSV."""
    t: list[float] = []
    north: list[float] = []
    east: list[float] = []
    up: list[float] = []
    with open(truth_csv, newline="") as f:
        for row in csv.DictReader(f):
            try:
                values = float(row["t_s"]), float(row["north_m"]), float(row["east_m"]), -float(row["down_m"])
            except (KeyError, TypeError, ValueError):  # a row cut short when the log stopped
                continue
            for column, v in zip((t, north, east, up), values):
                column.append(v)
    return t, north, east, up


def write_plot(truth_csv: Path, title: str) -> Path:
    """Write STEM-plot.png beside truth_csv (STEM: the CSV's name without -truth.csv) and return it."""
    t, north, east, up = read_track(truth_csv)
    fig = Figure(figsize=(11.0, 4.5))
    top, alt = fig.subplots(1, 2, gridspec_kw={"width_ratios": (1, 1.4)})
    top.plot(east, north, color="tab:blue", lw=1.2)
    if east:
        top.plot(east[0], north[0], "o", color="tab:green", label="start")
        top.plot(east[-1], north[-1], "x", color="tab:red", label="end")
        top.legend(loc="best", fontsize=8)
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("track (top view)")
    top.grid(True, alpha=0.3)
    alt.plot(t, up, color="tab:blue", lw=1.2)
    alt.set_xlabel("simulated time (s)")
    alt.set_ylabel("altitude above home (m)")
    alt.set_title("altitude")
    alt.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    stem = truth_csv.name.removesuffix("-truth.csv").removesuffix(".csv")
    out = truth_csv.with_name(f"{stem}-plot.png")
    fig.savefig(out, dpi=DPI)
    return out

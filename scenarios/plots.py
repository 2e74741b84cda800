"""PNG plots of a flown scenario: `write_plots(result, out_dir) -> [Path]`.

track.png (top view: east right, north up, equal aspect, with the uploaded waypoints and
the fence circle), altitude.png, attitude.png, speed.png and setpoints.png (position
setpoint against the truth; gaps where the autopilot had none). Each failed expectation is
marked where it failed (a red dashed line at `at_s`, a red cross at `where_ned` on the top
view) and a crash by a black line and cross; the failures are listed on the top view.
Matplotlib's Agg renderer on a bare Figure: no pyplot, no display, no global state.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from .runner import TRACE_FIELDS, ScenarioResult

DPI = 100
COL = {name: i for i, name in enumerate(TRACE_FIELDS)}
FAIL = "tab:red"


def write_plots(result: ScenarioResult, out_dir: str | Path) -> list[Path]:
    """Write the plots of `result` into out_dir (created); [] when nothing was traced."""
    if not result.trace:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = _columns(result.trace)
    paths = []
    for name, draw in (
        ("track", _track),
        ("altitude", _altitude),
        ("attitude", _attitude),
        ("speed", _speed),
        ("setpoints", _setpoints),
    ):
        fig = draw(result, data)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=DPI)
        paths.append(path)
    return paths


def _columns(trace: list[tuple]) -> dict[str, np.ndarray]:
    arr = np.array([tuple(float(v) for v in row[: len(TRACE_FIELDS)]) for row in trace], dtype=float)
    if arr.shape[1] < len(TRACE_FIELDS):  # an older trace: pad the missing columns with NaN
        arr = np.hstack([arr, np.full((len(arr), len(TRACE_FIELDS) - arr.shape[1]), np.nan)])
    return {name: arr[:, i] for name, i in COL.items()}


def _title(result: ScenarioResult, what: str) -> str:
    return f"{result.name}: {what} ({'PASS' if result.passed else 'FAIL'})"


def _figure(result: ScenarioResult, what: str, rows: int, size=(9.0, 5.0)):
    fig = Figure(figsize=size, dpi=DPI)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    fig.suptitle(_title(result, what), fontsize=11, x=0.09, ha="left")
    fig.subplots_adjust(left=0.09, right=0.97, top=0.9, bottom=0.1, hspace=0.12)
    axes[-1].set_xlabel("simulated time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _time_marks(result: ScenarioResult, data, axes) -> None:
    """Vertical lines at the failed expectations' times and at a crash, labelled on the top axes."""
    marks = [(c.at_s, c.expectation, FAIL) for c in result.checks if not c.passed and c.at_s is not None]
    if result.crashed:
        t = result.crash_t_s if result.crash_t_s is not None else float(data["t_s"][-1])
        marks.append((t, "crash", "black"))
    for t, label, colour in marks:
        for ax in axes:
            ax.axvline(t, color=colour, ls="--", lw=1.2)
        axes[0].annotate(
            _short(label),
            xy=(t, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(-4, -3),
            textcoords="offset points",
            rotation=90,
            ha="right",
            va="top",
            fontsize=7,
            color=colour,
        )


def _short(text: str, width: int = 60) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def _track(result: ScenarioResult, d):
    fig = Figure(figsize=(7.5, 7.5), dpi=DPI)
    ax = fig.add_subplot(1, 1, 1)
    fig.subplots_adjust(left=0.11, right=0.97, top=0.93, bottom=0.09)
    ax.set_title(_title(result, "top view"), fontsize=11)
    ax.plot(d["east_m"], d["north_m"], color="tab:blue", lw=1.5, label="track")
    ax.plot(0.0, 0.0, marker="^", color="tab:green", ms=9, ls="none", label="home")
    ax.plot(d["east_m"][-1], d["north_m"][-1], marker="o", color="tab:blue", ms=6, ls="none", label="end")
    if result.waypoints_ned:
        wp = np.array(result.waypoints_ned, dtype=float)
        ax.plot(wp[:, 1], wp[:, 0], ls=":", color="tab:orange", marker="s", ms=6, label="waypoints")
        for i, (n, e, _) in enumerate(wp):
            ax.annotate(str(i), (e, n), xytext=(4, 4), textcoords="offset points", fontsize=8, color="tab:orange")
    if result.fence_radius_m:
        ax.add_patch(
            Circle(
                (0.0, 0.0),
                result.fence_radius_m,
                fill=False,
                color="tab:purple",
                ls="--",
                label=f"fence {result.fence_radius_m:g} m",
            )
        )
    for c in result.checks:
        if not c.passed and c.where_ned is not None:
            ax.plot(c.where_ned[1], c.where_ned[0], marker="x", color=FAIL, ms=10, mew=2, ls="none")
            right = c.where_ned[1] > float(np.nanmean(d["east_m"]))  # label toward the middle
            ax.annotate(
                _short(c.expectation, 40),
                (c.where_ned[1], c.where_ned[0]),
                xytext=(-6 if right else 6, -12),
                textcoords="offset points",
                ha="right" if right else "left",
                fontsize=7,
                color=FAIL,
            )
    if result.crashed:
        ax.plot(d["east_m"][-1], d["north_m"][-1], marker="X", color="black", ms=12, ls="none", label="crash")
    if result.failures:
        lines = [textwrap.shorten(f, 90, placeholder="...") for f in result.failures[:6]]
        ax.text(
            0.01,
            0.01,
            "\n".join(lines),
            transform=ax.transAxes,
            fontsize=7,
            color=FAIL,
            va="bottom",
            bbox=dict(facecolor="white", alpha=0.8, edgecolor=FAIL),
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, alpha=0.3)
    ax.margins(0.08)
    ax.legend(loc="best", fontsize=8)
    return fig


def _legend(ax) -> None:
    """Above the axes, at the right: never over the data or the marks' labels."""
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=4, fontsize=8, frameon=False, borderaxespad=0.2)


def _altitude(result: ScenarioResult, d):
    fig, (ax,) = _figure(result, "altitude", 1)
    t = d["t_s"]
    ax.plot(t, -d["down_m"], color="tab:blue", label="altitude")
    ax.plot(t, -d["sp_down_m"], color="tab:orange", ls="--", label="setpoint")
    ax.fill_between(
        t,
        0,
        1,
        where=d["on_ground"] > 0.5,
        transform=ax.get_xaxis_transform(),
        color="tab:gray",
        alpha=0.15,
        lw=0,
        label="on ground",
    )
    ax.set_ylabel("above home (m)")
    _legend(ax)
    _time_marks(result, d, [ax])
    return fig


def _attitude(result: ScenarioResult, d):
    fig, (a1, a2) = _figure(result, "attitude", 2)
    t = d["t_s"]
    a1.plot(t, np.degrees(d["roll_rad"]), label="roll")
    a1.plot(t, np.degrees(d["pitch_rad"]), label="pitch")
    a1.set_ylabel("deg")
    _legend(a1)
    yaw = np.degrees(d["yaw_rad"])
    yaw[1:][np.abs(np.diff(yaw)) > 180.0] = np.nan  # break the line where it wraps at +-180
    a2.plot(t, yaw, color="tab:green", label="yaw")
    a2.set_ylim(-185, 185)
    a2.set_yticks([-180, -90, 0, 90, 180])
    a2.set_ylabel("yaw (deg)")
    _time_marks(result, d, [a1, a2])
    return fig


def _speed(result: ScenarioResult, d):
    fig, (ax,) = _figure(result, "speed", 1)
    t, vn, ve, vd = d["t_s"], d["vn_m_s"], d["ve_m_s"], d["vd_m_s"]
    ax.plot(t, np.sqrt(vn**2 + ve**2 + vd**2), color="black", label="ground speed (3-D)")
    ax.plot(t, np.hypot(vn, ve), color="tab:blue", label="horizontal")
    ax.plot(t, -vd, color="tab:orange", label="climb")
    ax.set_ylabel("m/s")
    _legend(ax)
    _time_marks(result, d, [ax])
    return fig


def _setpoints(result: ScenarioResult, d):
    fig, axes = _figure(result, "position setpoint tracking", 3, size=(9.0, 7.0))
    t = d["t_s"]
    for ax, (label, truth, sp, sign) in zip(
        axes,
        (
            ("north (m)", "north_m", "sp_north_m", 1.0),
            ("east (m)", "east_m", "sp_east_m", 1.0),
            ("altitude (m)", "down_m", "sp_down_m", -1.0),
        ),
    ):
        ax.plot(t, sign * d[truth], color="tab:blue", label="truth")
        ax.plot(t, sign * d[sp], color="tab:orange", ls="--", label="setpoint")
        ax.set_ylabel(label)
    _legend(axes[0])
    _time_marks(result, d, list(axes))
    return fig

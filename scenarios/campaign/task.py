"""The Dask task: one flight in a worker, returned as a small row.

The worker builds the scenario from the document, flies it with run_scenario (lockstep,
ephemeral loopback ports) and keeps only numbers: pass/fail, the reason, each
expectation's verdict and the first number of its detail, and metrics of the truth trace.
Logs are written only with keep_logs, into a temporary folder whose files come back as
bytes (so they reach the report from any worker host); otherwise nothing is written.
"""

from __future__ import annotations

import math
import os
import re
import socket
import tempfile
from pathlib import Path
from typing import Any

METRICS = ("final_dist_home_m", "max_alt_m", "max_alt_err_m", "max_xy_err_m", "max_tilt_deg", "max_speed_m_s")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def warm() -> int:
    """Import the flight's modules (run once per worker at start-up); returns the pid."""
    import scenarios.runner  # noqa: F401
    import sitl_runtime.builtin  # noqa: F401

    return os.getpid()


def fly_flight(row_id: str, data: dict, source: str, base: str, keep_logs: bool = False) -> dict:
    """Fly one flight; returns {'row': {column: value}, 'logs': {relative path: bytes}}."""
    from ..runner import run_scenario
    from ..schema import scenario_from_data

    sc = scenario_from_data(data, source, Path(base))
    logs: dict[str, bytes] = {}
    if keep_logs:
        with tempfile.TemporaryDirectory(prefix="sitl-flight-") as tmp:
            result = run_scenario(sc, report_dir=tmp)
            for f in sorted(Path(tmp).rglob("*")):
                if f.is_file():
                    logs[f.relative_to(tmp).as_posix()] = f.read_bytes()
    else:
        result = run_scenario(sc)
    row = {"row_id": row_id, **result_columns(result)}
    return {"row": row, "logs": logs}


def result_columns(result: Any) -> dict[str, Any]:
    """The row of one ScenarioResult (without the grid values)."""
    row: dict[str, Any] = {"passed": result.passed, "reason": result.reason, "crashed": result.crashed}
    row.update(trace_metrics(result.trace))
    row["sim_time_s"] = result.sim_time_s
    row["wall_time_s"] = result.wall_time_s
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    for i, c in enumerate(result.checks):
        name = f"expect[{i}].{c.expectation.split(' ', 1)[0]}"
        m = _NUMBER.search(c.detail)
        row[name] = c.passed
        row[f"{name}.value"] = float(m.group()) if m else math.nan
        row[f"{name}.detail"] = c.detail
    return row


def trace_metrics(trace: list[tuple]) -> dict[str, Any]:
    """landed and METRICS from the 10 Hz truth trace (NaN when it is empty)."""
    from ..runner import TRACE_FIELDS

    ix = {name: i for i, name in enumerate(TRACE_FIELDS)}
    out: dict[str, Any] = {"landed": False, **{m: math.nan for m in METRICS}}
    if not trace:
        return out
    n, e, d, g = ix["north_m"], ix["east_m"], ix["down_m"], ix["on_ground"]
    airborne = [r for r in trace if not r[g]]
    out["landed"] = bool(trace[-1][g]) and bool(airborne)
    out["final_dist_home_m"] = math.hypot(trace[-1][n], trace[-1][e])
    out["max_alt_m"] = max(-r[d] for r in trace)
    out["max_tilt_deg"] = max(
        math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r[ix["roll_rad"]]) * math.cos(r[ix["pitch_rad"]])))))
        for r in trace
    )
    out["max_speed_m_s"] = max(
        math.sqrt(r[ix["vn_m_s"]] ** 2 + r[ix["ve_m_s"]] ** 2 + r[ix["vd_m_s"]] ** 2) for r in trace
    )
    if "sp_down_m" in ix:
        sn, se, sd = ix["sp_north_m"], ix["sp_east_m"], ix["sp_down_m"]
        alt = [abs(r[d] - r[sd]) for r in airborne if math.isfinite(r[sd])]
        xy = [math.hypot(r[n] - r[sn], r[e] - r[se]) for r in airborne if math.isfinite(r[sn]) and math.isfinite(r[se])]
        out["max_alt_err_m"] = max(alt) if alt else math.nan
        out["max_xy_err_m"] = max(xy) if xy else math.nan
    return out

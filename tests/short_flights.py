"""Scenario text for tests that need a short real flight: wait_ready, arm, take off to
alt_m and wait until above reached_m; the test adds its own steps and expectations."""

from __future__ import annotations


def takeoff_then(
    name: str,
    rest: str = "",
    *,
    seed: int | str = 1,
    alt_m: float = 3.0,
    reached_m: float = 2.5,
    timeout_s: float = 20,
    time_limit_s: float | None = None,
    tables: str = "",
) -> str:
    """tables: more TOML tables (e.g. [environment.wind]) before the steps; rest: after them."""
    limit = f"time_limit_s = {time_limit_s}\n" if time_limit_s is not None else ""
    return f"""
[metadata]
name = "{name}"
seed = {seed}
{limit}
{tables}

[[steps]]
action = "wait_ready"

[[steps]]
action = "arm"

[[steps]]
action = "takeoff"
alt_m = {alt_m}

[[steps]]
action = "wait_until"
condition = "altitude > {reached_m}"
timeout_s = {timeout_s}
{rest}
"""

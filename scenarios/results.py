"""What a flown scenario gives: its ScenarioResult with one CheckResult per expectation."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class CheckResult:
    expectation: str
    passed: bool
    detail: str
    at_s: float | None = None  # when it failed (or passed), for the plots' marker; None: no one time
    where_ned: tuple[float, float, float] | None = None  # the point it concerns, NED from home, if any


@dataclass
class ScenarioResult:
    name: str
    source: str
    passed: bool
    reason: str = ""  # why it failed (a step, a crash, an error), "" if the flight went through
    checks: list[CheckResult] = field(default_factory=list)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    trace: list[tuple] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    statustexts: list[tuple[float, str]] = field(default_factory=list)
    crashed: bool = False
    files: list[Path] = field(default_factory=list)
    waypoints_ned: list[tuple[float, float, float]] = field(default_factory=list)  # uploaded mission, NED
    fence_radius_m: float | None = None  # GF_MAX_HOR_DIST when the scenario set one > 0
    crash_t_s: float | None = None  # when ground contact reported the crash
    crash_detail: str = ""  # e.g. 'impact 7.3 m/s at (12.0, 3.1) m'
    airframe: str = ""  # the airframe flown (name), "" if it was never loaded
    skipped: str = ""  # why it was not flown on this airframe (then passed is False and nothing flew)
    seed: int | None = None  # the scenario's [metadata] seed (the flight's), None if not known

    @property
    def failures(self) -> list[str]:
        out = [self.reason] if self.reason else []
        return out + [f"{c.expectation}: {c.detail}" for c in self.checks if not c.passed]

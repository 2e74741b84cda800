"""PX4's battery estimate (battery_status): charge remaining and the warning level, from the
simulated battery's readings and the BAT1_* / BAT_*_THR parameters."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .status import BatteryEstimate
from .types import NAN

LEVELS = ("none", "low", "critical", "emergency")  # in order of severity


class BatteryEstimator:
    """The charge estimate and its warning level; `update` on each BatteryReading."""

    def __init__(self, param: Callable[[str], float]):
        self.param = param
        self.seen = False
        self.voltage_v = NAN
        self.current_a = NAN
        self.consumed_mah = 0.0
        self.remaining = 1.0  # 0..1
        self.warning = "none"  # set by the commander when it acts on a new level
        self._start: tuple[float, float] | None = None  # (remaining, consumed mAh) at first reading

    def update(self, r: Any) -> None:
        """One sitl.sensors.BatteryReading."""
        self.seen = True
        self.voltage_v, self.current_a = r.voltage_v, r.current_a
        self.consumed_mah = r.consumed_mah
        self.remaining = self._remaining(r)

    def level(self) -> str:
        """The warning level the charge is at now (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR)."""
        r, p = self.remaining, self.param
        if r <= p("BAT_EMERGEN_THR"):
            return "emergency"
        if r <= p("BAT_CRIT_THR"):
            return "critical"
        if r <= p("BAT_LOW_THR"):
            return "low"
        return "none"

    def estimate(self) -> BatteryEstimate:
        return BatteryEstimate(
            self.seen,
            self.voltage_v,
            self.current_a,
            self.consumed_mah,
            self.remaining,
            self.warning,
            int(self.param("BAT1_N_CELLS")) or 4,
        )

    def _remaining(self, r: Any) -> float:
        """PX4's estimate: the cell voltage (load-compensated with BAT1_R_INTERNAL) gives the
        charge at the first reading; after that, charge drawn over BAT1_CAPACITY when set."""
        cells = int(self.param("BAT1_N_CELLS")) or 4
        v_cell = (r.voltage_v + r.current_a * max(self.param("BAT1_R_INTERNAL"), 0.0)) / cells
        empty, full = self.param("BAT1_V_EMPTY"), self.param("BAT1_V_CHARGED")
        by_voltage = max(0.0, min(1.0, (v_cell - empty) / (full - empty)))
        cap = self.param("BAT1_CAPACITY")
        if cap <= 0:
            return float(by_voltage)
        if self._start is None:
            self._start = (by_voltage, r.consumed_mah)
        start, consumed0 = self._start
        remaining: float = max(0.0, min(1.0, start - (r.consumed_mah - consumed0) / cap))
        return remaining

"""PX4's battery estimate (battery_status): charge remaining and the warning level, from the
simulated battery's readings and the BAT1_* / BAT_*_THR parameters; and the SIM_BAT_*
parameters of PX4's simulated pack, handed to sitl's SimBattery (docs/battery.md §1, §2)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sitl.sim_battery import SimBattery, SimBatterySettings

from ..params import ParamStore
from .status import BatteryEstimate
from .types import NAN

# what SimBatterySettings is made of: PX4's parameters, read again whenever one changes
SIM_BATTERY_PARAMS = (
    "SIM_BAT_DRAIN",
    "SIM_BAT_MIN_PCT",
    "SIM_BAT_ENABLE",
    "BAT1_N_CELLS",
    "BAT1_V_EMPTY",
    "BAT1_V_CHARGED",
)


def sim_battery_settings(param: Callable[[str], float]) -> SimBatterySettings:
    """The simulated pack's settings from the parameters (BAT1_N_CELLS 0, unknown, reads as 4)."""
    return SimBatterySettings(
        drain_s=float(param("SIM_BAT_DRAIN")),
        min_fraction=float(param("SIM_BAT_MIN_PCT")) / 100.0,
        enabled=int(param("SIM_BAT_ENABLE")) != 0,
        cells=int(param("BAT1_N_CELLS")) or 4,
        v_empty_cell=float(param("BAT1_V_EMPTY")),
        v_full_cell=float(param("BAT1_V_CHARGED")),
    )


def connect_sim_battery(pack: SimBattery, params: ParamStore, armed: Callable[[], bool]) -> Callable[[], None]:
    """Drive `pack` as PX4's battery_simulator is driven: its settings from `params`, live (a
    PARAM_SET applies at the pack's next update), and drained while armed() holds. Returns the
    function that stops following the parameters."""

    def param(name: str) -> float:
        return float(params.get(name))

    def changed(name: str, value: object) -> None:
        pack.configure(sim_battery_settings(param))

    pack.configure(sim_battery_settings(param))
    pack.connect(armed)
    return params.subscribe(changed, SIM_BATTERY_PARAMS)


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
        charge at the first reading; after that, charge drawn over BAT1_CAPACITY when set.
        Without a current (NaN: PX4's simulated pack has no current sensor) the voltage alone,
        at every reading (docs/battery.md §2)."""
        cells = int(self.param("BAT1_N_CELLS")) or 4
        no_current = r.current_a != r.current_a
        load_v = 0.0 if no_current else r.current_a * max(self.param("BAT1_R_INTERNAL"), 0.0)
        v_cell = (r.voltage_v + load_v) / cells
        empty, full = self.param("BAT1_V_EMPTY"), self.param("BAT1_V_CHARGED")
        by_voltage = max(0.0, min(1.0, (v_cell - empty) / (full - empty)))
        cap = self.param("BAT1_CAPACITY")
        if cap <= 0 or no_current:
            return float(by_voltage)
        if self._start is None:
            self._start = (by_voltage, r.consumed_mah)
        start, consumed0 = self._start
        remaining: float = max(0.0, min(1.0, start - (r.consumed_mah - consumed0) / cap))
        return remaining

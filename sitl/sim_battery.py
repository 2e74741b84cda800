"""The simulated pack of PX4 SITL (its battery_simulator), the built-in autopilot's default.

What it does (docs/battery.md §1; SI units, charge as a fraction 0..1):
    armed:    charge -= dt / drain_s            (SIM_BAT_DRAIN: full to empty in drain_s)
    disarmed: charge  = full                   (a fresh pack at every disarm; full = 1 by default)
    always:   charge  = max(charge, min_fraction)   (SIM_BAT_MIN_PCT / 100, applied to the
              stored charge, so raising it in flight recharges the pack at once)
    V = cells (v_empty_cell + charge (v_full_cell - v_empty_cell))   (BAT1_V_EMPTY, BAT1_V_CHARGED)
    no current sensor: current and charge drawn are NaN (BATTERY_STATUS reports them unknown).

The motors see an ideal supply: speed_scale is always 1, so this pack never sags or cuts them
and a vehicle hovers for hours (the physical LiPo, sitl/battery.py, is `--battery real`).
Its inputs are plain values: `configure(SimBatterySettings)` when a parameter changes, and
`connect(armed)`, a function that tells whether the firmware is armed now (read at every
update). Not connected, it is never armed and stays full.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from .battery import BatteryConfig

NAN = math.nan


@dataclass(frozen=True)
class SimBatterySettings:
    """What PX4's parameters make of the simulated pack (defaults: PX4's)."""

    drain_s: float = 60.0  # SIM_BAT_DRAIN: seconds armed from full to empty
    min_fraction: float = 0.5  # SIM_BAT_MIN_PCT / 100: it never drains below this
    enabled: bool = True  # SIM_BAT_ENABLE: 0 holds the pack full (docs/battery.md §1)
    cells: int = 4  # BAT1_N_CELLS
    v_empty_cell: float = 3.6  # BAT1_V_EMPTY (V)
    v_full_cell: float = 4.05  # BAT1_V_CHARGED (V)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.drain_s) and self.drain_s > 0):
            raise ValueError(f"SimBatterySettings.drain_s must be a time > 0 s, got {self.drain_s!r}")
        if not 0.0 <= self.min_fraction <= 1.0:
            raise ValueError(f"SimBatterySettings.min_fraction must lie in [0, 1], got {self.min_fraction!r}")
        if isinstance(self.cells, bool) or not isinstance(self.cells, int) or self.cells < 1:
            raise ValueError(f"SimBatterySettings.cells must be a positive integer, got {self.cells!r}")
        if not (math.isfinite(self.v_empty_cell) and math.isfinite(self.v_full_cell)):
            raise ValueError("SimBatterySettings cell voltages must be finite")


def drained(charge: float, dt_s: float, armed: bool, settings: SimBatterySettings, full: float = 1.0) -> float:
    """The charge dt_s seconds on (formulas in the module docstring); SIM_BAT_ENABLE 0 holds it full."""
    if not settings.enabled or not armed:
        c = full
    else:
        c = charge - dt_s / settings.drain_s
    return c if c > settings.min_fraction else settings.min_fraction


def sim_voltage_v(charge: float, settings: SimBatterySettings) -> float:
    """Pack voltage at a charge: the cell voltage linear between BAT1_V_EMPTY and BAT1_V_CHARGED."""
    s = settings
    return s.cells * (s.v_empty_cell + charge * (s.v_full_cell - s.v_empty_cell))


def _never_armed() -> bool:
    return False


class SimBattery:
    """PX4's simulated pack with the interface of battery.Battery that Vehicle and Simulation use.

    config: the airframe's pack (its cell count is the default setting; Vehicle reads it for
    the rotors' power, which this pack ignores). soc: the charge it starts at and is refilled
    to at every disarm (PX4: 1).
    """

    def __init__(
        self, config: BatteryConfig | None = None, soc: float = 1.0, settings: SimBatterySettings | None = None
    ):
        self.config = config if config is not None else BatteryConfig()
        if not (isinstance(soc, (int, float)) and 0.0 < soc <= 1.0):
            raise ValueError(f"soc must lie in (0, 1], got {soc!r}")
        self._full = float(soc)
        self._settings = settings if settings is not None else SimBatterySettings(cells=self.config.cells)
        self._armed: Callable[[], bool] = _never_armed
        self._was_armed = False
        self._charge = max(self._full, self._settings.min_fraction)
        self._voltage_v = sim_voltage_v(self._charge, self._settings)

    def configure(self, settings: SimBatterySettings) -> None:
        """New settings (a parameter changed): the floor and the voltage apply at once, as in PX4."""
        self._settings = settings
        self._charge = max(self._charge, settings.min_fraction) if settings.enabled else self._full
        self._voltage_v = sim_voltage_v(self._charge, settings)

    def connect(self, armed: Callable[[], bool]) -> None:
        """armed(): whether the firmware is armed now (PX4's vehicle_status arming state)."""
        self._armed = armed

    def update(self, dt_s: float) -> None:
        """dt_s seconds on; it drains only over time armed at both ends (PX4 starts integrating at arming)."""
        if not (dt_s >= 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
        armed = self._armed()
        s = self._settings
        self._charge = drained(self._charge, dt_s if self._was_armed else 0.0, armed, s, self._full)
        self._was_armed = armed
        self._voltage_v = sim_voltage_v(self._charge, s)

    def draw(self, dt_s: float, motor_power_w: float) -> None:
        """What Vehicle calls at 100 Hz: the motors' power does not drain this pack, time armed does."""
        self.update(dt_s)

    @property
    def settings(self) -> SimBatterySettings:
        return self._settings

    @property
    def soc(self) -> float:
        """State of charge, min_fraction .. 1."""
        return self._charge

    @property
    def remaining(self) -> float:
        """Charge left as a fraction, what the scenario trace's battery_remaining records (= soc)."""
        return self._charge

    @property
    def empty(self) -> bool:
        """Never: at worst it holds min_fraction (0 included, and the motors still run)."""
        return False

    @property
    def current_a(self) -> float:
        """NaN: PX4's simulated pack has no current sensor."""
        return NAN

    @property
    def consumed_mah(self) -> float:
        """NaN: without a current there is no charge count."""
        return NAN

    @property
    def voltage_v(self) -> float:
        return self._voltage_v

    @property
    def open_circuit_voltage_v(self) -> float:
        return self._voltage_v

    @property
    def cell_voltage_v(self) -> float:
        return self._voltage_v / self._settings.cells

    @property
    def speed_scale(self) -> float:
        """Always 1: the motors run on an ideal supply whatever the charge."""
        return 1.0

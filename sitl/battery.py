"""A LiPo battery pack and the electrical power the rotors draw from it: the real pack
(`--battery real`, docs/battery.md §4); the default is PX4's simulated one (sim_battery.py).

Pack (SI, per pack unless a name says cell):
    OCV(soc) = cells (v_empty_cell + shape(soc) (v_full_cell - v_empty_cell))
        shape: a typical LiPo resting-voltage curve (LIPO_OCV_SHAPE, 21 points at 5 %
        steps, linearly interpolated), normalised to 0 at soc 0 and 1 at soc 1.
    V = OCV - I R                 terminal voltage under the load current I
    consumed += I dt              coulomb counting; soc = soc0 - consumed / capacity

Rotors: the aerodynamic torque of rotor i is taken as the airframe's reaction torque
k_m T_i = k_m k_f w_i^2 (moment_per_thrust_m times thrust), scaled by
shaft_torque_scale, so
    P_elec = sum_i shaft_torque_scale k_m k_f w_i^3 / motor_efficiency   (rotor_power_w)
The motors are a constant-power load behind R and the avionics a constant current:
    I = I_av + I_m,  P_elec = (OCV - R I_av - R I_m) I_m
    I_m = 2 P / (V0 + sqrt(V0^2 - 4 R P)),  V0 = OCV - R I_av   (Battery.load_current_a)
(at V0^2 < 4 R P the pack gives its maximum power, I_m = V0 / 2R).

Sag: an ESC cannot spin a motor faster than its supply allows, so the motors' speed
span scales with V / (cells v_full_cell) (Battery.speed_scale, used by Vehicle). At
soc 0 the pack's low-voltage cut-off opens: no current, no thrust.

Calibration (x500, 5000 mAh 4S, defaults): the x500's Gazebo moment constant
(k_m = 0.016 m) implies 12.3 W of shaft power per newton at hover, about 1.4 times a
momentum-theory estimate for its 10-inch props at a figure of merit of 0.65 (8.6 W/N).
shaft_torque_scale = 0.7 with motor_efficiency = 0.7 and 0.5 A of avionics gives 249 W
of motor power at hover (15.6 A from a full pack, 18.3 A near empty) and 17.7 min from
full to cut-off (tests/test_battery.py pins it; with the unscaled k_m it would be 12.4 min).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # airframe.py builds its BatteryConfig from this module
    from .airframe import Airframe

# Resting cell voltage of a typical LiPo at soc 0, 0.05, ..., 1 (the common 21-point
# chart: 3.50 3.62 3.69 3.71 3.73 3.75 3.77 3.79 3.80 3.82 3.84 3.85 3.87 3.91 3.95
# 3.98 4.02 4.08 4.11 4.15 4.20 V), as fractions of the span from 3.5 V to 4.2 V.
LIPO_OCV_SHAPE: tuple[float, ...] = tuple(
    round((v - 3.5) / 0.7, 6)
    for v in (
        3.50,
        3.62,
        3.69,
        3.71,
        3.73,
        3.75,
        3.77,
        3.79,
        3.80,
        3.82,
        3.84,
        3.85,
        3.87,
        3.91,
        3.95,
        3.98,
        4.02,
        4.08,
        4.11,
        4.15,
        4.20,
    )
)

MAH_PER_AMP_SECOND = 1000.0 / 3600.0


@dataclass(frozen=True)
class BatteryConfig:
    """A LiPo pack and the power chain behind it (defaults: a 5000 mAh 4S pack for the x500)."""

    capacity_mah: float = 5000.0
    cells: int = 4
    internal_resistance_ohm: float = 0.02  # whole pack, wiring included
    v_full_cell: float = 4.2  # resting cell voltage at soc 1
    v_empty_cell: float = 3.5  # resting cell voltage at soc 0 (the cut-off)
    ocv_shape: tuple[float, ...] = LIPO_OCV_SHAPE  # evenly spaced in soc, 0 -> 1
    motor_efficiency: float = 0.7  # shaft power / electrical power, motors and ESCs
    shaft_torque_scale: float = 0.7  # aerodynamic torque / (k_m T): see the module docstring
    avionics_current_a: float = 0.5  # flight controller, receivers, GPS

    def __post_init__(self) -> None:
        for key in ("capacity_mah", "v_full_cell", "motor_efficiency", "shaft_torque_scale"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"BatteryConfig.{key} must be a positive number, got {v!r}")
        for key in ("internal_resistance_ohm", "avionics_current_a", "v_empty_cell"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"BatteryConfig.{key} must be a number >= 0, got {v!r}")
        if isinstance(self.cells, bool) or not isinstance(self.cells, int) or self.cells < 1:
            raise ValueError(f"BatteryConfig.cells must be a positive integer, got {self.cells!r}")
        if not self.v_empty_cell < self.v_full_cell:
            raise ValueError("BatteryConfig.v_empty_cell must be below v_full_cell")
        if self.motor_efficiency > 1:
            raise ValueError(f"BatteryConfig.motor_efficiency must be <= 1, got {self.motor_efficiency}")
        s = tuple(float(v) for v in self.ocv_shape)
        if len(s) < 2 or s[0] != 0.0 or s[-1] != 1.0 or any(not b >= a for a, b in zip(s, s[1:])):
            raise ValueError("BatteryConfig.ocv_shape must rise from 0.0 to 1.0 without falling")
        object.__setattr__(self, "ocv_shape", s)

    @property
    def full_voltage_v(self) -> float:
        """Resting voltage of the full pack."""
        return self.cells * self.v_full_cell

    def open_circuit_voltage_v(self, soc: float) -> float:
        """Resting pack voltage at a state of charge (clamped to [0, 1])."""
        s = self.ocv_shape
        t = (0.0 if soc < 0.0 else 1.0 if soc > 1.0 else soc) * (len(s) - 1)
        i = min(int(t), len(s) - 2)
        shape = s[i] + (t - i) * (s[i + 1] - s[i])
        return self.cells * (self.v_empty_cell + shape * (self.v_full_cell - self.v_empty_cell))


def rotor_power_coefficient(airframe: Airframe, config: BatteryConfig) -> float:
    """c (W s^3 / rad^3) in P_elec = c sum_i w_i^3: shaft_torque_scale k_m k_f / motor_efficiency."""
    return (
        config.shaft_torque_scale
        * airframe.moment_per_thrust_m
        * airframe.thrust_coefficient_n_s2_rad2
        / config.motor_efficiency
    )


def rotor_power_w(airframe: Airframe, config: BatteryConfig, rotor_speeds_rad_s: Sequence[float]) -> float:
    """Electrical power (W) the motors draw at these rotor speeds (formula in the module docstring)."""
    return rotor_power_coefficient(airframe, config) * sum(w * w * w for w in rotor_speeds_rad_s)


class Battery:
    """One pack's state: charge drawn, last load current, terminal voltage."""

    def __init__(self, config: BatteryConfig | None = None, soc: float = 1.0):
        self.config = config if config is not None else BatteryConfig()
        if not (isinstance(soc, (int, float)) and 0.0 <= soc <= 1.0):
            raise ValueError(f"soc must lie in [0, 1], got {soc!r}")
        self._soc0 = float(soc)
        self._consumed_mah = 0.0
        self._current_a = 0.0
        self._soc = self._soc0
        self._ocv_v = self.config.open_circuit_voltage_v(self._soc)

    def update(self, dt_s: float, current_a: float) -> None:
        """Draw current_a (A, >= 0) for dt_s seconds; an empty pack delivers nothing."""
        if not (dt_s >= 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
        if not (current_a >= 0 and math.isfinite(current_a)):
            raise ValueError(f"current_a must be finite and >= 0, got {current_a}")
        cfg = self.config
        if self._soc <= 0.0:
            current_a = 0.0
        left_mah = self._soc * cfg.capacity_mah
        drawn_mah = min(current_a * dt_s * MAH_PER_AMP_SECOND, left_mah)
        self._consumed_mah += drawn_mah
        self._soc = max(0.0, self._soc0 - self._consumed_mah / cfg.capacity_mah)
        if drawn_mah >= left_mah:  # the cut-off opens exactly at empty
            self._soc = 0.0
        self._current_a = current_a
        self._ocv_v = cfg.open_circuit_voltage_v(self._soc)

    def load_current_a(self, motor_power_w: float) -> float:
        """The current the pack gives now to motors drawing motor_power_w plus the avionics."""
        if self._soc <= 0.0:
            return 0.0
        cfg = self.config
        r, i_av = cfg.internal_resistance_ohm, cfg.avionics_current_a
        v0 = self._ocv_v - r * i_av
        p = motor_power_w if motor_power_w > 0.0 else 0.0
        disc = v0 * v0 - 4.0 * r * p
        if disc < 0.0:  # more than the pack can give: its maximum-power point
            return i_av + v0 / (2.0 * r)
        return i_av + 2.0 * p / (v0 + math.sqrt(disc))

    def draw(self, dt_s: float, motor_power_w: float) -> None:
        """Run dt_s seconds with the motors drawing motor_power_w (W) plus the avionics load."""
        self.update(dt_s, self.load_current_a(motor_power_w))

    @property
    def soc(self) -> float:
        """State of charge, 0 (cut-off) to 1 (full)."""
        return self._soc

    @property
    def remaining(self) -> float:
        """Charge left as a fraction of capacity, what BATTERY_STATUS.battery_remaining reports (= soc)."""
        return self._soc

    @property
    def empty(self) -> bool:
        return self._soc <= 0.0

    @property
    def current_a(self) -> float:
        """The load current of the last update (A)."""
        return self._current_a

    @property
    def consumed_mah(self) -> float:
        """Charge drawn since construction (mAh)."""
        return self._consumed_mah

    @property
    def open_circuit_voltage_v(self) -> float:
        return self._ocv_v

    @property
    def voltage_v(self) -> float:
        """Terminal voltage under the last load current: OCV - I R."""
        return self._ocv_v - self._current_a * self.config.internal_resistance_ohm

    @property
    def cell_voltage_v(self) -> float:
        return self.voltage_v / self.config.cells

    @property
    def speed_scale(self) -> float:
        """Factor on the motors' speed span: terminal over full voltage, 0 once empty."""
        if self._soc <= 0.0:
            return 0.0
        s = self.voltage_v / self.config.full_voltage_v
        return 0.0 if s < 0.0 else 1.0 if s > 1.0 else s

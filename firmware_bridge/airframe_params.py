"""The PX4 parameters an airframe file implies: what the built-in autopilot flies with and
what `sitl airframe export --px4` writes for real PX4.

One source of truth (docs/airframes.md): the geometry PX4's control allocation needs
(CA_ROTOR_COUNT, CA_ROTORn_PX/PY/PZ/KM/CT and, for a tilted rotor, AX/AY/AZ), the vehicle
type ground stations draw (MAV_TYPE), the hover thrust (MPC_THR_HOVER) and the pack
(BAT1_*) come from the airframe; its [px4] table then overrides any parameter, as PX4's
airframe scripts do (per-vehicle gains). A value saved in the state dir or set over MAVLink
still wins over all of these, as in PX4.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from sitl.airframe import UP_FRD, Airframe, AirframeError

from .param_defs import SITL_DEFAULTS, ParamDefinitionError, Value, load_definitions

# MAV_TYPE by rotor count. MAVLink has no 5- or 7-rotor type: those take the next larger one,
# so QGroundControl still draws a multirotor of about the right shape.
MAV_TYPE_BY_ROTORS: Mapping[int, int] = {3: 15, 4: 2, 5: 13, 6: 13, 7: 14, 8: 14}  # TRICOPTER, QUADROTOR, HEXA, OCTO
# PX4 keeps MPC_THR_HOVER in [0.1, 0.8]
THR_HOVER_MIN, THR_HOVER_MAX = 0.1, 0.8


def rotor_full_thrust_n(af: Airframe) -> float:
    """One rotor's thrust at full speed, k_f w_max^2 (PX4's CA_ROTORn_CT)."""
    return af.thrust_coefficient_n_s2_rad2 * af.speed_max_rad_s**2


def derived_px4_params(af: Airframe) -> dict[str, Value]:
    """The PX4 parameters that follow from the airframe's numbers (no overrides applied)."""
    out: dict[str, Value] = {
        "CA_AIRFRAME": 0,  # multirotor
        "CA_ROTOR_COUNT": af.num_rotors,
        "MAV_TYPE": MAV_TYPE_BY_ROTORS[af.num_rotors],
        "MPC_THR_HOVER": round(min(max(af.hover_thrust_fraction, THR_HOVER_MIN), THR_HOVER_MAX), 2),
        "BAT1_N_CELLS": af.battery.cells,
        "BAT1_CAPACITY": float(af.battery.capacity_mah),
        "BAT1_R_INTERNAL": float(af.battery.internal_resistance_ohm),
    }
    ct = round(rotor_full_thrust_n(af), 3)
    for i, r in enumerate(af.rotors):
        px, py, pz = r.position_frd_m
        out[f"CA_ROTOR{i}_PX"], out[f"CA_ROTOR{i}_PY"], out[f"CA_ROTOR{i}_PZ"] = px, py, pz
        out[f"CA_ROTOR{i}_KM"] = r.spin * af.moment_per_thrust_m
        out[f"CA_ROTOR{i}_CT"] = ct
        if r.axis_frd != UP_FRD:
            out[f"CA_ROTOR{i}_AX"], out[f"CA_ROTOR{i}_AY"], out[f"CA_ROTOR{i}_AZ"] = r.axis_frd
    return out


def px4_defaults(af: Airframe) -> dict[str, Value]:
    """PX4's SITL defaults, then what the airframe implies, then its [px4] overrides.

    Raises AirframeError naming the file and the `px4.NAME` key for an override PX4 does not
    know or whose value is outside PX4's range, so a bad file is refused before anything flies.
    """
    definitions = {d.name: d for d in load_definitions()}

    def check(name: str, value: Value, key: str) -> None:
        d = definitions.get(name)
        if d is None:
            raise AirframeError(f"{af.source}: {key}: PX4 has no parameter {name!r}")
        try:
            replace(d, default=value)  # a ParamDef checks its default's type and range
        except ParamDefinitionError as e:
            raise AirframeError(f"{af.source}: {key}: {e}") from None

    values: dict[str, Value] = {**SITL_DEFAULTS, **derived_px4_params(af)}
    for name, value in values.items():  # out of PX4's range: the file's numbers (e.g. its hover thrust)
        check(name, value, f"derived {name}")
    for name, value in af.px4_params:
        check(name, value, f"px4.{name}")
        values[name] = value
    return values

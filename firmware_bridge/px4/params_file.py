"""The px4-rc.params for real PX4 SITL flying an airframe (`sitl airframe export NAME --px4`,
firmware_bridge/airframes/px4_*.params).

A PX4 shell script of `param set` lines for PX4's external-simulator airframe 10016
(none_iris), whose own lines are the iris: rotor geometry (CA_ROTOR*), MAV_TYPE, and the
pack (BAT1_*) from firmware_bridge.airframe_params.derived_px4_params (the same values the
built-in autopilot flies with), plus what only real PX4 needs: the output functions of n
motors, PX4's thrust-curve factor, the hover thrust on that curve, and its simulated
battery's drain time. The airframe's [px4] table comes last and wins.

Outputs: simulator_mavlink sends PX4's actuator_outputs_sim as HIL_ACTUATOR_CONTROLS
controls[0..15]. pwm_out_sim publishes it, and on the px4_sitl board its outputs are the
PWM_MAIN group (PWMSim.hpp: PARAM_PREFIX "PWM_MAIN" under CONFIG_ARCH_BOARD_PX4_SITL; HIL_ACT
only for HITL boards), 16 channels; motor function MotorK is 100 + K. 10016 sets
PWM_MAIN_FUNC1..4 = 101..104, so a hexa needs 5 and 6 set, a tri needs 4 cleared; the file
clears every output from n + 1 to 8, as `param set` values persist in parameters.bson.
"""

from __future__ import annotations

from typing import cast

from firmware_bridge.airframe_params import (
    THR_HOVER_MAX,
    THR_HOVER_MIN,
    derived_px4_params,
    px4_defaults,
    rotor_full_thrust_n,
)
from firmware_bridge.external import airframe_path, airframe_ref, thrust_curve_fit
from firmware_bridge.param_defs import Value
from sitl import Airframe
from sitl.airframe import MAX_ROTORS
from sitl.battery import Battery, rotor_power_w

MOTOR1_FUNCTION = 101  # PX4's OutputFunction Motor1
CLEARED_OUTPUTS = MAX_ROTORS  # outputs n+1..8 are cleared: 10016 sets 1..4, an earlier airframe's parameters.bson more
DRAIN_STEP_S = 0.1
DRAIN_ROUND_S = 10
MAV_TYPE_NAMES = {2: "quadrotor", 13: "hexarotor", 14: "octorotor", 15: "tricopter"}


def px4_num(v: Value) -> str:
    """A value as `param set` takes it: ints bare, floats in at most 6 significant digits."""
    if isinstance(v, int):
        return str(v)
    text = f"{float(v):.6g}"
    return "0" if text == "-0" else text


def hover_endurance_s(af: Airframe) -> float:
    """Seconds of hover from a full pack to cut-off (our battery model at the hover rotor speeds)."""
    power = rotor_power_w(af, af.battery, af.hover_speeds_rad_s)
    pack, t = Battery(af.battery), 0.0
    while not pack.empty and t < 86400.0:
        pack.draw(DRAIN_STEP_S, power)
        t += DRAIN_STEP_S
    return t


def params_file(af: Airframe) -> str:
    """The px4-rc.params text for the airframe. AirframeError for a [px4] override PX4 does not take."""
    px4_defaults(af)  # refuses an unknown or out-of-range [px4] override, naming the file and key
    derived = derived_px4_params(af)
    n, ref = af.num_rotors, airframe_ref(af)
    f, _, worst, worst_at = thrust_curve_fit(af)
    fac = float(dict(af.px4_params).get("THR_MDL_FAC", round(f, 2)))  # the hover below is on the curve PX4 flies
    u = af.hover_command
    hover_curve = (1 - fac) * u + fac * u * u
    thr_hover = round(min(max(hover_curve, THR_HOVER_MIN), THR_HOVER_MAX), 2)
    endurance = hover_endurance_s(af)
    drain = max(DRAIN_ROUND_S, round(endurance / DRAIN_ROUND_S) * DRAIN_ROUND_S)
    a = af.speed_min_rad_s / af.speed_max_rad_s
    span = af.speed_max_rad_s - af.speed_min_rad_s
    mav_type = cast(int, derived["MAV_TYPE"])  # a MAV_TYPE enum value
    out: list[str | tuple[str, Value]] = [
        "#!/bin/sh",
        f"# PX4 parameters for airframe {af.name} ({airframe_path(af)}), when real PX4 SITL flies it through",
        f"# `sitl run --firmware px4 --airframe {ref}` on PX4's external-simulator airframe 10016 (none_iris).",
        *([f"# {af.description}"] if af.description else []),
        "# A PX4 shell script of `param set` lines. PX4's init.d-posix/rcS sources `px4-rc.params` from PATH",
        "# after the airframe file and before the simulator and the flight modules start, so copy it under",
        '# that name into a folder put first on PATH (README "### PX4"), or paste the lines into the pxh>',
        "# shell and restart PX4.",
        "#",
        f"# Generated from the airframe file alone by `sitl airframe export {ref} --px4`",
        "# (firmware_bridge/px4/params_file.py); tests/test_airframe_export.py keeps the shipped files equal",
        "# to what the command writes. Change the airframe, then export again.",
        "",
        f"# Vehicle type for ground stations: {n} rotors, MAV_TYPE {mav_type} ({MAV_TYPE_NAMES.get(mav_type, '')}).",
        ("MAV_TYPE", mav_type),
        "",
        "# Rotor geometry in body FRD metres and spin (KM > 0: CCW): rotor i of the file is PX4's motor i + 1,",
        "# so PX4's output order is ours for any geometry. KM is our moment_per_thrust_m, so PX4's allocation",
        "# expects the yaw torque our rotors give (PX4's stock airframes say 0.05). CT: full thrust of one",
        f"# rotor, k_f w_max^2 = {af.thrust_coefficient_n_s2_rad2:g} * {af.speed_max_rad_s:g}^2 = "
        f"{rotor_full_thrust_n(af):.3f} N.",
        ("CA_AIRFRAME", derived["CA_AIRFRAME"]),
        ("CA_ROTOR_COUNT", n),
    ]
    for i in range(n):
        out += [
            (k, derived[k])
            for k in (
                f"CA_ROTOR{i}_PX",
                f"CA_ROTOR{i}_PY",
                f"CA_ROTOR{i}_PZ",
                f"CA_ROTOR{i}_KM",
                f"CA_ROTOR{i}_CT",
                f"CA_ROTOR{i}_AX",
                f"CA_ROTOR{i}_AY",
                f"CA_ROTOR{i}_AZ",
            )
            if k in derived
        ]
    out += [
        "",
        f"# Outputs 1..{n} are motors 1..{n} (PWM_MAIN_FUNCn = {MOTOR1_FUNCTION}..{MOTOR1_FUNCTION + n - 1}): "
        f"simulator_mavlink sends them as",
        f"# HIL_ACTUATOR_CONTROLS.controls[0..{n - 1}], which drive our rotors 1..{n}."
        + (f" Outputs {n + 1}..{CLEARED_OUTPUTS} are cleared: 10016 sets" if n < CLEARED_OUTPUTS else ""),
        *(["# 1..4, and a parameters.bson saved with another airframe may set more."] if n < CLEARED_OUTPUTS else []),
    ]
    out += [(f"PWM_MAIN_FUNC{k + 1}", MOTOR1_FUNCTION + k) for k in range(n)]
    out += [(f"PWM_MAIN_FUNC{k + 1}", 0) for k in range(n, CLEARED_OUTPUTS)]
    out += [
        "",
        f"# Thrust curve. A command u asks for w = {af.speed_min_rad_s:g} + {span:g} u rad/s and thrust is "
        "k_f w^2, so the",
        f"# normalized thrust is ({a:.3g} + {1 - a:.3g} u)^2. PX4 models it as (1 - f) u + f u^2: the least-squares",
        f"# f on [0, 1] is {f:.3f} (worst error {worst:.3f} of full thrust, at u = {worst_at:.2g}).",
        ("THR_MDL_FAC", fac),
        f"# Hover: {af.mass_kg:g} kg x 9.80665 = {af.mass_kg * 9.80665:.2f} N of {af.max_thrust_n:.2f} N full "
        f"thrust ({af.hover_thrust_fraction:.3f}), at u = {u:.3f},",
        f"# where PX4's curve above gives {hover_curve:.3f}: PX4's hover thrust is on its curve. Its hover thrust",
        "# estimator refines it in flight.",
        ("MPC_THR_HOVER", thr_hover),
        "",
        f"# The pack ([battery], sitl/battery.py): {af.battery.cells}S LiPo, {af.battery.capacity_mah:g} mAh, "
        f"{af.battery.internal_resistance_ohm * 1000:g} mOhm. PX4 SITL",
        "# does not read our pack's voltage (simulator_mavlink has no battery input): its battery_simulator",
        "# feeds PX4, between PX4's own LiPo cell voltages (V_CHARGED, V_EMPTY), so SIM_BAT_DRAIN is set to",
        f"# our pack's hover endurance from full to cut-off ({endurance / 60:.1f} min).",
        ("BAT1_N_CELLS", derived["BAT1_N_CELLS"]),
        ("BAT1_CAPACITY", derived["BAT1_CAPACITY"]),
        ("BAT1_R_INTERNAL", derived["BAT1_R_INTERNAL"]),
        ("BAT1_V_CHARGED", 4.05),
        ("BAT1_V_EMPTY", 3.6),
        ("SIM_BAT_DRAIN", float(drain)),
    ]
    if af.px4_params:  # the [px4] table last, each parameter set once
        names = {k for k, _ in af.px4_params}
        out = [e for e in out if isinstance(e, str) or e[0] not in names]
        out += ["", "# The airframe's own [px4] table (per-vehicle tuning, as PX4's airframe scripts)."]
        out += [(k, v) for k, v in af.px4_params]
    return "\n".join(e if isinstance(e, str) else f"param set {e[0]} {px4_num(e[1])}" for e in out) + "\n"

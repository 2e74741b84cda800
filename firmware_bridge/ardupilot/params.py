"""ArduCopter parameters that follow from an airframe: the motor fit, and the whole .parm file
(`sitl airframe export NAME --ardupilot`, firmware_bridge/airframes/ardupilot_*.parm).

ArduPilot linearises thrust (AP_Motors_Thrust_Linearization): for a thrust demand T in
[0, 1] it outputs actuator = MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) s, where s
solves (1 - e) s + e s^2 = T, e = MOT_THST_EXPO. Our motor (sitl/airframe.py) turns
u = actuator (PWM 1000..2000 -> 0..1, outputs.py) into rotor speed w_min + u (w_max -
w_min), thrust k_f w^2. So MOT_THST_EXPO is the least-squares e of
thrust(u(s)) / thrust(u(1)) ~ (1 - e) s + e s^2 over s in [0, 1], and MOT_THST_HOVER is the
T at which u(s) is our hover command (what ArduPilot learns with MOT_HOVER_LEARN).
With spin_min = 0 and spin_max = 1 the fit is over the command u itself.
"""

from __future__ import annotations

from firmware_bridge.external import airframe_path, airframe_ref, thrust_curve_fit
from sitl import Airframe

from .frames import MOTOR1_FUNCTION, match_frame
from .outputs import PWM_MAX_US, PWM_MIN_US

# Our motor never stalls (it idles at speed_min for any command >= 0), so ArduPilot's spins can be
# low; armed idle must stay above exactly PWM_MIN_US, which stops the motor (outputs.py).
SPIN_ARM, SPIN_MIN, SPIN_MAX = 0.02, 0.03, 1.0
IN_PLACE = (
    "FRAME_CLASS",
    "FRAME_TYPE",
    "MOT_SPIN_ARM",
    "MOT_SPIN_MIN",
    "MOT_SPIN_MAX",
)  # overrides used in the derivation
LOW_ABOVE_CUTOFF_V_CELL = 0.1  # BATT_LOW_VOLT this much per cell above the pack's cut-off (BATT_CRT_VOLT)


def thrust_expo(airframe: Airframe, spin_min: float = 0.0, spin_max: float = 1.0) -> tuple[float, float]:
    """(MOT_THST_EXPO, RMS residual as a fraction of full thrust) for the airframe."""
    if not 0.0 <= spin_min < spin_max <= 1.0:
        raise ValueError(f"need 0 <= spin_min < spin_max <= 1, got {spin_min}, {spin_max}")
    e, rms, _, _ = thrust_curve_fit(airframe, spin_min, spin_max)
    return e, rms


def hover_throttle(airframe: Airframe, expo: float, spin_min: float = 0.0, spin_max: float = 1.0) -> float:
    """MOT_THST_HOVER: ArduPilot's thrust demand at which it outputs our hover command."""
    s = (airframe.hover_command - spin_min) / (spin_max - spin_min)
    return (1 - expo) * s + expo * s * s


def _num(v: float) -> str:
    """A parameter value as the .parm file writes it: an int bare, a float shortest with a decimal point."""
    return str(v) if isinstance(v, int) else repr(round(float(v), 4))


def parm_file(af: Airframe) -> str:
    """The ArduCopter .parm text for the airframe; ValueError if it is no ArduCopter frame (frames.py)."""
    frame, mapping = match_frame(af)
    over = dict(af.ardupilot_params)
    spin_arm, spin_min, spin_max = (
        over.get(k, d) for k, d in (("MOT_SPIN_ARM", SPIN_ARM), ("MOT_SPIN_MIN", SPIN_MIN), ("MOT_SPIN_MAX", SPIN_MAX))
    )
    if not 0.0 <= spin_min < spin_max <= 1.0:
        raise ValueError(f"{af.source}: ardupilot.MOT_SPIN_MIN/MAX must satisfy 0 <= min < max <= 1")
    expo, rms = thrust_expo(af, spin_min, spin_max)
    hover = hover_throttle(af, expo, spin_min, spin_max)
    pack = af.battery
    ref = airframe_ref(af)
    n = af.num_rotors
    lines = [
        f"# ArduCopter parameters for airframe {af.name} ({airframe_path(af)}), flown over the JSON backend",
        f"# (`sitl run --firmware ardupilot --airframe {ref}`).",
        *([f"# {af.description}"] if af.description else []),
        "# Load after copter.parm, e.g.",
        "#   arducopter --model JSON:127.0.0.1 --defaults copter.parm,<this file> -I0",
        f"# Generated from the airframe file alone by `sitl airframe export {ref} --ardupilot`",
        "# (firmware_bridge/ardupilot/params.py); tests/test_airframe_export.py keeps the shipped files equal",
        "# to what the command writes. Change the airframe, then export again.",
        "",
        f"# {frame.name[0].upper() + frame.name[1:]}: SERVO1..{n} = ArduCopter's motors 1..{n} "
        f"(AP_MotorsMatrix.cpp), matched to our rotors by bearing",
        "# from the nose (right positive) and spin (firmware_bridge/ardupilot/frames.py; copter.parm alone",
        "# sets FRAME_TYPE 0, plus):",
    ]
    for slot, rotor in zip(frame.motors, mapping):
        lines.append(f"#   motor {slot.output + 1}: {slot.describe():>16} = our rotor {rotor + 1}")
    lines += [f"FRAME_CLASS {frame.frame_class}", f"FRAME_TYPE {frame.frame_type}"]
    lines += [f"SERVO{k + 1}_FUNCTION {MOTOR1_FUNCTION + k}" for k in range(n)]
    lines += [
        "",
        f"# PWM {PWM_MIN_US}..{PWM_MAX_US} us is our normalized command 0..1 (firmware_bridge/ardupilot/outputs.py);",
        f"# exactly {PWM_MIN_US} us stops the motor, so armed idle and flight minimum sit just above it. Our",
        f"# motor idles at speed_min ({af.speed_min_rad_s:g} rad/s) for any command >= 0 and never stalls: "
        "the spins can be low.",
        *(
            [f"# {', '.join(k for k in IN_PLACE if k in over)}: from the airframe's [ardupilot] table."]
            if any(k in over for k in IN_PLACE)
            else []
        ),
        "MOT_PWM_TYPE 0",
        f"MOT_PWM_MIN {PWM_MIN_US}",
        f"MOT_PWM_MAX {PWM_MAX_US}",
        f"MOT_SPIN_ARM {_num(spin_arm)}",
        f"MOT_SPIN_MIN {_num(spin_min)}",
        f"MOT_SPIN_MAX {_num(spin_max)}",
        "",
        "# Thrust curve: least squares of thrust / full thrust against (1 - e) s + e s^2 over",
        "# ArduPilot's s in [0, 1] (actuator = MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) s):",
        f"# e = {expo:.3f}, RMS residual {rms * 100:.1f} % of full thrust. Hover: our command {af.hover_command:.3f} "
        f"(PWM {round(PWM_MIN_US + af.hover_command * (PWM_MAX_US - PWM_MIN_US))},",
        f"# {af.hover_thrust_fraction * 100:.1f} % of full thrust) is ArduPilot's throttle {hover:.3f}; "
        "MOT_HOVER_LEARN refines it in flight.",
        f"MOT_THST_EXPO {expo:.2f}",
        f"MOT_THST_HOVER {hover:.2f}",
        "MOT_HOVER_LEARN 2",
        "",
        f"# Battery: the airframe's {pack.capacity_mah:g} mAh {pack.cells}S pack ([battery], sitl/battery.py). "
        "The JSON interface",
        "# carries no battery, so ArduPilot's monitor reads its own SITL battery, set to match (critical at",
        f"# our cut-off, {pack.v_empty_cell:g} V a cell; low {LOW_ABOVE_CUTOFF_V_CELL:g} V a cell above it); "
        "voltage compensation stays off",
        "# because that voltage is not the one our motors feel.",
        "BATT_MONITOR 4",
        f"BATT_CAPACITY {round(pack.capacity_mah)}",
        f"BATT_LOW_VOLT {pack.cells * (pack.v_empty_cell + LOW_ABOVE_CUTOFF_V_CELL):.1f}",
        f"BATT_CRT_VOLT {pack.cells * pack.v_empty_cell:.1f}",
        f"SIM_BATT_VOLTAGE {pack.cells * pack.v_full_cell:.1f}",
        f"SIM_BATT_CAP_AH {_num(pack.capacity_mah / 1000.0)}",
        "MOT_BAT_VOLT_MAX 0",
        "MOT_BAT_VOLT_MIN 0",
    ]
    # The [ardupilot] table: the spins and the frame were used above; any other derived line it names
    # gives way to it, so every parameter is set once.
    rest = [(k, v) for k, v in af.ardupilot_params if k not in IN_PLACE]
    if rest:
        names = {k for k, _ in rest}
        lines = [ln for ln in lines if ln.startswith("#") or ln.split(" ", 1)[0] not in names]
        lines += ["", "# The airframe's own [ardupilot] table (per-vehicle tuning)."]
        lines += [f"{name} {_num(value)}" for name, value in rest]
    return "\n".join(lines) + "\n"

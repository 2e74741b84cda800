"""Shared pieces of the bridges to real firmware (PX4's simulator MAVLink API, ArduPilot's
JSON backend): the world without the built-in autopilot, matching our rotors to a
firmware's motor table, the thrust-curve fit both firmwares' parameters use, the sensor
noise floor, and the vehicle as a bridge gets it from the composition root (ExternalVehicle).

What a bridge owns is only its protocol and its clock; everything here is the same for
both. PX4 takes our rotor order as its own (the exported CA_ROTORn_* are our rotors in our
order); ArduPilot has fixed motor tables per frame (ardupilot/frames.py), matched by motor_map.

Frames and units as everywhere: NED world, FRD body, SI; motor commands normalized to
[0, 1] with NaN = stopped (sitl/airframe.py).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from sitl import Airframe, SensorConfig
from sitl.airframe import presets
from sitl.faults import Injection

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

    from sitl import Simulation  # a type only here: importing it loads the compiled physics

log = logging.getLogger(__name__)

C = TypeVar("C", bound="DataclassInstance")  # a sensor config (sensor_config lifts its noises)
FIT_SAMPLES = 1001  # points of the thrust-curve fits on [0, 1]


# --------------------------------------------------------------------------- motor order


@dataclass(frozen=True)
class MotorSlot:
    """One firmware motor output: where its rotor sits (bearing from the nose) and its spin."""

    output: int  # 0-based index in the firmware's outputs (ArduPilot's pwm[], SERVO output + 1)
    bearing_deg: float  # from the nose (FRD +x) toward the right (+y): atan2(y, x) in degrees
    spin: int  # +1 counter-clockwise seen from above (PX4 CA_ROTORn_KM > 0), -1 clockwise

    def describe(self) -> str:
        return f"{'CCW' if self.spin > 0 else 'CW'} at {self.bearing_deg:g} deg"


def rotor_bearing_deg(airframe: Airframe, index: int) -> float | None:
    """Bearing of rotor `index` from the nose in degrees ((-180, 180], right positive); None on the centre line."""
    x, y = airframe.rotors[index].position_frd_m[:2]
    if math.hypot(x, y) < 1e-6:
        return None
    return math.degrees(math.atan2(y, x))


def _angle_between_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def motor_map(airframe: Airframe, table: Sequence[MotorSlot], frame: str = "the firmware's frame") -> tuple[int, ...]:
    """Our rotor index for each firmware output of `table` (mapping[k] is driven by output k).

    A rotor fills a slot when it spins the same way and its bearing from the nose lies within
    a quarter of the spacing between neighbouring motors (22.5 deg for 4, 15 for 6, 11.25 for
    8), so a frame a little wider or longer than the firmware's regular one (PX4's iris, 13 deg
    off) still matches, and no rotor can fill two slots. Raises ValueError, naming the
    airframe and the first slot no rotor fills, when the rotors are not `frame` (e.g. the
    '+' seed_plus against a quad X): the firmware's mixer would then fly the wrong motors.
    """
    n = airframe.num_rotors
    name = f"airframe {airframe.name} ({airframe_path(airframe)})"
    if n != len(table):
        raise ValueError(f"{name} has {n} rotors, {frame} has {len(table)} motors")
    tolerance = 360.0 / n / 4
    bearings = [rotor_bearing_deg(airframe, i) for i in range(n)]
    out: list[int] = []
    for slot in table:
        found = [
            i
            for i, b in enumerate(bearings)
            if b is not None
            and airframe.rotors[i].spin == slot.spin
            and _angle_between_deg(b, slot.bearing_deg) <= tolerance
        ]
        if len(found) != 1:
            raise ValueError(
                f"{name} is not {frame}: no single rotor {slot.describe()} (within {tolerance:g} deg) "
                f"for its motor {slot.output + 1}"
            )
        out.append(found[0])
    if sorted(out) != list(range(n)):
        raise ValueError(f"{name}: its rotors do not match {frame} one to one")
    return tuple(out)


def describe_rotors(airframe: Airframe) -> str:
    """'1: CCW at 0 deg, 2: CW at 90 deg, ...': each rotor's spin and bearing from the nose."""
    parts = []
    for i, r in enumerate(airframe.rotors):
        b = rotor_bearing_deg(airframe, i)
        parts.append(f"{i + 1}: {'CCW' if r.spin > 0 else 'CW'} at {'the centre' if b is None else f'{b:.4g} deg'}")
    return ", ".join(parts)


def thrust_curve_fit(airframe: Airframe, lo: float = 0.0, hi: float = 1.0) -> tuple[float, float, float, float]:
    """The least-squares f of our thrust against a firmware's model (1 - f) s + f s^2, s in [0, 1].

    The firmware's actuator is lo + (hi - lo) s (a command u in our [0, 1]); our thrust is
    k_f w(u)^2 with w linear in u, normalized by the thrust at u = hi. PX4's THR_MDL_FAC is
    this fit over the whole range (lo 0, hi 1); ArduPilot's MOT_THST_EXPO over MOT_SPIN_MIN..MAX.
    Returns (f, RMS residual, worst residual, s of the worst), residuals as fractions of full thrust.
    """
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"need 0 <= lo < hi <= 1, got {lo}, {hi}")
    top = airframe.speed_for_command(hi) ** 2
    num = den = 0.0
    pts = []
    for i in range(FIT_SAMPLES):
        s = i / (FIT_SAMPLES - 1)
        f = airframe.speed_for_command(lo + (hi - lo) * s) ** 2 / top
        g = s * s - s  # f - s = e (s^2 - s) + residual
        num += (f - s) * g
        den += g * g
        pts.append((s, f))
    e = num / den
    res = [(abs(f - ((1 - e) * s + e * s * s)), s) for s, f in pts]
    worst, at = max(res)
    rms = (sum(r * r for r, _ in res) / len(res)) ** 0.5
    return e, rms, worst, at


def airframe_ref(af: Airframe) -> str:
    """How to name the airframe on the command line: a preset's name, else the file it came from."""
    stem = af.source[:-5] if af.source.endswith(".toml") else ""
    return stem if "/" not in af.source and stem in presets() else af.source


SHIPPED_DIR = Path(__file__).resolve().parent / "airframes"  # the exported files of the presets


def firmware_file_hint(af: Airframe, firmware: str) -> str:
    """Where a firmware's parameter file for af is ('px4' or 'ardupilot'): the shipped file of a
    preset, else the `sitl airframe export` command that writes it."""
    ref = airframe_ref(af)
    shipped = SHIPPED_DIR / (f"px4_{ref}.params" if firmware == "px4" else f"ardupilot_{ref}.parm")
    return str(shipped) if shipped.is_file() else f"`sitl airframe export {ref} --{firmware} -o FILE`"


def airframe_path(af: Airframe) -> str:
    """Where the airframe's file is, for people: sitl/airframes/NAME.toml for a preset."""
    ref = airframe_ref(af)
    return f"sitl/airframes/{af.source}" if ref != af.source else af.source


def commands_from_outputs(outputs: Sequence[float], mapping: Sequence[int]) -> list[float]:
    """Our motor commands from firmware outputs already normalized to [0, 1] (NaN = stopped).

    outputs[k] drives our rotor mapping[k]; values are clamped to [0, 1], NaN is kept.
    """
    cmd = [math.nan] * len(mapping)
    for k, i in enumerate(mapping):
        u = float(outputs[k])
        cmd[i] = u if u != u else (0.0 if u < 0.0 else 1.0 if u > 1.0 else u)
    return cmd


# --------------------------------------------------------------------------- sensors

# One least significant bit of PX4's simulated IMU FIFO (SimulatorMavlink.cpp: accel g/2048,
# gyro 2000 deg/s / 32768). Noise below it would read as identical samples.
PX4_ACCEL_LSB_M_S2 = 9.80665 / 2048.0
PX4_GYRO_LSB_RAD_S = math.radians(2000.0 / 32768.0)
# The least noise a firmware is fed even with --no-noise (1 sigma per sample): PX4 declares a
# sensor stale after ~100 identical samples and refuses to arm (docs/px4_bridge.md §12).
NOISE_FLOOR = {
    "accel_noise_m_s2": PX4_ACCEL_LSB_M_S2,
    "gyro_noise_rad_s": PX4_GYRO_LSB_RAD_S,
    "noise_tesla": 1e-8,
    "noise_pa": 0.05,
}


def sensor_config(noise: bool, floor: bool = True) -> SensorConfig:
    """The sensors a firmware is fed: the defaults, or noise-free for --no-noise.

    With floor (the default), every white noise is at least NOISE_FLOOR (about one LSB),
    so values are never repeated exactly. Biases and GPS errors are not floored.
    """
    cfg = SensorConfig() if noise else SensorConfig.noise_free()
    if not floor:
        return cfg

    def lift(c: C) -> C:
        return replace(c, **{k: max(getattr(c, k), v) for k, v in NOISE_FLOOR.items() if hasattr(c, k)})

    return SensorConfig(lift(cfg.imu), lift(cfg.mag), lift(cfg.baro), cfg.gps)


# --------------------------------------------------------------------------- the vehicle


@dataclass(frozen=True)
class ExternalVehicle:
    """One vehicle flown by a real firmware, as the composition root (sitl_runtime/bridges.py) hands
    it to a bridge: everything a bridge needs besides its protocol, already built and checked.

    The world comes from make_world, the same start state every call (sitl.world.build_world with
    sensor_config and the BatteryConfig defaults that the firmware parameter files describe), so a
    firmware restart restarts the vehicle exactly. Times are simulated seconds since the (re)start.
    """

    index: int  # 0-based instance: MAVLink system 1 + index, "vehicle index+1" in logs and log file names
    make_world: Callable[[], Simulation]  # the vehicle at its start state; called again at every restart
    port: int  # where the firmware finds us: TCP (PX4) or UDP (ArduPilot); 0 = an ephemeral port
    bind: str = "127.0.0.1"  # the address that port is bound on
    injections: tuple[Injection, ...] = ()  # failures on the simulated clock; motors 0-based, our rotor order
    log_dir: Path | None = None  # tlog and truth CSV (sitl.truth_csv.log_paths) go here; None: no logs
    duration_s: float | None = None  # simulated time (s) after which the vehicle is finished; None: until stopped
    speed: float | None = 1.0  # the pacer (sitl.clock.Pacer): times real time; None: as fast as the firmware goes

    @property
    def end_us(self) -> int | None:
        """duration_s in simulated microseconds (None: no end)."""
        return None if self.duration_s is None else round(self.duration_s * 1e6)

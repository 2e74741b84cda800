"""Shared pieces of the bridges to real firmware (PX4's simulator MAVLink API, ArduPilot's
JSON backend): the world without the built-in autopilot, matching our rotors to a
firmware's motor table, the thrust-curve fit both firmwares' parameters use, the sensor
noise floor, and the truth CSV / tlog writers.

What a bridge owns is only its protocol and its clock; everything here is the same for
both. PX4 takes our rotor order as its own (the exported CA_ROTORn_* are our rotors in our
order); ArduPilot has fixed motor tables per frame (ardupilot/frames.py), matched by motor_map.

Frames and units as everywhere: NED world, FRD body, SI; motor commands normalized to
[0, 1] with NaN = stopped (sitl/airframe.py).
"""

from __future__ import annotations

import csv
import logging
import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO, TextIO

from sitl import Airframe, Environment, SensorConfig, Simulation, WindConfig
from sitl.airframe import MAX_ROTORS, presets
from sitl.battery import Battery, BatteryConfig

if TYPE_CHECKING:  # the composition root's options; imported for types only
    from sitl_cli.run import RunOptions

log = logging.getLogger(__name__)

SPAWN_SPACING_M = 3.0  # as sitl_cli.run.SPACING_M: instance i spawns 3 i metres east of home
TRUTH_CSV_PERIOD_US = 20_000  # 50 Hz, as sitl_cli.run.CSV_PERIOD_US
STATE_CSV_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
                     "qw", "qx", "qy", "qz", "p_rad_s", "q_rad_s", "r_rad_s")
FIT_SAMPLES = 1001  # points of the thrust-curve fits on [0, 1]


def truth_csv_columns(rotors: int) -> tuple[str, ...]:
    """The truth CSV's header: time, the 13 rigid-body states, w1..wn (rad/s) of n rotors, on_ground."""
    return (*STATE_CSV_COLUMNS, *(f"w{i + 1}_rad_s" for i in range(rotors)), "on_ground")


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
        found = [i for i, b in enumerate(bearings) if b is not None and airframe.rotors[i].spin == slot.spin
                 and _angle_between_deg(b, slot.bearing_deg) <= tolerance]
        if len(found) != 1:
            raise ValueError(f"{name} is not {frame}: no single rotor {slot.describe()} (within {tolerance:g} deg) "
                             f"for its motor {slot.output + 1}")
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
# sensor stale after ~100 identical samples and refuses to arm (firmware_bridge.md section D).
NOISE_FLOOR = {"accel_noise_m_s2": PX4_ACCEL_LSB_M_S2, "gyro_noise_rad_s": PX4_GYRO_LSB_RAD_S,
               "noise_tesla": 1e-8, "noise_pa": 0.05}


def sensor_config(noise: bool, floor: bool = True) -> SensorConfig:
    """The sensors a firmware is fed: the defaults, or noise-free for --no-noise.

    With floor (the default), every white noise is at least NOISE_FLOOR (about one LSB),
    so values are never repeated exactly. Biases and GPS errors are not floored.
    """
    cfg = SensorConfig() if noise else SensorConfig.noise_free()
    if not floor:
        return cfg

    def lift(c):  # type: ignore[no-untyped-def]
        return replace(c, **{k: max(getattr(c, k), v) for k, v in NOISE_FLOOR.items() if hasattr(c, k)})

    return SensorConfig(lift(cfg.imu), lift(cfg.mag), lift(cfg.baro), cfg.gps)


# --------------------------------------------------------------------------- the world


def build_world(opts: "RunOptions", index: int = 0, *, sensors: SensorConfig | None = None,
                battery: BatteryConfig | None = BatteryConfig()) -> Simulation:
    """The Simulation of vehicle `index` as `sitl run` builds it, without the built-in autopilot.

    Airframe, home, wind, turbulence and gusts, seed (opts.seed + index, as sitl run), noise
    (sensor_config(opts.noise) unless `sensors` is given), spawn point SPAWN_SPACING_M x
    index east of home, and a battery (the BatteryConfig defaults, which the BAT1_* of the
    firmware parameter files describe, at opts.battery_remaining; None for an ideal supply).
    Nothing is attached: the bridge steps it with sim.step(commands). Calling it again
    gives the start state.
    """
    af = Airframe.load(opts.airframe)
    env = Environment(home=opts.home, wind=WindConfig(opts.wind_ned_m_s, opts.turbulence,
                                                      tuple(opts.gusts)))
    pack: BatteryConfig | Battery | None = battery
    soc = opts.battery_remaining
    if battery is not None and soc != 1.0:
        pack = Battery(battery, soc=soc)
    return Simulation(af, env, sensors if sensors is not None else sensor_config(opts.noise),
                      seed=opts.seed + index, position_ned=(0.0, SPAWN_SPACING_M * index, 0.0), battery=pack)


# --------------------------------------------------------------------------- logs


class TruthCsv:
    """The true state at 50 Hz of simulated time, the columns of `sitl run --log`'s truth CSV
    (truth_csv_columns: one w column for each of the vehicle's `rotors`).
    """

    def __init__(self, path: Path, rotors: int):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: TextIO | None = open(path, "w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(truth_csv_columns(rotors))
        self._flushed = time.monotonic()

    def write(self, sim: Simulation) -> None:
        """One row if sim.t_us is on the 50 Hz grid (call it after every physics step)."""
        if self._file is None or sim.t_us % TRUTH_CSV_PERIOD_US:
            return
        x = sim.vehicle.packed_state
        self._writer.writerow([f"{sim.t_us * 1e-6:.3f}", *(f"{v:.6g}" for v in x), int(sim.vehicle.state.on_ground)])
        if time.monotonic() - self._flushed >= 1.0:
            self._file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class Tlog:
    """A .tlog: each MAVLink frame after its 8-byte big-endian Unix time in microseconds
    (the format of pymavlink's tools and QGroundControl's replay, as VehicleNode writes)."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: BinaryIO | None = open(path, "ab")
        self._flushed = time.monotonic()

    def write(self, frame: bytes) -> None:
        if self._file is None:
            return
        self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))
        if time.monotonic() - self._flushed >= 1.0:
            self._file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def log_paths(log_dir: Path, index: int, what: str) -> tuple[Path, Path]:
    """(tlog, truth CSV) paths for vehicle index in log_dir, named as sitl run names them;
    `what` tells the link apart (e.g. "px4", "ardupilot")."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-vehicle{index + 1}-{what}"
    return log_dir / f"{base}.tlog", log_dir / f"{base}-truth.csv"


# --------------------------------------------------------------------------- failure injection

INJECT_SENSORS = ("gyro", "accel", "imu", "mag", "baro", "gps")
INJECT_FAULTS = {"ok": None, "off": "off", "stuck": "stuck"}


@dataclass(frozen=True)
class Injection:
    """A failure at t_us of simulated time: a sensor ok/off/stuck, or motors (0-based) failed off / ok.

    The same effects as MAV_CMD_INJECT_FAILURE on the built-in autopilot (sitl_cli.run.FaultInjector):
    SensorSuite.set_fault and Vehicle.motor_failed.
    """

    t_us: int
    target: str  # a sensor of INJECT_SENSORS, or "motor"
    fault: str | None  # None (healthy again), "off", "stuck"
    motors: tuple[int, ...] = ()

    def apply(self, sim: Simulation) -> None:
        if self.target == "motor":
            for i in self.motors:
                sim.vehicle.motor_failed[i] = self.fault == "off"
            log.info("t = %.3f s: motor(s) %s %s", sim.t_us * 1e-6, ",".join(str(i + 1) for i in self.motors),
                     "failed" if self.fault == "off" else "restored")
        else:
            sim.sensors.set_fault(self.target, self.fault)


def parse_injection(text: str, motor_count: int = MAX_ROTORS) -> Injection:
    """`WHAT:FAULT[@SECONDS]`, e.g. `gps:off@30`, `mag:stuck@10`, `motor2:off@20`, `gps:ok@40`.

    WHAT is gyro, accel, imu (both), mag, baro, gps, motor (all) or motorN (1-based, up to
    motor_count: the airframe's rotors; the default, the most any airframe has, checks only the
    syntax before an airframe is loaded);
    FAULT is off, stuck (sensors only) or ok; SECONDS (default 0) is simulated time since
    the vehicle (re)started. Raises ValueError with the reason.
    """
    spec = text.strip()
    head, _, when = spec.partition("@")
    what, sep, fault = head.partition(":")
    what, fault = what.strip().lower(), fault.strip().lower()
    if not sep or fault not in INJECT_FAULTS:
        raise ValueError(f"--inject {text!r}: expected WHAT:FAULT[@SECONDS] with FAULT off, stuck or ok")
    try:
        t_s = float(when) if when.strip() else 0.0
    except ValueError:
        t_s = math.nan
    if not (math.isfinite(t_s) and t_s >= 0):
        raise ValueError(f"--inject {text!r}: the time after @ must be seconds >= 0")
    t_us = round(t_s * 1e6)
    if what in INJECT_SENSORS:
        return Injection(t_us, what, INJECT_FAULTS[fault])
    if what.startswith("motor"):
        if fault == "stuck":
            raise ValueError(f"--inject {text!r}: motors can only be off or ok")
        number = what[5:]
        if not number:
            motors = tuple(range(motor_count))
        elif number.isdigit() and 1 <= int(number) <= motor_count:
            motors = (int(number) - 1,)
        else:
            raise ValueError(f"--inject {text!r}: no motor {number!r} (1..{motor_count})")
        return Injection(t_us, "motor", INJECT_FAULTS[fault], motors)
    raise ValueError(f"--inject {text!r}: unknown {what!r}; expected one of {', '.join(INJECT_SENSORS)}, "
                     f"motor, motor1..motor{motor_count}")


class FaultSchedule:
    """Injections applied when the simulated clock reaches them; restart() rewinds it for a new world."""

    def __init__(self, injections: Sequence[Injection] = ()):
        self.injections = sorted(injections, key=lambda j: j.t_us)
        self._next = 0

    def restart(self) -> None:
        self._next = 0

    def apply_due(self, sim: Simulation) -> None:
        """Apply every injection due at or before sim.t_us (call it once per step)."""
        inj = self.injections
        while self._next < len(inj) and inj[self._next].t_us <= sim.t_us:
            inj[self._next].apply(sim)
            self._next += 1

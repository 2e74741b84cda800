"""Shared pieces of the bridges to real firmware (PX4's simulator MAVLink API, ArduPilot's
JSON backend): the world without the built-in autopilot, the quad-X motor table, the
sensor noise floor, and the truth CSV / tlog writers.

What a bridge owns is only its protocol and its clock; everything here is the same for
both (firmware_bridge.md A.9 and B.5: PX4's and ArduPilot's quad-X motor order agree).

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
from sitl.battery import Battery, BatteryConfig

if TYPE_CHECKING:  # the composition root's options; imported for types only
    from sitl_cli.run import RunOptions

log = logging.getLogger(__name__)

SPAWN_SPACING_M = 3.0  # as sitl_cli.run.SPACING_M: instance i spawns 3 i metres east of home
TRUTH_CSV_PERIOD_US = 20_000  # 50 Hz, as sitl_cli.run.CSV_PERIOD_US
TRUTH_CSV_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
                     "qw", "qx", "qy", "qz", "p_rad_s", "q_rad_s", "r_rad_s",
                     "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s", "on_ground")

# --------------------------------------------------------------------------- motor order


@dataclass(frozen=True)
class MotorSlot:
    """One firmware output of a quad-X: where its rotor sits (signs in body FRD) and its spin."""

    output: int  # index in PX4's HIL_ACTUATOR_CONTROLS.controls / ArduPilot's pwm[]
    name: str
    front: int  # +1 in front of the centre of mass (FRD x > 0), -1 behind
    right: int  # +1 right of it (FRD y > 0), -1 left
    spin: int  # +1 counter-clockwise seen from above (PX4 CA_ROTORn_KM > 0), -1 clockwise


# PX4 10016_none_iris / 4001_gz_x500 (spec A.9) and ArduCopter FRAME_TYPE 1 (spec B.5): the same order.
QUAD_X: tuple[MotorSlot, ...] = (
    MotorSlot(0, "front right", +1, +1, +1),
    MotorSlot(1, "rear left", -1, -1, +1),
    MotorSlot(2, "front left", +1, -1, -1),
    MotorSlot(3, "rear right", -1, +1, -1),
)


def motor_map(airframe: Airframe, table: Sequence[MotorSlot] = QUAD_X) -> tuple[int, ...]:
    """Our rotor index for each firmware output of `table`, matched by quadrant and spin.

    For our x500 (rotors in PX4 order) this is the identity (0, 1, 2, 3). Raises
    ValueError, naming the airframe, when a rotor has no slot (e.g. the '+' seed_plus):
    the firmware's mixer would then fly the wrong motors.
    """
    out: list[int] = []
    for slot in table:
        found = [i for i, r in enumerate(airframe.rotors)
                 if math.copysign(1, r.position_frd_m[0]) == slot.front and r.position_frd_m[0] != 0
                 and math.copysign(1, r.position_frd_m[1]) == slot.right and r.position_frd_m[1] != 0
                 and r.spin == slot.spin]
        if len(found) != 1:
            raise ValueError(
                f"airframe {airframe.name} ({airframe.source}) is not a quad-X in the firmware's motor order: "
                f"no single {'CCW' if slot.spin > 0 else 'CW'} rotor {slot.name} for output {slot.output + 1}")
        out.append(found[0])
    if sorted(out) != list(range(len(airframe.rotors))):
        raise ValueError(f"airframe {airframe.name}: rotors do not match the quad-X table one to one")
    return tuple(out)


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
    """The true state at 50 Hz of simulated time, the columns of `sitl run --log`'s truth CSV."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: TextIO | None = open(path, "w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(TRUTH_CSV_COLUMNS)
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


def parse_injection(text: str, motor_count: int = 4) -> Injection:
    """`WHAT:FAULT[@SECONDS]`, e.g. `gps:off@30`, `mag:stuck@10`, `motor2:off@20`, `gps:ok@40`.

    WHAT is gyro, accel, imu (both), mag, baro, gps, motor (all) or motorN (1-based);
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

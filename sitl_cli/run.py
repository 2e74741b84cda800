"""`sitl run`: the composition root that builds world, autopilot and MAVLink links and
runs them on one clock.

Per control tick (250 Hz of simulated time): wait until the tick is due (real time or a
speed factor; reading MAVLink while waiting) -> each vehicle takes in its datagrams ->
physics and autopilot advance one control period -> each vehicle sends its telemetry
and answers. Ports as PX4 SITL: ground station from 18570+i to 14550, API from 14580+i
to 14540+i.
"""

from __future__ import annotations

import csv
import logging
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.mavlink.link import UdpLink
from firmware_bridge.mavlink.node import VehicleNode
from sitl import Airframe, Environment, Home, SensorConfig, Simulation, WindConfig
from sitl.battery import BatteryConfig
from sitl.clock import Pacer

log = logging.getLogger("sitl.run")
CONTROL_RATE_HZ = 250
CSV_PERIOD_US = 20_000  # truth CSV at 50 Hz
SPACING_M = 3.0  # instances spawn this far apart along east, as PX4's multi-vehicle SITL


@dataclass
class RunOptions:
    airframe: str = "x500"
    home: Home = field(default_factory=Home)
    seed: int = 0
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str | float = "none"
    speed: float | None = 1.0  # None: as fast as possible
    instances: int = 1
    gcs: tuple[str, int] = ("127.0.0.1", 14550)
    api: tuple[str, int] = ("127.0.0.1", 14540)
    bind: str = "127.0.0.1"
    gcs_bind_port: int = 18570
    api_bind_port: int = 14580
    log_dir: Path | None = None
    state_dir: Path | None = None
    estimator: str = "ekf"
    noise: bool = True
    duration_s: float | None = None  # stop after this much simulated time


class FaultInjector:
    """MAV_CMD_INJECT_FAILURE onto the simulated sensors and motors (mavsdk.md section 10)."""

    SENSORS = {0: "gyro", 1: "accel", 2: "mag", 3: "baro", 4: "gps"}
    TYPES = {0: None, 1: "off", 2: "stuck"}

    def __init__(self, sim: Simulation):
        self.sim = sim

    def __call__(self, unit: int, failure_type: int, instance: int) -> tuple[bool, str]:
        if unit in self.SENSORS:
            if failure_type not in self.TYPES:
                return False, f"failure type {failure_type} is not simulated for sensors (ok, off, stuck)"
            self.sim.sensors.set_fault(self.SENSORS[unit], self.TYPES[failure_type])
            return True, ""
        if unit == 101:  # motor
            if failure_type not in (0, 1):
                return False, "motors can only be failed off (1) or restored (0)"
            motors = range(4) if instance == 0 else [instance - 1] if 1 <= instance <= 4 else []
            if not motors:
                return False, f"no motor {instance}"
            for i in motors:
                self.sim.vehicle.motor_failed[i] = failure_type == 1
            return True, ""
        return False, f"failure unit {unit} is not simulated"


class Vehicle:
    """One simulated vehicle with its autopilot, MAVLink node and logs."""

    def __init__(self, opts: RunOptions, index: int):
        self.index = index
        sysid = 1 + index
        af = Airframe.load(opts.airframe)
        env = Environment(home=opts.home, wind=WindConfig(opts.wind_ned_m_s, opts.turbulence))
        state_dir = opts.state_dir / f"vehicle{sysid}" if opts.state_dir and opts.instances > 1 else opts.state_dir
        self.autopilot = Autopilot(af, env.home, magnetic=env.magnetic, estimator=opts.estimator,
                                   state_dir=state_dir)
        battery = battery_from_params(self.autopilot.param)
        self.sim = Simulation(af, env, SensorConfig() if opts.noise else SensorConfig.noise_free(),
                              seed=opts.seed + index, position_ned=(0.0, SPACING_M * index, 0.0), battery=battery)
        self.sim.attach(self.autopilot, CONTROL_RATE_HZ)
        links = [
            UdpLink(f"gcs{sysid}", (opts.bind, opts.gcs_bind_port + index), opts.gcs),
            UdpLink(f"api{sysid}", (opts.bind, opts.api_bind_port + index), (opts.api[0], opts.api[1] + index)),
        ]
        tlog = None
        self._csv: TextIO | None = None
        if opts.log_dir is not None:
            opts.log_dir.mkdir(parents=True, exist_ok=True)
            stamp = time.strftime("%Y%m%d-%H%M%S")
            tlog = opts.log_dir / f"{stamp}-vehicle{sysid}.tlog"
            self._csv = open(opts.log_dir / f"{stamp}-vehicle{sysid}-truth.csv", "w", newline="")
            self._writer = csv.writer(self._csv)
            self._writer.writerow(["t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
                                   "qw", "qx", "qy", "qz", "p_rad_s", "q_rad_s", "r_rad_s",
                                   "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s", "on_ground"])
            self._csv_flushed = time.monotonic()
        self.node = VehicleNode(self.autopilot, links, sysid=sysid, faults=FaultInjector(self.sim), tlog=tlog)
        self.node.commands.on_reboot = self.reboot

    def reboot(self) -> None:
        log.info("vehicle %d: reboot requested (parameters and missions are kept)", self.index + 1)

    def write_truth(self) -> None:
        if self._csv is None or self.sim.t_us % CSV_PERIOD_US:
            return
        x = self.sim.vehicle.packed_state
        self._writer.writerow([f"{self.sim.t_us * 1e-6:.3f}", *(f"{v:.6g}" for v in x),
                               int(self.sim.vehicle.state.on_ground)])
        if time.monotonic() - self._csv_flushed >= 1.0:
            self._csv.flush()
            self._csv_flushed = time.monotonic()

    def close(self) -> None:
        self.node.close()
        if self._csv is not None:
            self._csv.close()


def battery_from_params(param) -> BatteryConfig:
    """The simulated pack as the BAT1_* parameters describe it (BAT1_CAPACITY, _N_CELLS,
    _R_INTERNAL); unset values (-1 / 0) keep the model's defaults."""
    d = BatteryConfig()
    cap, cells, r = param("BAT1_CAPACITY"), int(param("BAT1_N_CELLS")), param("BAT1_R_INTERNAL")
    return BatteryConfig(capacity_mah=cap if cap > 0 else d.capacity_mah, cells=cells if cells > 0 else d.cells,
                         internal_resistance_ohm=r if r > 0 else d.internal_resistance_ohm)


class Runner:
    def __init__(self, opts: RunOptions):
        self.opts = opts
        self.vehicles = [Vehicle(opts, i) for i in range(opts.instances)]
        self.pacer = Pacer(opts.speed)
        self.stopping = False
        self.period_us = 1_000_000 // CONTROL_RATE_HZ

    def describe(self) -> str:
        lines = []
        for v in self.vehicles:
            gcs, api = v.node.links
            lines.append(f"vehicle {v.index + 1} (sysid {v.index + 1}): QGroundControl: UDP {gcs.remote[1]} "
                         f"(it connects by itself; we send from {gcs.local[0]}:{gcs.local[1]}); "
                         f"MAVSDK: udpin://0.0.0.0:{api.remote[1]}")
        speed = "as fast as possible" if self.opts.speed is None else f"{self.opts.speed:g}x real time"
        return "\n".join(lines + [f"running at {speed}; Ctrl-C to stop"])

    def run(self) -> None:
        sockets = [link.sock for v in self.vehicles for link in v.node.links]
        end_us = None if self.opts.duration_s is None else round(self.opts.duration_s * 1e6)
        sim0 = self.vehicles[0].sim
        try:
            while not self.stopping and (end_us is None or sim0.t_us < end_us):
                t = sim0.t_us
                while self.pacer.wait_until(t, sockets):
                    for v in self.vehicles:
                        v.node.poll(v.sim.t_us)
                for v in self.vehicles:
                    v.node.poll(t)
                    for _ in range(self.period_us // v.sim.physics_dt_us):
                        v.sim.step()
                        v.write_truth()
                    v.node.tick(v.sim.t_us)
        finally:
            self.close()

    def stop(self, *_: object) -> None:
        self.stopping = True

    def close(self) -> None:
        for v in self.vehicles:
            v.close()


def parse_pair(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    p = int(port)
    if not 0 < p < 65536:
        raise ValueError(f"port out of range in {text!r}")
    return (host or default_host, p)


def run(opts: RunOptions) -> None:
    runner = Runner(opts)
    signal.signal(signal.SIGTERM, runner.stop)
    signal.signal(signal.SIGINT, runner.stop)
    print(runner.describe(), flush=True)
    runner.run()
    log.info("stopped at t = %.1f s of simulated time", runner.vehicles[0].sim.t_us * 1e-6)

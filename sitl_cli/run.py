"""`sitl run`: the composition root that builds world, autopilot and MAVLink links and
runs them on one clock.

Per control tick (250 Hz of simulated time): wait until the tick is due (real time or a
speed factor; reading MAVLink while waiting) -> each vehicle takes in its datagrams ->
physics and autopilot advance one control period -> each vehicle sends its telemetry
and answers; answers to what came in go out as soon as it is read, not at the next tick.
Ports as PX4 SITL: ground station from 18570+i to 14550, API from 14580+i to 14540+i.

Many vehicles at a speed factor are split over worker processes (PX4 SITL runs one px4
process per vehicle; one Python process is one core): each paces its own vehicles
against the wall clock, so they stay together in simulated time. As fast as possible,
all stay in one process, on one clock.

As PX4's init.d-posix/rcS does for PX4_SIM_SPEED_FACTOR, `sitl run` multiplies the
link-loss timeouts by the speed factor (their defaults; a saved or set value is kept;
RunOptions.scale_timeouts): what they watch, a ground station's heartbeats, sticks and
offboard setpoints, comes at wall-clock rates from its clients. In-process clients that
live in simulated time leave it off.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import select
import signal
import sys
from collections.abc import Callable, Sequence

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.inject_failure import FaultInjector
from firmware_bridge.mavlink.link import UdpLink
from firmware_bridge.mavlink.node import VehicleNode
from sitl import Airframe, SensorConfig
from sitl.clock import Pacer
from sitl.truth_csv import TruthCsv, log_paths
from sitl.world import build_world
from sitl_runtime.bridges import world_spec
from sitl_runtime.options import CONTROL_RATE_HZ, RunOptions, speed_scaled_timeouts

log = logging.getLogger("sitl.run")
VEHICLES_PER_PROCESS = 16  # at 1x (fewer at a higher speed factor): each costs a few % of a core
class Vehicle:
    """One simulated vehicle with its autopilot, MAVLink node and logs."""

    def __init__(self, opts: RunOptions, index: int):
        self.index = index
        sysid = 1 + index
        state_dir = opts.state_dir / f"vehicle{sysid}" if opts.state_dir and opts.instances > 1 else opts.state_dir
        scaled = speed_scaled_timeouts(opts.speed) if opts.scale_timeouts else {}
        # the pack is the airframe file's [battery]; the autopilot's BAT1_* are derived from it
        # (airframe_params), so what it estimates and what drains agree
        self.sim = build_world(world_spec(opts), index, sensors=SensorConfig() if opts.noise else SensorConfig.noise_free())
        af, env = self.sim.vehicle.airframe, self.sim.environment
        self.autopilot = Autopilot(af, env.home, magnetic=env.magnetic, estimator=opts.estimator,
                                   state_dir=state_dir, defaults=scaled)
        self.sim.attach(self.autopilot, CONTROL_RATE_HZ)
        links = [
            UdpLink(f"gcs{sysid}", (opts.bind, _port(opts.gcs_bind_port, index)), opts.gcs),
            UdpLink(f"api{sysid}", (opts.bind, _port(opts.api_bind_port, index)), (opts.api[0], opts.api[1] + index)),
        ]
        tlog = None
        self._truth: TruthCsv | None = None
        if opts.log_dir is not None:
            opts.log_dir.mkdir(parents=True, exist_ok=True)
            tlog, truth = log_paths(opts.log_dir, index)
            self._truth = TruthCsv(truth, af.num_rotors)
        self.node = VehicleNode(self.autopilot, links, sysid=sysid, faults=FaultInjector(self.sim), tlog=tlog)
        self.node.commands.on_reboot = self.reboot

    def reboot(self) -> None:
        log.info("vehicle %d: reboot requested (parameters and missions are kept)", self.index + 1)

    @property
    def logs_truth(self) -> bool:
        return self._truth is not None

    def write_truth(self) -> None:
        if self._truth is not None:
            self._truth.write(self.sim)

    def close(self) -> None:
        self.node.close()
        if self._truth is not None:
            self._truth.close()


def _port(base: int, index: int) -> int:
    """Bind port of instance `index`: base + index, or 0 (an ephemeral port for every instance)."""
    return 0 if base == 0 else base + index


class Runner:
    def __init__(self, opts: RunOptions, indices: Sequence[int] | None = None):
        """The vehicles `indices` (default all of opts.instances) on one clock."""
        self.opts = opts
        self.vehicles = [Vehicle(opts, i) for i in (range(opts.instances) if indices is None else indices)]
        self.pacer = Pacer(opts.speed)
        self.stopping = False
        self.period_us = 1_000_000 // CONTROL_RATE_HZ

    def describe(self, header: bool = True) -> str:
        lines = []
        for v in self.vehicles:
            gcs, api = v.node.links
            lines.append(f"vehicle {v.index + 1} (sysid {v.index + 1}): QGroundControl: UDP {_port_text(gcs.remote)} "
                         f"(it connects by itself; we send from {gcs.local[0]}:{gcs.local[1]}); "
                         f"MAVSDK: udpin://0.0.0.0:{_port_text(api.remote)}")
        return "\n".join(lines + ([f"running at {_speed_text(self.opts.speed)}; Ctrl-C to stop"] if header else []))

    def run(self) -> None:
        owner = {link.sock: (v, link) for v in self.vehicles for link in v.node.links}
        sockets = list(owner)
        end_us = None if self.opts.duration_s is None else round(self.opts.duration_s * 1e6)
        sim0 = self.vehicles[0].sim
        steps = self.period_us // sim0.physics_dt_us
        wait_until = self.pacer.wait_until

        def take_in(readable: list) -> None:
            for sock in readable:  # only the links with datagrams; answers go out at once
                v, link = owner[sock]
                v.node.poll(v.sim.t_us, [link])
                v.node.flush()

        try:
            while not self.stopping and (end_us is None or sim0.t_us < end_us):
                t = sim0.t_us
                while readable := wait_until(t, sockets):
                    take_in(readable)
                readable = select.select(sockets, [], [], 0)[0]  # what came during the last tick
                if readable:
                    take_in(readable)
                for v in self.vehicles:
                    sim = v.sim
                    if v.logs_truth:
                        for _ in range(steps):
                            sim.step()
                            v.write_truth()
                    else:
                        for _ in range(steps):
                            sim.step()
                    v.node.tick(sim.t_us)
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


def _port_text(remote: tuple[str, int] | None) -> str:
    return "-" if remote is None else str(remote[1])


def _speed_text(speed: float | None) -> str:
    return "as fast as possible" if speed is None else f"{speed:g}x real time"


def process_count(opts: RunOptions) -> int:
    """opts.processes, or: one process as fast as possible (one clock) or for one vehicle; else
    enough for VEHICLES_PER_PROCESS vehicles at 1x each (fewer at a higher speed), at most one per core."""
    n = opts.instances
    if opts.processes:
        return max(1, min(opts.processes, n))
    if opts.speed is None or n == 1:
        return 1
    need = math.ceil(n * max(opts.speed, 1.0) / VEHICLES_PER_PROCESS)
    return max(1, min(os.cpu_count() or 1, n, need))


Setup = Callable[[Runner], "Callable[[], None] | None"]


def _run_part(opts: RunOptions, indices: Sequence[int], setup: Setup | None, header: bool) -> None:
    runner = Runner(opts, indices)
    finish = setup(runner) if setup is not None else None
    signal.signal(signal.SIGTERM, runner.stop)
    signal.signal(signal.SIGINT, runner.stop)
    sys.stdout.write(runner.describe(header) + "\n")  # one write: worker processes share stdout
    sys.stdout.flush()
    try:
        runner.run()
    finally:
        if finish is not None:
            finish()
    which = "" if header else f"vehicles {runner.vehicles[0].index + 1}..{runner.vehicles[-1].index + 1} "
    log.info("%sstopped at t = %.1f s of simulated time", which, runner.vehicles[0].sim.t_us * 1e-6)


def _worker(opts: RunOptions, indices: Sequence[int], setup: Setup | None) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's forwarding handler
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _run_part(opts, indices, setup, header=False)
    except KeyboardInterrupt:
        sys.exit(130)
    except (ValueError, OSError) as e:
        print(f"sitl: error: {e}", file=sys.stderr, flush=True)
        sys.exit(2)


def run(opts: RunOptions, setup: Setup | None = None) -> None:
    """Run every vehicle until stopped (SIGINT, SIGTERM) or opts.duration_s. setup(runner), if
    given, is called in each process once its vehicles are built; what it returns, if not None,
    is called after they stop."""
    k = process_count(opts)
    if k == 1:
        _run_part(opts, range(opts.instances), setup, header=True)
        return
    Airframe.load(opts.airframe)  # a bad file: one error here rather than one from each process
    n = opts.instances
    parts = [range(i * n // k, (i + 1) * n // k) for i in range(k)]
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    print(f"{n} vehicles in {k} processes (" + ", ".join(f"{p.start + 1}..{p.stop}" for p in parts)
          + f"), running at {_speed_text(opts.speed)}; Ctrl-C to stop", flush=True)
    procs = [ctx.Process(target=_worker, args=(opts, part, setup), name=f"sitl-vehicles-{part.start + 1}-{part.stop}")
             for part in parts]

    def stop_all(*_: object) -> None:
        for p in procs:
            if p.pid is not None and p.exitcode is None:
                try:
                    os.kill(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass

    signal.signal(signal.SIGTERM, stop_all)
    signal.signal(signal.SIGINT, stop_all)
    code = 0
    try:
        for p in procs:
            p.start()
        pending = list(procs)
        while pending:
            ready = multiprocessing.connection.wait([p.sentinel for p in pending])
            for p in [p for p in pending if p.sentinel in ready]:
                p.join()
                pending.remove(p)
                if p.exitcode and not code:  # one failed: stop the others
                    code = p.exitcode if p.exitcode > 0 else 1
                    log.error("%s exited with %s; stopping the others", p.name, p.exitcode)
                    stop_all()
    finally:
        stop_all()
        for p in procs:
            if p.pid is not None:
                p.join()
    if code:
        raise SystemExit(code)

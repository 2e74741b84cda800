"""`sitl run`'s root: build the parts of a RunOptions and drive them with sitl.loop.run_loop
until stopped (SIGINT, SIGTERM) or opts.duration_s of simulated time.

A vehicle shut down by MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN stops alone (PX4 SITL runs a process
per vehicle); the run ends, with status 0, once all have (docs/running.md §3). A local port in
use is an error naming it (sitl_runtime.ports), never a silent fallback.

opts.firmware picks who flies: "builtin" (our autopilot: sitl_runtime.builtin, many vehicles
split over worker processes by sitl_runtime.processes) or "px4" / "ardupilot" (real SITL
firmware through the bridges: run_external_firmware).

As PX4's init.d-posix/rcS does for PX4_SIM_SPEED_FACTOR, `sitl run` multiplies the
link-loss timeouts by the speed factor (their defaults; a saved or set value is kept;
RunOptions.scale_timeouts): what they watch, a ground station's heartbeats, sticks and
offboard setpoints, comes at wall-clock rates from its clients. In-process clients that
live in simulated time leave it off.
"""

from __future__ import annotations

import logging
import signal
import sys
from collections.abc import Callable, Sequence

from sitl import Airframe, jit
from sitl.clock import Pacer
from sitl.loop import run_loop

from .builtin import BuiltinPart, build_vehicle, check_ports
from .options import RunOptions
from .processes import process_count, run_in_processes, speed_text

log = logging.getLogger("sitl.run")


class BuiltinRun:
    """The built-in autopilot's vehicles `indices` (default all of opts.instances) of one process, on one clock."""

    def __init__(self, opts: RunOptions, indices: Sequence[int] | None = None):
        self.opts = opts
        self.vehicles = []
        try:
            for i in range(opts.instances) if indices is None else indices:
                self.vehicles.append(build_vehicle(opts, i))
        except BaseException:
            self.close()
            raise
        self.pacer = Pacer(opts.speed)
        end_us = None if opts.duration_s is None else round(opts.duration_s * 1e6)
        self.part = BuiltinPart(self.vehicles, self.pacer, end_us=end_us)
        self.stopping = False

    def describe(self, header: bool = True) -> str:
        lines = []
        for v in self.vehicles:
            gcs, api = v.node.links
            lines.append(
                f"vehicle {v.index + 1} (sysid {v.index + 1}): QGroundControl: UDP {_port_text(gcs.remote)} "
                f"(it connects by itself; we send from {gcs.local[0]}:{gcs.local[1]}); "
                f"MAVSDK: udpin://0.0.0.0:{_port_text(api.remote)}"
            )
        return "\n".join(lines + ([f"running at {speed_text(self.opts.speed)}; Ctrl-C to stop"] if header else []))

    def run(self) -> None:
        try:
            run_loop([self.part], lambda: self.stopping)
        finally:
            self.close()

    def stop(self, *_: object) -> None:
        self.stopping = True

    def close(self) -> None:
        for v in self.vehicles:
            v.close()


# setup(run), if given, is called in each process once its vehicles are built; what it returns,
# if not None, is called after they stop (the benches read the pacer's record with it)
Setup = Callable[[BuiltinRun], "Callable[[], None] | None"]


def fly_builtin(opts: RunOptions, indices: Sequence[int], setup: Setup | None, header: bool) -> None:
    """Fly vehicles `indices` in this process until stopped; header: this is the only process."""
    run = BuiltinRun(opts, indices)
    finish = setup(run) if setup is not None else None
    signal.signal(signal.SIGTERM, run.stop)
    signal.signal(signal.SIGINT, run.stop)
    sys.stdout.write(run.describe(header) + "\n")  # one write: worker processes share stdout
    sys.stdout.flush()
    try:
        run.run()
    finally:
        if finish is not None:
            finish()
    which = "" if header else f"vehicles {run.vehicles[0].index + 1}..{run.vehicles[-1].index + 1} "
    why = " (every vehicle shut down)" if all(v.shut_down for v in run.vehicles) else ""
    log.info("%sstopped at t = %.1f s of simulated time%s", which, run.part.t_us * 1e-6, why)


def run_external_firmware(opts: RunOptions) -> None:
    """--firmware px4 / ardupilot: the bridges' parts (sitl_runtime.bridges) on the one loop,
    each vehicle finishing at its own duration_s."""
    from .bridges import ardupilot_parts, px4_parts, run_parts

    run_parts(*(px4_parts(opts) if opts.firmware == "px4" else ardupilot_parts(opts)))


def tell_compile() -> None:
    """Say once, on stderr, that this start compiled the hot path and how long it took (a
    machine's first start; later ones load the cache: docs/speed.md §1)."""
    report = jit.compile_report()
    if report is not None:
        sys.stderr.write(report + "\n")
        sys.stderr.flush()


def run(opts: RunOptions, setup: Setup | None = None) -> None:
    """Run every vehicle of opts with its firmware until stopped or opts.duration_s."""
    tell_compile()  # the physics was compiled (or loaded) when builtin imported it
    if opts.firmware in ("px4", "ardupilot"):
        run_external_firmware(opts)
        return
    if opts.firmware != "builtin":
        raise ValueError(f"unknown firmware {opts.firmware!r}: builtin, px4 or ardupilot")
    k = process_count(opts)
    if k == 1:
        fly_builtin(opts, range(opts.instances), setup, True)
        return
    Airframe.load(opts.airframe)  # a bad file: one error here rather than one from each process
    check_ports(opts)  # a taken port: likewise, and before any vehicle flies
    run_in_processes(opts, k, fly_builtin, setup)


def _port_text(remote: tuple[str, int] | None) -> str:
    return "-" if remote is None else str(remote[1])

"""`sitl run --firmware ardupilot`: our physics as ArduPilot SITL's JSON backend.

Each vehicle i binds UDP port_base + 10 i (ArduPilot's --sim-port-out, 9002 + 10 x
instance) and answers whoever sends it servo frames (instance.py). ArduPilot waits for
each answer, so the pair is always in lockstep; --speed only decides when an answer
goes out: at a speed factor the answer for simulated time t is held until the wall
clock reaches it (sitl.clock.Pacer, one per vehicle, restarted with it); with `max` it
goes out at once. ArduPilot may start before or after us and restart at any time; no
wait here is longer than IDLE_POLL_S or one paced frame, so Ctrl-C and --duration always work.
"""

from __future__ import annotations

import logging
import select
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from firmware_bridge.external import firmware_file_hint
from sitl.faults import Injection, parse_injection
from sitl import Airframe

from .instance import Instance

if TYPE_CHECKING:
    from sitl_runtime.options import RunOptions

log = logging.getLogger(__name__)

DEFAULT_PORT = 9002  # ArduPilot's --sim-port-out default
INSTANCE_PORT_STEP = 10  # ArduPilot's -I N adds 10 N to its ports
IDLE_POLL_S = 0.1
def instance_port(base: int, index: int) -> int:
    """UDP port of vehicle `index`: base + 10 index, or 0 (an ephemeral port each) for base 0."""
    return 0 if base == 0 else base + INSTANCE_PORT_STEP * index


class Bridge:
    """All vehicles of one process, each lockstepped with its own ArduPilot."""

    def __init__(self, opts: "RunOptions", *, port_base: int = DEFAULT_PORT):
        self.opts = opts
        self.instances: list[Instance] = []
        injections = motor_injections(opts.inject, Airframe.load(opts.airframe).num_rotors)
        try:
            for i in range(opts.instances):
                self.instances.append(Instance(opts, i, instance_port(port_base, i), injections))
        except BaseException:
            self.close()
            raise
        self.stopping = False

    @property
    def ports(self) -> list[int]:
        return [inst.port for inst in self.instances]

    def describe(self) -> str:
        return "\n".join([inst.describe() for inst in self.instances] + [
            f"start ArduCopter with --model JSON:{self.opts.bind} and the parameters of {firmware_file_hint(Airframe.load(self.opts.airframe), 'ardupilot')} "
            f"(README, 'ArduPilot'); it runs once a MAVLink client is on its TCP 5760+10i; Ctrl-C to stop"])

    def run(self) -> None:
        """Serve until stop(), or until a vehicle reaches opts.duration_s of simulated time."""
        by_sock = {inst.sock: inst for inst in self.instances}
        sockets = list(by_sock)
        end_us = None if self.opts.duration_s is None else round(self.opts.duration_s * 1e6)
        try:
            while not self.stopping:
                if end_us is not None and any(inst.sim.t_us >= end_us for inst in self.instances):
                    for inst in self.instances:
                        inst.send_pending()  # the last answers still go out: ArduPilot is waiting for them
                    break
                waiting = [inst for inst in self.instances if inst.pending is not None]
                if not waiting:
                    readable = select.select(sockets, [], [], IDLE_POLL_S)[0]
                elif self.opts.speed is None:  # as fast as ArduPilot goes: answer at once
                    for inst in waiting:
                        inst.send_pending()
                    continue
                else:  # hold the earliest answer until the wall clock reaches its simulated time
                    first = min(waiting, key=lambda inst: inst.pacer.deadline(inst.pending[2]))
                    readable = first.pacer.wait_until(first.pending[2], sockets)
                    if not readable:
                        first.send_pending()
                        continue
                for sock in readable:
                    by_sock[sock].receive()
        finally:
            self.close()

    def stop(self, *_: object) -> None:
        self.stopping = True

    def close(self) -> None:
        for inst in self.instances:
            inst.close()


def motor_injections(specs: Sequence[str], motor_count: int = 4) -> list[Injection]:
    """The --inject specs for ArduPilot: motors only (motor1..motor<motor_count>, numbered as ArduPilot's).
    Its sensors are its own, made from our kinematics (spec B.3), so their failures are its SIM_*
    parameters (e.g. SIM_GPS1_ENABLE 0)."""
    out = [parse_injection(s, motor_count) for s in specs]
    for spec, inj in zip(specs, out):
        if inj.target != "motor":
            raise ValueError(f"--inject {spec!r}: with --firmware ardupilot only motors can be failed; ArduPilot "
                             "simulates its own sensors from our kinematics: fail them with its SIM_* parameters")
    return out


def run_ardupilot(opts: "RunOptions", *, port_base: int = DEFAULT_PORT) -> None:
    """Run the vehicles of opts for ArduPilot SITL until SIGINT/SIGTERM or opts.duration_s."""
    bridge = Bridge(opts, port_base=port_base)
    signal.signal(signal.SIGTERM, bridge.stop)
    signal.signal(signal.SIGINT, bridge.stop)
    speed = "as fast as ArduPilot goes" if opts.speed is None else f"at {opts.speed:g}x real time at most"
    failures = f"\nfailures: {', '.join(opts.inject)}" if opts.inject else ""
    sys.stdout.write(bridge.describe() + failures + f"\nrunning {speed}\n")
    sys.stdout.flush()
    bridge.run()
    log.info("stopped at t = %s s of simulated time",
             ", ".join(f"{inst.sim.t_us * 1e-6:.3f}" for inst in bridge.instances))

"""One vehicle served to one ArduPilot instance over its JSON backend (docs/ardupilot_bridge.md §1-§4), as a
part of the one loop (sitl.loop.run_loop): no loop of its own.

Per datagram (take_in): decode the servo frame -> a new frame_count steps the physics by
1/frame_rate and makes the answer with the state, pending until it is due; a repeated
one (ArduPilot resends after 1 s without an answer) gets the same answer again without a
step; a lower one means ArduPilot restarted, and the vehicle restarts too. Anything that
is not a servo frame is logged once per kind and gets no answer. ArduPilot waits for each
answer, so the pair is always in lockstep; the speed only decides when an answer goes
out: due_us() is the pending answer's simulated time (None when nothing is pending: we
wait for the next servo frame), the pacer holds it until the wall clock reaches it, and
advance() sends it; with speed None it goes out at once, from take_in. At vehicle.duration_s the last
answer goes out at once (ArduPilot is waiting for it) and the part is finished.

Time: ArduPilot's clock is the sum of our timestamp differences, so the timestamp of
the answer to the n-th new frame is exactly sum(1/frame_rate) (a Fraction, as float).
The physics keeps its integer-microsecond clock and steps to the nearest microsecond
of that time: at 1200 Hz alternately 833 and 834 us, never more than 0.5 us from the
timestamp and never drifting. A frame longer than MAX_STEP_US (frame_rate below 1 kHz)
is split into equal sub-steps, so RK4 and ground contact never step more than our
default 1 ms. (Building the Simulation at physics_rate_hz = frame_rate would fail for
1200 Hz, which is not a whole number of microseconds; accumulating 1 kHz ticks would
answer some frames with a state that did not move.) ArduPilot sets its next frame_rate
from 1/dt of our timestamps, so exact timestamps keep it steady.

Reset: the vehicle (vehicle.make_world()), its clock (timestamp 0, as a freshly started
physics program, which the restarted ArduPilot expects: its own last timestamp is 0), the
injection schedule, the pacing and the truth CSV (a new file) all start over.

Ports: vehicle i binds UDP base + 10 i (instance_port; ArduPilot's --sim-port-out, 9002 +
10 x instance) and answers whoever sends it servo frames.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Sequence
from fractions import Fraction
from typing import Any

from firmware_bridge.external import ExternalVehicle, airframe_ref
from sitl import Simulation
from sitl.clock import Pacer
from sitl.faults import FaultSchedule, Injection, parse_injection
from sitl.truth_csv import TruthCsv, log_paths

from .frames import match_frame
from .outputs import MotorCheck, motor_commands
from .protocol import MAX_DATAGRAM_BYTES, BadFrame, ServoFrame, parse_servo_frame, state_line

log = logging.getLogger(__name__)

MAX_STEP_US = 1000  # the longest physics step: our default 1 kHz
MAX_DATAGRAMS_PER_POLL = 256  # a flood of datagrams cannot starve the other instances
DEFAULT_PORT = 9002  # ArduPilot's --sim-port-out default
INSTANCE_PORT_STEP = 10  # ArduPilot's -I N adds 10 N to its ports


def instance_port(base: int, index: int) -> int:
    """UDP port of vehicle `index`: base + 10 index, or 0 (an ephemeral port each) for base 0."""
    return 0 if base == 0 else base + INSTANCE_PORT_STEP * index


def motor_injections(specs: Sequence[str], motor_count: int = 4) -> list[Injection]:
    """The --inject specs for ArduPilot: motors only (motor1..motor<motor_count>, numbered as ArduPilot's).
    Its sensors are its own, made from our kinematics (docs/ardupilot_bridge.md §3), so their failures are its SIM_*
    parameters (e.g. SIM_GPS1_ENABLE 0)."""
    out = [parse_injection(s, motor_count) for s in specs]
    for spec, inj in zip(specs, out):
        if inj.target != "motor":
            raise ValueError(
                f"--inject {spec!r}: with --firmware ardupilot only motors can be failed; ArduPilot "
                "simulates its own sensors from our kinematics: fail them with its SIM_* parameters"
            )
    return out


class Instance:
    """Vehicle `vehicle.index`, a sitl.loop.Part: its world, its UDP port and its lockstep state
    with ArduPilot."""

    def __init__(self, vehicle: ExternalVehicle):
        """vehicle.injections: motors already in our rotor order (ArduPilot's motor k + 1 is our
        rotor mapping[k], match_frame)."""
        self.vehicle = vehicle
        self.index = vehicle.index
        self.name = f"vehicle {vehicle.index + 1}"
        world = vehicle.make_world()
        airframe = world.vehicle.airframe
        # ArduPilot's motor k + 1 (SERVOk+1) drives our rotor mapping[k]; an airframe that is no
        # ArduCopter frame (frames.py) is refused here, before anything binds
        self.frame, self.mapping = match_frame(airframe)
        self.schedule = FaultSchedule(vehicle.injections)
        self.motor_check = MotorCheck(self.name, airframe_ref(airframe), self.frame)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((vehicle.bind, vehicle.port))
        except OSError as e:
            self.sock.close()
            raise OSError(
                f"{self.name}: cannot bind UDP {vehicle.bind}:{vehicle.port} for ArduPilot's JSON "
                f"backend: {e.strerror or e}"
            ) from None
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self._sockets: tuple[Any, ...] = (self.sock,)
        self._done = False  # vehicle.duration_s reached (or closed)
        self.runs = 0
        self.reported: set[str] = set()  # kinds of bad input already logged
        self.ignored = 0  # datagrams that were not servo frames
        self.peer: tuple[str, int] | None = None
        self.pending: tuple[bytes, tuple[str, int], int] | None = None  # (answer, to, due sim us)
        self._csv: TruthCsv | None = None
        self._start(world)
        end_us = vehicle.end_us
        if end_us is not None and self.sim.t_us >= end_us:  # duration 0: nothing to serve
            self._done = True
            self._sockets = ()

    # ---- sitl.loop.Part ----
    @property
    def sockets(self) -> Sequence[Any]:
        return self._sockets

    @property
    def finished(self) -> bool:
        return self._done

    def due_us(self) -> int | None:
        """The pending answer's simulated time; None: waiting for a servo frame."""
        return None if self.pending is None or self._done else self.pending[2]

    def take_in(self, readable: Sequence[Any]) -> None:
        """Servo frames in, the physics stepped; at vehicle.duration_s the last answer goes out at once."""
        if self._done:
            return
        self.receive()
        end_us = self.vehicle.end_us
        if end_us is not None and self.sim.t_us >= end_us:
            self.send_pending()  # ArduPilot is waiting for it
            self._done = True
            self._sockets = ()
        elif self.pacer.speed is None:
            self.send_pending()  # due at once: no pass through the loop for it

    def advance(self) -> None:
        """The pending answer, now that the pacer says it is due."""
        self.send_pending()

    # ---- lifecycle ----
    def _start(self, world: Simulation | None = None) -> None:
        """The start state: a fresh world, clock, schedule, pacer and log."""
        self.sim = world if world is not None else self.vehicle.make_world()
        self.runs += 1
        self.t_exact_s = Fraction(0)
        self.last_count: int | None = None
        self.last_answer: bytes | None = None
        self.pending = None
        self.pacer = Pacer(self.vehicle.speed)
        self.schedule.restart()
        self.motor_check.restart()
        if self._csv is not None:
            self._csv.close()
            self._csv = None
        if self.vehicle.log_dir is not None:
            what = "ardupilot" if self.runs == 1 else f"ardupilot-run{self.runs}"
            self._csv = TruthCsv(log_paths(self.vehicle.log_dir, self.index, what)[1], len(self.mapping))
            self._csv.write(self.sim)

    def close(self) -> None:
        """Release the socket and the log (again: nothing); the part is finished."""
        if self.sock.fileno() < 0:
            return
        if self.ignored:
            log.info("%s: ignored %d datagrams that were not servo frames", self.name, self.ignored)
        log.info("%s: stopped at t = %.3f s of simulated time", self.name, self.sim.t_us * 1e-6)
        self.sock.close()
        self._done = True
        self._sockets = ()
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    # ---- input ----
    def receive(self) -> None:
        """Take in the datagrams waiting on the socket; answers wait in self.pending."""
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
            except BlockingIOError:
                return
            except OSError as e:  # e.g. ECONNREFUSED: an earlier answer's peer has gone (ArduPilot stopped)
                log.debug("%s: receive: %s", self.name, e)
                return
            self.on_datagram(data, addr)

    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            frame = parse_servo_frame(data)
        except BadFrame as e:
            self.ignored += 1
            self._report(
                e.kind,
                "%s: ignored a datagram from %s:%d on UDP %d: %s (further ones of this kind are ignored silently)",
                self.name,
                addr[0],
                addr[1],
                self.port,
                e,
            )
            return
        if addr != self.peer:
            log.info(
                "%s: ArduPilot at %s:%d (UDP %d, %d channels, %d Hz)",
                self.name,
                addr[0],
                addr[1],
                self.port,
                len(frame.pwm_us),
                frame.frame_rate_hz,
            )
            self.peer = addr
        last = self.last_count
        if last is not None and frame.frame_count == last:
            if self.pending is not None:
                self.pending = (self.pending[0], addr, self.pending[2])
            elif self.last_answer is not None:
                self.send(self.last_answer, addr)  # a resend: the same answer, no step
            return
        if last is not None and frame.frame_count < last:
            log.info(
                "%s: frame_count fell from %d to %d: ArduPilot restarted; restarting the vehicle at its "
                "start state and time 0 (run %d)",
                self.name,
                last,
                frame.frame_count,
                self.runs + 1,
            )
            self._start()
        elif last is not None and frame.frame_count > last + 1:
            self._report(
                "gap",
                "%s: frame_count jumped from %d to %d; stepping one frame per frame received",
                self.name,
                last,
                frame.frame_count,
            )
        answer = self.step(frame)
        if answer is None:
            return
        self.last_count, self.last_answer = frame.frame_count, answer
        self.pending = (answer, addr, self.sim.t_us)

    # ---- physics ----
    def step(self, frame: ServoFrame) -> bytes | None:
        """Advance 1/frame_rate with the frame's motor outputs; the JSON answer (None if it cannot be made)."""
        sim, vehicle = self.sim, self.sim.vehicle
        self.motor_check.observe(vehicle.t_us, frame.pwm_us)
        commands = motor_commands(frame.pwm_us, self.mapping)
        self.t_exact_s += Fraction(1, frame.frame_rate_hz)
        start_us = vehicle.t_us
        target_us = round(self.t_exact_s * 1_000_000)
        n = -(-(target_us - start_us) // MAX_STEP_US)
        for j in range(1, n + 1):
            self.schedule.apply_due(sim)
            end_us = start_us + (target_us - start_us) * j // n
            vehicle.step((end_us - vehicle.t_us) * 1e-6, commands)
            if self._csv is not None:
                self._csv.write(sim)
        try:
            return state_line(float(self.t_exact_s), sim.truth())
        except ValueError:  # a non-finite state: the physics diverged
            self._report(
                "state",
                "%s: the simulated state is not finite at t = %.3f s; not answering "
                "(restart ArduPilot to restart the vehicle)",
                self.name,
                vehicle.t_us * 1e-6,
            )
            return None

    # ---- output ----
    def send(self, answer: bytes, addr: tuple[str, int]) -> None:
        try:
            self.sock.sendto(answer, addr)
        except OSError as e:
            self._report("send", "%s: cannot answer %s:%d: %s", self.name, addr[0], addr[1], e)

    def send_pending(self) -> None:
        if self.pending is not None:
            answer, addr, _ = self.pending
            self.pending = None
            self.send(answer, addr)

    def _report(self, kind: str, msg: str, *args: object) -> None:
        if kind not in self.reported:
            self.reported.add(kind)
            log.warning(msg, *args)

    def describe(self) -> str:
        return f"{self.name}: ArduPilot JSON backend on UDP {self.vehicle.bind}:{self.port} (arducopter -I{self.index})"

"""One vehicle served to one ArduPilot instance over its JSON backend (spec B.1-B.4).

Per datagram: decode the servo frame -> a new frame_count steps the physics by
1/frame_rate and answers with the state; a repeated one (ArduPilot resends after 1 s
without an answer) gets the same answer again without a step; a lower one means
ArduPilot restarted, and the vehicle restarts too. Anything that is not a servo frame
is logged once per kind and gets no answer.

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

Reset: the vehicle, its clock (timestamp 0, as a freshly started physics program,
which the restarted ArduPilot expects: its own last timestamp is 0), the injection
schedule, the pacing and the truth CSV (a new file) all start over.
"""

from __future__ import annotations

import logging
import socket
from dataclasses import replace
from fractions import Fraction
from typing import Sequence

from firmware_bridge.external import airframe_ref, build_world
from sitl.faults import FaultSchedule, Injection
from sitl.truth_csv import TruthCsv, log_paths
from sitl import Airframe
from sitl.clock import Pacer

from .frames import match_frame
from .outputs import MotorCheck, motor_commands
from .protocol import MAX_DATAGRAM_BYTES, BadFrame, ServoFrame, parse_servo_frame, state_line

log = logging.getLogger(__name__)

MAX_STEP_US = 1000  # the longest physics step: our default 1 kHz
MAX_DATAGRAMS_PER_POLL = 256  # a flood of datagrams cannot starve the other instances


class Instance:
    """The world of vehicle `index`, its UDP port and its lockstep state with ArduPilot."""

    def __init__(self, opts, index: int, port: int, injections: Sequence[Injection] = ()):
        """injections: parsed --inject specs (external.parse_injection), motors numbered as ArduPilot's."""
        self.opts = opts
        self.index = index
        self.name = f"vehicle {index + 1}"
        airframe = Airframe.load(opts.airframe)
        # ArduPilot's motor k + 1 (SERVOk+1) drives our rotor mapping[k]; an airframe that is no
        # ArduCopter frame (frames.py) is refused here, before anything binds
        self.frame, self.mapping = match_frame(airframe)
        self.schedule = FaultSchedule([replace(j, motors=tuple(self.mapping[m] for m in j.motors))
                                       for j in injections])
        self.motor_check = MotorCheck(self.name, airframe_ref(airframe), self.frame)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((opts.bind, port))
        except OSError as e:
            self.sock.close()
            raise OSError(f"{self.name}: cannot bind UDP {opts.bind}:{port} for ArduPilot's JSON backend: "
                          f"{e.strerror or e}") from None
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.runs = 0
        self.reported: set[str] = set()  # kinds of bad input already logged
        self.ignored = 0  # datagrams that were not servo frames
        self.peer: tuple[str, int] | None = None
        self.pending: tuple[bytes, tuple[str, int], int] | None = None  # (answer, to, due sim us)
        self._csv: TruthCsv | None = None
        self._start()

    # ---- lifecycle ----
    def _start(self) -> None:
        """The start state: a fresh world, clock, schedule, pacer and log."""
        self.sim = build_world(self.opts, self.index)
        self.runs += 1
        self.t_exact_s = Fraction(0)
        self.last_count: int | None = None
        self.last_answer: bytes | None = None
        self.pending = None
        self.pacer = Pacer(self.opts.speed)
        self.schedule.restart()
        self.motor_check.restart()
        if self._csv is not None:
            self._csv.close()
            self._csv = None
        if self.opts.log_dir is not None:
            what = "ardupilot" if self.runs == 1 else f"ardupilot-run{self.runs}"
            self._csv = TruthCsv(log_paths(self.opts.log_dir, self.index, what)[1], len(self.mapping))
            self._csv.write(self.sim)

    def close(self) -> None:
        if self.ignored:
            log.info("%s: ignored %d datagrams that were not servo frames", self.name, self.ignored)
        self.sock.close()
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
            self._report(e.kind, "%s: ignored a datagram from %s:%d on UDP %d: %s (further ones of this kind "
                                 "are ignored silently)", self.name, addr[0], addr[1], self.port, e)
            return
        if addr != self.peer:
            log.info("%s: ArduPilot at %s:%d (UDP %d, %d channels, %d Hz)", self.name, addr[0], addr[1],
                     self.port, len(frame.pwm_us), frame.frame_rate_hz)
            self.peer = addr
        last = self.last_count
        if last is not None and frame.frame_count == last:
            if self.pending is not None:
                self.pending = (self.pending[0], addr, self.pending[2])
            elif self.last_answer is not None:
                self.send(self.last_answer, addr)  # a resend: the same answer, no step
            return
        if last is not None and frame.frame_count < last:
            log.info("%s: frame_count fell from %d to %d: ArduPilot restarted; restarting the vehicle at its "
                     "start state and time 0 (run %d)", self.name, last, frame.frame_count, self.runs + 1)
            self._start()
        elif last is not None and frame.frame_count > last + 1:
            self._report("gap", "%s: frame_count jumped from %d to %d; stepping one frame per frame received",
                         self.name, last, frame.frame_count)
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
            self._report("state", "%s: the simulated state is not finite at t = %.3f s; not answering "
                                  "(restart ArduPilot to restart the vehicle)", self.name, vehicle.t_us * 1e-6)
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
        return f"{self.name}: ArduPilot JSON backend on UDP {self.opts.bind}:{self.port} (arducopter -I{self.index})"

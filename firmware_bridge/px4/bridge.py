"""One vehicle flown by a real PX4 SITL over its simulator MAVLink API (docs/px4_bridge.md),
as a part of the one loop (sitl.loop.run_loop): no loop of its own.

Per sensor step of 4 ms of simulated time t (the reference simulators' pattern, docs/px4_bridge.md §3):
faults due -> sensors sampled at t -> HIL_SENSOR (time_usec = t: PX4's clock), HIL_GPS
when a fix is delivered, in one write -> HIL_STATE_QUATERNION at the interval PX4 asked for
queued for the next write -> wait (pacing, lockstep) taking in what PX4 sends -> the physics
advances 4 ms at 1 kHz with the motor commands of the latest HIL_ACTUATOR_CONTROLS. As a
Part: the messages of t go out as soon as the previous step is done, due_us() is t + 4 ms
(the loop paces to it and hands over what PX4 sends meanwhile: take_in), and advance() is
the lockstep wait and the physics, then the messages of the next step. At --speed max a
running bridge shows the loop no sockets and reads PX4 in its own wait (docs/speed.md §7).

Lockstep, as gazebo-classic after commit 00ac441 and jMAVSim: until PX4's first actuator
message we free-run at the pacing (wall clock x speed; flat out with speed None).
After it, each step waits for PX4's answer to its HIL_SENSOR (the actuator message whose
time_usec has reached t), at most LOCKSTEP_WAIT_S and only while armed, then goes on with
the last commands, so arming cannot dead-lock. Departure: with speed None there is no
pacing to fall back on, so the bounded wait also applies while disarmed (otherwise we
would flood PX4 with thousands of sensor messages per second).

Connections: one PX4 at a time; until one comes the part's only socket is the TCP listener.
A new connection (PX4 started or restarted; it may replace a half-open old one) resets the
vehicle to its start state (vehicle.make_world()); so does PX4's clock going back. After
connecting we wait up to HEARTBEAT_WAIT_S (wall clock) for PX4's HEARTBEAT before the first
sensors. A disconnect is logged and we wait for the next. The world starts one sensor step
in (t = 4 ms, as gazebo's first update comes after its first physics step), so PX4's first
sample has a nonzero time and dt. After vehicle.duration_s the part is finished and closed.
"""

from __future__ import annotations

import gc
import logging
import math
import select
import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.external import ExternalVehicle, airframe_ref
from firmware_bridge.mavlink.tlog import Tlog
from sitl.clock import Pacer
from sitl.faults import FaultSchedule
from sitl.sensors import GpsReading, Reading
from sitl.truth_csv import TruthCsv, log_paths

from .actuators import ActuatorMapper, px4_motor_map
from .link import PeerGone, Px4Connection, Px4Listener
from .messages import (
    FULL_RESET_BIT,
    SIM_COMPONENT_ID,
    HilSensorState,
    heartbeat,
    hil_gps,
    hil_sensor,
    hil_state_quaternion,
)

log = logging.getLogger("firmware_bridge.px4")
SENSOR_PERIOD_US = 4000  # 250 Hz HIL_SENSOR, PX4's IMU_INTEG_RATE (docs/px4_bridge.md §10)
LOCKSTEP_WAIT_S = 0.010  # gazebo-classic 00ac441: wait at most 10 ms for the actuator message
HEARTBEAT_WAIT_S = 1.0  # PX4 sends its HEARTBEAT first; after this we send sensors anyway
HEARTBEAT_PERIOD_US = 1_000_000  # ours, 1 Hz of simulated time, as gazebo-classic
MOTOR_SILENCE_US = 200_000  # gazebo-classic: no actuator message for 0.2 s -> motors stopped
CLOCK_BACK_US = 1_000_000  # PX4's time going back more than this: PX4 restarted
MAV_CMD_SET_MESSAGE_INTERVAL = 511
HIL_STATE_QUATERNION_ID = 115


def settle_heap() -> None:
    """Collect, then move every object alive now (the modules, numba's and the world's: about
    110,000) out of the cyclic collector's reach (gc.freeze, process-wide). The steps allocate
    little that lives, but each full collection still walked all of them: 100-170 ms, once
    every few thousand steps, in the middle of the lockstep (docs/speed.md §7). unfreeze first,
    so a world dropped at a reconnect can still be collected."""
    gc.unfreeze()
    gc.collect()
    gc.freeze()


class Px4Bridge:
    """Vehicle `vehicle.index`, a sitl.loop.Part: listens on TCP vehicle.bind:vehicle.port and
    serves one PX4 at a time."""

    def __init__(self, vehicle: ExternalVehicle):
        self.vehicle = vehicle
        self.index = vehicle.index
        world = vehicle.make_world()  # a bad airframe fails here, before we listen
        self.mapping = px4_motor_map(world.vehicle.airframe)
        self.schedule = FaultSchedule(vehicle.injections)
        self.listener = Px4Listener(vehicle.bind, vehicle.port)
        self.port = self.listener.address[1]
        self.mav = mavlink.MAVLink(None, srcSystem=1 + vehicle.index, srcComponent=SIM_COMPONENT_ID)
        self.conn: Px4Connection | None = None
        self.sim = world
        self.pacer = Pacer(vehicle.speed)
        self.connections = 0
        self.resets = 0
        self._done = False  # vehicle.duration_s reached: finished, closed
        self._sockets: tuple[Any, ...] = (self.listener,)
        # speed None: once the steps run, advance() reads PX4 itself (one poll, one recv a step) and
        # the loop sees no socket of ours, so it selects on nothing between steps (docs/speed.md §7)
        self._reads_itself = vehicle.speed is None
        self._poller: Any = None  # select.poll() on the connection and the listener, per connection
        # per connection (set by _connected)
        self.heartbeat_seen = False
        self._started = False  # the heartbeat wait is over: sensor steps run
        self._heartbeat_deadline = 0.0
        # per world (reset by _reset_world)
        self.steps = 0
        self.actuator_messages = 0
        self.lockstep_timeouts = 0
        self.lockstep = False
        self.armed = False
        self._sent = False  # the messages of step sim.t_us have gone out
        self.mapper = ActuatorMapper(self.mapping, airframe_ref(world.vehicle.airframe))
        self._tlog: Tlog | None = None
        self._csv: TruthCsv | None = None
        log.info("vehicle %d: waiting for PX4 on TCP %s:%d", self.index + 1, *self.listener.address)

    # ------------------------------------------------------------------ sitl.loop.Part
    @property
    def sockets(self) -> Sequence[Any]:
        return self._sockets

    @property
    def finished(self) -> bool:
        return self._done

    def due_us(self) -> int | None:
        """The end of the step whose messages went out (the loop paces to it); None while there is
        no PX4, or while a new one has not said HEARTBEAT and HEARTBEAT_WAIT_S has not passed."""
        if self._done or self.conn is None:
            return None
        if not self._started and not self.heartbeat_seen and time.monotonic() < self._heartbeat_deadline:
            return None
        return self.sim.t_us + SENSOR_PERIOD_US

    def take_in(self, readable: Sequence[Any]) -> None:
        """What PX4 sent (answers go out at once) and new connections; the first sensors once PX4
        said HEARTBEAT, or after a reset."""
        connected = self.conn is not None
        try:
            self._take_in(readable)
            self._go_on()
        except PeerGone as e:
            self._disconnected(e)
        except Exception:
            if not connected:  # the first connection could not be set up (e.g. the log folder): give up
                raise
            self._failed()

    def advance(self) -> None:
        """One sensor step at due_us(): the bounded lockstep wait for PX4's answer, the physics
        4 ms, the next step's messages (or, the heartbeat wait over, the first step's)."""
        try:
            if self.conn is None or self._done:
                return
            if not self._started:
                if not self.heartbeat_seen:
                    log.warning(
                        "vehicle %d: no HEARTBEAT from PX4 within %.1f s; sending sensors anyway",
                        self.index + 1,
                        HEARTBEAT_WAIT_S,
                    )
                self._start()
            elif self._sent:
                self._step()
            self._go_on()
        except PeerGone as e:
            self._disconnected(e)
        except Exception:  # e.g. PX4 flew the vehicle out of the atmosphere model's range
            self._failed()

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        self._drop_connection()
        self.listener.close()
        self._sockets = ()

    def _disconnected(self, e: PeerGone) -> None:
        log.warning(
            "vehicle %d: PX4 disconnected at t = %.3f s (%s); %s",
            self.index + 1,
            self.sim.t_us * 1e-6,
            e,
            self._summary(),
        )
        self._drop_connection()
        log.info("vehicle %d: waiting for PX4 on TCP %s:%d", self.index + 1, *self.listener.address)

    def _failed(self) -> None:
        log.exception(
            "vehicle %d: the simulation failed at t = %.3f s; dropping PX4, the next connection starts from rest",
            self.index + 1,
            self.sim.t_us * 1e-6,
        )
        self._drop_connection()
        log.info("vehicle %d: waiting for PX4 on TCP %s:%d", self.index + 1, *self.listener.address)

    def _connected(self, sock: socket.socket, addr: tuple[str, int]) -> None:
        if self.conn is not None:
            log.warning(
                "vehicle %d: a new connection from %s:%d replaces PX4 at %s:%d (PX4 restarted?)",
                self.index + 1,
                *addr,
                *self.conn.peer,
            )
            self._drop_connection()
        self.connections += 1
        if self.vehicle.log_dir is not None:
            tlog_path, csv_path = log_paths(
                Path(self.vehicle.log_dir), self.index, "px4" if self.connections == 1 else f"px4-{self.connections}"
            )
            self._tlog, self._csv = Tlog(tlog_path), TruthCsv(csv_path, len(self.mapping))
        self.conn = Px4Connection(sock, addr, self.mav, self._tlog)
        self._sockets = (self.conn, self.listener)
        self._poller = select.poll()
        for fd in (self.conn.fileno(), self.listener.fileno()):
            self._poller.register(fd, select.POLLIN)
        # its errors are told once per connection
        self.mapper = ActuatorMapper(self.mapping, airframe_ref(self.sim.vehicle.airframe))
        self._reset_world()
        self.heartbeat_seen = self._started = False
        self._heartbeat_deadline = time.monotonic() + HEARTBEAT_WAIT_S
        log.info("vehicle %d: PX4 connected from %s:%d; vehicle at its start state", self.index + 1, *addr)

    def _drop_connection(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        for f in (self._tlog, self._csv):
            if f is not None:
                f.close()
        self._tlog = self._csv = None
        self._poller = None
        self._sockets = (self.listener,) if not self._done else ()

    def _reset_world(self) -> None:
        """The vehicle at its start state, one sensor step in, and the lockstep state cleared."""
        self.sim = self.vehicle.make_world()
        self.resets += 1
        self.schedule.restart()
        self.pacer = Pacer(self.vehicle.speed)
        self.sensor_state = HilSensorState()
        self.steps = self.actuator_messages = self.lockstep_timeouts = 0
        self.lockstep = self.armed = False
        self.commands = [math.nan] * len(self.mapping)
        self._sent = False
        self._answered_us = 0  # PX4 has answered the HIL_SENSOR of every step up to this time
        self._last_px4_time_us = 0
        self._last_actuator_sim_us: int | None = None
        self._silenced = False
        self._sent_us = 0
        self._state_interval_us = 0  # HIL_STATE_QUATERNION off until PX4 asks (it asks at connect)
        self._next_state_us = 0
        self._next_heartbeat_us = 0
        self._reset_bits = 0
        self._carry: list[Reading] = []  # readings taken between sensor steps (none with the default rates)
        self._physics_per_step = SENSOR_PERIOD_US // self.sim.physics_dt_us
        self._whole_ticks = self._physics_per_step * self.sim.physics_dt_us == SENSOR_PERIOD_US
        for _ in range(self._physics_per_step):  # t = 0 -> 4 ms at rest, motors stopped
            self.sim.step(self.commands)

    # ------------------------------------------------------------------ the step
    def _go_on(self) -> None:
        """Connected and past the heartbeat wait with this step's messages not yet out: the end
        (vehicle.duration_s reached), or send them."""
        if self.conn is None or self._done or not self._started and not self.heartbeat_seen or self._sent:
            return
        if not self._started:
            self._start()
        end_us = self.vehicle.end_us
        if end_us is not None and self.sim.t_us >= end_us:
            log.info(
                "vehicle %d: %.1f s of simulated time done; %s", self.index + 1, self.sim.t_us * 1e-6, self._summary()
            )
            self._done = True
            self.close()
            return
        self._send()

    def _start(self) -> None:
        """The heartbeat wait is over: the sensor steps run (and, at speed None, read PX4 themselves)."""
        self._started = True
        settle_heap()
        if self._reads_itself and self.conn is not None:
            self._sockets = ()

    def _send(self) -> None:
        """The messages of step t = sim.t_us: faults due, sensors sampled at t, HIL_* out.

        HIL_SENSOR and HIL_GPS (PX4's inputs at t) go out in one write, behind what the last step
        left queued; then, while PX4 computes its answer, HIL_STATE_QUATERNION of t (ground truth
        only, §6) and our HEARTBEAT are encoded and queued for the next write. PX4 still reads
        them at its time t (its clock moves only with the next HIL_SENSOR), and nothing but
        the sensors stands between PX4's answer and its next input (docs/speed.md §7)."""
        sim, conn = self.sim, self.conn
        assert conn is not None
        t = sim.t_us
        self.schedule.apply_due(sim)
        if t >= sim.sensors.next_due_us:  # from the packed state: no Truth record built (docs/speed.md §5)
            vehicle = sim.vehicle
            sampled = sim.sensors.sample_state(t, vehicle.packed_state, vehicle.specific_force_frd)
        else:
            sampled = []
        readings = self._carry + sampled if self._carry else sampled
        self._carry = []
        bits = self.sensor_state.update(readings) | self._reset_bits
        self._reset_bits = 0
        self._sent_us = t
        self._sent = True
        conn.queue(hil_sensor(self.mav, t, self.sensor_state, bits))
        for r in readings:
            if isinstance(r, GpsReading):
                conn.queue(hil_gps(self.mav, r))
        if not conn.flush():
            conn.flush(wait_s=0.05)  # PX4 reads slower than we write: let it catch up (or PeerGone)
        if self._state_interval_us and t >= self._next_state_us:
            env = sim.environment
            truth = sim.truth()  # the state at t, as the sensors read it
            conn.queue(hil_state_quaternion(self.mav, truth, env.home, sim.vehicle.wind_ned_m_s, env.gravity_m_s2))
            self._next_state_us = max(self._next_state_us + self._state_interval_us, t + 1)
        if t >= self._next_heartbeat_us:
            conn.queue(heartbeat(self.mav))
            self._next_heartbeat_us = t + HEARTBEAT_PERIOD_US

    def _step(self) -> None:
        """Paced to the end of step t (by the loop): in lockstep wait for PX4's answer to it, then
        advance the physics 4 ms with the latest commands."""
        sim, conn = self.sim, self.conn
        t = self._sent_us
        self._lockstep_wait(t)
        if self.conn is not conn or self.sim is not sim:
            return  # replaced or reset while waiting
        if (
            self.armed
            and not self._silenced
            and self._last_actuator_sim_us is not None
            and t - self._last_actuator_sim_us >= MOTOR_SILENCE_US
        ):
            log.warning(
                "vehicle %d: no actuator message from PX4 for %.1f s of simulated time: motors stopped",
                self.index + 1,
                MOTOR_SILENCE_US * 1e-6,
            )
            self._silenced = True
            self.commands = [math.nan] * len(self.mapping)
        csv = self._csv
        if csv is None and self._whole_ticks and sim.sensors.next_due_us >= t + SENSOR_PERIOD_US:
            # No sensor falls due within the step (none does at the default rates) and no truth
            # row is written per tick: the ticks are Simulation.advance's quiet stretch, the
            # same physics in one call (compiled in one kernel call where sitl has one).
            sim.commands = list(self.commands)
            sim.advance(SENSOR_PERIOD_US * 1e-6)
        else:
            step = sim.step
            commands: list[float] | None = self.commands  # held by sim after the first tick
            for _ in range(self._physics_per_step):
                late = step(commands)
                commands = None
                if late:
                    self._carry.extend(late)
                if csv is not None:
                    csv.write(sim)
        self.steps += 1
        self._sent = False

    def _lockstep_wait(self, t: int) -> None:
        """In lockstep (armed, or always with speed None): wait at most LOCKSTEP_WAIT_S for the answer
        to step t. When the loop does not read our sockets (speed None), what came is taken in here
        even when there is no need to wait."""
        conn, sim = self.conn, self.sim
        assert conn is not None
        if not self.lockstep or self._answered_us >= t or not (self.armed or self.vehicle.speed is None):
            if self._reads_itself:
                self._poll(0.0)
            return
        deadline = time.monotonic() + LOCKSTEP_WAIT_S
        while self._answered_us < t and self.conn is conn and self.sim is sim:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.lockstep_timeouts += 1
                log.debug(
                    "vehicle %d: no actuator message for t = %d us within %.0f ms",
                    self.index + 1,
                    t,
                    LOCKSTEP_WAIT_S * 1e3,
                )
                return
            self._poll(remaining)

    # ------------------------------------------------------------------ input
    def _poll(self, timeout_s: float) -> None:
        """Wait up to timeout_s for input on the connection or the listener and take it in."""
        conn, poller = self.conn, self._poller
        assert conn is not None and poller is not None
        ready = poller.poll(timeout_s * 1e3)  # ms; any event (data, hang-up, error) is read
        if ready:
            fd = conn.fileno()
            self._take_in([conn if f == fd else self.listener for f, _ in ready])

    def _take_in(self, readable: Sequence[Any]) -> None:
        """Handle what is readable: the connection first (its EOF is a disconnect), then a new one."""
        conn = self.conn
        if conn is not None and conn in readable:
            for msg in conn.receive():
                try:
                    self._on_message(msg)
                except PeerGone:
                    raise
                except Exception:  # a bug in a handler must not take the simulation down
                    log.exception("vehicle %d: handling %s from PX4 failed", self.index + 1, msg.get_type())
                if self.conn is not conn:
                    return
            if conn.eof:
                raise PeerGone("PX4 closed the connection")
        if self.listener in readable:
            accepted = self.listener.accept()
            if accepted is not None:
                self._connected(*accepted)

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            self._on_actuators(msg)
        elif kind == "HEARTBEAT":
            if not self.heartbeat_seen:
                self.heartbeat_seen = True
                log.info(
                    "vehicle %d: PX4 heartbeat (system %d, autopilot %d, %s)",
                    self.index + 1,
                    msg.get_srcSystem(),
                    msg.autopilot,
                    "armed" if msg.base_mode & 128 else "disarmed",
                )
        elif kind == "COMMAND_LONG":
            self._on_command(msg)

    def _on_command(self, msg: Any) -> None:
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if msg.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = msg.param1, msg.param2
            if not (math.isfinite(msg_id) and math.isfinite(interval_us)) or interval_us < -1:
                result = mavlink.MAV_RESULT_DENIED
                log.warning(
                    "vehicle %d: SET_MESSAGE_INTERVAL with bad parameters %r, %r", self.index + 1, msg_id, interval_us
                )
            elif round(msg_id) == HIL_STATE_QUATERNION_ID:
                # -1: off; 0: the default (every sensor step, as gazebo-classic); else the interval in us
                self._state_interval_us = (
                    0 if interval_us == -1 else SENSOR_PERIOD_US if interval_us == 0 else max(1, round(interval_us))
                )
                self._next_state_us = self.sim.t_us
                result = mavlink.MAV_RESULT_ACCEPTED
                log.info(
                    "vehicle %d: HIL_STATE_QUATERNION %s",
                    self.index + 1,
                    "off" if not self._state_interval_us else f"every {self._state_interval_us} us",
                )
        else:
            log.info("vehicle %d: PX4 sent command %d on the simulator link: unsupported", self.index + 1, msg.command)
        assert self.conn is not None
        self.conn.send(
            self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _on_actuators(self, msg: Any) -> None:
        raw_us = int(msg.time_usec)
        if self.lockstep and 0 < raw_us < self._last_px4_time_us - CLOCK_BACK_US:
            log.warning(
                "vehicle %d: PX4's clock went back from %.3f s to %.3f s: PX4 restarted; "
                "vehicle reset to its start state",
                self.index + 1,
                self._last_px4_time_us * 1e-6,
                raw_us * 1e-6,
            )
            self._reset_world()
            self._reset_bits = FULL_RESET_BIT  # as jMAVSim after a reset
            return
        self._last_px4_time_us = max(self._last_px4_time_us, raw_us)
        # The answer to step t carries PX4's time t (= our HIL_SENSOR time). A time that is not
        # on our clock (0, or far ahead) counts as the answer to the latest step.
        answered = raw_us if 0 < raw_us <= self._sent_us + CLOCK_BACK_US else self._sent_us
        self._answered_us = max(self._answered_us, answered)
        if not self.lockstep:
            self.lockstep = True
            log.info(
                "vehicle %d: first actuator message at t = %.3f s: lockstep from now on (PX4 flags %d)",
                self.index + 1,
                self.sim.t_us * 1e-6,
                msg.flags,
            )
        armed = bool(msg.mode & 128)
        if armed != self.armed:
            log.info(
                "vehicle %d: PX4 %s at t = %.3f s",
                self.index + 1,
                "armed" if armed else "disarmed",
                self.sim.t_us * 1e-6,
            )
            self.armed = armed
        self.actuator_messages += 1
        self._last_actuator_sim_us = self.sim.t_us
        self._silenced = False
        self.commands = self.mapper.commands(msg.controls, msg.mode, self.sim.t_us)

    def _summary(self) -> str:
        conn = self.conn
        bad = conn.rx_bad if conn is not None else 0
        return (
            f"{self.steps} steps ({self.steps * SENSOR_PERIOD_US * 1e-6:.1f} s), {self.actuator_messages} "
            f"actuator messages, {self.lockstep_timeouts} lockstep waits timed out, {bad} bad frames"
        )

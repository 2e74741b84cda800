"""The vehicle of one test: a built-in vehicle flown by sitl.loop.run_loop in a daemon thread of
the test process, on free ports, until stop() (docs/pytest_plugin.md §1, §4, §5).

Data flows one way. The test queues commands (set_wind, inject) that the loop applies at the
next tick boundary, and after every tick the loop publishes a new frozen Truth record (and, ten
times a second of simulated time, a Readiness one) by swapping one reference, so the test never
reads half-updated state and never touches the simulation itself (Exchange). The pieces here
(LoopThread, Exchange, inject_command, wind_command, wait_ready) serve firmware.py's vehicle too.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from sitl import Home, Simulation
from sitl.clock import Pacer
from sitl.faults import parse_injection
from sitl.geodesy import ned_to_geodetic
from sitl.loop import Part, run_loop
from sitl.rotation import quat_to_euler
from sitl.truth_csv import TruthCsv
from sitl_runtime.builtin import BuiltinPart, BuiltinVehicle, build_vehicle
from sitl_runtime.options import RunOptions

from .settings import VehicleSettings

log = logging.getLogger("sitl.pytest")
HOST = "127.0.0.1"
READINESS_EVERY_TICKS = 25  # the pre-arm state is looked at 10 times a second of simulated time
STOP_TIMEOUT_S = 10.0  # how long stop() waits for the loop's thread
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Truth:
    """The true state at the last tick, as the simulator knows it (world NED from home on the
    ground, body FRD, SI units; docs/pytest_plugin.md §4)."""

    t_s: float  # simulated time since the vehicle started
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3
    quaternion: tuple[float, float, float, float]  # (w, x, y, z), body FRD -> NED
    rate_frd_rad_s: Vec3
    rotor_speeds_rad_s: tuple[float, ...]  # PX4's motor order
    motors_failed: tuple[bool, ...]
    on_ground: bool
    armed: bool  # as the autopilot has it
    wind_ned_m_s: Vec3  # the wind blowing at the vehicle now (steady + turbulence + gusts)
    home: Home

    @property
    def euler_rad(self) -> Vec3:
        """(roll, pitch, yaw), Z-Y-X, radians."""
        return quat_to_euler(self.quaternion)

    @property
    def roll_rad(self) -> float:
        return self.euler_rad[0]

    @property
    def pitch_rad(self) -> float:
        return self.euler_rad[1]

    @property
    def yaw_rad(self) -> float:
        return self.euler_rad[2]

    @property
    def altitude_above_home_m(self) -> float:
        return -self.position_ned_m[2]

    @property
    def geodetic(self) -> Vec3:
        """(lat_deg, lon_deg, alt_m AMSL) of the vehicle."""
        return ned_to_geodetic(self.home, *self.position_ned_m)

    @property
    def lat_deg(self) -> float:
        return self.geodetic[0]

    @property
    def lon_deg(self) -> float:
        return self.geodetic[1]

    @property
    def alt_amsl_m(self) -> float:
        return self.geodetic[2]


@dataclass(frozen=True)
class Readiness:
    """Would the autopilot arm now (docs/pytest_plugin.md §5)? What is missing if not."""

    t_s: float
    missing: tuple[str, ...]

    @property
    def ready(self) -> bool:
        return not self.missing


def readiness(v: BuiltinVehicle) -> Readiness:
    """What MAVSDK's is_armable and QGC's "Ready To Fly" reflect: home set, the estimate
    aligned with a position fix, the commander's pre-arm checks passing."""
    ap = v.autopilot
    missing = []
    est = ap.est
    if est is None or not est.attitude_valid:
        missing.append("attitude estimate not aligned")
    if est is None or not (est.local_position_valid and est.global_position_valid):
        missing.append("no position estimate (GPS fix)")
    if not ap.home_set:
        missing.append("home position not set")
    failure = ap.commander_status().prearm_failure
    if failure is not None and failure != "attitude estimate not ready":  # said above
        missing.append(f"pre-arm check: {failure}")
    return Readiness(v.sim.t_us * 1e-6, tuple(missing))


def truth_of(v: BuiltinVehicle) -> Truth:
    return truth_of_sim(v.sim, v.autopilot.armed)


def truth_of_sim(sim: Simulation, armed: bool) -> Truth:
    """The Truth of a simulation whichever autopilot flies it; `armed` is that autopilot's word."""
    s = sim.vehicle.state
    return Truth(
        t_s=s.t_us * 1e-6,
        position_ned_m=s.position_ned,
        velocity_ned_m_s=s.velocity_ned,
        quaternion=s.quaternion,
        rate_frd_rad_s=s.rate_frd,
        rotor_speeds_rad_s=tuple(s.rotor_speeds),
        motors_failed=tuple(sim.vehicle.motor_failed),
        on_ground=s.on_ground,
        armed=armed,
        wind_ned_m_s=sim.vehicle.wind_ned_m_s,
        home=sim.environment.home,
    )


Command = Callable[[Simulation], bool]  # run at a tick boundary: True once done, False to run again next tick


def inject_command(failure: str, rotors: int) -> Command:
    """inject(failure) as a command: `sitl run --inject`'s WHAT:FAULT[@S] (sitl.faults.parse_injection,
    whose ValueError a bad one raises here), applied at the first tick at or after S."""
    injection = parse_injection(failure, rotors)

    def apply(sim: Simulation) -> bool:
        if sim.t_us < injection.t_us:
            return False  # looked at again next tick
        injection.apply(sim)
        return True

    return apply


def wind_command(north_m_s: float, east_m_s: float, down_m_s: float) -> Command:
    """set_wind(...) as a command: the steady wind (NED, m/s); turbulence and gusts stay as configured."""
    ned = (float(north_m_s), float(east_m_s), float(down_m_s))
    if not all(math.isfinite(x) for x in ned):
        raise ValueError(f"set_wind{ned}: expected finite numbers (m/s, NED)")

    def apply(sim: Simulation) -> bool:
        v = sim.vehicle
        v.set_wind(replace(v.environment.wind, steady_ned_m_s=ned))
        return True

    return apply


class Exchange:
    """What a test's thread and its vehicle's loop share (docs/pytest_plugin.md §4, §5): commands
    the test queues, run by the loop at the next tick boundary; the Truth the loop publishes after
    every tick and the Readiness every READINESS_EVERY_TICKS, each by swapping one reference."""

    def __init__(self, truth: Truth, readiness: Readiness):
        self.commands: deque[Command] = deque()  # appended by the test's thread, popped by the loop's
        self.truth = truth
        self.readiness = readiness
        self._ticks = 0

    def apply(self, sim: Simulation) -> None:
        commands = self.commands
        for _ in range(len(commands)):  # those queued by now; one not done goes back for the next tick
            command = commands.popleft()
            if not command(sim):
                commands.append(command)

    def publish(self, truth: Truth, readiness: Callable[[], Readiness]) -> None:
        self.truth = truth
        self._ticks += 1
        if self._ticks % READINESS_EVERY_TICKS == 0:
            self.readiness = readiness()


class TestPart:
    """BuiltinPart of one vehicle as a sitl.loop part, plus what a test asks for (its Exchange):
    commands queued by the test applied at the tick boundary, a Truth published after every tick."""

    __test__ = False  # not a pytest test class, whatever its name

    def __init__(self, vehicle: BuiltinVehicle, pacer: Pacer):
        self.vehicle = vehicle
        self.inner = BuiltinPart([vehicle], pacer)
        self.pacer = pacer
        self.exchange = Exchange(truth_of(vehicle), readiness(vehicle))

    @property
    def sockets(self) -> Sequence[Any]:
        return self.inner.sockets

    @property
    def finished(self) -> bool:
        return self.inner.finished

    def due_us(self) -> int:
        return self.inner.due_us()

    def take_in(self, readable: Sequence[Any]) -> None:
        self.inner.take_in(readable)

    def advance(self) -> None:
        self.exchange.apply(self.vehicle.sim)
        self.inner.advance()
        self.exchange.publish(truth_of(self.vehicle), lambda: readiness(self.vehicle))


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing has bound now (the kernel's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


class VehicleError(RuntimeError):
    """The vehicle's loop stopped with an error, or it did not become ready in time."""


class LoopThread:
    """One sitl.loop part flown by run_loop in a daemon thread until stop(); the error that ended
    the loop is kept for check(), and close() runs when the loop ends, however it ends. No signal
    handlers: a thread cannot set them; stop() raises the loop's stop flag and joins it."""

    def __init__(self, part: Part, close: Callable[[], None], name: str, label: str):
        self.part = part
        self.label = label  # what the log calls the vehicle: "sitl vehicle", "sitl px4"
        self.error: BaseException | None = None
        self._close = close
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            run_loop([self.part], self._stop.is_set)
        except BaseException as e:  # handed to the test at its next call, or at teardown
            self.error = e
            log.exception("%s: the loop stopped with an error", self.label)
        finally:
            self._close()

    def alive(self) -> bool:
        return self._thread.is_alive()

    def check(self) -> None:
        """Raise VehicleError if the loop stopped with an error."""
        if self.error is not None:
            raise VehicleError(f"the simulated vehicle stopped with an error: {self.error!r}") from self.error

    def stop(self) -> None:
        """Raise the stop flag and join the thread, STOP_TIMEOUT_S at most (again: nothing)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(STOP_TIMEOUT_S)
        if self._thread.is_alive():
            log.error("%s: the loop did not stop within %.0f s", self.label, STOP_TIMEOUT_S)


def wait_ready(get_readiness: Callable[[], Readiness], alive: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Return once get_readiness() is ready, polled every 20 ms; else VehicleError "{what} after
    timeout_s" saying what is missing, once timeout_s of wall-clock time passed or the loop died."""
    deadline = time.monotonic() + timeout_s
    while True:
        r = get_readiness()
        if r.ready:
            return
        if time.monotonic() > deadline or not alive():
            raise VehicleError(f"{what} after {timeout_s:g} s (t = {r.t_s:.1f} s simulated): " + "; ".join(r.missing))
        time.sleep(0.02)


class PublishedState:
    """truth, t_s and readiness of a vehicle: what its loop last published into its Exchange
    (`_shared`), each read after the vehicle's `_check()`, which raises VehicleError once the
    vehicle failed. Both vehicle kinds mix it in (one level; nothing else is inherited)."""

    _shared: Exchange
    settings: VehicleSettings
    sysid: int

    @property
    def mavsdk_url(self) -> str:
        raise NotImplementedError

    def _check(self) -> None:
        raise NotImplementedError

    @property
    def truth(self) -> Truth:
        """The true state at the last tick (a new frozen record after every tick)."""
        self._check()
        return self._shared.truth

    @property
    def t_s(self) -> float:
        """Simulated time (s) at the last tick, also after stop() or an error."""
        return self._shared.truth.t_s

    @property
    def readiness(self) -> Readiness:
        """Built-in autopilot: would it arm now (docs/pytest_plugin.md §5). Real firmware: it is
        connected to the bridge and flies it in lockstep (§7); whether it would arm is the
        firmware's to say (MAVSDK's telemetry.health().is_armable)."""
        self._check()
        return self._shared.readiness

    def __repr__(self) -> str:  # what pytest prints for the fixture's argument in a failure
        return (
            f"<{type(self).__name__} {self.settings.firmware} sysid {self.sysid} {self.mavsdk_url} t={self.t_s:.2f} s>"
        )


class SitlVehicle(PublishedState):
    """What the sitl_vehicle fixture yields (docs/pytest_plugin.md §1): one running vehicle with
    the built-in autopilot, where its MAVLink goes, its logs, its true state and a few knobs."""

    def __init__(self, opts: RunOptions, settings: VehicleSettings):
        self.settings = settings
        self.opts = opts
        assert opts.log_dir is not None
        self.log_dir: Path = opts.log_dir
        self.gcs_address: tuple[str, int] = opts.gcs  # where it sends its ground-station link
        self.api_address: tuple[str, int] = opts.api  # where it sends its API (MAVSDK) link
        self.sysid = 1
        self._vehicle = build_vehicle(opts, 0)
        try:
            self._part = TestPart(self._vehicle, Pacer(opts.speed))
        except BaseException:
            self._vehicle.close()
            raise
        self._shared = self._part.exchange
        self._loop = LoopThread(self._part, self._vehicle.close, f"sitl-vehicle-{self.api_address[1]}", "sitl vehicle")

    @property
    def mavsdk_url(self) -> str:
        """For Mavsdk.add_any_connection (or mavsdk-grpc's System.connect): listen where the API link goes."""
        return f"udpin://{self.api_address[0]}:{self.api_address[1]}"

    @property
    def tlog_path(self) -> Path | None:
        return self._vehicle.tlog

    @property
    def firmware_log(self) -> Path | None:
        """The firmware process's output: none, the built-in autopilot is no process."""
        return None

    @property
    def truth_csv_path(self) -> Path | None:
        truth: TruthCsv | None = self._vehicle.truth
        return None if truth is None else truth.path

    def _check(self) -> None:
        self._loop.check()

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Return once the autopilot would arm (readiness), else VehicleError after timeout_s of
        wall-clock time saying what is missing."""
        wait_ready(lambda: self.readiness, self._loop.alive, timeout_s, "vehicle not ready to arm")

    def inject(self, failure: str) -> None:
        """A failure in `sitl run --inject`'s words, WHAT:FAULT[@S] (sitl.faults.parse_injection):
        gps:off, mag:stuck, motor2:off, gps:ok ...; at the next tick, or with @S at simulated
        time S since start (at once if that has passed)."""
        self._loop.check()
        self._shared.commands.append(inject_command(failure, self._vehicle.sim.vehicle.airframe.num_rotors))

    def set_wind(self, north_m_s: float, east_m_s: float, down_m_s: float = 0.0) -> None:
        """The steady wind (NED, m/s) from the next tick on; turbulence and gusts as configured."""
        self._loop.check()
        self._shared.commands.append(wind_command(north_m_s, east_m_s, down_m_s))

    def stop(self) -> None:
        """Stop the loop, join its thread, close the sockets and logs (again: nothing)."""
        self._loop.stop()

    def check(self) -> None:
        """Raise if the loop stopped with an error (the fixture calls it at teardown)."""
        self._loop.check()


class Vehicle(Protocol):
    """What the fixture yields, whoever flies it: SitlVehicle (built-in autopilot) or
    firmware.FirmwareVehicle (real PX4 / ArduPilot SITL), docs/pytest_plugin.md §1, §7."""

    settings: VehicleSettings
    log_dir: Path
    gcs_address: tuple[str, int]
    api_address: tuple[str, int]
    sysid: int

    @property
    def mavsdk_url(self) -> str: ...
    @property
    def tlog_path(self) -> Path | None: ...
    @property
    def truth_csv_path(self) -> Path | None: ...
    @property
    def firmware_log(self) -> Path | None: ...
    @property
    def truth(self) -> Truth: ...
    @property
    def t_s(self) -> float: ...
    @property
    def readiness(self) -> Readiness: ...
    def wait_ready(self, timeout_s: float = 60.0) -> None: ...
    def inject(self, failure: str) -> None: ...
    def set_wind(self, north_m_s: float, east_m_s: float, down_m_s: float = 0.0) -> None: ...
    def stop(self) -> None: ...
    def check(self) -> None: ...


def launch_builtin(opts: RunOptions, settings: VehicleSettings) -> Vehicle:
    return SitlVehicle(opts, settings)


def launch_real(opts: RunOptions, settings: VehicleSettings) -> Vehicle:
    """Real PX4 or ArduPilot SITL (imported only when a test asks for one)."""
    from .firmware import launch_firmware

    return launch_firmware(opts, settings)


# settings.firmware -> how its vehicle starts (docs/pytest_plugin.md §7); the names are settings.FIRMWARES
LAUNCHERS: dict[str, Callable[[RunOptions, VehicleSettings], Vehicle]] = {
    "builtin": launch_builtin,
    "px4": launch_real,
    "ardupilot": launch_real,
}


def launch(settings: VehicleSettings, log_dir: Path) -> Vehicle:
    """Start the vehicle `settings` describe, logging into log_dir, on free ports: its links
    bound to ephemeral ones, sending to two ports nothing has bound (the test's clients listen
    there), by the launcher of its firmware."""
    gcs, api = (HOST, free_udp_port()), (HOST, free_udp_port())
    while api[1] == gcs[1]:
        api = (HOST, free_udp_port())
    launcher = LAUNCHERS.get(settings.firmware)
    if launcher is None:
        raise ValueError(f"firmware {settings.firmware!r}: the plugin starts {', '.join(LAUNCHERS)}")
    return launcher(settings.run_options(log_dir, gcs, api), settings)

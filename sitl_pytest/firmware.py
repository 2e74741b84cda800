"""Real PX4 and ArduPilot SITL for the sitl_vehicle fixture (docs/pytest_plugin.md §7).

Our side of one test's vehicle is the bridge of `sitl run --firmware px4|ardupilot`
(sitl_runtime.bridges.px4_parts / ardupilot_parts: a lockstep part holding the Simulation),
driven by sitl.loop.run_loop in a daemon thread as the built-in vehicle is; the firmware is a
child process in a process group of its own that dies with the test process (PR_SET_PDEATHSIG),
its output in log_dir, stopped at teardown by signalling that group and nothing else.

Ports are the firmware's own, per instance N = the pytest-xdist worker's number (gw1 -> 1):
PX4 `-i N`: our simulator TCP 4560+N, its MAVLink UDP 18570+N -> 14550 and 14580+N -> 14540+N
(MAV_SYS_ID N+1, rcS sets it); ArduPilot `-I N`: MAVLink TCP 5760+10N (SERIAL0) and 5762+10N
(SERIAL1), our JSON backend UDP 9002+10N, sysid 1. They are checked free before anything starts.
"""

from __future__ import annotations

import ctypes
import errno
import logging
import os
import re
import signal
import socket
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from firmware_bridge.ardupilot.instance import Instance
from firmware_bridge.ardupilot.params import parm_file
from firmware_bridge.px4.bridge import Px4Bridge
from firmware_bridge.px4.params_file import params_file
from sitl import Airframe, Simulation
from sitl.clock import Pacer
from sitl_runtime.bridges import ardupilot_parts, px4_parts
from sitl_runtime.options import AS_FAST_AS_POSSIBLE_FACTOR, RunOptions

from .settings import VehicleSettings
from .vehicle import (
    HOST,
    STOP_TIMEOUT_S,
    Exchange,
    LoopThread,
    PublishedState,
    Readiness,
    Truth,
    VehicleError,
    inject_command,
    truth_of_sim,
    wait_ready,
    wind_command,
)

log = logging.getLogger("sitl.pytest")

BIN_ENV = {"px4": "SITL_PX4_BIN", "ardupilot": "SITL_ARDUPILOT_BIN"}
WHAT = {"px4": "PX4 SITL (build/px4_sitl_*/bin/px4)", "ardupilot": "ArduCopter SITL (build/sitl/bin/arducopter)"}
ARDUPILOT_DEFAULTS_ENV = "SITL_ARDUPILOT_DEFAULTS"
COPTER_DEFAULTS = Path("Tools/autotest/default_params/copter.parm")  # in ArduPilot's source tree
PX4_AUTOSTART = "10016"  # none_iris: a multicopter flown by an external simulator (our bridge)
PX4_SIM_PORT, PX4_GCS_PORT, PX4_API_PORT = 4560, 14550, 14540  # + N, 14550 for every instance
ARDUPILOT_JSON_PORT, ARDUPILOT_TCP_PORT, ARDUPILOT_STEP = 9002, 5760, 10  # + 10 N
TERM_WAIT_S = 3.0  # PX4 gets SIGTERM, then SIGKILL after this; ArduPilot SIGKILL at once
SPINNING_RAD_S = 1.0  # ArduPilot's arming state as the JSON link shows it: its motors turn
PR_SET_PDEATHSIG = 1


class FirmwareError(RuntimeError):
    """A named build that is not there, a firmware port in use, a firmware that would not start."""


def build_path(settings: VehicleSettings, environ: Mapping[str, str] = os.environ) -> Path | None:
    """The binary of settings.firmware: --sitl-NAME-bin, else $SITL_NAME_BIN; None if neither is
    set. FirmwareError if the one named is no executable file."""
    name = settings.firmware
    option = settings.px4_bin if name == "px4" else settings.ardupilot_bin
    raw = option or environ.get(BIN_ENV[name]) or None
    if raw is None:
        return None
    where = f"--sitl-{name}-bin" if option else f"${BIN_ENV[name]}"
    path = Path(raw).expanduser()
    if not path.is_file() or not os.access(path, os.X_OK):
        raise FirmwareError(f"{where}={raw!r}: no executable file there (the {WHAT[name]} binary)")
    return path.resolve()


def missing_build(settings: VehicleSettings) -> str | None:
    """Why a firmware test is skipped (no build named), or None."""
    if build_path(settings) is not None:
        return None
    name = settings.firmware
    return (
        f"firmware={name!r} needs a {WHAT[name]} build: set {BIN_ENV[name]} (or --sitl-{name}-bin) "
        "to its path (docs/pytest_plugin.md §7)"
    )


def instance_number(environ: Mapping[str, str] = os.environ) -> int:
    """N of the firmware's `-i N` / `-I N`: the pytest-xdist worker's number (gw3 -> 3), 0 without xdist."""
    m = re.fullmatch(r"gw(\d+)", environ.get("PYTEST_XDIST_WORKER", ""))
    return int(m.group(1)) if m else 0


# --------------------------------------------------------------------------- ports


@dataclass(frozen=True)
class Port:
    protocol: str  # "TCP" or "UDP"
    port: int
    what: str


def firmware_ports(firmware: str, n: int) -> tuple[Port, ...]:
    """The local ports instance n binds (or its API peer listens on), each with what it is for."""
    if firmware == "px4":
        return (
            Port("TCP", PX4_SIM_PORT + n, "our simulator link, PX4's simulator_mavlink connects"),
            Port("UDP", 18570 + n, "PX4's ground-station link"),
            Port("UDP", 14580 + n, "PX4's API link"),
            Port("UDP", PX4_API_PORT + n, "where PX4's API link sends: the test's MAVSDK listens"),
            Port("UDP", 14280 + n, "PX4's payload link"),
            Port("UDP", 13030 + n, "PX4's gimbal link"),
        )
    base = ARDUPILOT_STEP * n
    return (
        Port("UDP", ARDUPILOT_JSON_PORT + base, "our JSON backend, ArduPilot's physics link"),
        Port("TCP", ARDUPILOT_TCP_PORT + base, "ArduPilot's SERIAL0 (MAVLink)"),
        Port("TCP", ARDUPILOT_TCP_PORT + 2 + base, "ArduPilot's SERIAL1 (MAVLink)"),
        Port("TCP", ARDUPILOT_TCP_PORT + 3 + base, "ArduPilot's SERIAL2"),
    )


def _taken(p: Port) -> bool:
    kind = socket.SOCK_STREAM if p.protocol == "TCP" else socket.SOCK_DGRAM
    with socket.socket(socket.AF_INET, kind) as s:
        if p.protocol == "TCP":  # a connection in TIME_WAIT does not count; a listener does
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", p.port))  # the firmware binds every address
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return True
            raise
    return False


def check_ports(firmware: str, n: int) -> None:
    """FirmwareError naming every port of instance n in use (a firmware left running?)."""
    taken = [p for p in firmware_ports(firmware, n) if _taken(p)]
    if taken:
        listed = "; ".join(f"{p.protocol} {p.port} ({p.what})" for p in taken)
        raise FirmwareError(
            f"{firmware} instance {n}: ports in use: {listed}. Is a {firmware} SITL or `sitl run` still "
            f"running (`ss -tuapn | grep {taken[0].port}` names it)? Instance N is the pytest-xdist "
            "worker's number; to run beside it, use another network namespace (docs/pytest_plugin.md §7)"
        )


# --------------------------------------------------------------------------- the process


def _pdeathsig() -> Callable[[], None]:
    """What the child runs between fork and exec: prctl looked up here, in the parent, so that
    the child loads nothing (another thread may have held the loader's lock at the fork)."""
    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def in_child() -> None:
        prctl(PR_SET_PDEATHSIG, signal.SIGKILL)

    return in_child


class FirmwareProcess:
    """The firmware in a process group of its own (pgid = its pid), killed if the test process
    dies; stop() signals that group only."""

    def __init__(self, argv: Sequence[str], cwd: Path, env: Mapping[str, str], output: Path, terminate: bool):
        self.output = output
        self.terminate = terminate  # SIGTERM first (PX4); else SIGKILL at once (ArduPilot ignores SIGTERM)
        with open(output, "wb") as out:
            self.proc = subprocess.Popen(
                list(argv),
                cwd=cwd,
                env=dict(env),
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                process_group=0,
                preexec_fn=_pdeathsig(),
            )
        log.info("sitl firmware: started %s (pid %d) in %s", argv[0], self.proc.pid, cwd)

    def exit_code(self) -> int | None:
        return self.proc.poll()

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.output.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def _signal_group(self, sig: signal.Signals) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:  # the group is empty
            pass

    def stop(self) -> None:
        """SIGTERM (if terminate) and TERM_WAIT_S, then SIGKILL to the group; reaps the leader."""
        if self.proc.poll() is None and self.terminate:
            self._signal_group(signal.SIGTERM)
            try:
                self.proc.wait(TERM_WAIT_S)
            except subprocess.TimeoutExpired:
                log.warning("sitl firmware: pid %d did not stop on SIGTERM within %.0f s", self.proc.pid, TERM_WAIT_S)
        self._signal_group(signal.SIGKILL)  # the leader, if still there, and any child it left
        try:
            self.proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            log.error("sitl firmware: pid %d survived SIGKILL for %.0f s", self.proc.pid, STOP_TIMEOUT_S)


def speed_factor(speed: float | None) -> str:
    """PX4_SIM_SPEED_FACTOR / --speedup for our speed ("max": the top of --speed's range)."""
    return f"{AS_FAST_AS_POSSIBLE_FACTOR if speed is None else speed:g}"


def start_px4(binary: Path, opts: RunOptions, n: int, log_dir: Path) -> FirmwareProcess:
    """PX4 `bin/px4 -d -i n` in a fresh rootfs under log_dir: the build's read-only etc/ linked,
    nothing else copied (parameters, dataman and the .ulg logs are written there anew), our
    airframe's px4-rc.params in a folder first on PATH (rcS sources it after airframe 10016)."""
    build = binary.parent.parent
    etc = (build / "rootfs" / "etc") if (build / "rootfs" / "etc").exists() else build / "etc"
    etc = etc.resolve()
    if not (etc / "init.d-posix" / "rcS").is_file():
        raise FirmwareError(f"{binary}: no {etc}/init.d-posix/rcS beside it; expected bin/px4 of a px4_sitl build")
    rootfs, params = log_dir / "px4-rootfs", log_dir / "px4-params"
    rootfs.mkdir()
    params.mkdir()
    (rootfs / "etc").symlink_to(etc, target_is_directory=True)
    (params / "px4-rc.params").write_text(params_file(Airframe.load(opts.airframe)))
    env = dict(os.environ)
    env.update(
        PATH=os.pathsep.join([str(params), env.get("PATH", os.defpath)]),
        PX4_SYS_AUTOSTART=PX4_AUTOSTART,
        PX4_SIM_MODEL="none_iris",
        PX4_SIM_SPEED_FACTOR=speed_factor(opts.speed),
    )
    argv = [str(binary), "-d", "-i", str(n)]
    return FirmwareProcess(argv, rootfs, env, log_dir / "px4.log", terminate=True)


def ardupilot_defaults(binary: Path, environ: Mapping[str, str] = os.environ) -> Path:
    """copter.parm: $SITL_ARDUPILOT_DEFAULTS, else the source tree's (binary = SRC/build/sitl/bin/arducopter)."""
    raw = environ.get(ARDUPILOT_DEFAULTS_ENV)
    path = Path(raw).expanduser() if raw else binary.parents[3] / COPTER_DEFAULTS
    if not path.is_file():
        raise FirmwareError(
            f"ArduCopter's defaults {path}: no such file; set {ARDUPILOT_DEFAULTS_ENV} to "
            f"Tools/autotest/default_params/copter.parm of the source tree {binary} was built from"
        )
    return path


def start_ardupilot(binary: Path, opts: RunOptions, n: int, log_dir: Path) -> FirmwareProcess:
    """arducopter -I n in a fresh working dir under log_dir (it writes eeprom.bin and logs/ there),
    copter.parm then our airframe's .parm as defaults. SERIAL0 is `tcp:0` without `:wait`, so it
    runs before a client connects (the fixture's vehicle flies from the start, as PX4's does)."""
    work = log_dir / "ardupilot"
    work.mkdir()
    ours = log_dir / "ardupilot.parm"
    ours.write_text(parm_file(Airframe.load(opts.airframe)))
    h = opts.home
    argv = [str(binary), "--model", f"JSON:{HOST}", "--home", f"{h.lat_deg!r},{h.lon_deg!r},{h.alt_m!r},0"]
    argv += ["-w", "-I", str(n), "--speedup", speed_factor(opts.speed), "--serial0", "tcp:0"]
    argv += ["--defaults", f"{ardupilot_defaults(binary)},{ours}"]
    return FirmwareProcess(argv, work, os.environ, log_dir / "ardupilot.log", terminate=False)


# --------------------------------------------------------------------------- our side


def px4_state(b: Px4Bridge) -> tuple[bool, tuple[str, ...]]:
    """(armed, what is missing before PX4 flies in lockstep) as the simulator link shows them."""
    if b.conn is None:
        return False, (f"PX4 not connected on TCP {b.port}",)
    if not b.heartbeat_seen:
        return False, ("no HEARTBEAT from PX4 yet",)
    if not b.lockstep:
        return b.armed, ("PX4 not in lockstep yet (no HIL_ACTUATOR_CONTROLS)",)
    return b.armed, ()


def ardupilot_state(i: Instance) -> tuple[bool, tuple[str, ...]]:
    spinning = any(w > SPINNING_RAD_S for w in i.sim.vehicle.state.rotor_speeds)
    if i.peer is None or i.last_count is None:
        return spinning, (f"no servo frame from ArduPilot yet on UDP {i.port}",)
    return spinning, ()


class BridgeTestPart:
    """A bridge as a sitl.loop part plus what a test asks for (vehicle.TestPart's twin, with an
    Exchange): commands applied between steps, a Truth after every step. The bridge may replace
    its Simulation (a firmware restart): commands and truth always use the current one."""

    __test__ = False

    def __init__(self, bridge: Px4Bridge | Instance, state: Callable[[], tuple[bool, tuple[str, ...]]]):
        self.bridge = bridge
        self.state = state
        self.exchange = Exchange(*self._observe())

    @property
    def sim(self) -> Simulation:
        return self.bridge.sim

    @property
    def pacer(self) -> Pacer:  # the bridge's, which a firmware restart replaces
        return self.bridge.pacer

    @pacer.setter
    def pacer(self, pacer: Pacer) -> None:
        self.bridge.pacer = pacer

    @property
    def sockets(self) -> Sequence[Any]:
        return self.bridge.sockets

    @property
    def finished(self) -> bool:
        return self.bridge.finished

    def due_us(self) -> int | None:
        return self.bridge.due_us()

    def _observe(self) -> tuple[Truth, Readiness]:
        armed, missing = self.state()
        truth = truth_of_sim(self.sim, armed)
        return truth, Readiness(truth.t_s, missing)

    def _publish(self) -> None:
        truth, ready = self._observe()
        self.exchange.publish(truth, lambda: ready)

    def take_in(self, readable: Sequence[Any]) -> None:  # ArduPilot's steps happen here
        self.exchange.apply(self.sim)
        self.bridge.take_in(readable)
        self._publish()

    def advance(self) -> None:  # PX4's steps happen here
        self.exchange.apply(self.sim)
        self.bridge.advance()
        self._publish()


class FirmwareVehicle(PublishedState):
    """What the sitl_vehicle fixture yields for firmware="px4" / "ardupilot": the Vehicle of
    vehicle.py (docs/pytest_plugin.md §1, §7), the firmware's MAVLink on its own ports."""

    def __init__(self, opts: RunOptions, settings: VehicleSettings, binary: Path, n: int):
        assert opts.log_dir is not None
        self.settings, self.log_dir, self.instance = settings, opts.log_dir, n
        name = settings.firmware
        check_ports(name, n)
        bridge: Px4Bridge | Instance
        if name == "px4":
            api = PX4_API_PORT + n
            opts = replace(opts, instances=1, px4_port=PX4_SIM_PORT + n, gcs=(HOST, PX4_GCS_PORT), api=(HOST, api))
            self.sysid = n + 1  # rcS: MAV_SYS_ID = instance + 1
            self.gcs_address, self.api_address = (HOST, PX4_GCS_PORT), (HOST, api)
            self._url = f"udpin://{HOST}:{api}"
            px4 = px4_parts(opts)[0][0]
            bridge, state = px4, lambda: px4_state(px4)
        else:
            base = ARDUPILOT_STEP * n
            opts = replace(opts, instances=1, ardupilot_port=ARDUPILOT_JSON_PORT + base)
            self.sysid = 1  # SYSID_THISMAV's default for every instance
            self.api_address = (HOST, ARDUPILOT_TCP_PORT + base)  # TCP servers: clients connect
            self.gcs_address = (HOST, ARDUPILOT_TCP_PORT + 2 + base)
            self._url = f"tcpout://{HOST}:{ARDUPILOT_TCP_PORT + base}"
            ap = ardupilot_parts(opts)[0][0]
            bridge, state = ap, lambda: ardupilot_state(ap)
        self.opts = opts
        try:
            self._part = BridgeTestPart(bridge, state)
            start = start_px4 if name == "px4" else start_ardupilot
            self._process = start(binary, opts, n, self.log_dir)
        except BaseException:
            bridge.close()
            raise
        self._shared = self._part.exchange
        self._closed = False
        self._loop = LoopThread(self._part, bridge.close, f"sitl-{name}-{n}", f"sitl {name}")

    @property
    def mavsdk_url(self) -> str:
        """PX4: listen where its API link sends (udpin); ArduPilot: connect to its SERIAL0 (tcpout)."""
        return self._url

    def _newest(self, pattern: str) -> Path | None:
        found = sorted(self.log_dir.glob(pattern), key=lambda p: p.stat().st_mtime)
        return found[-1] if found else None

    @property
    def tlog_path(self) -> Path | None:
        """PX4's simulator link (HIL_* both ways); ArduPilot's JSON link is no MAVLink: None."""
        return self._newest("*-vehicle1-px4*.tlog")

    @property
    def truth_csv_path(self) -> Path | None:
        return self._newest("*-vehicle1-*truth.csv")

    @property
    def firmware_log(self) -> Path:
        return self._process.output

    def _check(self) -> None:
        """The loop's error, else the firmware's exit (before stop())."""
        self._loop.check()
        code = self._process.exit_code()
        if code is not None and not self._closed:
            raise VehicleError(
                f"{self.settings.firmware} exited with code {code} ({self._process.output}):\n{self._process.tail()}"
            )

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        wait_ready(
            lambda: self.readiness, self._loop.alive, timeout_s, f"{self.settings.firmware} not flying the vehicle"
        )

    def inject(self, failure: str) -> None:
        """As SitlVehicle.inject, on our side's world: sensors reach PX4 as we feed them; ArduPilot
        makes its own sensors from our kinematics, so there only motor failures mean anything."""
        self._check()
        self._shared.commands.append(inject_command(failure, self.sim_rotors))

    @property
    def sim_rotors(self) -> int:
        return self._part.sim.vehicle.airframe.num_rotors

    def set_wind(self, north_m_s: float, east_m_s: float, down_m_s: float = 0.0) -> None:
        self._check()
        self._shared.commands.append(wind_command(north_m_s, east_m_s, down_m_s))

    def stop(self) -> None:
        """Stop the firmware (its process group only), then the loop; close the sockets and logs."""
        if self._closed:
            return
        self._closed = True
        self._process.stop()
        self._loop.stop()

    def check(self) -> None:
        """Raise if the loop stopped with an error (the fixture calls it at teardown)."""
        self._loop.check()


def launch_firmware(opts: RunOptions, settings: VehicleSettings) -> FirmwareVehicle:
    """vehicle.LAUNCHERS' entry for "px4" and "ardupilot" (the fixture skipped the test if no build is named)."""
    binary = build_path(settings)
    if binary is None:
        raise FirmwareError(missing_build(settings) or settings.firmware)
    return FirmwareVehicle(opts, settings, binary, instance_number())

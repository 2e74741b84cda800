"""`sitl bench px4`: real PX4 SITL in our lockstep at `--speed max`, simulated / wall time
(docs/speed.md §7). Prints figures, never asserts on time.

Our side is what `sitl run --firmware px4 --speed max` runs (sitl_runtime.bridges.px4_parts on
sitl.loop.run_loop, in this process); PX4 is the build named by --px4-bin or $SITL_PX4_BIN,
started as the pytest plugin starts it (`px4 -d -i N` in a fresh rootfs with the build's etc/
linked and our airframe's px4-rc.params first on PATH, docs/pytest_plugin.md §7). No MAVLink
client competes for the CPU: PX4 flies itself through its own shell (`px4-commander --instance
N takeoff`, then `land`), the commands given at simulated times from the loop's own thread.
The flight: PX4 boots, takes off to MIS_TAKEOFF_ALT (2.5 m), hovers (counted from CLIMBED_M
up), lands and disarms itself. The figure is taken over the lockstep part (from PX4's first
actuator message to its disarm), where both sides strictly take turns.

PX4's ports are fixed per instance (4560+N, 18570+N, 14580+N, ...): run it where no other PX4
runs, or in a network namespace of its own. Without a build it says why and skips.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_bridge.px4.params_file import params_file
from sitl import Airframe
from sitl_runtime.bridges import px4_parts
from sitl_runtime.options import AS_FAST_AS_POSSIBLE_FACTOR, RunOptions

TARGET_RTF = 20.0  # issue 16: real PX4 through `sitl run --firmware px4 --speed max`
BIN_ENV = "SITL_PX4_BIN"
TAKEOFF_FROM_S = 5.0  # simulated s: PX4's estimator needs GPS first; takeoff is retried until armed
CLIMBED_M = 2.0  # the hover starts once above this (PX4's MIS_TAKEOFF_ALT is 2.5 m) ...
CLIMB_LIMIT_S = 30.0  # ... or this long after arming
RETRY_S = 2.0  # simulated s between tries of a command that has not taken effect
WALL_LIMIT_S = 300.0
PX4_AUTOSTART = "10016"  # none_iris: a multicopter flown by an external simulator (docs/px4_bridge.md §1)
TERM_WAIT_S = 3.0


@dataclass
class Px4Flight:
    """What one bench flight measured (times in seconds)."""

    sim_s: float = 0.0  # simulated, connect to the end
    wall_s: float = 0.0
    lockstep_sim_s: float = 0.0  # simulated, PX4's first actuator message to its disarm
    lockstep_wall_s: float = 0.0
    flight_sim_s: float = 0.0  # simulated, the first takeoff command to the disarm (PX4 booted)
    flight_wall_s: float = 0.0
    armed_at_s: float | None = None
    climbed_at_s: float | None = None
    landed: bool = False
    max_alt_m: float = 0.0
    cpu_ours_s: float = 0.0  # this process, lockstep part
    cpu_px4_s: float = 0.0  # PX4, whole run
    cpu_px4_lockstep_s: float = 0.0  # PX4, lockstep part (its boot scripts still run in its first second)
    steps: int = 0
    lockstep_timeouts: int = 0
    commands: list[str] = field(default_factory=list)

    @property
    def rtf(self) -> float:
        return self.lockstep_sim_s / self.lockstep_wall_s if self.lockstep_wall_s > 0 else 0.0

    @property
    def flight_rtf(self) -> float:
        return self.flight_sim_s / self.flight_wall_s if self.flight_wall_s > 0 else 0.0


class Pilot:
    """PX4's shell commands at simulated times; called by run_loop as its stop check (every pass,
    in the loop's thread, so it reads the bridge between steps)."""

    def __init__(self, bridge, commander: Path, instance: int, hover_s: float, flight: Px4Flight, px4_pid: int = 0):
        self.bridge, self.commander, self.instance, self.px4_pid = bridge, commander, instance, px4_pid
        self.hover_s, self.flight = hover_s, flight
        self.next_try_us = round(TAKEOFF_FROM_S * 1e6)
        self.child: subprocess.Popen | None = None
        self.lockstep_at: tuple[float, float, int, float] | None = None  # wall, cpu, sim us, PX4's cpu
        self.takeoff_at: tuple[float, int] | None = None  # wall, sim us of the first takeoff command
        self.landing_sent = False
        self.done = False
        self.deadline = time.monotonic() + WALL_LIMIT_S
        self._next_alt_us = 0

    def _command(self, *words: str) -> None:
        if self.child is not None and self.child.poll() is None:
            return  # the last one still runs (PX4 answers in simulated time)
        self.child = subprocess.Popen(
            [str(self.commander), "--instance", str(self.instance), *words],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.flight.commands.append(f"{' '.join(words)} at {self.bridge.sim.t_us * 1e-6:.1f} s")

    def __call__(self) -> bool:
        b, f = self.bridge, self.flight
        if self.done or time.monotonic() > self.deadline or b.finished:
            return True
        t = b.sim.t_us
        if b.lockstep and self.lockstep_at is None:
            self.lockstep_at = (time.monotonic(), _cpu_s(), t, _cpu_s(self.px4_pid) if self.px4_pid else 0.0)
        if t >= self._next_alt_us:
            f.max_alt_m = max(f.max_alt_m, -b.sim.truth().position_ned[2])
            self._next_alt_us = t + 100_000
            armed_at = f.armed_at_s
            up = armed_at is not None and (f.max_alt_m >= CLIMBED_M or t * 1e-6 >= armed_at + CLIMB_LIMIT_S)
            if f.climbed_at_s is None and up:
                f.climbed_at_s = t * 1e-6
        if f.armed_at_s is None:
            if b.armed:
                f.armed_at_s = t * 1e-6
            elif t >= self.next_try_us:
                if self.takeoff_at is None:
                    self.takeoff_at = (time.monotonic(), t)
                self._command("takeoff")  # switches to takeoff and arms
                self.next_try_us = t + round(RETRY_S * 1e6)
        elif b.armed:
            if f.climbed_at_s is not None and t * 1e-6 >= f.climbed_at_s + self.hover_s and t >= self.next_try_us:
                self._command("land")
                self.landing_sent = True
                self.next_try_us = t + round(5 * RETRY_S * 1e6)
        elif self.landing_sent:  # disarmed by PX4's land detector
            f.landed = True
            self.done = True
        return self.done


def _cpu_s(pid: int | None = None) -> float:
    """CPU seconds (user + system) of this process, or of process pid (from /proc)."""
    if pid is None:
        t = os.times()
        return t.user + t.system
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Px4Process:
    """PX4 SITL `bin/px4 -d -i N` in a fresh rootfs under `where`, in a process group of its own
    (stop() signals that group only), its output in where/px4.log."""

    def __init__(self, binary: Path, airframe: str, instance: int, where: Path):
        etc = next(
            (d for d in (binary.parent.parent / "rootfs" / "etc", binary.parent.parent / "etc") if d.is_dir()), None
        )
        if etc is None or not (etc / "init.d-posix" / "rcS").is_file():
            raise FileNotFoundError(
                f"{binary}: no etc/init.d-posix/rcS beside it; expected bin/px4 of a px4_sitl build"
            )
        rootfs, params = where / "px4-rootfs", where / "px4-params"
        rootfs.mkdir()
        params.mkdir()
        (rootfs / "etc").symlink_to(etc.resolve(), target_is_directory=True)
        (params / "px4-rc.params").write_text(params_file(Airframe.load(airframe)))
        env = dict(os.environ)
        env.update(
            PATH=os.pathsep.join([str(params), env.get("PATH", os.defpath)]),
            PX4_SYS_AUTOSTART=PX4_AUTOSTART,
            PX4_SIM_MODEL="none_iris",
            PX4_SIM_SPEED_FACTOR=f"{AS_FAST_AS_POSSIBLE_FACTOR:g}",
        )
        self.output = where / "px4.log"
        with open(self.output, "wb") as out:
            self.proc = subprocess.Popen(
                [str(binary), "-d", "-i", str(instance)],
                cwd=rootfs,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                process_group=0,
            )

    def tail(self, lines: int = 15) -> str:
        return "\n".join(self.output.read_text(errors="replace").splitlines()[-lines:])

    def stop(self) -> None:
        """SIGTERM to the group, SIGKILL after TERM_WAIT_S."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(TERM_WAIT_S)
                break
            except subprocess.TimeoutExpired:
                continue


def binary_path(option: str | None) -> Path | None:
    raw = option or os.environ.get(BIN_ENV) or None
    return None if raw is None else Path(raw).expanduser().resolve()


def fly_px4(binary: Path, airframe: str = "x500", instance: int = 0, hover_s: float = 20.0) -> Px4Flight:
    """One flight (module docstring); a taken simulator port raises PortInUse (an OSError)."""
    from sitl.loop import run_loop

    commander = binary.parent / "px4-commander"
    if not commander.exists():
        raise FileNotFoundError(f"{commander}: PX4's shell client (a link to px4 beside it) is missing")
    opts = RunOptions(airframe=airframe, speed=None, firmware="px4", px4_port=4560 + instance)
    flight = Px4Flight()
    with tempfile.TemporaryDirectory(prefix="sitl-bench-px4-") as tmp:
        bridges, _ = px4_parts(opts)
        bridge = bridges[0]
        px4 = None
        try:
            px4 = Px4Process(binary, airframe, instance, Path(tmp))
            pilot = Pilot(bridge, commander, instance, hover_s, flight, px4.proc.pid)
            t0 = time.monotonic()
            run_loop(bridges, pilot)
            end_wall, end_cpu = time.monotonic(), _cpu_s()
            flight.wall_s, flight.sim_s = end_wall - t0, bridge.sim.t_us * 1e-6
            flight.cpu_px4_s = _cpu_s(px4.proc.pid)  # its threads are one process
            if pilot.lockstep_at is not None:
                w, c, s, p = pilot.lockstep_at
                flight.lockstep_wall_s, flight.cpu_ours_s = end_wall - w, end_cpu - c
                flight.lockstep_sim_s = (bridge.sim.t_us - s) * 1e-6
                flight.cpu_px4_lockstep_s = flight.cpu_px4_s - p
            if pilot.takeoff_at is not None:
                w, s = pilot.takeoff_at
                flight.flight_wall_s, flight.flight_sim_s = end_wall - w, (bridge.sim.t_us - s) * 1e-6
            flight.steps, flight.lockstep_timeouts = bridge.steps, bridge.lockstep_timeouts
            if not flight.landed:
                flight.commands.append("PX4's log ends:\n" + px4.tail())
        finally:
            if px4 is not None:
                px4.stop()
            bridge.close()
    return flight


def print_px4(binary_option: str | None, airframe: str = "x500", instance: int = 0, hover_s: float = 20.0) -> int:
    binary = binary_path(binary_option)
    if binary is None:
        print(f"px4: skipped: no PX4 SITL build named (set {BIN_ENV} or --px4-bin to build/px4_sitl_*/bin/px4)")
        return 0
    if not binary.is_file() or not os.access(binary, os.X_OK):
        print(f"px4: {binary}: no executable file there (PX4's build/px4_sitl_*/bin/px4)")
        return 2
    f = fly_px4(binary, airframe, instance, hover_s)
    print(f"px4: real PX4 SITL ({binary}) in our lockstep, --speed max, {airframe}, instance {instance}:")
    print(f"  PX4 boots, takes off (shell `commander takeoff`), hovers {hover_s:g} s, lands, disarms")
    print(
        f"  lockstep: {f.lockstep_sim_s:.1f} s simulated in {f.lockstep_wall_s:.2f} s wall = {f.rtf:.1f}x real time"
        f"  ({'landed and disarmed' if f.landed else 'DID NOT FINISH'}, max altitude {f.max_alt_m:.1f} m)"
    )
    print(
        f"  from the takeoff command on (PX4 booted): {f.flight_sim_s:.1f} s simulated in {f.flight_wall_s:.2f} s "
        f"wall = {f.flight_rtf:.1f}x"
    )
    print(f"  whole run from PX4's start: {f.sim_s:.1f} s simulated in {f.wall_s:.2f} s wall")
    per_step = 1e6 / (f.lockstep_sim_s / 0.004) if f.lockstep_sim_s else 0.0
    print(
        f"  CPU in lockstep: ours {f.cpu_ours_s:.2f} s ({f.cpu_ours_s * per_step:.0f} us per 4 ms step), "
        f"PX4's {f.cpu_px4_lockstep_s:.2f} s ({f.cpu_px4_lockstep_s * per_step:.0f} us per step; "
        f"{f.cpu_px4_s:.2f} s over the whole run); {f.steps} steps, {f.lockstep_timeouts} lockstep waits timed out"
    )
    print("  commands: " + "; ".join(f.commands))
    print(f"  target >= {TARGET_RTF:g}x real time: {'met' if f.landed and f.rtf >= TARGET_RTF else 'NOT met'}")
    return 0 if f.landed else 1

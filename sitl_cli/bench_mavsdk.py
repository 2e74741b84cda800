"""`sitl bench mavsdk`: MAVSDK's takeoff, goto, mission and RTL at `--speed max`, wall time.
Prints figures and the target, never asserts on time (docs/speed.md §8).

The vehicle is a `sitl run --speed max` child process (the command line itself) on free ports:
every bind port ephemeral, its API link sending to the port MAVSDK (the native `mavsdk` package,
docs/mavsdk.md) listens on, its ground-station link to a free port nobody listens on (as
14550 with no QGroundControl: it gets HEARTBEATs only, docs/speed.md §6). The script is the
takeoff-goto-mission-RTL flight of tests/test_e2e_mavsdk.py without its checks: take off to 5 m,
go to a point 30 m away at 8 m, upload and fly a 4-corner square at 8 m/s, return to launch and
land, until disarmed. Each stage is timed in wall time and in simulated time (HIGHRES_IMU's time_usec as
MAVSDK's telemetry.imu() reports it), so what limits the total shows: the vehicle's speed, or
waits on the wall clock (start-up, discovery, round trips of the mission upload).

Waits poll MAVSDK's cached telemetry every POLL_S: a client that polled at 50 ms, as scripts
commonly do, would add up to 50 ms a wait.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl.geodesy import Home, geodetic_to_ned, ned_to_geodetic

from .bench_link_child import proc_tree_cpu_s

TARGET_WALL_S = 3.5  # half of PX4 SIH's wall time for the same script (6.9 s on a 2-core machine)
PX4_SIH_WALL_S = 6.9
POLL_S = 0.002  # how often a wait looks at MAVSDK's cached telemetry (wall seconds)
STAGE_TIMEOUT_S = 60.0  # wall seconds any one stage may take before the attempt fails
GOTO_NE_M = (24.0, 18.0)  # the goto point, north and east of home
GOTO_ALT_M = 8.0  # above home
SQUARE_NE_M = ((24.0, -2.0), (4.0, -2.0), (4.0, 18.0), (14.0, 18.0))
TAKEOFF_ALT_M = 5.0
MISSION_SPEED_M_S = 8.0


def _offset(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """The point north_m/east_m (m) from lat/lon (deg), by sitl's own geodesy."""
    lat, lon, _ = ned_to_geodetic(Home(lat_deg, lon_deg, 0.0), north_m, east_m, 0.0)
    return lat, lon


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Horizontal distance (m) between two points, by sitl's own geodesy."""
    n, e, _ = geodetic_to_ned(Home(lat1, lon1, 0.0), lat2, lon2, 0.0)
    return math.hypot(n, e)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Stage:
    name: str
    wall_s: float
    sim_s: float  # simulated seconds the stage took (nan where no IMU time was known yet)


@dataclass
class FlightResult:
    passed: bool = False
    error: str = ""
    start_s: float = math.nan  # wall: spawning `sitl run` until MAVSDK is connected to it
    script_s: float = math.nan  # wall: the script, connection included, until disarmed
    total_s: float = math.nan  # wall: start to disarmed, start-up included
    sim_s: float = math.nan  # simulated seconds the script flew
    vehicle_cpu_s: float = math.nan  # CPU seconds the `sitl run` process used, start-up included
    stages: list[Stage] = field(default_factory=list)


class _Script:
    """The flight, stage by stage, each stage timed on both clocks."""

    def __init__(self, system: Any, result: FlightResult, deadline: Callable[[], float]):
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mission import Mission
        from mavsdk.plugins.telemetry import Telemetry

        self.action, self.mission, self.telemetry = Action(system), Mission(system), Telemetry(system)
        self.result = result
        self._deadline = deadline
        self._wall0 = time.monotonic()
        self._sim0 = self._sim_s()
        self.first_sim_s = self._sim0

    def destroy(self) -> None:
        for plugin in (self.action, self.mission, self.telemetry):
            try:
                plugin.destroy()
            except Exception:
                pass

    def _sim_s(self) -> float:
        try:
            t = self.telemetry.imu().timestamp_us
        except Exception:
            return math.nan
        return t * 1e-6 if t else math.nan

    def stage(self, name: str) -> None:
        """End the current stage under `name`."""
        wall, sim = time.monotonic(), self._sim_s()
        self.result.stages.append(Stage(name, wall - self._wall0, sim - self._sim0))
        if self.first_sim_s != self.first_sim_s:
            self.first_sim_s = sim
        self._wall0, self._sim0 = wall, sim

    def wait(self, what: str, cond: Callable[[], Any]) -> None:
        end = min(self._deadline(), time.monotonic() + STAGE_TIMEOUT_S)
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(what)
            time.sleep(POLL_S)

    def fly(self) -> None:
        action, mission, t = self.action, self.mission, self.telemetry
        self.wait("health (global position, home)", lambda: t.health_all_ok())
        home = t.home()
        self.stage("healthy")
        action.set_takeoff_altitude(TAKEOFF_ALT_M)
        action.arm()
        action.takeoff()
        self.wait("takeoff", lambda: t.position().relative_altitude_m > TAKEOFF_ALT_M - 0.5)
        self.stage(f"arm, take off to {TAKEOFF_ALT_M:g} m")
        lat, lon = _offset(home.latitude_deg, home.longitude_deg, *GOTO_NE_M)
        action.goto_location(lat, lon, home.absolute_altitude_m + GOTO_ALT_M, 0.0)

        def arrived() -> bool:
            p = t.position()
            return (
                _distance_m(p.latitude_deg, p.longitude_deg, lat, lon) < 1.0
                and abs(p.relative_altitude_m - GOTO_ALT_M) < 0.7
            )

        self.wait("goto", arrived)
        self.stage("goto")
        self._upload(home)
        self.stage("mission upload")
        mission.start_mission()
        self.wait("mission", lambda: mission.is_mission_finished())
        self.stage("mission")
        action.return_to_launch()
        self.wait("landed", lambda: not t.in_air())
        self.wait("disarmed", lambda: not t.armed())
        self.stage("return to launch, land, disarm")

    def _upload(self, home: Any) -> None:
        from mavsdk.plugins.mission import MissionItem, MissionPlan

        items = []
        for north, east in SQUARE_NE_M:
            la, lo = _offset(home.latitude_deg, home.longitude_deg, north, east)
            items.append(
                MissionItem(
                    latitude_deg=la,
                    longitude_deg=lo,
                    relative_altitude_m=GOTO_ALT_M,
                    speed_m_s=MISSION_SPEED_M_S,
                    is_fly_through=False,
                    acceptance_radius_m=1.0,
                )
            )
        self.mission.upload_mission(MissionPlan(items))


def _spawn(api_port: int, gcs_port: int, log: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sitl_cli.main", "run", "--speed", "max", "--bind-ports", "0"]
    cmd += ["--api", f"127.0.0.1:{api_port}", "--gcs", f"127.0.0.1:{gcs_port}"]
    with open(log, "wb") as out:
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)


def fly_once(wall_limit_s: float = 120.0) -> FlightResult:
    """One `sitl run --speed max` child and the MAVSDK script against it."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    result = FlightResult()
    api_port = _free_udp_port()
    log = Path(os.environ.get("TMPDIR", "/tmp")) / f"sitl-bench-mavsdk-{os.getpid()}.log"
    gcs_port = _free_udp_port()  # closed: no ground station
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    script: _Script | None = None
    t0 = time.monotonic()
    sdk.add_any_connection(f"udpin://127.0.0.1:{api_port}")  # listening before the vehicle speaks
    proc = _spawn(api_port, gcs_port, log)
    deadline = t0 + wall_limit_s
    try:
        system = None
        while system is None:
            if proc.poll() is not None:
                raise RuntimeError(f"sitl run exited with {proc.returncode}")
            if time.monotonic() > deadline:
                raise TimeoutError("connect")
            system = sdk.first_autopilot(0.05)
        connected = time.monotonic()
        result.start_s = connected - t0
        script = _Script(system, result, lambda: deadline)
        result.stages.append(Stage("start sitl run, discover the autopilot", result.start_s, math.nan))
        script.fly()
        done = time.monotonic()
        result.passed = True
        result.script_s = done - connected
        result.total_s = done - t0
        result.sim_s = script._sim_s() - script.first_sim_s
        result.vehicle_cpu_s = proc_tree_cpu_s(proc.pid)
    except Exception as e:  # a refused command, a timeout: the attempt fails, the bench goes on
        result.error = f"{type(e).__name__}: {e}"
        tail = log.read_text(errors="replace").splitlines()[-5:] if log.exists() else []
        result.error += "".join(f"\n    sitl run: {line}" for line in tail)
    finally:
        if script is not None:
            script.destroy()
        sdk.destroy()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.unlink(missing_ok=True)
    return result


def print_mavsdk(runs: int = 3, wall_limit_s: float = 120.0) -> list[FlightResult]:
    """`runs` flights, each stage printed, then the best wall time and the target."""
    import mavsdk

    print(
        f"MAVSDK {getattr(mavsdk, '__version__', '?')}: take off ({TAKEOFF_ALT_M:g} m), goto, "
        f"4-corner mission, RTL against `sitl run --speed max` ({os.cpu_count()} cores), {runs} runs:"
    )
    results = []
    for i in range(runs):
        r = fly_once(wall_limit_s)
        results.append(r)
        if not r.passed:
            print(f"  run {i + 1}: FAILED: {r.error}")
            continue
        speed = r.sim_s / r.script_s if r.script_s > 0 else math.nan
        print(
            f"  run {i + 1}: script {r.script_s:.2f} s wall ({r.sim_s:.1f} s simulated, {speed:.0f}x), "
            f"start-up and discovery {r.start_s:.2f} s, total {r.total_s:.2f} s; the vehicle process used "
            f"{r.vehicle_cpu_s:.2f} CPU s (a machine busy elsewhere shows as wall time above it)"
        )
        for s in r.stages[1:]:
            x = s.sim_s / s.wall_s if s.wall_s > 0 and s.sim_s == s.sim_s else math.nan
            print(f"      {s.name:<34} {s.wall_s:6.2f} s wall  {s.sim_s:6.1f} s simulated  ({x:.0f}x)")
    passed = [r for r in results if r.passed]
    if passed:
        best = min(r.script_s for r in passed)
        print(
            f"  best script wall time {best:.2f} s (start-up excluded; best total "
            f"{min(r.total_s for r in passed):.2f} s); target < {TARGET_WALL_S:g} s (PX4 SIH: "
            f"{PX4_SIH_WALL_S:g} s): {'met' if best < TARGET_WALL_S else 'NOT met'}"
        )
    else:
        print(f"  no run passed; target < {TARGET_WALL_S:g} s: NOT met")
    return results

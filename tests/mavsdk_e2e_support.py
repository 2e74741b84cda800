"""Helpers of the MAVSDK end-to-end tests (test_e2e_mavsdk.py): a real `sitl run`
subprocess on free UDP ports, and MAVSDK (the native `mavsdk` package) connections to it
with bounded waits only.

Nothing here may block without a deadline: MAVSDK calls go through their *_async
variants (`call`, `ok`) or run in a daemon thread that is waited for with a timeout
(`in_thread`), conditions are polled against the plugins' cached getters (`wait_until`),
and the subprocess is always stopped (SIGTERM, then SIGKILL). The child also gets
SIGTERM from the kernel if the test process dies (PR_SET_PDEATHSIG), so a killed pytest
leaves no vehicle behind.
"""

from __future__ import annotations

import csv
import ctypes
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CONNECT_TIMEOUT_S = 20.0
CALL_TIMEOUT_S = 15.0


class E2EError(AssertionError):
    pass


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_ports(n: int, consecutive: bool = False) -> list[int]:
    """n distinct free ports; with `consecutive`, p, p+1, ... (the API ports of --instances n)."""
    if not consecutive:
        ports: list[int] = []
        while len(ports) < n:
            p = free_udp_port()
            if p not in ports:
                ports.append(p)
        return ports
    for _ in range(50):
        base = free_udp_port()
        if base + n > 65535:
            continue
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return list(range(base, base + n))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise E2EError(f"no {n} consecutive free UDP ports")


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


@dataclass
class Sitl:
    """One `sitl run` subprocess; its stdout and stderr go to a file in log_dir."""

    api_port: int
    gcs_port: int
    log_dir: Path
    state_dir: Path
    speed: float = 4.0
    instances: int = 1
    extra: tuple[str, ...] = ()
    proc: subprocess.Popen | None = None
    output: Path | None = None
    _out: Any = field(default=None, repr=False)

    def start(self) -> Sitl:
        cmd = [
            sys.executable,
            "-m",
            "sitl_cli.main",
            "run",
            "--gcs",
            f"127.0.0.1:{self.gcs_port}",
            "--api",
            f"127.0.0.1:{self.api_port}",
            "--speed",
            f"{self.speed:g}",
            "--log",
            str(self.log_dir),
            "--state-dir",
            str(self.state_dir),
            "--bind-ports",
            "0",  # any free local ports: a vehicle left running elsewhere does not take ours
        ]
        if self.instances != 1:
            cmd += ["--instances", str(self.instances)]
        cmd += list(self.extra)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        n = 0
        while (self.log_dir / f"sitl-output-{n}.txt").exists():
            n += 1
        self.output = self.log_dir / f"sitl-output-{n}.txt"
        self._out = open(self.output, "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=subprocess.STDOUT,
            env=env,
            preexec_fn=_pdeathsig,
        )
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def check_alive(self) -> None:
        if not self.alive():
            raise E2EError(f"sitl exited with {self.proc.returncode if self.proc else None}:\n{self.tail()}")

    def tail(self, n: int = 40) -> str:
        if self.output is None or not self.output.exists():
            return ""
        return "\n".join(self.output.read_text(errors="replace").splitlines()[-n:])

    def stop(self, timeout_s: float = 8.0) -> int | None:
        """SIGTERM, then SIGKILL; always returns (the exit code, or None if it would not die)."""
        rc = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
                try:
                    self.proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    try:
                        self.proc.wait(5.0)
                    except subprocess.TimeoutExpired:
                        pass
            rc = self.proc.returncode
        if self._out is not None:
            self._out.close()
            self._out = None
        return rc

    def truth_csv(self, sysid: int = 1) -> Path:
        files = sorted(self.log_dir.glob(f"*-vehicle{sysid}-truth.csv"))
        if not files:
            raise E2EError(f"no truth CSV for vehicle {sysid} in {self.log_dir}")
        return files[-1]


# ------------------------------------------------------------------ waiting


def wait_until(
    pred: Callable[[], Any], timeout_s: float, what: str, period_s: float = 0.05, sitl: Sitl | None = None
) -> Any:
    """Poll `pred` until it returns something truthy; that value, or E2EError after timeout_s."""
    deadline = time.monotonic() + timeout_s
    last_exc: Exception | None = None
    while True:
        try:
            v = pred()
            if v:
                return v
        except E2EError:
            raise
        except Exception as e:  # a getter may fail before its first message: retry
            last_exc = e
        if sitl is not None:
            sitl.check_alive()
        if time.monotonic() > deadline:
            extra = f" (last error: {last_exc!r})" if last_exc else ""
            tail = f"\n--- sitl output:\n{sitl.tail()}" if sitl is not None else ""
            raise E2EError(f"timed out after {timeout_s:g} s waiting for {what}{extra}{tail}")
        time.sleep(period_s)


def _name(fn: Callable, what: str | None) -> str:
    return what or getattr(fn, "__name__", "call")


def call(async_fn: Callable, *args: Any, timeout_s: float = CALL_TIMEOUT_S, what: str | None = None) -> tuple:
    """Run a MAVSDK *_async call, wait for its callback at most timeout_s and return the
    callback's arguments without the trailing user_data: (result,) or (result, data)."""
    done = threading.Event()
    box: list[tuple] = []

    def callback(*cb_args: Any) -> None:
        if not done.is_set():
            box.append(cb_args[:-1])
            done.set()

    async_fn(*args, callback)
    if not done.wait(timeout_s):
        raise E2EError(f"{_name(async_fn, what)}: no result within {timeout_s:g} s")
    return box[0]


def ok(async_fn: Callable, *args: Any, timeout_s: float = CALL_TIMEOUT_S, what: str | None = None) -> Any:
    """`call`, and fail unless the result is SUCCESS; the data, if any."""
    out = call(async_fn, *args, timeout_s=timeout_s, what=what)
    result = out[0]
    if getattr(result, "name", str(result)) != "SUCCESS":
        raise E2EError(f"{_name(async_fn, what)}{args!r} -> {result!r}")
    return out[1] if len(out) > 1 else None


def in_thread(fn: Callable, *args: Any, timeout_s: float = CALL_TIMEOUT_S, what: str | None = None) -> Any:
    """Run a blocking MAVSDK call (one without an *_async variant) in a daemon thread and
    wait for it at most timeout_s; its return value, or its exception re-raised."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = fn(*args)
        except BaseException as e:
            box["error"] = e

    th = threading.Thread(target=run, daemon=True, name=_name(fn, what))
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        raise E2EError(f"{_name(fn, what)}{args!r}: no return within {timeout_s:g} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


# ------------------------------------------------------------------ MAVSDK


class Drone:
    """One MAVSDK instance connected to one vehicle, with the plugins the tests use."""

    def __init__(self, port: int, sitl: Sitl | None = None, timeout_s: float = CONNECT_TIMEOUT_S):
        from mavsdk import ComponentType, Configuration, Mavsdk

        self.sitl = sitl
        self._plugins: dict[str, Any] = {}
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            result = self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            if getattr(result, "name", "") != "SUCCESS":
                raise E2EError(f"add_any_connection on {port}: {result!r}")
            self.system = self._first_autopilot(timeout_s)
        except BaseException:
            self.close()
            raise

    def _first_autopilot(self, timeout_s: float):
        # bounded slices, so that a dead subprocess is noticed early
        deadline = time.monotonic() + timeout_s
        while True:
            system = self.mavsdk.first_autopilot(1.0)
            if system is not None:
                return system
            if self.sitl is not None:
                self.sitl.check_alive()
            if time.monotonic() > deadline:
                tail = f"\n--- sitl output:\n{self.sitl.tail()}" if self.sitl is not None else ""
                raise E2EError(f"no autopilot within {timeout_s:g} s{tail}")

    def _plugin(self, name: str, factory: Callable[[], Any]) -> Any:
        if name not in self._plugins:
            self._plugins[name] = factory()
        return self._plugins[name]

    @property
    def action(self):
        from mavsdk.plugins.action import Action

        return self._plugin("action", lambda: Action(self.system))

    @property
    def telemetry(self):
        from mavsdk.plugins.telemetry import Telemetry

        return self._plugin("telemetry", lambda: Telemetry(self.system))

    @property
    def mission(self):
        from mavsdk.plugins.mission import Mission

        return self._plugin("mission", lambda: Mission(self.system))

    @property
    def param(self):
        from mavsdk.plugins.param import Param

        return self._plugin("param", lambda: Param(self.system))

    @property
    def offboard(self):
        from mavsdk.plugins.offboard import Offboard

        return self._plugin("offboard", lambda: Offboard(self.system))

    @property
    def info(self):
        from mavsdk.plugins.info import Info

        return self._plugin("info", lambda: Info(self.system))

    def sysid(self) -> int:
        return int(self.system.get_system_id())

    def wait(self, pred: Callable[[], Any], timeout_s: float, what: str, period_s: float = 0.05) -> Any:
        return wait_until(pred, timeout_s, what, period_s, sitl=self.sitl)

    # ---- common flows
    def wait_healthy(self, timeout_s: float = 30.0) -> None:
        t = self.telemetry
        self.wait(lambda: t.health_all_ok(), timeout_s, "health_all_ok")
        self.wait(lambda: t.health().is_armable, timeout_s, "is_armable")

    def arm_and_takeoff(self, altitude_m: float = 2.5, timeout_s: float = 40.0) -> None:
        t = self.telemetry
        ok(self.action.set_takeoff_altitude_async, float(altitude_m))
        ok(self.action.arm_async)
        self.wait(lambda: t.armed(), 5.0, "armed")
        ok(self.action.takeoff_async)
        self.wait(lambda: t.in_air(), timeout_s, "in_air")
        self.wait(
            lambda: abs(t.position().relative_altitude_m - altitude_m) < 0.5,
            timeout_s,
            f"takeoff altitude {altitude_m} m",
        )

    def wait_landed_disarmed(self, timeout_s: float = 60.0) -> None:
        t = self.telemetry
        self.wait(lambda: not t.in_air(), timeout_s, "on the ground", period_s=0.1)
        self.wait(lambda: not t.armed(), timeout_s, "disarmed", period_s=0.1)

    def close(self) -> None:
        for p in list(self._plugins.values()):
            try:
                p.destroy()
            except Exception:
                pass
        self._plugins.clear()
        try:
            self.mavsdk.destroy()
        except Exception:
            pass


# ------------------------------------------------------------------ geometry and truth


EARTH_RADIUS_M = 6_371_000.0


def offset_lat_lon(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    n = math.radians(lat2 - lat1) * EARTH_RADIUS_M
    e = math.radians(lon2 - lon1) * EARTH_RADIUS_M * math.cos(math.radians(lat1))
    return math.hypot(n, e)


def read_truth(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def quat_to_euler_deg(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0

"""`sitl bench link`'s vehicle process and machine floor probe, apart from the figures.

The vehicle runs as a child process (`python -m sitl_cli.bench_link_child --child CONFIG`:
sitl_runtime.root.run, as `sitl run`, worker processes included) with every port ephemeral
and its remotes pointed at sockets of the benchmark's process. A bare select() loop in
another process (`--probe SECONDS PERIOD`), doing nothing at the same tick rate, measures
how late the machine itself wakes a process in the same window ("machine floor").
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from sitl_runtime.options import CONTROL_PERIOD_US


# ----------------------------------------------------------------------------- small tools
def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in 0..100); NaN for no values."""
    if not values:
        return float("nan")
    s = sorted(values)
    k = max(0, min(len(s) - 1, round(q / 100.0 * len(s) + 0.5) - 1))
    return s[k]


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A port the kernel picks (bind to 0), released for a client that must be told a port."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def udp_socket(timeout: float | None = None, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.bind(("127.0.0.1", 0))
    s.settimeout(timeout)
    return s


def proc_tree_cpu_s(root: int) -> float:
    """User + system CPU seconds of root and all its descendants, from /proc/<pid>/stat."""
    tck = os.sysconf("SC_CLK_TCK")
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()  # after "pid (comm) "
        pid = int(entry)
        parent[pid] = int(fields[1])
        cpu[pid] = (int(fields[11]) + int(fields[12])) / tck  # utime, stime
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        total += cpu.get(pid, 0.0)
        todo.extend(child for child, ppid in parent.items() if ppid == pid)
    return total


# ----------------------------------------------------------------------------- the child vehicle
def child_main(config: dict) -> None:
    """`sitl run` (sitl_runtime.root.run, worker processes included) on ephemeral ports, remotes as configured.

    Each process prints one JSON line {"ports": {index: [gcs, api]}} once its vehicles are
    built, and one {"result": ...} with its Pacer's lateness record (ticks at or after
    skip_s of simulated time) when they stop.
    """
    from sitl_runtime.options import RunOptions
    from sitl_runtime.root import run

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    opts = RunOptions(
        speed=config.get("speed", 1.0),
        instances=int(config.get("instances", 1)),
        gcs_bind_port=0,
        api_bind_port=0,
        duration_s=config.get("duration_s"),
        seed=int(config.get("seed", 0)),
        processes=config.get("processes"),
        scale_timeouts=True,
    )
    gcs = tuple(config["gcs"]) if config.get("gcs") else None
    api = tuple(config["api"]) if config.get("api") else None
    skip = int(round(float(config.get("skip_s", 0.0)) * 1e6 / CONTROL_PERIOD_US))

    def setup(runner):
        for v in runner.vehicles:
            v.node.links[0].remote = gcs
            v.node.links[1].remote = api
        runner.pacer.keep_lateness = True
        _emit({"ports": {v.index: [link.local[1] for link in v.node.links] for v in runner.vehicles}})
        wall0 = time.monotonic()

        def finish():
            late = runner.pacer.lateness_s[skip:]
            _emit(
                {
                    "result": {
                        "vehicles": len(runner.vehicles),
                        "sim_s": runner.vehicles[0].sim.t_us * 1e-6,
                        "wall_s": time.monotonic() - wall0,
                        "warned": runner.pacer.warned,
                        "ticks": len(late),
                        "late_p50_ms": percentile(late, 50) * 1e3,
                        "late_p99_ms": percentile(late, 99) * 1e3,
                        "late_max_ms": max(late, default=float("nan")) * 1e3,
                        "late_over_1ms": sum(1 for x in late if x > 1e-3),
                    }
                }
            )

        return finish

    run(opts, setup)


def _emit(obj: dict) -> None:
    """One JSON line in one write: the processes of a child share its stdout (and PYTHONUNBUFFERED
    would make print() write the newline separately)."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def _combine(results: list[dict]) -> dict:
    """One figure set for all processes: the worst of each."""
    if not results:
        return {}
    if len(results) == 1:
        return results[0]
    return {
        "vehicles": sum(r["vehicles"] for r in results),
        "sim_s": min(r["sim_s"] for r in results),
        "wall_s": max(r["wall_s"] for r in results),
        "warned": any(r["warned"] for r in results),
        "ticks": min(r["ticks"] for r in results),
        "processes": len(results),
        **{k: max(r[k] for r in results) for k in ("late_p50_ms", "late_p99_ms", "late_max_ms", "late_over_1ms")},
    }


@dataclass
class Child:
    proc: subprocess.Popen
    ports: dict[int, list[int]]
    stderr_path: Path
    result: dict = field(default_factory=dict)

    def stop(self, timeout: float = 30.0) -> dict:
        """SIGTERM (if still running), wait, and return the figures of its processes combined."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        results = []
        for line in (out or "").splitlines():
            if line.startswith("{"):
                msg = json.loads(line)
                if "result" in msg:
                    results.append(msg["result"])
        self.result = _combine(results)
        return self.result

    def log(self) -> str:
        try:
            return self.stderr_path.read_text()
        except OSError:
            return ""

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        try:
            self.stderr_path.unlink()
        except OSError:
            pass


def spawn(config: dict, start_timeout_s: float = 120.0, *, module: str = "sitl_cli.bench_link_child") -> Child:
    """Start a child vehicle process (`python -m module --child CONFIG`) and wait until all its
    vehicles' ports are bound (it prints them as a JSON line {"ports": {index: [ports]}})."""
    what = module.rpartition(".")[2].removesuffix("_child").replace("_", " ")
    fd, name = tempfile.mkstemp(prefix=f"sitl-{what.replace(' ', '-')}-", suffix=".log")
    with os.fdopen(fd, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", module, "--child", json.dumps(config)],
            stdout=subprocess.PIPE,
            stderr=err,
            stdin=subprocess.DEVNULL,
            text=True,
        )
    child = Child(proc, {}, Path(name))
    want = int(config.get("instances", 1))
    timer = threading.Timer(start_timeout_s, proc.kill)  # a child that never comes up ends readline
    timer.start()
    assert proc.stdout is not None  # stdout=PIPE
    try:
        while len(child.ports) < want:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("{"):
                child.ports.update({int(k): v for k, v in json.loads(line).get("ports", {}).items()})
    finally:
        timer.cancel()
    if len(child.ports) < want:
        log = child.log()
        child.close()
        raise RuntimeError(f"{what}: the vehicle process did not start:\n{log[-2000:]}")
    return child


# ----------------------------------------------------------------------------- machine floor
def timer_baseline(seconds: float = 2.0, period_s: float = CONTROL_PERIOD_US * 1e-6) -> dict:
    """How late a bare select() loop with no work wakes at 250 Hz on this machine now: the
    floor under the run loop's tick lateness (other load, a virtual CPU's wake-up)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        late = []
        due = time.monotonic()
        for _ in range(max(1, round(seconds / period_s))):
            due += period_s
            wait = due - time.monotonic()
            if wait > 0:
                select.select([s], [], [], wait)
            late.append(time.monotonic() - due)
    ms = [x * 1e3 for x in late]
    return {"p50_ms": percentile(ms, 50), "p99_ms": percentile(ms, 99), "max_ms": max(ms)}


class FloorProbe:
    """timer_baseline in its own process, alongside a measurement: how late the machine
    itself wakes a process in the same wall window."""

    def __init__(self, seconds: float, period_s: float = CONTROL_PERIOD_US * 1e-6):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_cli.bench_link_child", "--probe", repr(seconds), repr(period_s)],
            stdout=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
        )

    def result(self, timeout: float = 60.0) -> dict:
        try:
            out, _ = self.proc.communicate(timeout=timeout)
            return json.loads(out.strip().splitlines()[-1])
        except (subprocess.TimeoutExpired, ValueError, IndexError):
            self.proc.kill()
            self.proc.wait()
            return {"p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}


def floor_text(f: dict) -> str:
    return f"p50 {f['p50_ms']:.3f} ms  p99 {f['p99_ms']:.3f} ms  max {f['max_ms']:.3f} ms"


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        child_main(json.loads(sys.argv[2]))
    elif len(sys.argv) == 4 and sys.argv[1] == "--probe":
        print(json.dumps(timer_baseline(float(sys.argv[2]), float(sys.argv[3]))), flush=True)
    else:
        print("usage: sitl bench link (this module is the benchmark's own child process)", file=sys.stderr)
        sys.exit(2)

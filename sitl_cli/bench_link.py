"""`sitl bench link`: the MAVLink side and the run loop under load. Prints figures, never
asserts on time.

The vehicle runs as a child process (sitl_cli.bench_link_child: the same root as `sitl run`)
with every port ephemeral and its remotes pointed at sockets of this process, so it never
touches 14540/14550 and the clients here do not share its interpreter:

(a) command latency: COMMAND_LONG REQUEST_MESSAGE(AUTOPILOT_VERSION) from a raw UDP
    client, wall time from send to its COMMAND_ACK, at 1x real time;
(b) tick lateness (the Pacer's record) and every stream's rate against
    DEFAULT_RATES_HZ, in simulated time, at 1x and 10x;
(c) the highest speed factor at which a MAVSDK (libcmavsdk) takeoff, mission and
    landing still passes;
(d) CPU per vehicle at 1x with 1, 50, 100 and 200 instances (process-tree CPU time from
    /proc over a fixed wall interval, processes as `sitl run` picks them: sitl_runtime.processes),
    whether the loop kept real time, and its tick lateness p99; the most vehicles at 1x is the
    figure, 200 on 2 cores the target (docs/speed.md §8).

Alongside (a), (b) and (d) a bare select() loop in another process, doing nothing at the
same tick rate, measures how late the machine itself wakes a process in the same window
("machine floor"): lateness beyond it is the run loop's, lateness up to it is the machine's.
"""

from __future__ import annotations

import bisect
import os
import random
import subprocess
import threading
import time
from typing import Any

from sitl_runtime.options import CONTROL_PERIOD_US

from .bench_link_child import FloorProbe, floor_text, free_udp_port, percentile, proc_tree_cpu_s, spawn, udp_socket

CLIENT_SYSID, CLIENT_COMPID = 245, 190  # as MAVSDK's ground station
MSG_COMMAND_ACK = 77
CMD_REQUEST_MESSAGE = 512
MSG_AUTOPILOT_VERSION = 148

TARGET_COMMAND_P99_MS = 5.0
TARGET_LATENESS_P99_MS = 1.0
TARGET_RATE_ERROR_PCT = 2.0
TARGET_INSTANCES = 200  # MAVLink vehicles at 1x real time on a 2-core machine (issue 16)
KEPT_REAL_TIME = 0.99  # simulated / wall time over a run at 1x that counts as real time


def _msg_id(frame: bytes) -> int:
    """Message id from a raw MAVLink frame's header (no decoding); -1 if not a frame."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return -1


def _parser():
    from pymavlink.dialects.v20 import common as mavlink

    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def _decode(parser, frame: bytes) -> list[Any]:
    parser.buf, parser.buf_index = bytearray(), 0
    parser.expected_length = 8  # HEADER_LEN_V1 + 2, as the node resets its decoder per datagram
    try:
        msgs = parser.parse_buffer(frame) or []
    except Exception:
        return []
    return [m for m in msgs if m.get_type() != "BAD_DATA"]


# ----------------------------------------------------------------------------- (a) command latency
def bench_commands(count: int = 500, speed: float = 1.0, seed: int = 1) -> dict:
    """COMMAND_LONG REQUEST_MESSAGE(AUTOPILOT_VERSION) -> COMMAND_ACK, wall time, one at a time,
    each sent at a random phase of the control tick."""
    from pymavlink.dialects.v20 import common as mavlink

    rng = random.Random(seed)
    child = spawn({"speed": speed, "gcs": None, "api": None})
    sock = udp_socket(timeout=1.0)
    try:
        vehicle = ("127.0.0.1", child.ports[0][1])  # vehicle 1's API link
        enc = mavlink.MAVLink(None, srcSystem=CLIENT_SYSID, srcComponent=CLIENT_COMPID)
        parser = _parser()
        sock.sendto(enc.heartbeat_encode(6, 8, 0, 0, 4).pack(enc), vehicle)  # a GCS heartbeat first
        latencies, timeouts, not_accepted = [], 0, 0
        warmup = 10
        probe = FloorProbe(count * (CONTROL_PERIOD_US * 1e-6 / speed + 0.5e-3))  # about as long as the commands take
        for i in range(warmup + count):
            time.sleep(rng.uniform(0.0, 2 * CONTROL_PERIOD_US * 1e-6 / speed))
            frame = enc.command_long_encode(1, 1, CMD_REQUEST_MESSAGE, 0, MSG_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(
                enc
            )
            t0 = time.perf_counter()
            sock.sendto(frame, vehicle)
            ack = None
            while ack is None:
                try:
                    data = sock.recv(65535)
                except TimeoutError:
                    break
                if _msg_id(data) != MSG_COMMAND_ACK:
                    continue
                t1 = time.perf_counter()
                for m in _decode(parser, data):
                    if m.get_type() == "COMMAND_ACK" and m.command == CMD_REQUEST_MESSAGE:
                        ack = m
            if i < warmup:
                continue
            if ack is None:
                timeouts += 1
                continue
            latencies.append(t1 - t0)
            not_accepted += ack.result != 0
        floor = probe.result()
    finally:
        sock.close()
        final = child.stop()
        child.close()
    ms = [x * 1e3 for x in latencies]
    return {
        "count": count,
        "acked": len(ms),
        "timeouts": timeouts,
        "not_accepted": not_accepted,
        "p50_ms": percentile(ms, 50),
        "p99_ms": percentile(ms, 99),
        "max_ms": max(ms, default=float("nan")),
        "child": final,
        "floor": floor,
    }


def print_commands(count: int) -> dict:
    r = bench_commands(count)
    ok = r["p99_ms"] < TARGET_COMMAND_P99_MS and r["timeouts"] == 0
    print(
        f"command latency at 1x: COMMAND_LONG REQUEST_MESSAGE(AUTOPILOT_VERSION) -> COMMAND_ACK, wall time, "
        f"raw UDP client, {r['count']} commands:"
    )
    print(
        f"  p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  max {r['max_ms']:.2f} ms  "
        f"({r['acked']} acked, {r['timeouts']} timed out, {r['not_accepted']} not accepted)"
    )
    print(
        f"  target p99 < {TARGET_COMMAND_P99_MS:g} ms: {'met' if ok else 'NOT met'}  (machine floor meanwhile: "
        f"{floor_text(r['floor'])})"
    )
    return r


# ----------------------------------------------------------------------------- (b) lateness and stream rates
# where a message carries the simulated time at which it was sent: field, us per unit
SIM_STAMP = {
    "ATTITUDE": ("time_boot_ms", 1000),
    "ATTITUDE_QUATERNION": ("time_boot_ms", 1000),
    "LOCAL_POSITION_NED": ("time_boot_ms", 1000),
    "GLOBAL_POSITION_INT": ("time_boot_ms", 1000),
    "HIGHRES_IMU": ("time_usec", 1),
    "ALTITUDE": ("time_usec", 1),
    "HOME_POSITION": ("time_usec", 1),
}


class Listener:
    """Receives every datagram on a socket in a thread, stamped with the wall clock."""

    def __init__(self):
        self.sock = udp_socket(timeout=0.2, rcvbuf=1 << 22)
        self.addr = self.sock.getsockname()
        self.frames: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        recv, frames, mono = self.sock.recv, self.frames, time.monotonic
        while not self._stop.is_set():
            try:
                data = recv(65535)
            except TimeoutError:
                continue
            except OSError:
                break
            frames.append((mono(), data))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()


def stream_rates(frames: list[tuple[float, bytes]], speed: float, t0_s: float, t1_s: float) -> dict[str, dict]:
    """Each default stream's rate in simulated time over [t0_s, t1_s) of simulated time.

    A message's simulated time is its own stamp (SIM_STAMP) or, for those without, that of
    the stamped message nearest in arrival plus the wall difference times the speed.
    Rate = (n - 1) / (last - first): exact for a message on a regular grid.
    """
    from pymavlink.dialects.v20 import common as mavlink

    from firmware_bridge.mavlink.services.telemetry import DEFAULT_RATES_HZ

    parser = _parser()
    decoded = []
    for wall, data in frames:
        for m in _decode(parser, data):
            decoded.append((wall, m))
    stamped = []
    for wall, m in decoded:
        spec = SIM_STAMP.get(m.get_type())
        if spec is not None:
            stamped.append((wall, getattr(m, spec[0]) * spec[1] * 1e-6))
    stamped.sort()
    walls = [w for w, _ in stamped]
    times: dict[int, list[float]] = {}
    for wall, m in decoded:
        spec = SIM_STAMP.get(m.get_type())
        if spec is not None:
            t = getattr(m, spec[0]) * spec[1] * 1e-6
        elif walls:
            i = bisect.bisect_left(walls, wall)
            j = min((k for k in (i - 1, i) if 0 <= k < len(walls)), key=lambda k: abs(walls[k] - wall))
            t = stamped[j][1] + (wall - walls[j]) * (speed or 1.0)
        else:
            continue
        if t0_s <= t < t1_s:
            times.setdefault(m.get_msgId(), []).append(t)
    out = {}
    for msg_id, hz in DEFAULT_RATES_HZ.items():
        if not hz:
            continue
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else str(msg_id)
        ts = sorted(times.get(msg_id, []))
        if len(ts) >= 2 and ts[-1] > ts[0]:
            rate = (len(ts) - 1) / (ts[-1] - ts[0])
            err = (rate - hz) / hz * 100.0
        elif (t1_s - t0_s) * hz >= 3:  # at least 3 due in the window and fewer than 2 came
            rate, err = len(ts) / (t1_s - t0_s), -100.0
        else:  # the window is too short for this rate
            rate, err = float("nan"), float("nan")
        out[name] = {"target_hz": hz, "n": len(ts), "rate_hz": rate, "error_pct": err}
    return out


def bench_streams(speed: float, sim_s: float = 10.0, warmup_s: float | None = None) -> dict:
    """Tick lateness and stream rates over sim_s simulated seconds after warmup_s (estimator
    convergence, home, first events; default min(5 s, sim_s))."""
    warmup_s = min(5.0, sim_s) if warmup_s is None else warmup_s
    listener = Listener()
    try:
        child = spawn(
            {
                "speed": speed,
                "gcs": list(listener.addr),
                "api": None,
                "duration_s": warmup_s + sim_s + 0.1,
                "skip_s": warmup_s,
            }
        )
        try:
            time.sleep(warmup_s / speed)
            probe = FloorProbe(sim_s / speed, CONTROL_PERIOD_US * 1e-6 / speed)
            try:
                child.proc.wait(timeout=(warmup_s + sim_s) / speed * 3 + 60)
            except subprocess.TimeoutExpired:
                pass
            final = child.stop()
            floor = probe.result()
        finally:
            child.close()
        time.sleep(0.1)
    finally:
        listener.close()
    return {
        "speed": speed,
        "sim_s": sim_s,
        "child": final,
        "floor": floor,
        "rates": stream_rates(listener.frames, speed, warmup_s, warmup_s + sim_s),
    }


def print_streams(speeds: tuple[float, ...], sim_s: float) -> list[dict]:
    results = []
    for speed in speeds:
        r = bench_streams(speed, sim_s)
        c = r["child"]
        print(
            f"run loop at {speed:g}x: {sim_s:g} s simulated ({sim_s / speed:g} s wall), "
            f"{c.get('ticks', 0)} ticks{', COULD NOT KEEP UP' if c.get('warned') else ''}:"
        )
        ok = c.get("late_p99_ms", float("inf")) < TARGET_LATENESS_P99_MS
        print(
            f"  tick lateness p50 {c.get('late_p50_ms', float('nan')):.3f} ms  "
            f"p99 {c.get('late_p99_ms', float('nan')):.3f} ms  max {c.get('late_max_ms', float('nan')):.3f} ms  "
            f"({c.get('late_over_1ms', 0)} ticks > 1 ms)  target p99 < {TARGET_LATENESS_P99_MS:g} ms: "
            f"{'met' if ok else 'NOT met'}"
        )
        print(
            f"  machine floor in the same window (a bare select() loop at the same tick rate, doing nothing, "
            f"in another process): {floor_text(r['floor'])}"
        )
        worst = 0.0
        parts = []
        for name, s in r["rates"].items():
            if s["error_pct"] != s["error_pct"]:
                parts.append(f"{name} -/{s['target_hz']:g} Hz (window too short, n={s['n']})")
                continue
            worst = max(worst, abs(s["error_pct"]))
            parts.append(f"{name} {s['rate_hz']:.3f}/{s['target_hz']:g} Hz ({s['error_pct']:+.2f} %, n={s['n']})")
        print("  stream rates in simulated time (measured/table):")
        for k in range(0, len(parts), 3):
            print("    " + ";  ".join(parts[k : k + 3]))
        print(
            f"  worst stream rate error {worst:.2f} %  target within {TARGET_RATE_ERROR_PCT:g} %: "
            f"{'met' if worst <= TARGET_RATE_ERROR_PCT else 'NOT met'}"
        )
        results.append(r)
    return results


# ----------------------------------------------------------------------------- (c) MAVSDK flight vs speed
def _mavsdk_flight(url: str, result: dict, cancel: threading.Event) -> None:
    """Takeoff to 10 m, a 2-waypoint mission, land, wait for the disarm; fills result['stage']."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.telemetry import Telemetry

    from sitl import Home
    from sitl.geodesy import ned_to_geodetic

    def wait(what: str, cond, poll_s: float = 0.02) -> None:
        result["stage"] = what
        while not cond():
            if cancel.is_set():
                raise TimeoutError(what)
            time.sleep(poll_s)

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(url)
        result["stage"] = "connect"
        system = None
        while system is None:
            if cancel.is_set():
                raise TimeoutError("connect")
            system = sdk.first_autopilot(1.0)
        action, mission, telemetry = Action(system), Mission(system), Telemetry(system)
        wait("health (global position, home)", lambda: telemetry.health_all_ok())
        home = Home()
        items = []
        for north, east in ((20.0, 0.0), (20.0, 20.0)):
            lat, lon, _ = ned_to_geodetic(home, north, east, 0.0)
            items.append(
                MissionItem(
                    latitude_deg=lat,
                    longitude_deg=lon,
                    relative_altitude_m=10.0,
                    speed_m_s=5.0,
                    is_fly_through=True,
                    acceptance_radius_m=2.0,
                )
            )
        result["stage"] = "upload mission"
        mission.upload_mission(MissionPlan(items))
        result["stage"] = "arm"
        action.set_takeoff_altitude(10.0)
        action.arm()
        result["stage"] = "takeoff"
        action.takeoff()
        wait("climb to 9 m", lambda: telemetry.position().relative_altitude_m > 9.0)
        result["stage"] = "start mission"
        mission.start_mission()
        wait("mission", lambda: mission.is_mission_finished())
        result["stage"] = "land"
        action.land()
        wait("landing and disarm", lambda: not telemetry.armed())
        result["stage"] = "done"
        result["passed"] = True
    except Exception as e:  # a refused command, a timeout: the attempt fails, the bench goes on
        result["error"] = f"{type(e).__name__}: {e}"
    finally:
        sdk.destroy()


def bench_mavsdk(speed: float | None, wall_limit_s: float = 90.0) -> dict:
    """One MAVSDK takeoff-mission-land at `speed` (None: as fast as possible), bounded in wall time."""
    port = free_udp_port()
    child = spawn({"speed": speed, "gcs": None, "api": ["127.0.0.1", port]})
    result: dict = {"speed": speed, "passed": False, "stage": "start"}
    cancel = threading.Event()
    t0 = time.monotonic()
    worker = threading.Thread(target=_mavsdk_flight, args=(f"udpin://127.0.0.1:{port}", result, cancel), daemon=True)
    worker.start()
    worker.join(wall_limit_s)
    if worker.is_alive():
        cancel.set()
        result.setdefault("error", f"no finish within {wall_limit_s:g} s wall")
    result["wall_s"] = time.monotonic() - t0
    final = child.stop()
    worker.join(30.0)
    result["sim_s"] = final.get("sim_s", float("nan"))
    result["log"] = [line for line in child.log().splitlines() if "WARNING" in line or "ERROR" in line][:5]
    child.close()
    return result


def print_mavsdk(speeds: tuple[float | None, ...], wall_limit_s: float) -> list[dict]:
    print(f"MAVSDK {_mavsdk_version()} takeoff (10 m), 2-waypoint mission, land, up to {wall_limit_s:g} s wall each:")
    results, best = [], None
    for speed in speeds:
        r = bench_mavsdk(speed, wall_limit_s)
        label = "max" if speed is None else f"{speed:g}x"
        if r["passed"]:
            best = label
            print(f"  {label:>5}: passed  ({r['sim_s']:.1f} s simulated in {r['wall_s']:.1f} s wall)")
        else:
            print(
                f"  {label:>5}: FAILED at {r['stage']}: {r.get('error', '')}  "
                f"({r['sim_s']:.1f} s simulated in {r['wall_s']:.1f} s wall)"
            )
            for line in r["log"]:
                print(f"         vehicle log: {line}")
        results.append(r)
    print(f"  highest speed factor that passes: {best or 'none'}")
    return results


def _mavsdk_version() -> str:
    try:
        import mavsdk

        return mavsdk.__version__
    except Exception:
        return "?"


# ----------------------------------------------------------------------------- (d) CPU per vehicle
def bench_cpu(
    instances: int, seconds: float = 10.0, settle_s: float | None = None, processes: int | None = None
) -> dict:
    """CPU time of the vehicle process tree over `seconds` of wall time at 1x, after settle_s
    (default min(3 s, seconds)) of running; processes as `sitl run --processes` (default: as it
    decides). As a fleet's run: every ground-station link sends to one socket that listens (a
    ground station for all, never read: the kernel drops what does not fit), every API link to a
    closed port (no MAVSDK on most of them), which then gets HEARTBEATs only (docs/speed.md §6)."""
    settle_s = min(3.0, seconds) if settle_s is None else settle_s
    sink = udp_socket()
    try:
        addr = list(sink.getsockname())
        closed = ["127.0.0.1", free_udp_port()]
        config = {"speed": 1.0, "instances": instances, "gcs": addr, "api": closed, "skip_s": settle_s}
        child = spawn({**config, "processes": processes})
        try:
            time.sleep(settle_s)
            c0, w0 = proc_tree_cpu_s(child.proc.pid), time.monotonic()
            probe = FloorProbe(seconds)
            time.sleep(seconds)
            c1, w1 = proc_tree_cpu_s(child.proc.pid), time.monotonic()
            floor = probe.result()
            final = child.stop()
            warned = "cannot keep up" in child.log()
        finally:
            child.close()
    finally:
        sink.close()
    total = (c1 - c0) / (w1 - w0) * 100.0
    rtf = final.get("sim_s", 0.0) / final["wall_s"] if final.get("wall_s") else float("nan")
    return {
        "instances": instances,
        "cpu_pct": total,
        "cpu_pct_per_vehicle": total / instances,
        "rtf": rtf,
        "kept": rtf >= KEPT_REAL_TIME,
        "warned": warned or bool(final.get("warned")),
        "child": final,
        "floor": floor,
    }


def print_cpu(counts: tuple[int, ...], seconds: float) -> list[dict]:
    print(
        f"CPU at 1x real time, {seconds:g} s wall per count, ground-station links to a listening socket, "
        f"API links to a closed port ({os.cpu_count()} cores):"
    )
    results = []
    for n in counts:
        r = bench_cpu(n, seconds)
        c = r["child"]
        procs = c.get("processes", 1)
        print(
            f"  {n:>3} vehicles in {procs} process{'es' if procs > 1 else ''}: {r['cpu_pct']:.1f} % of one core "
            f"= {r['cpu_pct_per_vehicle']:.2f} % per vehicle ({r['cpu_pct_per_vehicle'] / r['rtf']:.2f} % per vehicle "
            f"per simulated second); real time {'kept' if r['kept'] else 'NOT kept'} "
            f"(simulated/wall {r['rtf']:.3f}{'' if not r['warned'] else ', the Pacer warned: cannot keep up'}; "
            f"tick lateness p99 {c.get('late_p99_ms', float('nan')):.3f} ms, "
            f"max {c.get('late_max_ms', float('nan')):.1f} ms; machine floor p99 {r['floor']['p99_ms']:.3f} ms, "
            f"max {r['floor']['max_ms']:.1f} ms)"
        )
        results.append(r)
    kept = [r["instances"] for r in results if r["kept"]]
    print(
        f"  vehicles at 1x: {max(kept) if kept else 0} (the most that kept real time of those tried); target "
        f"{TARGET_INSTANCES} vehicles at 1x on 2 cores (simulated/wall >= {KEPT_REAL_TIME:g}, tick lateness p99 "
        f"reported, not a condition): {'met' if any(n >= TARGET_INSTANCES for n in kept) else 'NOT met'}"
    )
    return results


# ----------------------------------------------------------------------------- entry
def print_link(
    commands: int = 500,
    stream_s: float = 10.0,
    speeds: tuple = (5.0, 10.0, 20.0, 40.0, None),
    instances: tuple[int, ...] = (1, 50, 100, 200),
    cpu_s: float = 10.0,
    flight_wall_s: float = 90.0,
) -> None:
    print_commands(commands)
    print_streams((1.0, 10.0), stream_s)
    if speeds:
        print_mavsdk(tuple(speeds), flight_wall_s)
    if instances:
        print_cpu(tuple(instances), cpu_s)

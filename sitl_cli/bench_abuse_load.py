"""`sitl bench abuse flood` and `soak` (docs/abuse.md §3, §4): a vehicle flying a mission under
a flood of valid messages from several sources, and one flying a looping mission for hours of
simulated time at --speed max. Prints figures; AbuseFailed when the vehicle did not come through.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl import Home
from sitl.geodesy import ned_to_geodetic

from .bench_abuse import AbuseFailed
from .bench_abuse_child import spawn
from .bench_abuse_client import Client, rss_kb
from .bench_link_child import percentile, udp_socket

SQUARE_NE_M = ((30.0, 0.0), (30.0, 30.0), (0.0, 30.0), (0.0, 0.0))
MISSION_ALT_M = 10.0
FLOOD_POOL = 1024  # pre-packed frames per source (a multiple of 256: the sequence numbers run on)
PROBE_PERIOD_S = 0.1
PROBE_RETRY_S, PROBE_TRIES = (
    0.5,
    3,
)  # a probe not answered within PROBE_RETRY_S is sent again (its datagram was dropped)
SOAK_GROWTH_LIMIT_KB = 10 * 1024  # RSS growth from simulated hour 1 to the end that fails the soak


def mission(client: Client, loop: bool) -> list[Any]:
    """Takeoff to MISSION_ALT_M, the 30 m square, then land (or DO_JUMP back to the first corner forever)."""
    home = Home()
    c = mavlink
    items = [client.mission_item(0, c.MAV_CMD_NAV_TAKEOFF, home.lat_deg, home.lon_deg, MISSION_ALT_M)]
    for n, e in SQUARE_NE_M:
        lat, lon, _ = ned_to_geodetic(home, n, e, 0.0)
        items.append(client.mission_item(len(items), c.MAV_CMD_NAV_WAYPOINT, lat, lon, MISSION_ALT_M))
    if loop:
        items.append(client.mission_item(len(items), c.MAV_CMD_DO_JUMP, 0.0, 0.0, 0.0, p1=1, p2=-1))
    else:
        items.append(client.mission_item(len(items), c.MAV_CMD_NAV_LAND, home.lat_deg, home.lon_deg, 0.0))
    return items


def start_mission(client: Client, loop: bool) -> None:
    client.restore_streams()
    if not client.wait(lambda s: s.heartbeats > 0, 30.0):
        raise AbuseFailed("no heartbeat from the vehicle")
    result = client.upload_mission(mission(client, loop))
    if result != mavlink.MAV_MISSION_ACCEPTED:
        raise AbuseFailed(f"mission upload: MISSION_ACK {result}")
    if not client.arm():
        raise AbuseFailed("arm refused")
    if client.command(mavlink.MAV_CMD_MISSION_START, 0, 0) != mavlink.MAV_RESULT_ACCEPTED:
        raise AbuseFailed("MISSION_START refused")


# ----------------------------------------------------------------------------- flood
def _flood_pool(sysid: int, seed: int) -> list[bytes]:
    """Valid, harmless messages from one source, packed by pymavlink: parameter and mission
    reads, heartbeats, pings, REQUEST_MESSAGE."""
    import random

    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    c = mavlink
    kinds = (
        lambda: mav.param_request_read_encode(1, 1, b"", rng.randint(0, 400)),
        lambda: mav.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1),
        lambda: mav.mission_request_list_encode(1, 1, c.MAV_MISSION_TYPE_MISSION),
        lambda: mav.heartbeat_encode(c.MAV_TYPE_GCS, c.MAV_AUTOPILOT_INVALID, 0, 0, 4),
        lambda: mav.ping_encode(rng.getrandbits(48), rng.getrandbits(32), 0, 0),
        lambda: mav.command_long_encode(
            1, 1, c.MAV_CMD_REQUEST_MESSAGE, 0, c.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0
        ),
        lambda: mav.command_long_encode(
            1, 1, c.MAV_CMD_REQUEST_MESSAGE, 0, c.MAVLINK_MSG_ID_SYS_STATUS, 0, 0, 0, 0, 0, 0
        ),
        lambda: mav.command_long_encode(1, 1, c.MAV_CMD_RUN_PREARM_CHECKS, 0, 0, 0, 0, 0, 0, 0, 0),
    )
    return [rng.choice(kinds)().pack(mav) for _ in range(FLOOD_POOL)]


@dataclass
class Flood:
    """`sources` sockets sending pre-packed frames round-robin at `rate` datagrams/s in total, in a thread."""

    vehicle: tuple[str, int]
    rate: float
    sources: int
    seed: int = 1
    sent: list[int] = field(default_factory=list)
    ports: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.socks = [udp_socket() for _ in range(self.sources)]
        self.ports = [s.getsockname()[1] for s in self.socks]
        self.sent = [0] * self.sources
        self.pools = [_flood_pool(200 + k, self.seed + k) for k in range(self.sources)]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        t0 = time.perf_counter()
        done = 0
        n = self.sources
        while not self._stop.is_set():
            due = int((time.perf_counter() - t0) * self.rate)
            while done < due:
                k = done % n
                sock, pool = self.socks[k], self.pools[k]
                try:
                    sock.sendto(pool[self.sent[k] % FLOOD_POOL], self.vehicle)
                except OSError:
                    pass
                self.sent[k] += 1
                done += 1
            time.sleep(0.001)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(5.0)
        for s in self.socks:
            s.close()


def bench_flood(
    rate: float = 20_000,
    seconds: float = 120.0,
    sources: int = 4,
    speed: float | None = 1.0,
    seed: int = 1,
    probe_tries: int = PROBE_TRIES,
) -> dict:
    """A mission (takeoff, 30 m square, land) flown while `sources` flood the vehicle's API link."""
    child = spawn({"speed": speed, "seed": seed})
    pid = child.proc.pid
    latencies: list[float] = []
    timeouts = not_accepted = retried = 0
    try:
        api = ("127.0.0.1", child.ports[0][1])
        client = Client(api)
        flood = Flood(api, rate, sources, seed)
        try:
            start_mission(client, loop=False)
            rss0 = rss_kb(pid)
            t0, sim0_ms = time.monotonic(), client.seen.time_boot_ms
            flood.start()
            while time.monotonic() - t0 < seconds and client.seen.armed:
                t1 = time.perf_counter()
                result = client.command(
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                    timeout_s=PROBE_RETRY_S,
                    retries=probe_tries,
                )
                if result is None:
                    timeouts += 1
                else:
                    latency = _ack_time(client, t1) - t1
                    latencies.append(latency)
                    retried += latency > PROBE_RETRY_S
                    not_accepted += result != mavlink.MAV_RESULT_ACCEPTED
                time.sleep(max(0.0, PROBE_PERIOD_S - (time.perf_counter() - t1)))
            flood_s = time.monotonic() - t0
            flood_sim_s = (client.seen.time_boot_ms - sim0_ms) * 1e-3
            flood.stop()
            rss1 = rss_kb(pid)
            landed = client.wait(lambda s: not s.armed, 300.0)
            reached = client.seen.reached
        finally:
            flood.stop()
            client.close()
    finally:
        final = child.stop()
        child.close()
    ms = [x * 1e3 for x in latencies]
    first = [x for x in ms if x <= PROBE_RETRY_S * 1e3]
    got = sum(final.get("by_port", {}).get(str(p), 0) for p in flood.ports)
    return {
        "rate": rate,
        "sources": sources,
        "flood_s": flood_s,
        "flood_sim_s": flood_sim_s,
        "sent": sum(flood.sent),
        "received": got,
        "probes": len(ms) + timeouts,
        "acked": len(ms),
        "timeouts": timeouts,
        "not_accepted": not_accepted,
        "retried": retried,
        "p50_ms": percentile(ms, 50),
        "p99_ms": percentile(ms, 99),
        "first_p50_ms": percentile(first, 50),
        "first_p99_ms": percentile(first, 99),
        "max_ms": max(ms, default=float("nan")),
        "mission_done": landed and reached >= len(SQUARE_NE_M),
        "landed": landed,
        "reached": reached,
        "rss_kb": (rss0, rss1),
        "errors": final.get("errors", -1),
        "first_errors": final.get("first_errors", []),
        "child": final,
    }


def _ack_time(client: Client, after: float) -> float:
    """Arrival time of the first COMMAND_ACK(REQUEST_MESSAGE) after `after` (perf_counter s)."""
    for t, ack in list(client.acks):
        if t >= after and ack.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return t
    return float("nan")


def print_flood(rate: float, seconds: float, sources: int, speed: float | None = 1.0) -> dict:
    r = bench_flood(rate, seconds, sources, speed)
    print(
        f"flood: {sources} sources, {rate:,.0f} valid messages/s in total (parameter and mission reads, heartbeats, "
        f"pings, REQUEST_MESSAGE) over UDP to the vehicle's API link during a mission (takeoff, 30 m square, land):"
    )
    sent_rate = r["sent"] / r["flood_s"] if r["flood_s"] else float("nan")
    print(
        f"  sent {r['sent']:,} in {r['flood_s']:.1f} s = {sent_rate:,.0f}/s; the vehicle took in {r['received']:,} "
        f"({r['sent'] - r['received']:,} dropped by the kernel: its receive buffer was full)"
    )
    print(
        f"  COMMAND_ACK latency (wall) of a probe REQUEST_MESSAGE every {PROBE_PERIOD_S * 1e3:g} ms, from its first "
        f"send (resent after {PROBE_RETRY_S:g} s, {PROBE_TRIES} tries): p50 {r['p50_ms']:.2f} ms  "
        f"p99 {r['p99_ms']:.2f} ms  max {r['max_ms']:.2f} ms"
    )
    print(
        f"    answered at the first try: p50 {r['first_p50_ms']:.2f} ms  p99 {r['first_p99_ms']:.2f} ms; "
        f"{r['acked']} of {r['probes']} acked, {r['retried']} needed a resend, {r['timeouts']} never acked, "
        f"{r['not_accepted']} not accepted"
    )
    want = "" if speed is None else f" (asked: {speed:g}x)"
    print(
        f"  simulated time meanwhile: {r['flood_sim_s']:.1f} s in {r['flood_s']:.1f} s wall = "
        f"{r['flood_sim_s'] / r['flood_s']:.2f}x{want}"
    )
    rss0, rss1 = r["rss_kb"]
    print(f"  RSS {rss0 / 1024:.1f} MB before, {rss1 / 1024:.1f} MB after ({(rss1 - rss0) / 1024:+.1f} MB)")
    print(f"  handler exceptions: {r['errors']}")
    for line in r["first_errors"]:
        print(f"    {line}")
    print(
        f"  mission: {'completed (every corner reached, landed, disarmed)' if r['mission_done'] else 'NOT completed'} "
        f"(last item reached {r['reached']})"
    )
    every = r["timeouts"] == 0 and r["retried"] == 0
    print(
        f"  target: every probe acked at the first try (the issue saw ACK p99 34 ms at 20,000/s): "
        f"{'met' if every else 'NOT met'}; the mission completes and no handler exception: "
        f"{'met' if r['mission_done'] and not r['errors'] else 'NOT met'}"
    )
    problems = []  # lost probes are the kernel's drops when the vehicle cannot keep up: a figure, not a failure
    if not r["mission_done"]:
        problems.append("the mission did not complete")
    if r["errors"]:
        problems.append(f"{r['errors']} handler exceptions")
    print(f"  outcome: {'PASSED' if not problems else 'FAILED: ' + '; '.join(problems)}")
    if problems:
        raise AbuseFailed("; ".join(problems))
    return r


# ----------------------------------------------------------------------------- soak
def bench_soak(
    hours: float = 24.0,
    sample_s: float = 3600.0,
    seed: int = 1,
    report: Any = None,
    wall_limit_s: float | None = None,
) -> dict:
    """A looping mission at --speed max for `hours` of simulated time; RSS every sample_s simulated."""
    sink = udp_socket()  # the ground station link's remote: sent to, never read
    child = spawn({"speed": None, "seed": seed, "gcs": list(sink.getsockname())})
    pid = child.proc.pid
    samples: list[dict] = []
    stopped = ""
    try:
        client = Client(("127.0.0.1", child.ports[0][1]))
        try:
            start_mission(client, loop=True)
            wall0 = time.monotonic()
            sim0 = client.seen.time_boot_ms * 1e-3
            next_s = sample_s
            last_reached = client.seen.reached_count
            while True:
                if child.proc.poll() is not None:
                    stopped = f"the vehicle process exited ({child.proc.returncode})"
                    break
                seen = client.seen
                sim_s = seen.time_boot_ms * 1e-3 - sim0
                if not seen.armed:
                    stopped = f"disarmed at {sim_s / 3600:.2f} h (altitude {seen.rel_alt_m:.1f} m)"
                    break
                if wall_limit_s is not None and time.monotonic() - wall0 > wall_limit_s:
                    stopped = f"wall limit {wall_limit_s:g} s at {sim_s / 3600:.2f} h"
                    break
                if sim_s >= next_s:
                    wall = time.monotonic() - wall0
                    flying = seen.rel_alt_m > 2.0 and seen.reached_count > last_reached
                    sample = {
                        "sim_h": sim_s / 3600,
                        "wall_s": wall,
                        "rss_kb": rss_kb(pid),
                        "flying": flying,
                        "alt_m": seen.rel_alt_m,
                        "laps_items": seen.reached_count - last_reached,
                    }
                    last_reached = seen.reached_count
                    samples.append(sample)
                    if report is not None:
                        report(sample)
                    if not flying:
                        stopped = f"not flying the mission at {sample['sim_h']:.2f} h (altitude {seen.rel_alt_m:.1f} m)"
                        break
                    next_s += sample_s
                    if sim_s >= hours * 3600:
                        break
                time.sleep(0.05)
        finally:
            client.close()
    finally:
        final = child.stop()
        child.close()
        sink.close()
    growth = samples[-1]["rss_kb"] - samples[0]["rss_kb"] if len(samples) >= 2 else 0
    return {
        "samples": samples,
        "stopped": stopped,
        "growth_kb": growth,
        "errors": final.get("errors", -1),
        "first_errors": final.get("first_errors", []),
        "child": final,
    }


def print_soak(hours: float, sample_s: float = 3600.0) -> dict:
    print(
        f"soak: a looping mission (takeoff, 30 m square, DO_JUMP back forever) at --speed max for {hours:g} "
        "simulated h; "
        f"RSS every {sample_s / 3600:g} simulated h (the default simulated pack: it never empties)"
    )

    def report(s: dict) -> None:
        print(
            f"  {s['sim_h']:6.2f} h simulated, {s['wall_s']:7.1f} s wall ({s['sim_h'] * 3600 / s['wall_s']:.1f}x): "
            f"RSS {s['rss_kb'] / 1024:.1f} MB, {s['laps_items']} waypoints reached since the last sample "
            f"({s['laps_items'] / len(SQUARE_NE_M):.0f} laps), "
            f"altitude {s['alt_m']:.1f} m",
            flush=True,
        )

    r = bench_soak(hours, sample_s, report=report)
    problems = []
    if r["stopped"]:
        problems.append(r["stopped"])
    if len(r["samples"]) >= 2:
        print(
            f"  RSS growth from the first sample to the last: {r['growth_kb'] / 1024:+.1f} MB "
            f"(limit {SOAK_GROWTH_LIMIT_KB / 1024:g} MB)"
        )
        if r["growth_kb"] > SOAK_GROWTH_LIMIT_KB:
            problems.append(f"RSS grew {r['growth_kb'] / 1024:.1f} MB")
    print(f"  handler exceptions: {r['errors']}")
    for line in r["first_errors"]:
        print(f"    {line}")
    if r["errors"]:
        problems.append(f"{r['errors']} handler exceptions")
    print(f"  outcome: {'PASSED' if not problems else 'FAILED: ' + '; '.join(problems)}")
    if problems:
        raise AbuseFailed("; ".join(problems))
    return r

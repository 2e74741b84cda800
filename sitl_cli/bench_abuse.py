"""`sitl bench abuse fuzz|flood|soak`: a vehicle under hostile and heavy input (docs/abuse.md).
Prints figures and outcomes; exits non-zero (AbuseFailed) when the vehicle crashed, hung,
logged a handler exception or could not fly afterwards. Never asserts on time.

The vehicle is `sitl run`'s (sitl_cli.bench_abuse_child: the composition root, built-in
autopilot, real UDP on 127.0.0.1 ephemeral ports) in a child process; the datagrams and the
pymavlink ground station (bench_abuse_client) are in this one.
"""

from __future__ import annotations

import logging
import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from .abuse_frames import HostileDatagrams, exclusions_text
from .bench_abuse_child import ErrorCount, spawn
from .bench_abuse_client import Client, rss_kb, takeoff_land
from .bench_link_child import udp_socket

WINDOW_BYTES = 100_000  # sent before waiting for a PING echo: fits the vehicle's 212 KB receive buffer
CHUNK = 20_000  # datagrams generated ahead of sending (generation is not timed)
HANG_S = 10.0  # no PING echo within this: the vehicle hung


class AbuseFailed(RuntimeError):
    """The vehicle did not come through (the bench's exit status)."""


def _results(codes: dict, enum: str) -> str:
    names = mavlink.enums[enum]
    parts = []
    for code, n in sorted(codes.items(), key=lambda kv: -kv[1]):
        name = names[int(code)].name.replace(enum + "_", "") if int(code) in names else str(code)
        parts.append(f"{name} {n:,}")
    return ", ".join(parts) or "none"


# ----------------------------------------------------------------------------- fuzz
def _fuzz_udp(gen: HostileDatagrams, n: int, vehicle: tuple[str, int], sync: Client) -> dict:
    """Send n datagrams to `vehicle` over UDP, a window at a time, each window closed by a PING
    echoed on `sync`'s socket (so none is dropped by a full receive buffer and the figure is
    the vehicle's rate). Returns what was sent and the timed seconds."""
    sock = udp_socket()
    port = sock.getsockname()[1]
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    sent = sent_bytes = windows = 0
    busy_s = 0.0
    ping_seq = 1000
    try:
        while sent < n:
            chunk = gen.batch(min(CHUNK, n - sent))
            i = 0
            while i < len(chunk):
                t0 = time.perf_counter()
                budget = 0
                while i < len(chunk) and (budget == 0 or budget + len(chunk[i]) + 1024 <= WINDOW_BYTES):
                    d = chunk[i]
                    budget += len(d) + 1024  # the kernel's own overhead per datagram, about
                    try:
                        sock.sendto(d, vehicle)
                    except OSError:
                        pass  # a hostile datagram the kernel will not send (never happens on loopback)
                    sent += 1
                    sent_bytes += len(d)
                    i += 1
                ping_seq = ping_seq + 1 if ping_seq < 2**32 - 1 else 1000
                if not sync.ping(ping_seq, HANG_S):
                    raise AbuseFailed(f"fuzz: the vehicle stopped answering after {sent:,} datagrams (no PING echo)")
                busy_s += time.perf_counter() - t0
                windows += 1
    finally:
        sock.close()
    return {"sent": sent, "sent_bytes": sent_bytes, "busy_s": busy_s, "windows": windows, "port": port}


def _fuzz_direct(gen: HostileDatagrams, n: int) -> dict:
    """The same datagrams straight into VehicleNode.datagram in this process (no sockets, no
    loop): the decoder's and handlers' own rate, for comparison with the UDP figure."""
    from sitl_runtime.builtin import build_vehicle
    from sitl_runtime.options import CONTROL_PERIOD_US, RunOptions

    v = build_vehicle(RunOptions(gcs_bind_port=0, api_bind_port=0, gcs=("127.0.0.1", 9), api=("127.0.0.1", 9)))
    quiet = logging.getLogger("firmware_bridge")
    level, errors = quiet.level, ErrorCount()
    quiet.setLevel(logging.ERROR)  # the refusals' warnings, a million of them, are not the figure
    quiet.addHandler(errors)
    try:
        v.node.links[0].remote = v.node.links[1].remote = None
        busy_s = 0.0
        done = 0
        t_us = 0
        while done < n:
            chunk = gen.batch(min(CHUNK, n - done))
            t0 = time.perf_counter()
            for k, d in enumerate(chunk):
                v.node.datagram(d, ("127.0.0.1", 40000), t_us, v.node.links[1])
                if k % 200 == 199:
                    v.node.flush()
            v.node.flush()
            busy_s += time.perf_counter() - t0
            done += len(chunk)
            t_us += CONTROL_PERIOD_US
        return {
            "sent": done,
            "busy_s": busy_s,
            "rx_count": v.node.rx_count,
            "rx_errors": v.node.rx_errors,
            "errors": errors.count,
            "first_errors": errors.first,
        }
    finally:
        quiet.setLevel(level)
        quiet.removeHandler(errors)
        v.close()


def bench_fuzz(
    datagrams: int = 1_000_000,
    seed: int = 1,
    speed: float | None = 1.0,
    flight_wall_s: float = 180.0,
    child_config: dict | None = None,
) -> dict:
    """A vehicle on the ground gets `datagrams` hostile datagrams, then flies (takeoff, land);
    child_config: more of bench_abuse_child's configuration (tests: raise_in)."""
    gen = HostileDatagrams(seed)
    child = spawn({"speed": speed, "seed": seed, **(child_config or {})})
    pid = child.proc.pid
    try:
        api = ("127.0.0.1", child.ports[0][1])
        client = Client(api)
        try:
            if not client.wait(lambda s: s.heartbeats > 0, 30.0):
                raise AbuseFailed("fuzz: no heartbeat from the vehicle before the fuzz")
            time.sleep(1.0)
            rss0 = rss_kb(pid)
            try:
                sent = _fuzz_udp(gen, datagrams, api, client)
            except AbuseFailed as e:
                code = child.proc.poll()
                gone = "" if code is None else f"; the vehicle process exited with {code}"
                raise AbuseFailed(f"{e}{gone}; its log ends:\n{child.log()[-2000:]}") from None
            rss1 = rss_kb(pid)
            alive = child.proc.poll() is None
            passed, stage = takeoff_land(client, 10.0, flight_wall_s) if alive else (False, "vehicle process gone")
            rss2 = rss_kb(pid)
        finally:
            client.close()
    finally:
        final = child.stop()
        log = child.log()
        child.close()
    return {
        **sent,
        "datagrams": datagrams,
        "seed": seed,
        "kinds": dict(gen.counts.kinds),
        "child": final,
        "exit_code": child.proc.returncode,
        "rss_kb": (rss0, rss1, rss2),
        "flight_passed": passed,
        "flight_stage": stage,
        "log_tail": [line for line in log.splitlines() if "ERROR" in line or "Traceback" in line][:5],
    }


def print_fuzz(datagrams: int, seed: int, speed: float | None = 1.0, direct: bool = False) -> dict:
    print(f"fuzz: {datagrams:,} hostile datagrams (seed {seed}) over UDP to a vehicle on the ground, then a flight")
    print("  not fuzzed (they legitimately change the flight; docs/abuse.md §2):")
    for line in exclusions_text():
        print(f"    {line}")
    r = bench_fuzz(datagrams, seed, speed)
    c = r["child"]
    rate = r["sent"] / r["busy_s"] if r["busy_s"] else float("nan")
    print(
        f"  sent {r['sent']:,} datagrams ({r['sent_bytes'] / 1e6:.1f} MB) in {r['busy_s']:.1f} s = "
        f"{rate:,.0f} datagrams/s ({r['windows']:,} windows, each closed by a PING echo)"
    )
    print("  kinds: " + ", ".join(f"{k} {v:,}" for k, v in sorted(r["kinds"].items(), key=lambda kv: -kv[1])))
    got = c.get("by_port", {}).get(str(r["port"]), 0)
    print(
        f"  vehicle took in {got:,} of them (lost on the way: {r['sent'] - got:,}); messages decoded "
        f"{c.get('rx_count', 0):,}, rejected as bad data {c.get('rx_errors', 0):,}"
    )
    print(f"  COMMAND_ACK results: {_results(c.get('command_acks', {}), 'MAV_RESULT')}")
    print(f"  ACCEPTED commands (with the flight after's): {_results(c.get('accepted', {}), 'MAV_CMD')}")
    print(f"  MISSION_ACK types: {_results(c.get('mission_acks', {}), 'MAV_MISSION_RESULT')}")
    print(f"  STATUSTEXT sent: {c.get('statustexts', 0):,}")
    errors = c.get("errors", -1)
    print(f"  handler exceptions (log records at ERROR and above): {errors}")
    for line in c.get("first_errors", []):
        print(f"    {line}")
    rss0, rss1, rss2 = r["rss_kb"]
    print(
        f"  RSS before {rss0 / 1024:.1f} MB, after the fuzz {rss1 / 1024:.1f} MB, after the flight {rss2 / 1024:.1f} MB"
    )
    print(
        f"  flight after (arm, takeoff to 10 m, land): {'passed' if r['flight_passed'] else 'FAILED'} "
        f"({r['flight_stage']})"
    )
    if direct:
        d = _fuzz_direct(HostileDatagrams(seed), datagrams)
        print(
            f"  for comparison, the same datagrams into VehicleNode.datagram in-process (no UDP, no loop): "
            f"{d['sent'] / d['busy_s']:,.0f} datagrams/s ({d['rx_count']:,} decoded, {d['rx_errors']:,} bad data, "
            f"{d['errors']} handler exceptions)"
        )
        errors += d["errors"]
    problems = []
    if r["exit_code"] not in (0, -15):
        problems.append(f"the vehicle process exited with {r['exit_code']}")
    if errors != 0:
        problems.append(f"{errors} handler exceptions")
    if not r["flight_passed"]:
        problems.append(f"the flight after failed ({r['flight_stage']})")
    print(f"  outcome: {'PASSED' if not problems else 'FAILED: ' + '; '.join(problems)}")
    if problems:
        raise AbuseFailed("; ".join(problems))
    return r

"""`sitl bench abuse`'s vehicle process (docs/abuse.md §4): `sitl run` (sitl_runtime.root.run,
built-in autopilot, real UDP) on ephemeral ports, with counters the benchmark reads at the end.

`python -m sitl_cli.bench_abuse_child CONFIG` prints {"ports": {index: [gcs, api]}} once built
and {"result": {...}} when stopped (SIGTERM): datagrams and bytes taken in, the node's
rx_count / rx_errors, COMMAND_ACK results and MISSION_ACK types sent, and every log record
at ERROR or above (a handler that raised is logged so: "handler for ... failed", "... dropped").
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections import Counter
from typing import Any

from . import bench_link_child
from .bench_link_child import Child, _emit


class ErrorCount(logging.Handler):
    """Counts records at ERROR and above; keeps the first few, tracebacks included."""

    def __init__(self, keep: int = 5):
        super().__init__(logging.ERROR)
        self.count = 0
        self.first: list[str] = []
        self.keep = keep
        self.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.first) < self.keep:
            self.first.append(self.format(record))


class Counters:
    """What one vehicle took in and refused, from wrappers on its node (the product is unchanged)."""

    def __init__(self, node: Any):
        self.node = node
        self.datagrams = 0
        self.bytes = 0
        self.by_port: Counter[int] = Counter()  # datagrams by the sender's port
        self.command_acks: Counter[int] = Counter()
        self.mission_acks: Counter[int] = Counter()
        self.accepted: Counter[int] = Counter()  # ACCEPTED COMMAND_ACKs by command
        self.statustexts = 0
        datagram, flush = node.datagram, node.flush

        def counted_datagram(data: bytes, addr: Any, t_us: int, link: Any = None) -> None:
            self.datagrams += 1
            self.bytes += len(data)
            self.by_port[addr[1]] += 1
            datagram(data, addr, t_us, link)

        def counted_flush() -> None:
            for msg, _ in node.ctx.outbox:
                kind = msg.get_type()
                if kind == "COMMAND_ACK":
                    self.command_acks[int(msg.result)] += 1
                    if msg.result == 0:
                        self.accepted[int(msg.command)] += 1
                elif kind == "MISSION_ACK":
                    self.mission_acks[int(msg.type)] += 1
                elif kind == "STATUSTEXT":
                    self.statustexts += 1
            flush()

        node.datagram, node.flush = counted_datagram, counted_flush

    def result(self) -> dict:
        return {
            "datagrams": self.datagrams,
            "bytes": self.bytes,
            "by_port": dict(self.by_port),
            "rx_count": self.node.rx_count,
            "rx_errors": self.node.rx_errors,
            "command_acks": dict(self.command_acks),
            "mission_acks": dict(self.mission_acks),
            "accepted": dict(self.accepted),
            "statustexts": self.statustexts,
        }


def child_main(config: dict) -> None:
    """One built-in vehicle through the composition root; remotes: gcs as configured, api none."""
    from sitl_runtime.options import RunOptions
    from sitl_runtime.root import run

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    errors = ErrorCount()
    logging.getLogger().addHandler(errors)
    opts = RunOptions(
        speed=config.get("speed", 1.0),
        gcs_bind_port=0,
        api_bind_port=0,
        seed=int(config.get("seed", 0)),
        scale_timeouts=True,
        processes=1,
    )
    gcs = tuple(config["gcs"]) if config.get("gcs") else None

    def setup(runner: Any) -> Any:
        v = runner.vehicles[0]
        v.node.links[0].remote = gcs
        v.node.links[1].remote = None
        counters = Counters(v.node)
        broken = config.get("raise_in")
        if broken:  # tests/test_abuse.py: a handler that raises must show in the counts

            def raising(msg: Any, peer: Any, t_us: int) -> None:
                raise RuntimeError(f"a deliberately broken {broken} handler")

            v.node.handlers.setdefault(broken, []).append(raising)
        _emit({"ports": {v.index: [link.local[1] for link in v.node.links]}})
        wall0 = time.monotonic()

        def finish() -> None:
            ap = v.autopilot.vehicle_status()
            _emit(
                {
                    "result": {
                        **counters.result(),
                        "errors": errors.count,
                        "first_errors": errors.first,
                        "sim_s": v.sim.t_us * 1e-6,
                        "wall_s": time.monotonic() - wall0,
                        "armed": bool(getattr(ap, "armed", False)),
                    }
                }
            )

        return finish

    run(opts, setup)


def spawn(config: dict, start_timeout_s: float = 120.0) -> Child:
    """Start the vehicle process and wait for its ports (bench_link_child.Child to stop and read it)."""
    return bench_link_child.spawn(config, start_timeout_s, module="sitl_cli.bench_abuse_child")


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--child":
        print("usage: sitl bench abuse (this module is the benchmark's own child process)", file=sys.stderr)
        sys.exit(2)
    child_main(json.loads(sys.argv[2]))

"""Test helpers for signing and MAVLink 1 (docs/signing.md): a real built-in vehicle in this
process on ephemeral loopback ports, stepped tick by tick, and raw-UDP pymavlink clients that
sign (or not) and speak MAVLink 2 (or 1).

The vehicle sends its broadcasts to the first client's port (its --gcs), so that client also
hears heartbeats and streams; any client gets the answers to what it sent (the vehicle answers
the address a request came from). Everything runs in simulated time that the test advances with
`Bench.pump`; loopback UDP delivers before the next tick reads.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from firmware_bridge.mavlink.signing import key_from_passphrase, wall_timestamp
from sitl_runtime.builtin import BuiltinVehicle, build_vehicle
from sitl_runtime.options import CONTROL_PERIOD_US, RunOptions

PASSPHRASE = "correct horse battery staple"
KEY = key_from_passphrase(PASSPHRASE)
OTHER_KEY = key_from_passphrase("not the vehicle's passphrase")
FORCE = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm without pre-arm checks


def free_udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


class Client:
    """A ground station on its own UDP socket: every frame it sends is packed by pymavlink, signed
    with `key` when given; its decoder checks our signatures with `key` and, without
    `allow_unsigned`, refuses every unsigned frame (so what it receives verified)."""

    def __init__(
        self,
        vehicle_addr: tuple[str, int],
        *,
        key: bytes | None = None,
        v1: bool = False,
        sysid: int = 255,
        compid: int = 190,
        allow_unsigned: bool = False,
        sock: socket.socket | None = None,
    ):
        self.sock = sock or free_udp_socket()
        self.addr = self.sock.getsockname()
        self.vehicle_addr = vehicle_addr
        dialect: Any = mavlink1 if v1 else mavlink2
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.dec = dialect.MAVLink(None)
        self.dec.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.timestamp = wall_timestamp()
            self.mav.signing.sign_outgoing = True
            self.dec.signing.secret_key = key
            self.dec.signing.timestamp = wall_timestamp()
            if allow_unsigned:
                self.dec.signing.allow_unsigned_callback = lambda mav, msg_id: True
        self.msgs: list[Any] = []
        self.frames: list[bytes] = []  # every datagram received, raw
        self.heard_from: tuple[str, int] | None = None  # where the last datagram came from
        self.bad = 0

    def send(self, msg: Any) -> bytes:
        frame = msg.pack(self.mav)
        self.sock.sendto(frame, self.vehicle_addr)
        return frame

    def send_raw(self, frame: bytes) -> None:
        self.sock.sendto(frame, self.vehicle_addr)

    def arm(self, arm: bool = True) -> bytes:
        return self.send(self.mav.command_long_encode(1, 1, 400, 0, 1 if arm else 0, FORCE, 0, 0, 0, 0, 0))

    def drain(self) -> None:
        while True:
            try:
                data, self.heard_from = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.frames.append(data)
            for m in self.dec.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    self.bad += 1
                else:
                    self.msgs.append(m)

    def take(self, kind: str) -> list[Any]:
        """The messages of type `kind` received so far, removed from the list."""
        self.drain()
        found = [m for m in self.msgs if m.get_type() == kind]
        self.msgs = [m for m in self.msgs if m.get_type() != kind]
        return found

    def close(self) -> None:
        self.sock.close()


class Bench:
    """One built-in vehicle (sysid 1) on ephemeral ports whose broadcasts go to `gcs`'s socket."""

    def __init__(
        self,
        tmp_path: Path,
        *,
        key_file: Path | None = None,
        state_dir: Path | None = None,
        gcs: tuple[str, int] | None = None,
    ):
        """gcs: where the vehicle broadcasts (default: a socket of ours that `client()` hands out)."""
        self.gcs_sock: socket.socket | None = free_udp_socket() if gcs is None else None
        self._api_sink = free_udp_socket()  # the API link's remote: a port nobody reads, never 14540
        opts = RunOptions(
            gcs=gcs or self.gcs_sock.getsockname(),
            api=self._api_sink.getsockname(),
            gcs_bind_port=0,
            api_bind_port=0,
            noise=False,
            estimator="truth",
            speed=None,
            state_dir=state_dir,
            signing_key_file=key_file,
        )
        self.vehicle: BuiltinVehicle = build_vehicle(opts, 0)
        self.node = self.vehicle.node
        self.addr = self.node.links[0].local
        self._steps = CONTROL_PERIOD_US // self.vehicle.sim.physics_dt_us

    def client(self, **kw: Any) -> Client:
        """A client on the socket the vehicle broadcasts to (the first one only) or its own."""
        sock, self.gcs_sock = self.gcs_sock, None
        return Client(self.addr, sock=sock, **kw)

    def run_in_background(self, stop: threading.Event) -> threading.Thread:
        """Fly on a thread at about real time until `stop` is set (for clients in other processes)."""

        def loop() -> None:
            period_s = CONTROL_PERIOD_US / 1e6
            next_s = time.monotonic()
            while not stop.is_set():
                self.pump(1)
                next_s += period_s
                time.sleep(max(0.0, next_s - time.monotonic()))

        t = threading.Thread(target=loop, daemon=True, name="vehicle")
        t.start()
        return t

    def pump(self, ticks: int = 5) -> None:
        v = self.vehicle
        for _ in range(ticks):
            v.node.poll(v.sim.t_us)
            v.node.flush()
            for _ in range(self._steps):
                v.sim.step()
            v.node.tick(v.sim.t_us)

    @property
    def armed(self) -> bool:
        return self.vehicle.autopilot.vehicle_status().armed

    def close(self) -> None:
        self.vehicle.close()
        self._api_sink.close()
        if self.gcs_sock is not None:
            self.gcs_sock.close()


def key_file(tmp_path: Path, text: str = PASSPHRASE + "\n") -> Path:
    path = tmp_path / "signing.pass"
    path.write_text(text, encoding="utf-8")
    return path

"""End-to-end helpers: a real `sitl run` subprocess and a raw-pymavlink ground station on UDP.

`VehicleProcess` starts ``python -m sitl_cli.main run`` on free loopback ports with its
stderr (the vehicle's log) in a temporary file, and always stops it (SIGTERM, then kill).
`Gcs` is the ground-station side as QGroundControl has it: one UDP socket bound to the
port the vehicle sends to, the vehicle's address learned from its first datagram, every
frame MAVLink 2 from sysid 255 / compid 190, a HEARTBEAT every second. A receiver thread
decodes everything the vehicle sends (pymavlink ``parse_buffer``) into a list that the
test waits on with bounded timeouts (wall-clock seconds: QGC's timeouts are wall time).
"""

from __future__ import annotations

import math
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from firmware_bridge.autopilot.modes import Mode

ROOT = Path(__file__).resolve().parents[1]
NAN = float("nan")
OTHER_SYSTEM = 42  # a system id no test vehicle has: messages to it must change nothing
SPEED = 4  # the vehicle runs at 4x real time: its 1 Hz streams arrive at 4 Hz

# PX4 custom modes (main << 16 | sub << 24), from the product's one mode table
MANUAL, ALTITUDE, POSITION = Mode.MANUAL.custom_mode, Mode.ALTCTL.custom_mode, Mode.POSCTL.custom_mode
TAKEOFF, HOLD, MISSION = Mode.AUTO_TAKEOFF.custom_mode, Mode.AUTO_LOITER.custom_mode, Mode.AUTO_MISSION.custom_mode
RETURN, LAND = Mode.AUTO_RTL.custom_mode, Mode.AUTO_LAND.custom_mode
OFFBOARD, STABILIZED = Mode.OFFBOARD.custom_mode, Mode.STABILIZED.custom_mode
# every custom mode PX4 may report: the simulator's, and AUTO follow-target, precision land and VTOL
# takeoff (sub modes 7, 8, 9), which it does not fly
PX4_MODES = {m.custom_mode for m in Mode} | {(4 << 16) | (sub << 24) for sub in (7, 8, 9)}
ON_GROUND, IN_AIR, TAKING_OFF, LANDING = 1, 2, 3, 4  # MAV_LANDED_STATE
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

PROTOCOL_VERSION_ID, PROTOCOL_VERSION_CRC_EXTRA = 300, 217  # not in pymavlink's common dialect


class ProtocolVersion:
    """A decoded PROTOCOL_VERSION (300) frame."""

    def __init__(self, src: tuple[int, int], payload: bytes):
        self._src = src
        self.version, self.min_version, self.max_version = struct.unpack_from("<HHH", payload.ljust(22, b"\0"))

    def get_type(self) -> str:
        return "PROTOCOL_VERSION"

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class VehicleProcess:
    """`sitl run` on free ports; `gcs_sock` is already bound to the port it sends telemetry to."""

    def __init__(self, *extra: str, speed: int = SPEED):
        # pick the ground-station port by binding it (and keep it: no race with other tests)
        self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.gcs_sock.bind(("127.0.0.1", 0))
        self.gcs_port = self.gcs_sock.getsockname()[1]
        self.api_port = free_port()
        self._stderr = tempfile.NamedTemporaryFile(prefix="sitl-e2e-", suffix=".log", delete=False)
        self._stdout = tempfile.NamedTemporaryFile(prefix="sitl-e2e-", suffix=".out", delete=False)
        self.args = [
            sys.executable,
            "-m",
            "sitl_cli.main",
            "run",
            "--gcs",
            f"127.0.0.1:{self.gcs_port}",
            "--api",
            f"127.0.0.1:{self.api_port}",
            "--speed",
            str(speed),
            "--bind-ports",
            "0",  # any free local ports: a vehicle left running elsewhere does not take ours
            *extra,
        ]
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            self.args,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=self._stdout,
            stderr=self._stderr,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    @property
    def log_path(self) -> str:
        return self._stderr.name

    def log(self) -> str:
        with open(self._stderr.name, encoding="utf-8", errors="replace") as f:
            return f.read()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int | None:
        """SIGTERM, then kill; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.gcs_sock.close()
        return self.proc.returncode

    def cleanup(self) -> None:
        """Delete the log files (kept, and their paths printed, when SITL_E2E_KEEP_LOGS is set)."""
        if os.environ.get("SITL_E2E_KEEP_LOGS"):
            print(f"vehicle log kept: {self._stderr.name}")
            return
        for f in (self._stderr, self._stdout):
            f.close()
            try:
                os.unlink(f.name)
            except OSError:
                pass


Pred = Callable[[Any], bool]


def is_(kind: str, **fields: Any) -> Pred:
    """A predicate: message type `kind` whose fields equal `fields`."""

    def pred(m: Any) -> bool:
        return m.get_type() == kind and all(getattr(m, k, None) == v for k, v in fields.items())

    pred.__name__ = f"{kind}({', '.join(f'{k}={v}' for k, v in fields.items())})"
    return pred


class Gcs:
    """A QGroundControl-like ground station on the socket the vehicle sends to."""

    def __init__(self, sock: socket.socket, sysid: int = 255, compid: int = 190):
        self.sock = sock
        self.sock.settimeout(0.2)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._send_lock = threading.Lock()
        self.cond = threading.Condition()
        self.msgs: list[tuple[float, Any]] = []  # (monotonic s, message) in arrival order
        self.last: dict[str, Any] = {}
        self.vehicle: tuple[str, int] | None = None
        self.sysid: int | None = None  # V, from the first heartbeat
        self.v1_frames = 0
        self.bad_frames = 0
        self.foreign: list[str] = []  # messages from another sysid / compid than (V, 1)
        self.heartbeats_on = threading.Event()
        self.heartbeats_on.set()
        self.heartbeats_sent = 0
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._rx_loop, daemon=True, name="gcs-rx"),
            threading.Thread(target=self._heartbeat_loop, daemon=True, name="gcs-hb"),
        ]
        for t in self._threads:
            t.start()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)

    # ------------------------------------------------------------------ receiving
    def _decode(self, data: bytes, dec: mavlink.MAVLink) -> list[Any]:
        if len(data) >= 12 and data[0] == 0xFD and data[7] | data[8] << 8 | data[9] << 16 == PROTOCOL_VERSION_ID:
            n = data[1]
            crc = x25crc(data[1 : 10 + n])
            crc.accumulate(struct.pack("B", PROTOCOL_VERSION_CRC_EXTRA))
            if len(data) >= 12 + n and struct.unpack_from("<H", data, 10 + n)[0] == crc.crc:
                return [ProtocolVersion((data[5], data[6]), data[10 : 10 + n])]
            self.bad_frames += 1
            return []
        dec.buf, dec.buf_index = bytearray(), 0
        dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            return dec.parse_buffer(data) or []
        except Exception:
            self.bad_frames += 1
            return []

    def _rx_loop(self) -> None:
        dec = mavlink.MAVLink(None)
        dec.robust_parsing = True
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            now = time.monotonic()
            if self.vehicle is None:
                self.vehicle = addr  # QGC learns the vehicle from its first datagram
            out = []
            for m in self._decode(data, dec):
                kind = m.get_type()
                if kind == "BAD_DATA":
                    self.bad_frames += 1
                    continue
                if kind != "PROTOCOL_VERSION":
                    buf = m.get_msgbuf()
                    if buf and buf[0] != 0xFD:
                        self.v1_frames += 1
                if kind == "HEARTBEAT" and self.sysid is None and m.get_srcComponent() == 1:
                    self.sysid = m.get_srcSystem()
                if m.get_srcComponent() != 1 or self.sysid not in (None, m.get_srcSystem()):
                    self.foreign.append(f"{kind} from {m.get_srcSystem()}/{m.get_srcComponent()}")
                out.append((now, m))
            if out:
                with self.cond:
                    self.msgs.extend(out)
                    for _, m in out:
                        self.last[m.get_type()] = m
                    self.cond.notify_all()

    def mark(self) -> int:
        with self.cond:
            return len(self.msgs)

    def wait(self, pred: Pred, timeout: float, since: int | None = None, what: str | None = None) -> Any:
        """The first message from `since` (an index from mark(); default now) matching pred,
        within timeout wall seconds; AssertionError otherwise."""
        return self.wait_t(pred, timeout, since, what)[0]

    def wait_t(
        self, pred: Pred, timeout: float, since: int | None = None, what: str | None = None
    ) -> tuple[Any, float, int]:
        """As wait, with the arrival time and the index just after the message."""
        deadline = time.monotonic() + timeout
        with self.cond:
            i = len(self.msgs) if since is None else since
            while True:
                while i < len(self.msgs):
                    t, m = self.msgs[i]
                    i += 1
                    if pred(m):
                        return m, t, i
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {what or getattr(pred, '__name__', 'message')} within {timeout:g} s")
                self.cond.wait(left)

    def collect(self, since: int, until: int | None = None) -> list[Any]:
        with self.cond:
            return [m for _, m in self.msgs[since:until]]

    def no_message(self, pred: Pred, seconds: float, since: int | None = None) -> bool:
        """True if nothing matching pred arrives within `seconds`."""
        try:
            self.wait(pred, seconds, since)
        except AssertionError:
            return True
        return False

    def wait_vehicle(self, timeout: float) -> None:
        self.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
            timeout,
            since=0,
            what="first vehicle HEARTBEAT",
        )

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any) -> None:
        assert self.vehicle is not None, "vehicle address not known yet"
        with self._send_lock:
            frame = msg.pack(self.mav)
            self.sock.sendto(frame, self.vehicle)

    def send_heartbeat(self) -> None:
        self.send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 192, 0, mavlink.MAV_STATE_ACTIVE
            )
        )
        self.heartbeats_sent += 1

    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            if self.vehicle is not None and self.heartbeats_on.is_set():
                try:
                    self.send_heartbeat()
                except OSError:
                    pass
            self._stop.wait(1.0)

    # ------------------------------------------------------------------ commands
    @property
    def V(self) -> int:
        assert self.sysid is not None
        return self.sysid

    def command_long(
        self, command: int, *params: float, timeout: float = 1.2, tries: int = 1, target: tuple[int, int] | None = None
    ) -> Any:
        """COMMAND_LONG to (V, 1); the COMMAND_ACK from compid 1 for `command` (QGC's match) within
        `timeout` per transmission, resent up to `tries` with confirmation 0, 1, 2."""
        p = list(params) + [0.0] * (7 - len(params))
        ts, tc = target or (self.V, 1)
        for confirmation in range(tries):
            since = self.mark()
            self.send(self.mav.command_long_encode(ts, tc, command, confirmation, *p))
            try:
                return self.wait(self._ack_for(command), timeout, since)
            except AssertionError:
                if confirmation == tries - 1:
                    raise AssertionError(f"no COMMAND_ACK({command}) within {timeout:g} s x {tries}") from None
        raise AssertionError("unreachable")

    def command_int(
        self,
        command: int,
        frame: int,
        p1: float,
        p2: float,
        p3: float,
        p4: float,
        x: int,
        y: int,
        z: float,
        timeout: float = 1.2,
    ) -> Any:
        since = self.mark()
        self.send(self.mav.command_int_encode(self.V, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z))
        return self.wait(self._ack_for(command), timeout, since)

    def _ack_for(self, command: int) -> Pred:
        def pred(m: Any) -> bool:
            return m.get_type() == "COMMAND_ACK" and m.command == command and m.get_srcComponent() == 1

        pred.__name__ = f"COMMAND_ACK({command})"
        return pred

    def request_message(self, msg_id: int, p2: float = 0.0, timeout: float = 1.2) -> tuple[Any, Any]:
        """QGC's RequestMessageCoordinator: REQUEST_MESSAGE(msg_id), up to 3 transmissions; the
        ACK and (when ACCEPTED) the message, no later than 1 s after the ACK. Returns (ack, msg)."""
        wanted = (
            mavlink.mavlink_map[msg_id].msgname
            if msg_id in mavlink.mavlink_map
            else ("PROTOCOL_VERSION" if msg_id == PROTOCOL_VERSION_ID else None)
        )
        since = self.mark()
        ack = self.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id, p2, timeout=timeout, tries=3)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            return ack, None
        msg = self.wait(
            lambda m: m.get_type() == wanted and m.get_srcComponent() == 1, 1.0, since, what=f"{wanted} after its ACK"
        )
        return ack, msg

    def set_mode(self, custom_mode: int, timeout: float = 1.3, tries: int = 3) -> float:
        """QGC's _setFlightModeAndValidate: SET_MODE, confirmed by the heartbeat within 1.3 s per
        try, 3 tries. Returns the seconds it took."""
        t0 = time.monotonic()
        for _ in range(tries):
            hb = self.last.get("HEARTBEAT")
            base = ((hb.base_mode if hb else 0) & ~1) | 1
            since = self.mark()
            self.send(self.mav.set_mode_encode(self.V, base, custom_mode))
            try:
                self.wait(
                    lambda m: (
                        m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.custom_mode == custom_mode
                    ),
                    timeout,
                    since,
                )
                return time.monotonic() - t0
            except AssertionError:
                continue
        raise AssertionError(f"heartbeat never showed mode {custom_mode:#x} ({tries} x {timeout} s)")

    # ------------------------------------------------------------------ state
    def heartbeat(self) -> Any:
        return self.last["HEARTBEAT"]

    def armed(self) -> bool:
        return bool(self.heartbeat().base_mode & SAFETY_ARMED)

    def mode(self) -> int:
        return self.heartbeat().custom_mode

    def position(self) -> Any:
        return self.last["GLOBAL_POSITION_INT"]

    def rel_alt(self) -> float:
        return self.position().relative_alt / 1000.0

    def amsl(self) -> float:
        return self.position().alt / 1000.0

    def landed_state(self) -> int:
        return self.last["EXTENDED_SYS_STATE"].landed_state

    def summary(self) -> str:
        """The latest state, for failure messages."""
        out = []
        hb, p, e = self.last.get("HEARTBEAT"), self.last.get("GLOBAL_POSITION_INT"), self.last.get("EXTENDED_SYS_STATE")
        if hb is not None:
            out.append(f"mode {hb.custom_mode:#x} armed {bool(hb.base_mode & SAFETY_ARMED)}")
        if p is not None:
            out.append(f"lat {p.lat} lon {p.lon} rel_alt {p.relative_alt / 1000:.2f} m")
        if e is not None:
            out.append(f"landed_state {e.landed_state}")
        texts = [m.text for _, m in self.msgs[-3000:] if m.get_type() == "STATUSTEXT"]
        if texts:
            out.append(f"last texts {texts[-5:]}")
        return "; ".join(out)

    def wait_until(self, cond: Callable[[], bool], timeout: float, what: str, poll: float = 0.05) -> float:
        """Poll cond() (on the latest telemetry) until true; returns the seconds it took."""
        t0 = time.monotonic()
        while True:
            try:
                if cond():
                    return time.monotonic() - t0
            except KeyError:
                pass
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"{what}: not within {timeout:g} s ({self.summary()})")
            time.sleep(poll)


def offset_deg(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """lat/lon moved by north/east metres (flat Earth: fine over tens of metres)."""
    r = 6378137.0
    return lat + math.degrees(north_m / r), lon + math.degrees(east_m / (r * math.cos(math.radians(lat))))


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    r = 6378137.0
    dn = math.radians(lat2 - lat1) * r
    de = math.radians(lon2 - lon1) * r * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


def param_raw(msg: Any) -> bytes:
    """The 4 bytes of a PARAM_VALUE's param_value as sent (byte-wise INT32 survives no float)."""
    buf = bytes(msg.get_msgbuf())
    header = 10 if buf[0] == 0xFD else 6
    return buf[header : header + 4].ljust(4, b"\0")


def param_decoded(msg: Any) -> int | float:
    raw = param_raw(msg)
    if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", raw)[0]
    return struct.unpack("<f", raw)[0]


def int32_as_float(v: int) -> float:
    return struct.unpack("<f", struct.pack("<i", v))[0]


def running_vehicle():
    """Body of a module fixture: a vehicle that runs for the module, then stops cleanly with
    no traceback in its log (so a crash on bad input fails the module's tests)."""
    v = VehicleProcess()
    yield v
    code = v.stop()
    log = v.log()
    v.cleanup()
    assert "Traceback" not in log, log[-4000:]
    assert code in (0, -15), f"vehicle exited with {code}\n{log[-2000:]}"


def connected_gcs(vehicle: VehicleProcess) -> Iterator[Gcs]:
    """Body of a module fixture: a `Gcs` connected to `vehicle` (its heartbeat seen, ours going
    out, position and home known), with an empty `state` for facts learned by earlier tests."""
    g = Gcs(vehicle.gcs_sock)
    g.wait_vehicle(timeout=15.0)
    g.send_heartbeat()
    g.wait_until(lambda: g.last["GLOBAL_POSITION_INT"].lat != 0 and "HOME_POSITION" in g.last, 20, "position and home")
    g.state = {}
    yield g
    g.close()

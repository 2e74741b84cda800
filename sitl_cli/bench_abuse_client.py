"""The pymavlink client of `sitl bench abuse` (docs/abuse.md §4): a ground station on a real UDP
socket that arms, takes off, flies a mission, lands and probes commands, as a user would.

Only the message ids it follows are decoded (read from the frame header first): the vehicle
sends every frame as its own datagram, and at --speed max its telemetry outruns a decoder
that parses everything. Wall-clock timeouts throughout; altitudes are metres above home.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .bench_link_child import udp_socket

GCS_SYSID, GCS_COMPID = 245, 190  # as MAVSDK's ground station
FOLLOWED = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_PING,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
}
# asked for again at the default rate before a flight (a fuzzed SET_MESSAGE_INTERVAL may have stopped them)
NEEDED_STREAMS = (
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
)


def msg_id(frame: bytes) -> int:
    """Message id from a raw MAVLink frame's header; -1 if it is not one."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return -1


@dataclass
class Seen:
    """The vehicle as last heard."""

    armed: bool = False
    custom_mode: int = 0
    rel_alt_m: float = float("nan")
    alt_amsl_m: float = float("nan")
    landed_state: int = 0
    time_boot_ms: int = 0
    mission_current: int = -1
    reached: int = -1
    reached_count: int = 0
    heartbeats: int = 0


class Client:
    """A ground station on its own socket, talking to the vehicle at `vehicle` (host, port)."""

    def __init__(self, vehicle: tuple[str, int], heartbeat_s: float = 1.0):
        self.vehicle = vehicle
        self.sock = udp_socket(timeout=0.2, rcvbuf=1 << 22)
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.seen = Seen()
        self.acks: deque[tuple[float, Any]] = deque(maxlen=1000)
        self.mission_msgs: deque[Any] = deque(maxlen=1000)
        self.pings: dict[int, float] = {}
        self.statustext: deque[str] = deque(maxlen=50)
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._rx = threading.Thread(target=self._receive, daemon=True)
        self._rx.start()
        self._hb = threading.Thread(target=self._heartbeats, args=(heartbeat_s,), daemon=True)
        self._hb.start()

    # ------------------------------------------------------------------ plumbing
    def send(self, msg: Any) -> None:
        with self._send_lock:
            frame = msg.pack(self.mav)
        try:
            self.sock.sendto(frame, self.vehicle)
        except OSError:
            pass  # a full buffer or ICMP error: the protocol retries

    def _heartbeats(self, period_s: float) -> None:
        while not self._stop.is_set():
            self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
            self._stop.wait(period_s)

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                return
            if msg_id(data) not in FOLLOWED:
                continue
            p = self._parser
            p.buf, p.buf_index, p.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = p.parse_buffer(data) or []
            except Exception:
                continue
            now = time.perf_counter()
            for m in msgs:
                if m.get_type() != "BAD_DATA" and m.get_srcSystem() == 1:
                    self._take(m, now)

    def _take(self, m: Any, now: float) -> None:
        s, kind = self.seen, m.get_type()
        with self._lock:
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                s.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                s.custom_mode = m.custom_mode
                s.heartbeats += 1
            elif kind == "GLOBAL_POSITION_INT":
                s.rel_alt_m = m.relative_alt * 1e-3
                s.alt_amsl_m = m.alt * 1e-3
                s.time_boot_ms = m.time_boot_ms
            elif kind == "SYSTEM_TIME":
                s.time_boot_ms = max(s.time_boot_ms, m.time_boot_ms)
            elif kind == "EXTENDED_SYS_STATE":
                s.landed_state = m.landed_state
            elif kind == "COMMAND_ACK":
                self.acks.append((now, m))
            elif kind == "PING":
                self.pings[m.seq] = now
            elif kind == "MISSION_CURRENT":
                s.mission_current = m.seq
            elif kind == "MISSION_ITEM_REACHED":  # repeated with the next MISSION_CURRENTs: count changes
                s.reached_count += m.seq != s.reached
                s.reached = m.seq
            elif kind.startswith("MISSION_"):
                self.mission_msgs.append(m)
            elif kind == "STATUSTEXT":
                self.statustext.append(m.text)

    def close(self) -> None:
        self._stop.set()
        self._rx.join(2.0)
        self._hb.join(2.0)
        self.sock.close()

    # ------------------------------------------------------------------ waiting
    def wait(self, cond: Callable[[Seen], bool], timeout_s: float, poll_s: float = 0.02) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                if cond(self.seen):
                    return True
            time.sleep(poll_s)
        return False

    def ping(self, seq: int, timeout_s: float) -> bool:
        """PING request (target 0/0) and wait for its echo: everything sent before it has been read."""
        self.pings.pop(seq, None)
        self.send(self.mav.ping_encode(int(time.time() * 1e6), seq, 0, 0))
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if seq in self.pings:
                return True
            time.sleep(0.0002)
        return False

    def command(self, cmd: int, *params: float, timeout_s: float = 2.0, retries: int = 3) -> int | None:
        """COMMAND_LONG to the vehicle; its COMMAND_ACK result, or None (no answer)."""
        p = list(params) + [0.0] * (7 - len(params))
        t0 = time.perf_counter()  # a late ACK of an earlier try counts too
        for attempt in range(retries):
            self.send(self.mav.command_long_encode(1, 1, cmd, attempt, *p))
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                with self._lock:
                    for t, ack in self.acks:
                        if t >= t0 and ack.command == cmd and ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                            return int(ack.result)
                time.sleep(0.002)
        return None

    # ------------------------------------------------------------------ flights
    def restore_streams(self) -> None:
        for mid in NEEDED_STREAMS:
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0)  # 0: the default rate

    def arm(self, timeout_s: float = 60.0) -> bool:
        """Arm, retried while the vehicle is not ready (estimator, GPS)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED:
                return True
            time.sleep(0.5)
        return False

    def upload_mission(self, items: Sequence[Any], timeout_s: float = 20.0) -> int | None:
        """The mission protocol as a ground station: MISSION_COUNT, then every item asked for;
        the MISSION_ACK type (0 accepted) or None."""
        self.mission_msgs.clear()
        self.send(self.mav.mission_count_encode(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION))
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            while self.mission_msgs:
                m = self.mission_msgs.popleft()
                kind = m.get_type()
                if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and 0 <= m.seq < len(items):
                    self.send(items[m.seq])
                elif kind == "MISSION_ACK":
                    return int(m.type)
            time.sleep(0.002)
        return None

    def mission_item(self, seq: int, command: int, lat: float, lon: float, alt_m: float, p1: float = 0, p2: float = 0):
        return self.mav.mission_item_int_encode(
            1,
            1,
            seq,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command,
            0,
            1,
            p1,
            p2,
            0,
            float("nan"),
            round(lat * 1e7),
            round(lon * 1e7),
            alt_m,
            mavlink.MAV_MISSION_TYPE_MISSION,
        )


def takeoff_land(client: Client, alt_m: float = 10.0, wall_s: float = 120.0) -> tuple[bool, str]:
    """Arm, take off to alt_m, land, wait for the disarm: (passed, the stage reached)."""
    client.restore_streams()
    if not client.wait(lambda s: s.heartbeats > 0, 10.0):
        return False, "no heartbeat"
    if not client.arm(min(60.0, wall_s)):
        return False, "arm refused"
    if not client.wait(lambda s: math.isfinite(s.alt_amsl_m), 10.0):
        return False, "no position"
    home_amsl_m = client.seen.alt_amsl_m - client.seen.rel_alt_m  # NAV_TAKEOFF's param7 is AMSL
    nan = float("nan")
    if client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home_amsl_m + alt_m) != 0:
        return False, "takeoff refused"
    if not client.wait(lambda s: s.rel_alt_m > alt_m - 1.0, wall_s):
        return False, f"did not reach {alt_m - 1:g} m (at {client.seen.rel_alt_m:.1f} m)"
    if client.command(mavlink.MAV_CMD_NAV_LAND) != 0:
        return False, "land refused"
    if not client.wait(lambda s: not s.armed, wall_s):
        return False, f"did not land and disarm (at {client.seen.rel_alt_m:.1f} m)"
    return True, "landed and disarmed"


def rss_kb(pid: int) -> int:
    """Resident set size of a process, kB (/proc/PID/status VmRSS); 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0

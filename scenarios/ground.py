"""The scenario's ground station: a pymavlink UDP client with a live view and a flight record.

What is decoded (docs/speed.md §8, "The scenario library"): a datagram's frame header is read
(msgid, component), and pymavlink decodes at once only the kinds whose every message
counts: the record's (RECORD_KINDS) and the replies the steps wait for in the inbox
(INBOX_KINDS, plus what a step asks for with `watch`). The others (most of the telemetry:
IMU, attitude, local position at 10-50 Hz) are kept undecoded as the latest of their kind in
the live view, and pymavlink decodes one when a step reads it. What a step sees is the same
either way; the vehicle's ~130 messages per simulated second cost ~15 decodes.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.modes import Mode

HEARTBEAT_PERIOD_US = 1_000_000
STATUSTEXT_CHUNK = 50  # bytes: a shorter chunk ends a chunked STATUSTEXT
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MODE_NAMES = {m.custom_mode: m.short_name for m in Mode}  # HEARTBEAT custom_mode -> scenario mode name
RECORD_KINDS = frozenset({"HEARTBEAT", "STATUSTEXT", "MISSION_CURRENT"})  # the flight record reads each one
# what the client's steps wait for in the inbox (scenarios.client, steps/mission.py)
INBOX_KINDS = frozenset({"COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"})
KIND_NAMES = {msg_id: cls.msgname for msg_id, cls in mavlink.mavlink_map.items()}  # msgid -> message name
VEHICLE_COMPID = 1  # the autopilot's component: the only one the ground station listens to
_V1, _V2, _SIGNED = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2, mavlink.MAVLINK_IFLAG_SIGNED
_V1_MIN, _V2_MIN = mavlink.HEADER_LEN_V1 + 2, mavlink.HEADER_LEN_V2 + 2  # header and CRC: a frame's bytes but payload
_SIGNATURE = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN


def frame_header(data: bytes) -> tuple[int, int] | None:
    """(msgid, compid) of a datagram that is one whole MAVLink frame pymavlink would take, read from
    its header alone; None for anything else (several frames, a bad header: pymavlink parses those)."""
    n = len(data)
    if n >= _V2_MIN and data[0] == _V2:
        flags = data[2]
        end = _V2_MIN + data[1]
        if flags == _SIGNED:
            end += _SIGNATURE
        elif flags:
            return None
        return (data[7] | data[8] << 8 | data[9] << 16, data[6]) if end == n else None
    if n >= _V1_MIN and data[0] == _V1:
        return (data[5], data[4]) if _V1_MIN + data[1] == n else None
    return None


class LiveView(Mapping[str, Any]):
    """The latest message of each kind, as a read-only mapping by message name; a kind that came
    in undecoded (`put_frame`) is decoded by pymavlink when first read."""

    def __init__(self) -> None:
        self._latest: dict[str, Any] = {}  # name -> message, or the bytes of its frame
        self._dec = mavlink.MAVLink(None)
        self._dec.robust_parsing = True

    def put(self, kind: str, msg: Any) -> None:
        self._latest[kind] = msg

    def put_frame(self, kind: str, frame: bytes) -> None:
        self._latest[kind] = frame

    def get(self, kind: str, default: Any = None) -> Any:
        m = self._latest.get(kind)
        if type(m) is bytes:
            m = self._decode(kind, m)
        return default if m is None else m

    def _decode(self, kind: str, frame: bytes) -> Any:
        dec = self._dec
        dec.buf, dec.buf_index = bytearray(), 0
        dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = dec.parse_buffer(frame) or []
        except Exception:
            msgs = []
        m = msgs[0] if msgs and msgs[0].get_type() == kind else None
        if m is None:  # a frame pymavlink refuses (bad CRC) was never a message of the live view
            del self._latest[kind]
        else:
            self._latest[kind] = m
        return m

    def __getitem__(self, kind: str) -> Any:
        m = self.get(kind)
        if m is None:
            raise KeyError(kind)
        return m

    def __contains__(self, kind: object) -> bool:
        return isinstance(kind, str) and self.get(kind) is not None

    def __iter__(self) -> Iterator[str]:
        return iter([k for k in list(self._latest) if k in self])

    def __len__(self) -> int:
        return sum(1 for _ in self)


class GroundStation:
    """The scenario's MAVLink client on its own UDP socket (sysid 255, compid 190).

    Two views of what the vehicle sends: the live one (`last`, `inbox`: what the steps act
    on) and the flight record (`modes`, `statustexts`, `mission_complete_t`: what the
    expectations judge after the flight, as a telemetry log would hold it). With the link
    cut (`cut`) nothing is sent and the live view freezes; the record goes on. The inbox
    holds the kinds steps wait for (INBOX_KINDS and those `watch`ed), in order of arrival.
    """

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        # asked each tick whether anything came: most ticks nothing did, and a poll that says so
        # costs less than a recvfrom that raises BlockingIOError
        self._poll = select.poll()
        self._poll.register(self.sock, select.POLLIN)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.dec = mavlink.MAVLink(None)
        self.dec.robust_parsing = True
        self.vehicle: tuple[str, int] | None = None
        self.last = LiveView()
        self.inbox: list[Any] = []  # messages of the inbox kinds since the current step last looked
        self.inbox_kinds = set(INBOX_KINDS)
        self._decoded = RECORD_KINDS | self.inbox_kinds  # the kinds decoded on arrival
        self.modes: list[str] = []
        self.statustexts: list[tuple[float, str]] = []
        self.mode_changes: list[tuple[float, str]] = []  # (t_s, mode) of the record, repeats collapsed
        self.mission_complete_t: float | None = None  # the record's
        self.mission_complete_live = False  # the live view's
        self.cut = False
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self.t_us = 0  # simulated time of the last receive

    @property
    def t_s(self) -> float:
        """Simulated time of the last receive, s (rounded to the microsecond, as the record's times)."""
        return round(self.t_us * 1e-6, 6)

    def watch(self, kinds: Iterable[str]) -> None:
        """Put messages of these kinds into the inbox too, from now on (a step that waits for them)."""
        self.inbox_kinds.update(kinds)
        self._decoded = RECORD_KINDS | self.inbox_kinds

    def send(self, msg: Any) -> None:
        if self.vehicle is not None and not self.cut:
            self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def receive(self, t_us: int) -> None:
        """Take in what the vehicle sent since the last call, at simulated time t_us."""
        self.t_us = t_us
        recv, poll, names, decoded = self.sock.recvfrom, self._poll.poll, KIND_NAMES, self._decoded
        while poll(0):
            try:
                data, addr = recv(65535)
            except OSError:  # BlockingIOError: nothing more now
                return
            self.vehicle = self.vehicle or addr
            head = frame_header(data)
            if head is None or names.get(head[0]) in decoded:
                self._parse(data)
            elif not self.cut and head[1] == VEHICLE_COMPID:
                self.last.put_frame(names.get(head[0], f"UNKNOWN_{head[0]}"), data)

    def _parse(self, data: bytes) -> None:
        """pymavlink decodes the whole datagram (it holds a kind decoded on arrival, or is not clean frames)."""
        self.dec.buf, self.dec.buf_index = bytearray(), 0
        self.dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = self.dec.parse_buffer(data) or []
        except Exception:
            return
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA" or m.get_srcComponent() != VEHICLE_COMPID:
                continue
            if not self.cut:
                self.last.put(kind, m)
                if kind in self.inbox_kinds:
                    self.inbox.append(m)
            if kind in RECORD_KINDS:
                self._record(m, kind, self.t_s)

    def _record(self, m: Any, kind: str, t_s: float) -> None:
        if kind == "HEARTBEAT":
            name = MODE_NAMES.get(m.custom_mode, f"{m.custom_mode:#x}")
            if not self.modes or self.modes[-1] != name:
                self.modes.append(name)
                self.mode_changes.append((t_s, name))
        elif kind == "STATUSTEXT":
            text = self._statustext(m)
            if text is not None:
                self.statustexts.append((t_s, text))
        elif kind == "MISSION_CURRENT" and getattr(m, "mission_state", 0) == mavlink.MISSION_STATE_COMPLETE:
            if self.mission_complete_t is None:
                self.mission_complete_t = t_s
            self.mission_complete_live = self.mission_complete_live or not self.cut

    def _statustext(self, m: Any) -> str | None:
        """The whole text, or None while a chunked one (id != 0) is incomplete."""
        text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
        text_id = getattr(m, "id", 0)
        if not text_id:
            return text
        chunks = self._chunks.setdefault(text_id, [])
        if getattr(m, "chunk_seq", 0) == 0:
            chunks.clear()
        chunks.append(text)
        if len(text.encode("utf-8")) < STATUSTEXT_CHUNK:
            del self._chunks[text_id]
            return "".join(chunks)
        return None

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    # state views
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & ARMED)

    def mode(self) -> str:
        hb = self.last.get("HEARTBEAT")
        return "" if hb is None else MODE_NAMES.get(hb.custom_mode, f"{hb.custom_mode:#x}")

    def rel_alt_m(self) -> float | None:
        p = self.last.get("GLOBAL_POSITION_INT")
        return None if p is None else p.relative_alt / 1000.0

    def landed_state(self) -> int | None:
        e = self.last.get("EXTENDED_SYS_STATE")
        return None if e is None else e.landed_state

    def holds(self, c: Any) -> bool:
        """Whether a wait_until Condition (scenarios.steps.waits) holds on the live view."""
        return c.holds(self)

    def summary(self) -> str:
        alt = self.rel_alt_m()
        out = [f"mode {self.mode() or '?'}", f"armed {self.armed()}"]
        if alt is not None:
            out.append(f"altitude {alt:.2f} m")
        if self.statustexts:
            out.append(f"last texts {[t for _, t in self.statustexts[-3:]]}")
        return ", ".join(out)

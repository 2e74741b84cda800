"""The scenario's ground station: a pymavlink UDP client with a live view and a flight record."""

from __future__ import annotations

import socket
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.modes import Mode

HEARTBEAT_PERIOD_US = 1_000_000
STATUSTEXT_CHUNK = 50  # bytes: a shorter chunk ends a chunked STATUSTEXT
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MODE_NAMES = {m.custom_mode: m.short_name for m in Mode}  # HEARTBEAT custom_mode -> scenario mode name


class GroundStation:
    """The scenario's MAVLink client on its own UDP socket (sysid 255, compid 190).

    Two views of what the vehicle sends: the live one (`last`, `inbox`: what the steps act
    on) and the flight record (`modes`, `statustexts`, `mission_complete_t`: what the
    expectations judge after the flight, as a telemetry log would hold it). With the link
    cut (`cut`) nothing is sent and the live view freezes; the record goes on.
    """

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.dec = mavlink.MAVLink(None)
        self.dec.robust_parsing = True
        self.vehicle: tuple[str, int] | None = None
        self.last: dict[str, Any] = {}
        self.inbox: list[Any] = []  # messages since the current step last looked
        self.modes: list[str] = []
        self.statustexts: list[tuple[float, str]] = []
        self.mode_changes: list[tuple[float, str]] = []  # (t_s, mode) of the record, repeats collapsed
        self.mission_complete_t: float | None = None  # the record's
        self.mission_complete_live = False  # the live view's
        self.cut = False
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self.t_s = 0.0

    def send(self, msg: Any) -> None:
        if self.vehicle is not None and not self.cut:
            self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def receive(self, t_s: float) -> None:
        self.t_s = t_s
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.vehicle = self.vehicle or addr
            self.dec.buf, self.dec.buf_index = bytearray(), 0
            self.dec.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = self.dec.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                kind = m.get_type()
                if kind == "BAD_DATA" or m.get_srcComponent() != 1:
                    continue
                if not self.cut:
                    self.last[kind] = m
                    self.inbox.append(m)
                self._record(m, kind, t_s)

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

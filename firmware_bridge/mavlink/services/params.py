"""The parameter microservice, as PX4's MavlinkParametersManager answers it.

What QGroundControl and MAVSDK rely on (docs/qgc.md §4, docs/mavsdk.md §9):

- **Fixed list.** param_count is the store's count in every PARAM_VALUE and param_index is the
  store's name-sorted index, the same in the list stream and in every later reply.
- **Byte-wise values.** An INT32's four bytes *are* the float field (PARAM_ENCODE_BYTEWISE).
  The outgoing PARAM_VALUE is packed from those raw bytes, not from a Python float: CPython
  (before 3.14) quietens a signalling NaN on a float32 round trip, which would change INT32
  values in 0x7F800001..0x7FBFFFFF and 0xFF800001..0xFFBFFFFF (e.g. -5000000). Incoming
  PARAM_SET values are read from the received frame's bytes when the frame is at hand, for
  the same reason (params.py: "use the *_bytes functions where the raw payload is reachable").
- **PARAM_REQUEST_LIST** streams every parameter once, in index order, to the peer that asked,
  paced over ticks (`LIST_RATE_HZ` per second of simulated time, at most `LIST_BURST` per tick).
  A repeated request from the same peer restarts its stream at index 0 (as PX4 does).
- **PARAM_REQUEST_READ** with param_index >= 0 answers that index (the name is ignored); with a
  negative index (MAVLink: -1) it looks the name up. Unknown name or index: no answer (PX4;
  QGC and MAVSDK time out and retry). The answer goes to the peer that asked.
- **PARAM_SET** of a known name with its own type and a valid value stores it and broadcasts
  the PARAM_VALUE echo (the new value, the parameter's type) to every peer. A refused value
  (wrong param_type, out of range, not integral, NaN, not an allowed enum value) changes
  nothing: the asking peer gets a PARAM_VALUE with the value in force and every peer a
  STATUSTEXT (WARNING) with the reason, so QGC reports "write failed" and MAVSDK sees the
  mismatch. Unknown name: no PARAM_VALUE, only a log line (PX4).
- **_HASH_CHECK.** Not answered: QGC 5.1 waits 1 s for it, then requests the list (docs/qgc.md
  §4.1, "simplest for the emulator"). A matching hash would make QGC load its cache instead,
  and QGC's hash leaves out the parameters its own metadata marks volatile, which our
  definitions do not know. A PARAM_SET "_HASH_CHECK" (QGC's "stop streaming") stops the
  list stream to that peer without a reply, as PX4.
- **Changes from elsewhere** (another service or the autopilot setting a parameter) are
  broadcast as PARAM_VALUE on the next tick, as PX4 sends parameters changed on board.
- **Addressing.** A message whose target_system is neither ours nor 0, or whose
  target_component is neither ours nor 0 (MAV_COMP_ID_ALL), is ignored (PX4 checks both).
- **PARAM_EXT_*** are not handled: PX4's autopilot ignores them (clients use that protocol
  for cameras), and the protocol has no "unsupported" answer for a request.
- **param_id** is read from the raw 16 bytes when present: cut at the first NUL, 16 characters
  without a terminator are a full name; anything not printable ASCII is ignored and logged.

Handlers never raise: an unexpected error is logged and the message dropped.
"""

from __future__ import annotations

import logging
import math
import struct
import types
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...autopilot.events import Event
from ...param_defs import MAX_NAME_LENGTH, ParamDef, SetStatus, Value
from ...params import SetResult, decode_bytewise_bytes, encode_bytewise_bytes
from ..context import IDLE_US, NodeContext, Peer

logger = logging.getLogger(__name__)

HASH_CHECK = "_HASH_CHECK"
LIST_RATE_HZ = 1000.0  # PARAM_VALUEs per second of simulated time, per requesting peer
LIST_BURST = 20  # at most this many per tick and peer (PX4 over UDP: 20 per mavlink loop)
CHANGED_BURST = 20  # unsolicited PARAM_VALUEs for on-board changes, per tick
STATUSTEXT_LEN = 50
_MAVLINK2_MAGIC, _MAVLINK1_MAGIC = 0xFD, 0xFE
_PARAM_VALUE_TAIL = struct.Struct("<HH16sB")  # after the 4 value bytes: count, index, id, type
_MAV_PARAM_TYPE_NAMES = {
    1: "UINT8",
    2: "INT8",
    3: "UINT16",
    4: "INT16",
    5: "UINT32",
    6: "INT32",
    7: "UINT64",
    8: "INT64",
    9: "REAL32",
    10: "REAL64",
}


@dataclass
class _ListStream:
    """One PARAM_REQUEST_LIST being answered: the next index and the pacing credit."""

    next_index: int
    credit: float  # PARAM_VALUEs that may go out now
    last_us: int


def _pack_bytewise(self: Any, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
    """PARAM_VALUE.pack with param_value taken from `_param_value_raw` (4 bytes), not a float."""
    payload = self._param_value_raw + _PARAM_VALUE_TAIL.pack(
        self.param_count, self.param_index, self._param_id_raw, self.param_type
    )
    return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def _raw_field_bytes(msg: Any, offset: int, size: int) -> bytes | None:
    """`size` payload bytes at `offset` from the frame the message was parsed from (or packed
    to), or None when there is no such frame or it no longer matches the message."""
    try:
        buf = msg.get_msgbuf()
    except Exception:
        return None
    if not buf or len(buf) < 3:
        return None
    if buf[0] == _MAVLINK2_MAGIC and len(buf) >= 10:
        header_len, msg_id = 10, buf[7] | buf[8] << 8 | buf[9] << 16
    elif buf[0] == _MAVLINK1_MAGIC and len(buf) >= 6:
        header_len, msg_id = 6, buf[5]
    else:
        return None
    if msg_id != msg.get_msgId():
        return None
    payload = bytes(buf[header_len : header_len + buf[1]])  # MAVLink 2 drops trailing zeros
    return payload[offset : offset + size].ljust(size, b"\0")


def _raw_param_value(msg: Any) -> bytes:
    """The 4 bytes of a PARAM_SET's param_value (offset 0 on the wire)."""
    value = msg.param_value
    raw = _raw_field_bytes(msg, 0, 4)
    if raw is not None:
        (wire,) = struct.unpack("<f", raw)
        if wire == value or (math.isnan(wire) and isinstance(value, float) and math.isnan(value)):
            return raw
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"param_value {value!r} is not a number")
    try:
        return struct.pack("<f", value)
    except OverflowError:
        return struct.pack("<f", math.copysign(math.inf, value))


class ParamService:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET for the autopilot's ParamStore."""

    def __init__(self, ctx: NodeContext):
        self.ctx = ctx
        self.store = ctx.autopilot.params
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {
            "PARAM_REQUEST_LIST": self._guarded(self.handle_request_list),
            "PARAM_REQUEST_READ": self._guarded(self.handle_request_read),
            "PARAM_SET": self._guarded(self.handle_set),
        }
        self._streams: dict[Peer, _ListStream] = {}
        self._changed: deque[str] = deque()  # names changed on board, to broadcast at tick
        self._echoing: str | None = None  # the name a PARAM_SET is storing (echoed directly)
        self._statustext_id = 0
        self._unsubscribe = self.store.subscribe(self._on_change)

    # --- Service protocol ---------------------------------------------------------------------
    def tick(self, t_us: int) -> None:
        if not self._changed and not self._streams:
            return  # nothing to send (the common tick)
        try:
            self._send_changed()
            for peer, stream in list(self._streams.items()):
                self._advance(peer, stream, t_us)
        except Exception:
            logger.exception("parameter service tick failed")

    def next_tick_us(self, t_us: int) -> int:
        """At the next tick while there is something to send, else never (the store wakes the node)."""
        return t_us + 1 if self._changed or self._streams else IDLE_US

    def on_event(self, event: Event, t_us: int) -> None:
        """No autopilot event concerns parameters (changes arrive through the store)."""

    def close(self) -> None:
        """Stop following the store (a node that drops this service should call it)."""
        self._unsubscribe()

    @property
    def streaming_to(self) -> tuple[Peer, ...]:
        """Peers with a list stream in progress."""
        return tuple(self._streams)

    # --- handlers -----------------------------------------------------------------------------
    def handle_request_list(self, msg: Any, peer: Peer, t_us: int) -> None:
        if not self._for_us(msg):
            return
        stream = self._streams.get(peer)
        if stream is None:
            # one credit at once, so the first PARAM_VALUE goes out on the next tick
            self._streams[peer] = _ListStream(0, 1.0, t_us)
        else:
            stream.next_index = 0  # a repeated request restarts the stream (PX4)
        logger.debug("parameter list requested by %s", peer)

    def handle_request_read(self, msg: Any, peer: Peer, t_us: int) -> None:
        if not self._for_us(msg):
            return
        index = int(msg.param_index)
        if index >= 0:
            if index >= self.store.count:
                logger.info(
                    "PARAM_REQUEST_READ from %s: no parameter index %d (count %d)", peer, index, self.store.count
                )
                return
            self._send_value(self.store.definition(index), to=peer)
            return
        name = self._param_name(msg, peer)
        if name is None:
            return
        if name == HASH_CHECK:
            logger.debug("%s read from %s not answered (no parameter cache hash)", HASH_CHECK, peer)
            return
        if name not in self.store:
            logger.info("PARAM_REQUEST_READ from %s: unknown parameter %r", peer, name)
            return
        self._send_value(self.store.definition(name), to=peer)

    def handle_set(self, msg: Any, peer: Peer, t_us: int) -> None:
        if not self._for_us(msg):
            return
        name = self._param_name(msg, peer)
        if name is None:
            return
        if name == HASH_CHECK:
            self._streams.pop(peer, None)  # QGC loaded its cache: stop streaming (PX4)
            return
        if name not in self.store:
            logger.info("PARAM_SET from %s: unknown parameter %r, not answered", peer, name)
            return
        d = self.store.definition(name)
        result = self._apply(d, msg)
        if result.ok:
            self._send_value(d, to=None)  # the echo goes to every ground station
            return
        logger.warning("PARAM_SET from %s refused: %s", peer, result.reason)
        self._send_value(d, to=peer)  # the value in force: the client sees nothing changed
        self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Param {result.reason}")

    # --- internals ----------------------------------------------------------------------------
    def _guarded(self, handler: Callable[[Any, Peer, int], None]) -> Callable[[Any, Peer, int], None]:
        def guarded(msg: Any, peer: Peer, t_us: int) -> None:
            try:
                handler(msg, peer, t_us)
            except Exception:
                logger.exception("%s from %s: dropped after an internal error", _type_of(msg), peer)

        guarded.__name__ = guarded.__qualname__ = handler.__name__
        return guarded

    def _for_us(self, msg: Any) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.ctx.sysid) and component in (0, self.ctx.compid)

    def _param_name(self, msg: Any, peer: Peer) -> str | None:
        """The param_id as a name, or None (logged) when it is not printable ASCII."""
        raw = getattr(msg, "_param_id_raw", None)
        if not isinstance(raw, (bytes, bytearray)):
            raw = getattr(msg, "param_id", b"")
            if isinstance(raw, str):
                raw = raw.encode("utf-8", errors="surrogateescape")
        if not isinstance(raw, (bytes, bytearray)):
            logger.warning("%s from %s: param_id %r is not text; ignored", _type_of(msg), peer, raw)
            return None
        raw = bytes(raw).split(b"\0", 1)[0][:MAX_NAME_LENGTH]  # 16 bytes: no terminator
        if not all(0x20 < b < 0x7F for b in raw):
            logger.warning("%s from %s: param_id %r is not printable ASCII; ignored", _type_of(msg), peer, raw)
            return None
        return raw.decode("ascii")

    def _apply(self, d: ParamDef, msg: Any) -> SetResult:
        """Decode the PARAM_SET value in the parameter's own type and offer it to the store."""
        current = self.store.get(d.name)
        if msg.param_type != d.mav_param_type:
            got = _MAV_PARAM_TYPE_NAMES.get(msg.param_type, str(msg.param_type))
            return SetResult(SetStatus.WRONG_TYPE, d.name, current, f"{d.name}: type {got} sent, is {d.type}")
        try:
            value: Value = decode_bytewise_bytes(_raw_param_value(msg), d.type)
        except ValueError as e:
            return SetResult(SetStatus.WRONG_TYPE, d.name, current, f"{d.name}: {e}")
        self._echoing = d.name
        try:
            return self.store.set(d.name, value)
        finally:
            self._echoing = None

    def _on_change(self, name: str, value: Value) -> None:
        if name != self._echoing:
            self._changed.append(name)
            self.ctx.wake()  # changed on board (the autopilot, a script): broadcast at the next tick

    def _send_changed(self) -> None:
        seen: set[str] = set()
        while self._changed and len(seen) < CHANGED_BURST:
            name = self._changed.popleft()
            if name not in seen:
                seen.add(name)
                self._send_value(self.store.definition(name), to=None)

    def _advance(self, peer: Peer, stream: _ListStream, t_us: int) -> None:
        dt_us = max(0, t_us - stream.last_us)
        stream.last_us = max(stream.last_us, t_us)
        stream.credit = min(float(LIST_BURST), stream.credit + dt_us * 1e-6 * LIST_RATE_HZ)
        n = min(int(stream.credit), self.store.count - stream.next_index)
        for _ in range(n):
            self._send_value(self.store.definition(stream.next_index), to=peer)
            stream.next_index += 1
        stream.credit -= n
        if stream.next_index >= self.store.count:
            del self._streams[peer]
            logger.debug("parameter list sent to %s", peer)

    def _send_value(self, d: ParamDef, to: Peer | None) -> None:
        self.ctx.send(self.param_value(d.name), to=to)

    def param_value(self, name: str) -> Any:
        """The PARAM_VALUE message for `name` now, packed byte-wise (see the module docstring).

        Its param_value attribute is the float a receiver decodes; packing uses the exact bytes.
        """
        d = self.store.definition(name)
        raw = encode_bytewise_bytes(self.store.get(name), d.type)
        (as_float,) = struct.unpack("<f", raw)
        msg = self.ctx.mav.param_value_encode(
            name.encode("ascii"), as_float, d.mav_param_type, self.store.count, self.store.index_of(name)
        )
        msg._param_value_raw = raw
        msg.pack = types.MethodType(_pack_bytewise, msg)
        return msg

    def _statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to every peer; text over 50 bytes goes in chunks (id, chunk_seq)."""
        data = text.encode("ascii", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            self.ctx.send(self.ctx.mav.statustext_encode(severity, data), to=None)
            return
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        chunks = [data[i : i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # the text ends with a chunk shorter than 50 (a NUL)
        for seq, chunk in enumerate(chunks):
            self.ctx.send(self.ctx.mav.statustext_encode(severity, chunk, self._statustext_id, seq), to=None)


def _type_of(msg: Any) -> str:
    try:
        return msg.get_type()
    except Exception:
        return type(msg).__name__


__all__ = ["ParamService", "HASH_CHECK", "LIST_RATE_HZ", "LIST_BURST", "CHANGED_BURST"]

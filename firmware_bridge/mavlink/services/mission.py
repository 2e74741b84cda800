"""The MAVLink mission microservice: mission, geofence and rally transfer, as PX4 answers it.

Sans-I/O (see ``..context``): handlers keyed by message type, ``tick(t_us)`` for retries,
timeouts and the 1 Hz MISSION_CURRENT, ``on_event`` for the autopilot's mission progress.
The behaviour follows PX4's ``src/modules/mavlink/mavlink_mission.cpp`` except where this
docstring says otherwise; the item conversions are in mission_codec.py.

Upload (GCS -> vehicle), mission_type 0 mission, 1 fence, 2 rally:
  MISSION_COUNT(n) -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT(0) -> ... -> MISSION_ACK.
  n = 0 clears the list (ACK ACCEPTED); n above the list's storage (mission.MAX_ITEMS) ->
  ACK NO_SPACE; an unknown mission_type -> ACK UNSUPPORTED. An item other than the one
  requested is ignored and the request is repeated every RETRY_US (250 ms, PX4); after
  TIMEOUT_US (5 s, PX4) without a message from the sender the upload is dropped with a
  STATUSTEXT "Operation timeout" (PX4) and a MISSION_ACK OPERATION_CANCELLED (the protocol's
  cancel; PX4 sends none). When all items are in, `validate_mission` and then
  `limit_problems` (positions around home, the geofence, MIS_DIST_1WP: docs/limits.md §3) decide: ACK ACCEPTED
  and `autopilot.upload` (skipped when the items equal the stored ones, as PX4 skips an
  unchanged CRC), or the first problem's MAV_MISSION_RESULT, a STATUSTEXT with the reason,
  and nothing changes. A new MISSION_COUNT from the same peer restarts its upload from item
  0 (PX4 answers ERROR once items have arrived; restarting cannot mix two lists); one from
  another peer while an upload runs gets ACK ERROR (PX4). Float MISSION_ITEMs are accepted
  (x/y degrees; frames 5/6 in them are UNSUPPORTED_FRAME) and switch the requests to
  MISSION_REQUEST, as PX4 does; an ACK UNSUPPORTED from the sender toggles INT/float.
  A duplicate of the last item after the final ACK gets that ACK again (lost ACK, PX4).
  A peer's new COUNT, REQUEST_LIST or CLEAR_ALL supersedes its own unfinished transfer (the
  GCS has moved on; PX4 calls itself busy until its 5 s timeout).

Download (vehicle -> GCS): MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT(i)
  -> MISSION_ITEM_INT(i) -> MISSION_ACK. The list is a snapshot taken at the request, so
  an upload or clear during a download cannot change the items it serves; several peers
  may download at once, also during another peer's upload (PX4 does across its links).
  MISSION_REQUEST (float) is answered with MISSION_ITEM, as PX4 does. Frames are reported
  as PX4 reports them: relative altitude as 6 (3 in float), AMSL as 5 (0 in float), 2 as
  is; every other field is the item as uploaded. A request beyond the count -> ACK ERROR.

MISSION_CLEAR_ALL(type 0/1/2/255) -> clear and ACK ACCEPTED (unknown type: UNSUPPORTED).
MISSION_SET_CURRENT(seq) -> `autopilot.set_current_item` and a MISSION_CURRENT at once; an
  invalid seq changes nothing and sends nothing here (PX4 sends a STATUSTEXT; the autopilot
  emits its own "Mission item N does not exist"). Ignored during the peer's own upload (PX4).
MISSION_CURRENT: at 1 Hz and on the first tick after (seq, total, mission_state) changes
  (events are coalesced), at once after an accepted upload, a clear or a set current; to
  every peer; total is UINT16_MAX without a mission (PX4); seq is kept below total. mission_state:
  NO_MISSION without items, COMPLETE after 'mission_finished' (until the current item
  changes or a new mission arrives), ACTIVE in Mission mode, PAUSED once the mission has
  been flown and the mode left (PX4 needs an item reached), else NOT_STARTED. PX4 also
  counts its Takeoff and Land modes as ACTIVE; here only Mission mode is.
MISSION_ITEM_REACHED on 'item_reached', repeated with the next 10 MISSION_CURRENTs (PX4).

Refusals PX4 reports only by STATUSTEXT are sent to the peer concerned (CRITICAL, as PX4).
Messages for another system, or for a component other than 1, 190 (mission planner) or 0,
are ignored (PX4's check). A handler never raises: anything unexpected is logged.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.events import Event, ItemReached, MissionCurrent, MissionFinished
from firmware_bridge.autopilot.limits import envelope_of
from firmware_bridge.autopilot.mission import (
    ACCEPTED,
    ERROR,
    FENCE,
    MAX_ITEMS,
    MISSION,
    NO_SPACE,
    RALLY,
    UNSUPPORTED,
    UNSUPPORTED_FRAME,
    MissionItem,
    MissionProblem,
    limit_problems,
    result_name,
    validate_mission,
)
from firmware_bridge.autopilot.modes import Mode

from ..context import NodeContext, Peer
from .mission_codec import decode_item, encode_item

log = logging.getLogger(__name__)

RETRY_US = 250_000  # PX4 MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT: resend a request
TIMEOUT_US = 5_000_000  # PX4 MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT: nothing from the partner
CURRENT_PERIOD_US = 1_000_000  # MISSION_CURRENT at 1 Hz
REACHED_REPEATS = 10  # PX4 repeats the last MISSION_ITEM_REACHED with 10 more MISSION_CURRENTs
NO_MISSION_TOTAL = 0xFFFF  # MISSION_CURRENT.total without a mission
MISSION_TYPE_ALL = mavlink.MAV_MISSION_TYPE_ALL
OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED
MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED = 1, 2  # MISSION_CURRENT.mission_mode
STATE_NO_MISSION = mavlink.MISSION_STATE_NO_MISSION
STATE_NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
STATE_ACTIVE = mavlink.MISSION_STATE_ACTIVE
STATE_PAUSED = mavlink.MISSION_STATE_PAUSED
STATE_COMPLETE = mavlink.MISSION_STATE_COMPLETE
TYPES = (MISSION, FENCE, RALLY)
TARGET_COMPONENTS_EXTRA = (mavlink.MAV_COMP_ID_MISSIONPLANNER, mavlink.MAV_COMP_ID_ALL)
SEVERITY_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
STATUSTEXT_LEN = 50


@dataclass(frozen=True)
class Partner:
    """The other end of a transfer: its MAVLink ids and its address."""

    sysid: int
    compid: int
    peer: Peer | None


@dataclass
class _Upload:
    partner: Partner
    mission_type: int
    count: int
    last_recv_us: int
    last_sent_us: int = 0
    int_mode: bool = True
    items: list[MissionItem] = field(default_factory=list)
    float_int_frames: list[int] = field(default_factory=list)  # seqs of float items in frame 5/6
    requests: int = 0


@dataclass
class _Download:
    partner: Partner
    mission_type: int
    items: tuple
    last_recv_us: int
    int_mode: bool = True
    sent: int = 0  # items 0..sent-1 have been sent at least once

    @property
    def all_sent(self) -> bool:
        return self.sent >= len(self.items)


@dataclass(frozen=True)
class _Done:
    """The last finished upload, to answer a repeated final item (the GCS lost our ACK)."""

    partner: Partner
    mission_type: int
    count: int
    result: int


class MissionService:
    """Mission, fence and rally transfer, MISSION_CURRENT and MISSION_ITEM_REACHED."""

    def __init__(self, ctx: NodeContext):
        self.ctx = ctx
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {
            name: self._guard(name, fn)
            for name, fn in (
                ("MISSION_COUNT", self._on_count),
                ("MISSION_ITEM_INT", self._on_item_int),
                ("MISSION_ITEM", self._on_item_float),
                ("MISSION_REQUEST_LIST", self._on_request_list),
                ("MISSION_REQUEST_INT", self._on_request_int),
                ("MISSION_REQUEST", self._on_request_float),
                ("MISSION_ACK", self._on_ack),
                ("MISSION_CLEAR_ALL", self._on_clear_all),
                ("MISSION_SET_CURRENT", self._on_set_current),
            )
        }
        self._upload: _Upload | None = None
        self._downloads: dict[Partner, _Download] = {}
        self._last_done: _Done | None = None
        ap = ctx.autopilot
        self._seq = ap.vehicle_status().mission_current
        self._mission_ref = ap.mission_items(MISSION)
        self._started = False
        self._finished = False
        self._last_reached = -1
        self._reached_repeats = REACHED_REPEATS
        self._current_key: tuple[int, ...] | None = None
        self._stale = True  # an event came since MISSION_CURRENT's state was last worked out
        self._periodic_us: int | None = None
        self._text_id = 0

    # ------------------------------------------------------------------ public
    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    def tick(self, t_us: int) -> None:
        try:
            self._tick(t_us)
        except Exception:  # a service never takes the node down
            log.exception("mission service tick failed")

    def next_tick_us(self, t_us: int) -> int:
        """At the next tick during a transfer or after an event, else at the next periodic
        MISSION_CURRENT. A mission replaced meanwhile (here or through the autopilot's API)
        comes with the autopilot's MissionCurrent event, which has the node tick this at once."""
        if self._upload is not None or self._downloads or self._stale or self._periodic_us is None:
            return t_us + 1
        return self._periodic_us + CURRENT_PERIOD_US

    def on_event(self, event: Event, t_us: int) -> None:
        self._stale = True
        try:
            self._on_event(event, t_us)
        except Exception:
            log.exception("mission service failed on event %r", event)

    # ------------------------------------------------------------------ plumbing
    def _guard(self, name: str, fn: Callable[[Any, Partner, int], None]) -> Callable[[Any, Peer, int], None]:
        def handler(msg: Any, peer: Peer, t_us: int) -> None:
            try:
                if not self._for_me(msg):
                    return
                fn(msg, Partner(int(msg.get_srcSystem()), int(msg.get_srcComponent()), peer), int(t_us))
            except Exception:
                log.exception("%s from %s: handler failed on %r", name, peer, msg)

        handler.__name__ = f"handle_{name.lower()}"
        return handler

    def _for_me(self, msg: Any) -> bool:
        """PX4's CHECK_SYSID_COMPID_MISSION."""
        return msg.target_system == self.ctx.sysid and (
            msg.target_component == self.ctx.compid or msg.target_component in TARGET_COMPONENTS_EXTRA
        )

    @property
    def _mav(self) -> mavlink.MAVLink:
        return self.ctx.mav

    def _ack(self, p: Partner, result: int, mission_type: int) -> None:
        self.ctx.send(self._mav.mission_ack_encode(p.sysid, p.compid, result, mission_type & 0xFF), to=p.peer)

    def _text(self, text: str, to: Peer | None, severity: int = SEVERITY_CRITICAL) -> None:
        """STATUSTEXT, chunked (id/chunk_seq) when longer than one message."""
        data = text.encode("ascii", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            self.ctx.send(self._mav.statustext_encode(severity, data), to=to)
            return
        self._text_id = self._text_id % 0xFFFF + 1
        chunks = [data[i : i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # the receiver needs a short chunk to know the text ended
        for n, chunk in enumerate(chunks):
            self.ctx.send(self._mav.statustext_encode(severity, chunk, self._text_id, n), to=to)

    def _items(self, mission_type: int) -> tuple:
        return tuple(self.ctx.autopilot.mission_items(mission_type))

    def _forget(self, p: Partner) -> None:
        """Drop p's own transfers: a new request from a peer supersedes its unfinished one."""
        if self._upload is not None and self._upload.partner == p:
            log.info("mission upload from %s abandoned by a new request", p.peer)
            self._upload = None
        self._downloads.pop(p, None)

    # ------------------------------------------------------------------ upload
    def _on_count(self, msg: Any, p: Partner, t_us: int) -> None:
        mt, count = int(getattr(msg, "mission_type", 0)), int(msg.count)
        up = self._upload
        if up is not None and up.partner != p:
            log.info("MISSION_COUNT from %s refused: upload from %s in progress", p.peer, up.partner.peer)
            self._ack(p, ERROR, mt)
            return
        self._forget(p)
        if self._last_done is not None and self._last_done.partner == p:
            self._last_done = None
        if mt not in MAX_ITEMS:
            self._ack(p, UNSUPPORTED, mt)
            return
        if count > MAX_ITEMS[mt]:
            log.info("MISSION_COUNT %d for type %d refused: at most %d", count, mt, MAX_ITEMS[mt])
            self._ack(p, NO_SPACE, mt)
            return
        if count == 0:
            result = self._store((), mt)
            self._ack(p, result, mt)
            if mt == MISSION:
                self._send_current(force=True)
            return
        self._upload = _Upload(p, mt, count, last_recv_us=t_us)
        self._request(self._upload, t_us)

    def _request(self, up: _Upload, t_us: int) -> None:
        seq = len(up.items)
        up.last_sent_us = t_us
        up.requests += 1
        encode = self._mav.mission_request_int_encode if up.int_mode else self._mav.mission_request_encode
        self.ctx.send(encode(up.partner.sysid, up.partner.compid, seq, up.mission_type), to=up.partner.peer)

    def _on_item_int(self, msg: Any, p: Partner, t_us: int) -> None:
        self._on_item(msg, p, t_us, int_msg=True)

    def _on_item_float(self, msg: Any, p: Partner, t_us: int) -> None:
        self._on_item(msg, p, t_us, int_msg=False)

    def _on_item(self, msg: Any, p: Partner, t_us: int, int_msg: bool) -> None:
        mt, seq = int(getattr(msg, "mission_type", 0)), int(msg.seq)
        up = self._upload
        if up is None or up.partner != p:
            done = self._last_done
            if done is not None and done.partner == p and done.mission_type == mt and seq == done.count - 1:
                self._ack(p, done.result, mt)  # our final ACK was lost: say it again
            elif up is not None:
                self._text("Mission item ignored: another upload is in progress", p.peer)
            else:
                self._text("Mission item ignored: no upload in progress", p.peer)
                self._ack(p, ERROR, mt)
            return
        up.last_recv_us = t_us
        if mt != up.mission_type:
            log.info("mission item of type %d in an upload of type %d: upload cancelled", mt, up.mission_type)
            self._upload = None
            self._ack(p, ERROR, mt)
            return
        if seq != len(up.items):
            return  # PX4: ignore it; the retry asks for the expected item again
        up.int_mode = int_msg
        item, int_frame_in_float = decode_item(msg, seq, mt, int_msg)
        if int_frame_in_float:
            up.float_int_frames.append(seq)
        up.items.append(item)
        if len(up.items) < up.count:
            self._request(up, t_us)
            return
        self._upload = None
        result, why = self._commit(up)
        self._last_done = _Done(p, mt, up.count, result)
        self._ack(p, result, mt)
        if why:
            self._text(why, p.peer)
        if mt == MISSION and result == ACCEPTED:
            self._send_current(force=True)

    def _commit(self, up: _Upload) -> tuple[int, str]:
        """Validate and store a complete upload: (MAV_MISSION_RESULT, reason for a refusal)."""
        items = tuple(up.items)
        problems = list(validate_mission(items, up.mission_type))
        problems += [
            MissionProblem(s, UNSUPPORTED_FRAME, f"frame {items[s].frame} needs MISSION_ITEM_INT")
            for s in up.float_int_frames
        ]
        if not problems:
            problems = self._limit_problems(items, up.mission_type)
        if problems:
            first = min(problems, key=lambda q: q.seq)
            log.info("mission upload (type %d, %d items) refused: %s", up.mission_type, len(items), first)
            return first.result, f"Mission rejected: {first}"
        return self._store(items, up.mission_type), ""

    def _limit_problems(self, items: tuple, mission_type: int) -> list[MissionProblem]:
        """The items outside the limits around home (docs/limits.md §3): a mission also against
        the geofence and, from where the vehicle is (home without an estimate), MIS_DIST_1WP."""
        ap = self.ctx.autopilot
        start: tuple[float, float] | None = None
        mis_dist_1wp = 0.0
        if mission_type == MISSION:
            est, home = ap.est, ap.home_status()
            if est is not None and est.local_position_valid:
                start = (est.position_ned[0], est.position_ned[1])
            elif home.set:
                start = (home.position_ned[0], home.position_ned[1])
            try:
                mis_dist_1wp = float(ap.param("MIS_DIST_1WP"))
            except KeyError:
                pass
        env = envelope_of(ap, fence=mission_type == MISSION)
        return limit_problems(items, mission_type, env, ap.origin, start, mis_dist_1wp)

    def _store(self, items: tuple, mission_type: int) -> int:
        """Hand a validated list to the autopilot (unchanged lists are left alone, as PX4)."""
        ap = self.ctx.autopilot
        if items == self._items(mission_type):
            return ACCEPTED
        r = ap.upload(items, mission_type)
        if not r.ok:
            log.warning("autopilot refused a validated list of type %d: %s", mission_type, r.reason)
            return ERROR
        if mission_type == MISSION:
            self._seq = ap.vehicle_status().mission_current
        return ACCEPTED

    # ------------------------------------------------------------------ download
    def _on_request_list(self, msg: Any, p: Partner, t_us: int) -> None:
        mt = int(getattr(msg, "mission_type", 0))
        self._forget(p)
        items = self._items(mt) if mt in TYPES else ()
        if items:
            self._downloads[p] = _Download(p, mt, items, last_recv_us=t_us)
        self.ctx.send(self._mav.mission_count_encode(p.sysid, p.compid, len(items), mt & 0xFF), to=p.peer)

    def _on_request_int(self, msg: Any, p: Partner, t_us: int) -> None:
        self._on_request(msg, p, t_us, int_mode=True)

    def _on_request_float(self, msg: Any, p: Partner, t_us: int) -> None:
        self._on_request(msg, p, t_us, int_mode=False)

    def _on_request(self, msg: Any, p: Partner, t_us: int, int_mode: bool) -> None:
        mt, seq = int(getattr(msg, "mission_type", 0)), int(msg.seq)
        dl = self._downloads.get(p)
        if dl is None:
            if self._upload is not None and self._upload.partner == p:
                self._text("Mission item request ignored: upload in progress", p.peer)
            # otherwise no transfer: ignored silently, as PX4 (some OSDs send stray requests)
            return
        if mt != dl.mission_type:
            return  # PX4: a request of another list is ignored
        dl.last_recv_us = t_us
        if not 0 <= seq < len(dl.items):
            del self._downloads[p]
            self._text(f"Mission download: item {seq} requested, only {len(dl.items)}", p.peer)
            self._ack(p, ERROR, mt)
            return
        dl.int_mode = int_mode
        current = dl.mission_type == MISSION and seq == self._current_seq()
        item = encode_item(self._mav, p.sysid, p.compid, seq, dl.items[seq], dl.mission_type, current, dl.int_mode)
        self.ctx.send(item, to=p.peer)
        dl.sent = max(dl.sent, seq + 1)

    # ------------------------------------------------------------------ ack, clear, set current
    def _on_ack(self, msg: Any, p: Partner, t_us: int) -> None:
        mt, result = int(getattr(msg, "mission_type", 0)), int(msg.type)
        dl = self._downloads.get(p)
        if dl is not None and dl.mission_type == mt:
            del self._downloads[p]  # the download is over, whatever the GCS says
            if result != ACCEPTED:
                log.info("mission download of type %d ended by %s: %s", mt, p.peer, result_name(result))
            return
        up = self._upload
        if up is None or up.partner != p:
            return
        up.last_recv_us = t_us
        if result == UNSUPPORTED:  # the GCS wants the other item format (PX4)
            up.int_mode = not up.int_mode
            self._request(up, t_us)
        elif result == OPERATION_CANCELLED:
            log.info("mission upload cancelled by %s", p.peer)
            self._upload = None
        elif result != ACCEPTED:
            log.info("MISSION_ACK %s from %s during an upload: ignored", result_name(result), p.peer)

    def _on_clear_all(self, msg: Any, p: Partner, t_us: int) -> None:
        mt = int(getattr(msg, "mission_type", 0))
        self._forget(p)
        kinds: tuple[int, ...]
        if mt == MISSION_TYPE_ALL:
            kinds = TYPES
        elif mt in TYPES:
            kinds = (mt,)
        else:
            self._ack(p, UNSUPPORTED, mt)
            return
        result = ACCEPTED
        for kind in kinds:
            if self._store((), kind) != ACCEPTED:
                result = ERROR
        self._ack(p, result, mt)
        if MISSION in kinds:
            self._send_current(force=True)

    def _on_set_current(self, msg: Any, p: Partner, t_us: int) -> None:
        if self._upload is not None and self._upload.partner == p:
            self._text("Set current mission item ignored: upload in progress", p.peer)
            return
        seq = int(msg.seq)
        r = self.ctx.autopilot.set_current_item(seq)
        if not r.ok:
            log.info("MISSION_SET_CURRENT %d refused: %s", seq, r.reason)
            return
        self._seq = seq
        self._finished = False
        self._send_current(force=True)

    # ------------------------------------------------------------------ progress
    def _on_event(self, event: Event, t_us: int) -> None:
        """Progress is noted here and reported by the next tick, so that a burst of events
        (the item reached, the next current item, the end, the mode change) gives one
        MISSION_CURRENT with the state they add up to, not a transient one per event."""
        if isinstance(event, MissionCurrent):
            self._seq = event.seq
            self._finished = False
        elif isinstance(event, ItemReached):
            seq = event.seq
            self._started = True
            self._last_reached, self._reached_repeats = seq, 0
            self.ctx.send(self._mav.mission_item_reached_encode(seq & 0xFFFF))
        elif isinstance(event, MissionFinished):
            self._finished = True

    def _tick(self, t_us: int) -> None:
        up = self._upload
        if up is not None:
            if t_us - up.last_recv_us > TIMEOUT_US:
                log.info("mission upload from %s timed out after %d requests", up.partner.peer, up.requests)
                self._upload = None
                self._text("Operation timeout", up.partner.peer)
                self._ack(up.partner, OPERATION_CANCELLED, up.mission_type)
            elif t_us - up.last_sent_us > RETRY_US:
                self._request(up, t_us)
        for p, dl in list(self._downloads.items()) if self._downloads else ():
            if t_us - dl.last_recv_us > TIMEOUT_US:
                del self._downloads[p]
                if not dl.all_sent:
                    log.info("mission download by %s timed out", p.peer)
                    self._text("Operation timeout", p.peer)
        if self._periodic_us is None or t_us - self._periodic_us >= CURRENT_PERIOD_US:
            self._periodic_us = t_us
            self._send_current(force=True)
            if self._last_reached >= 0 and self._reached_repeats < REACHED_REPEATS and self._total() > 0:
                self._reached_repeats += 1
                self.ctx.send(self._mav.mission_item_reached_encode(self._last_reached & 0xFFFF))
        elif self._stale or self.ctx.autopilot.mission_items(MISSION) is not self._mission_ref:
            self._send_current()  # only then can the state have changed (mode changes come as events)

    def _total(self) -> int:
        return len(self.ctx.autopilot.mission_items(MISSION))

    def _current_seq(self) -> int:
        total = self._total()
        return min(max(self._seq, 0), total - 1) if total else 0

    def _state(self) -> tuple[int, int]:
        """(mission_state, mission_mode) of MISSION_CURRENT."""
        ap = self.ctx.autopilot
        items = ap.mission_items(MISSION)
        if items is not self._mission_ref:  # a new mission: nothing flown of it yet
            self._mission_ref = items
            self._started = self._finished = False
            self._last_reached, self._reached_repeats = -1, REACHED_REPEATS
        in_mission = ap.vehicle_status().mode is Mode.AUTO_MISSION
        mode = MISSION_MODE_ACTIVE if in_mission else MISSION_MODE_SUSPENDED
        if not items:
            return STATE_NO_MISSION, mode
        if in_mission:
            self._started = True
        if self._finished:
            return STATE_COMPLETE, mode
        if in_mission:
            return STATE_ACTIVE, mode
        return (STATE_PAUSED if self._started else STATE_NOT_STARTED), mode

    def _send_current(self, force: bool = False) -> None:
        self._stale = False
        state, mode = self._state()
        total = self._total()
        key = (self._current_seq(), total if total else NO_MISSION_TOTAL, state, mode)
        if not force and key == self._current_key:
            return
        self._current_key = key
        self.ctx.send(self._mav.mission_current_encode(*key))

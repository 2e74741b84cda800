"""The parameter microservice, sans-I/O: a pymavlink encoder plays the ground station (255/190),
handlers and ticks are called directly and the outbox is inspected (docs/qgc.md §4, docs/mavsdk.md §9)."""

import logging
import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.params import LIST_BURST, LIST_RATE_HZ, ParamService
from firmware_bridge.param_defs import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32
from firmware_bridge.params import decode_bytewise, decode_bytewise_bytes, encode_bytewise, encode_bytewise_bytes
from sitl.airframe import Airframe
from sitl.geodesy import Home

GCS = ("127.0.0.1", 14550)
API = ("127.0.0.1", 14540)
TICK_US = 4000  # the autopilot's 250 Hz control tick
SNAN_INTS = (0x7F800001, 0x7FBFFFFF, -5_000_000, -(2**22) - 1)  # int32s whose bytes are sNaNs


@pytest.fixture(scope="module")
def airframe():
    return Airframe.load("x500")


@pytest.fixture
def ctx(airframe):
    return NodeContext(new_encoder(1), Autopilot(airframe, Home()))


@pytest.fixture
def svc(ctx):
    return ParamService(ctx)


@pytest.fixture
def gcs():
    return new_encoder(255, 190)


def on_wire(msg, sender):
    """The message as the vehicle would receive it: packed by `sender`, parsed by a fresh codec."""
    parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(sender))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def received(msg, ctx):
    """An outgoing message as a ground station decodes it (real pack, fresh parser)."""
    return on_wire(msg, ctx.mav)


def feed(svc, msg, peer=GCS, t_us=0):
    svc.handlers[msg.get_type()](msg, peer, t_us)


def values(ctx):
    return [(m, to) for m, to in ctx.outbox if m.get_type() == "PARAM_VALUE"]


def texts(ctx):
    return [m.text for m, _ in ctx.outbox if m.get_type() == "STATUSTEXT"]


def decoded(msg):
    """(name, value) of a PARAM_VALUE, INT32 decoded byte-wise as QGC and MAVSDK do."""
    t = "INT32" if msg.param_type == MAV_PARAM_TYPE_INT32 else "REAL32"
    return msg.param_id, decode_bytewise(msg.param_value, t)


def f32(v):
    """A store value as float32 (what PX4 holds and the wire carries); ints unchanged."""
    return v if isinstance(v, int) else struct.unpack("<f", struct.pack("<f", v))[0]


def wire_value_bytes(buf: bytes) -> bytes:
    """The 4 param_value bytes of a packed MAVLink 2 PARAM_VALUE / PARAM_SET frame."""
    assert buf[0] == 0xFD
    return (buf[10 : 10 + buf[1]] + b"\0" * 4)[:4]


def c_client_set(gcs, name, raw, mav_type, target=(1, 1)):
    """A received PARAM_SET whose value bytes are exactly `raw`, as a C client (QGC, MAVSDK)
    sends them; pymavlink's own float packing could change a signalling-NaN pattern."""
    msg = gcs.param_set_encode(*target, name.encode(), struct.unpack("<f", raw)[0], mav_type)
    payload = raw + struct.pack("<BB16sB", *target, name.encode(), mav_type)
    [parsed] = mavlink.MAVLink(None).parse_buffer(msg._pack(gcs, msg.crc_extra, payload))
    assert wire_value_bytes(parsed.get_msgbuf()) == raw
    return parsed


def run_list(svc, ctx, t0=0, peer=GCS, max_ticks=10_000):
    """Ticks until the stream to `peer` ends; returns the number of ticks."""
    for n in range(1, max_ticks + 1):
        svc.tick(t0 + n * TICK_US)
        if peer not in svc.streaming_to:
            return n
    raise AssertionError("the list stream never ended")


# --- PARAM_REQUEST_LIST -------------------------------------------------------------------------
@pytest.mark.parametrize("through_wire", [False, True])
def test_list_streams_every_parameter_once_in_index_order(svc, ctx, gcs, through_wire):
    store = ctx.autopilot.params
    req = gcs.param_request_list_encode(1, 0)  # QGC sends it to MAV_COMP_ID_ALL
    feed(svc, on_wire(req, gcs) if through_wire else req, GCS, 0)
    assert not ctx.outbox, "the stream is paced by tick, not answered in the handler"
    svc.tick(TICK_US)
    first = values(ctx)
    assert 1 <= len(first) <= LIST_BURST < store.count, "the first value goes out at once, not all"
    ticks = 1 + run_list(svc, ctx, TICK_US)
    out = values(ctx)
    assert len(out) == store.count
    assert ticks * TICK_US < 5_000_000, "QGC wants the whole list well within 5 s"
    assert all(to == GCS for _, to in out)
    msgs = [received(m, ctx) for m, _ in out]
    assert [m.param_index for m in msgs] == list(range(store.count))
    assert {m.param_count for m in msgs} == {store.count}
    assert [m.param_id for m in msgs] == [d.name for d in store.definitions]
    assert all(m.param_type == store.definition(m.param_id).mav_param_type for m in msgs)
    assert {m.param_type for m in msgs} == {MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32}
    assert dict(decoded(m) for m in msgs) == {n: f32(v) for n, v in store.items()}
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in msgs)
    svc.tick((ticks + 10) * TICK_US)
    assert len(values(ctx)) == store.count, "nothing more once the list is done"


def test_list_is_paced_by_simulated_time(svc, ctx, gcs):
    feed(svc, gcs.param_request_list_encode(1, 1), GCS, 1_000_000)
    svc.tick(1_000_000)
    assert len(values(ctx)) == 1, "one value on the tick of the request"
    svc.tick(1_000_000)
    assert len(values(ctx)) == 1, "no time, no more values"
    svc.tick(1_000_000 + 10_000)
    assert len(values(ctx)) == 1 + int(10_000e-6 * LIST_RATE_HZ)
    before = len(values(ctx))
    svc.tick(60_000_000)  # a long gap never bursts more than LIST_BURST
    assert len(values(ctx)) - before == LIST_BURST


def test_list_to_two_peers_and_restart(svc, ctx, gcs):
    store = ctx.autopilot.params
    feed(svc, gcs.param_request_list_encode(1, 0), GCS, 0)
    for n in range(1, 6):
        svc.tick(n * TICK_US)
    feed(svc, gcs.param_request_list_encode(1, 0), API, 5 * TICK_US)
    feed(svc, gcs.param_request_list_encode(1, 0), GCS, 5 * TICK_US)  # QGC's retry: restart
    run_list(svc, ctx, 5 * TICK_US, GCS)
    run_list(svc, ctx, 5 * TICK_US, API)
    for peer in (GCS, API):
        idx = [m.param_index for m, to in values(ctx) if to == peer]
        restarted = idx[idx.index(0, 1) :] if peer == GCS else idx
        assert restarted == list(range(store.count))
    assert svc.streaming_to == ()


# --- PARAM_REQUEST_READ -------------------------------------------------------------------------
@pytest.mark.parametrize("through_wire", [False, True])
def test_read_by_name(svc, ctx, gcs, through_wire):
    store = ctx.autopilot.params
    req = gcs.param_request_read_encode(1, 1, b"SYS_AUTOSTART", -1)
    feed(svc, on_wire(req, gcs) if through_wire else req)
    [(msg, to)] = values(ctx)
    assert to == GCS
    m = received(msg, ctx)
    assert decoded(m) == ("SYS_AUTOSTART", 4001)
    assert m.param_type == MAV_PARAM_TYPE_INT32
    assert (m.param_index, m.param_count) == (store.index_of("SYS_AUTOSTART"), store.count)
    assert m.param_value != 4001.0, "byte-wise, not cast"


def test_read_by_index_ignores_the_name(svc, ctx, gcs):
    store = ctx.autopilot.params
    i = store.index_of("MIS_TAKEOFF_ALT")
    feed(svc, on_wire(gcs.param_request_read_encode(1, 1, b"SYS_AUTOSTART", i), gcs))
    feed(svc, on_wire(gcs.param_request_read_encode(1, 1, b"", store.count - 1), gcs))
    a, b = (received(m, ctx) for m, _ in values(ctx))
    assert (a.param_id, a.param_index, a.param_type) == ("MIS_TAKEOFF_ALT", i, MAV_PARAM_TYPE_REAL32)
    assert a.param_value == pytest.approx(store.get("MIS_TAKEOFF_ALT"))
    assert (b.param_id, b.param_index) == (store.definitions[-1].name, store.count - 1)


def test_read_answers_what_the_list_said(svc, ctx, gcs):
    store = ctx.autopilot.params
    for i in (0, 17, store.count // 2):
        feed(svc, gcs.param_request_read_encode(1, 1, b"", i))
        m = received(values(ctx)[-1][0], ctx)
        feed(svc, gcs.param_request_read_encode(1, 1, m.param_id.encode(), -1))
        n = received(values(ctx)[-1][0], ctx)
        assert (n.param_id, n.param_index, n.param_count, n.param_value) == (m.param_id, i, store.count, m.param_value)


@pytest.mark.parametrize(
    "name, index",
    [
        (b"NOT_A_PARAM", -1),
        (b"sys_autostart", -1),
        (b"", -1),
        (b"", 5000),
        (b"", 32767),
        (b"_HASH_CHECK", -1),  # not answered: QGC 5.1 then asks for the list after 1 s
    ],
)
def test_read_unknown_gets_no_answer(svc, ctx, gcs, name, index):
    feed(svc, on_wire(gcs.param_request_read_encode(1, 1, name, index), gcs))
    svc.tick(TICK_US)
    assert ctx.outbox == []


# --- PARAM_SET ----------------------------------------------------------------------------------
@pytest.mark.parametrize("through_wire", [False, True])
def test_set_real32_echoes_the_new_value_to_everyone(svc, ctx, gcs, through_wire):
    store = ctx.autopilot.params
    msg = gcs.param_set_encode(1, 1, b"RTL_RETURN_ALT", 40.0, MAV_PARAM_TYPE_REAL32)
    feed(svc, on_wire(msg, gcs) if through_wire else msg)
    assert store.get("RTL_RETURN_ALT") == 40.0
    [(echo, to)] = values(ctx)
    assert to is None
    m = received(echo, ctx)
    assert (m.param_id, m.param_value, m.param_type) == ("RTL_RETURN_ALT", 40.0, MAV_PARAM_TYPE_REAL32)
    assert (m.param_index, m.param_count) == (store.index_of("RTL_RETURN_ALT"), store.count)
    assert texts(ctx) == []
    svc.tick(TICK_US)
    assert len(values(ctx)) == 1, "the echo is not sent twice"


@pytest.mark.parametrize("value", [4, 0, 1, 2**31 - 1, -(2**31), 123456789, -1, *SNAN_INTS])
def test_set_int32_bytewise_round_trip(svc, ctx, gcs, value):
    """MAVSDK/QGC send INT32 byte-wise; the echo carries the same 4 bytes back, even when they
    spell a signalling NaN (which a float32 round trip in Python would quieten)."""
    store = ctx.autopilot.params
    name = "CAL_MAG1_ID"  # INT32 without limits
    raw = encode_bytewise_bytes(value, "INT32")
    feed(svc, c_client_set(gcs, name, raw, MAV_PARAM_TYPE_INT32))
    assert store.get(name) == value
    [(echo, to)] = values(ctx)
    assert to is None
    out_buf = echo.pack(ctx.mav)
    assert wire_value_bytes(out_buf) == raw
    [m] = mavlink.MAVLink(None).parse_buffer(out_buf)
    assert (m.param_id, m.param_type, m.param_index) == (name, MAV_PARAM_TYPE_INT32, store.index_of(name))
    assert decode_bytewise_bytes(wire_value_bytes(out_buf), "INT32") == value
    if not math.isnan(m.param_value):  # what a pymavlink client decodes
        assert decode_bytewise(m.param_value, "INT32") == value


def test_int32_through_a_pymavlink_client(svc, ctx, gcs):
    """A pymavlink GCS packs the float itself; outside the NaN patterns that is exact too."""
    feed(
        svc,
        on_wire(gcs.param_set_encode(1, 1, b"CAL_MAG1_ID", encode_bytewise(-123, "INT32"), MAV_PARAM_TYPE_INT32), gcs),
    )
    assert ctx.autopilot.params.get("CAL_MAG1_ID") == -123
    assert decoded(received(values(ctx)[0][0], ctx)) == ("CAL_MAG1_ID", -123)


def test_set_int32_as_mavsdk_sends_it(svc, ctx, gcs):
    """docs/mavsdk.md §9: set_param_int 4 arrives as 5.6e-45, type INT32; the echo must match."""
    feed(
        svc, on_wire(gcs.param_set_encode(1, 1, b"NAV_DLL_ACT", encode_bytewise(3, "INT32"), MAV_PARAM_TYPE_INT32), gcs)
    )
    assert ctx.autopilot.params.get("NAV_DLL_ACT") == 3
    assert ctx.autopilot.param("NAV_DLL_ACT") == 3, "the autopilot sees the change at once"
    m = received(values(ctx)[0][0], ctx)
    assert decoded(m) == ("NAV_DLL_ACT", 3) and m.param_type == MAV_PARAM_TYPE_INT32


@pytest.mark.parametrize(
    "name, value, mav_type, why",
    [
        ("MPC_XY_VEL_MAX", 25.0, MAV_PARAM_TYPE_REAL32, "above max"),
        ("MPC_XY_VEL_MAX", -1.0, MAV_PARAM_TYPE_REAL32, "below min"),
        ("MPC_XY_VEL_MAX", math.nan, MAV_PARAM_TYPE_REAL32, "finite"),
        ("MPC_XY_VEL_MAX", math.inf, MAV_PARAM_TYPE_REAL32, "finite"),
        ("MPC_XY_VEL_MAX", encode_bytewise(15, "INT32"), MAV_PARAM_TYPE_INT32, "type"),
        ("NAV_DLL_ACT", 3.0, MAV_PARAM_TYPE_REAL32, "type"),  # a cast, not byte-wise: refused
        ("NAV_DLL_ACT", encode_bytewise(4, "INT32"), MAV_PARAM_TYPE_INT32, "one of"),
        ("SYS_AUTOSTART", encode_bytewise(-5, "INT32"), MAV_PARAM_TYPE_INT32, "below min"),
        ("COM_RC_IN_MODE", encode_bytewise(1, "INT32"), 4, "type"),  # MAV_PARAM_TYPE_INT16
    ],
)
def test_set_refused_keeps_value_and_echoes_it(svc, ctx, gcs, name, value, mav_type, why):
    store = ctx.autopilot.params
    before = store.get(name)
    feed(svc, on_wire(gcs.param_set_encode(1, 1, name.encode(), value, mav_type), gcs))
    assert store.get(name) == before
    [(echo, to)] = values(ctx)
    assert to == GCS
    m = received(echo, ctx)
    d = store.definition(name)
    assert (m.param_id, m.param_type) == (name, d.mav_param_type), "the parameter's own type"
    assert decoded(m) == (name, before)
    text = "".join(texts(ctx))  # one STATUSTEXT, or chunks of one
    assert name in text and why in text
    assert all(len(t) <= 50 for t in texts(ctx))


def test_long_refusal_text_is_chunked(svc, ctx, gcs):
    feed(svc, gcs.param_set_encode(1, 1, b"NAV_DLL_ACT", encode_bytewise(4, "INT32"), MAV_PARAM_TYPE_INT32))
    chunks = [m for m, to in ctx.outbox if m.get_type() == "STATUSTEXT"]
    assert len(chunks) >= 2 and all(to is None for m, to in ctx.outbox if m in chunks)
    assert {m.id for m in chunks} != {0} and len({m.id for m in chunks}) == 1
    assert [m.chunk_seq for m in chunks] == list(range(len(chunks)))
    assert len(chunks[-1].text) < 50
    whole = "".join(m.text for m in chunks)
    assert whole.startswith("Param NAV_DLL_ACT") and "one of" in whole
    assert {m.severity for m in chunks} == {mavlink.MAV_SEVERITY_WARNING}


def test_set_unknown_name_gets_no_param_value(svc, ctx, gcs):
    feed(svc, on_wire(gcs.param_set_encode(1, 1, b"NOT_A_PARAM", 1.0, MAV_PARAM_TYPE_REAL32), gcs))
    feed(svc, gcs.param_set_encode(1, 1, b"_HASH_CHECK", 1.0, 5))
    svc.tick(TICK_US)
    assert values(ctx) == []


def test_hash_check_set_stops_the_stream(svc, ctx, gcs):
    feed(svc, gcs.param_request_list_encode(1, 0))
    svc.tick(TICK_US)
    sent = len(values(ctx))
    feed(svc, gcs.param_set_encode(1, 1, b"_HASH_CHECK", 0.0, 5))
    svc.tick(100 * TICK_US)
    assert 0 < sent == len(values(ctx)) < ctx.autopilot.params.count
    assert svc.streaming_to == ()


def test_change_from_elsewhere_is_broadcast_on_tick(svc, ctx):
    ctx.autopilot.params.set("MPC_XY_CRUISE", 6.5)
    assert values(ctx) == []
    svc.tick(TICK_US)
    [(msg, to)] = values(ctx)
    assert to is None and decoded(received(msg, ctx)) == ("MPC_XY_CRUISE", 6.5)
    svc.close()
    ctx.autopilot.params.set("MPC_XY_CRUISE", 7.0)
    svc.tick(2 * TICK_US)
    assert len(values(ctx)) == 1


# --- addressing and robustness ------------------------------------------------------------------
@pytest.mark.parametrize("target", [(2, 1), (2, 0), (255, 0), (1, 100), (1, 190)])
def test_messages_for_another_system_or_component_are_ignored(svc, ctx, gcs, target):
    store = ctx.autopilot.params
    ts, tc = target
    feed(svc, gcs.param_request_list_encode(ts, tc))
    feed(svc, gcs.param_request_read_encode(ts, tc, b"SYS_AUTOSTART", -1))
    feed(svc, gcs.param_request_read_encode(ts, tc, b"", 3))
    feed(svc, gcs.param_set_encode(ts, tc, b"RTL_RETURN_ALT", 45.0, MAV_PARAM_TYPE_REAL32))
    for n in range(1, 50):
        svc.tick(n * TICK_US)
    assert ctx.outbox == []
    assert store.get("RTL_RETURN_ALT") != 45.0


def test_broadcast_target_is_accepted(svc, ctx, gcs):
    feed(svc, gcs.param_request_read_encode(0, 0, b"SYS_AUTOSTART", -1))
    feed(svc, gcs.param_set_encode(0, 0, b"RTL_RETURN_ALT", 45.0, MAV_PARAM_TYPE_REAL32))
    assert len(values(ctx)) == 2 and ctx.autopilot.params.get("RTL_RETURN_ALT") == 45.0


def test_param_id_null_padding_and_full_16_chars(svc, ctx, gcs):
    store = ctx.autopilot.params
    name16 = next(d.name for d in store.definitions if len(d.name) == 16)
    for raw in (b"SYS_AUTOSTART\0\0\0", b"SYS_AUTOSTART\0junk", name16.encode()):
        feed(svc, on_wire(gcs.param_request_read_encode(1, 1, raw, -1), gcs))
    names = [received(m, ctx).param_id for m, _ in values(ctx)]
    assert names == ["SYS_AUTOSTART", "SYS_AUTOSTART", name16]
    out = values(ctx)[-1][0].pack(ctx.mav)
    assert name16.encode() in out, "a 16-character id goes out without a terminator"


@pytest.mark.parametrize(
    "raw", [b"\xff\xfeSYS", "SYS_AUTOSTÄRT".encode(), b"SYS AUTOSTART", b"\x01\x02\x03", b"\x80" * 16]
)
def test_garbage_param_id_is_ignored_and_logged(svc, ctx, gcs, caplog, raw):
    caplog.set_level(logging.WARNING, "firmware_bridge.mavlink.services.params")
    feed(svc, on_wire(gcs.param_request_read_encode(1, 1, raw, -1), gcs))
    feed(svc, gcs.param_set_encode(1, 1, raw, 1.0, MAV_PARAM_TYPE_REAL32))
    assert ctx.outbox == []
    assert "param_id" in caplog.text


def test_a_broken_message_never_raises(svc, ctx, gcs, caplog):
    store = ctx.autopilot.params
    before = store.get("RTL_RETURN_ALT")
    msg = gcs.param_set_encode(1, 1, b"RTL_RETURN_ALT", 1.0, MAV_PARAM_TYPE_REAL32)
    msg.param_value = "forty"  # not a number: refused like any bad value
    feed(svc, msg)
    assert store.get("RTL_RETURN_ALT") == before
    assert [to for _, to in values(ctx)] == [GCS] and "forty" in "".join(texts(ctx))
    ctx.outbox.clear()
    msg = gcs.param_request_read_encode(1, 1, b"SYS_AUTOSTART", -1)
    msg.param_index = None  # cannot come off the wire: logged and dropped
    feed(svc, msg)
    assert ctx.outbox == [] and "internal error" in caplog.text

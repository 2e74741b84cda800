"""The log protocol service, sans-I/O (docs/ulog.md §4): a pymavlink encoder plays the ground
station, handlers and ticks are called directly and the outbox is decoded as a client would."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.log_files import CHUNK, DATA_PER_TICK, LogFilesService
from sitl.airframe import Airframe
from sitl.geodesy import Home

GCS = ("127.0.0.1", 14550)
NAMES = ("2026-01-02/10_00_00.ulg", "2026-01-01/23_59_59.ulg", "2026-01-02/10_00_00_1.ulg")


@pytest.fixture(scope="module")
def autopilot():
    return Autopilot(Airframe.load("x500"), Home())


@pytest.fixture
def logs(tmp_path):
    root = tmp_path / "log"
    for i, name in enumerate(NAMES):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(bytes(range(256)) * (i + 1) + b"x" * i)
    (root / "2026-01-02" / "notes.txt").write_text("not a log")
    return root


def make(autopilot, root, writing=None):
    ctx = NodeContext(new_encoder(1), autopilot)
    return ctx, LogFilesService(ctx, root, writing)


def feed(svc, msg):
    wire = mavlink.MAVLink(None).parse_buffer(msg.pack(new_encoder(255, 190)))
    svc.handlers[msg.get_type()](wire[0], GCS, 0)


def drain(ctx, svc, ticks=200):
    out = []
    for _ in range(ticks):
        svc.tick(0)
        while ctx.outbox:
            msg, to = ctx.outbox.pop(0)
            assert to == GCS
            out.extend(mavlink.MAVLink(None).parse_buffer(msg.pack(ctx.mav)))
    return out


def test_list_ids_oldest_first_ranges_and_empty(autopilot, logs, tmp_path):
    ctx, svc = make(autopilot, logs)
    g = new_encoder(255, 190)
    feed(svc, g.log_request_list_encode(1, 1, 0, 0xFFFF))
    entries = drain(ctx, svc)
    assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 3, 2), (1, 3, 2), (2, 3, 2)]
    sizes = [(logs / n).stat().st_size for n in sorted(NAMES)]
    assert [e.size for e in entries] == sizes
    assert entries[0].time_utc == 1767311999 and entries[1].time_utc == entries[2].time_utc == 1767348000
    feed(svc, g.log_request_list_encode(1, 1, 1, 1))  # a re-request of one entry
    assert [(e.id, e.last_log_num) for e in drain(ctx, svc)] == [(1, 1)]
    feed(svc, g.log_request_list_encode(2, 1, 0, 0xFFFF))  # another system's
    assert drain(ctx, svc) == []
    ctx, svc = make(autopilot, tmp_path / "none")
    feed(svc, g.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert [(e.id, e.num_logs, e.size) for e in drain(ctx, svc)] == [(0, 0, 0)]


def test_data_is_rate_limited_exact_and_bad_requests_change_nothing(autopilot, logs):
    ctx, svc = make(autopilot, logs)
    g = new_encoder(255, 190)
    feed(svc, g.log_request_list_encode(1, 1, 0, 0xFFFF))
    drain(ctx, svc)
    blob = (logs / sorted(NAMES)[2]).read_bytes()
    feed(svc, g.log_request_data_encode(1, 1, 2, 0, 0xFFFFFFFF))
    svc.tick(0)
    assert len(ctx.outbox) == DATA_PER_TICK  # no flood: a few per tick
    got = drain(ctx, svc)
    assert b"".join(bytes(m.data[: m.count]) for m in got) == blob
    assert [m.ofs for m in got] == list(range(0, len(blob) + 1, CHUNK))[: len(got)]
    assert got[-1].count == len(blob) % CHUNK
    feed(svc, g.log_request_data_encode(1, 1, 2, 180, 100))  # a range from the middle
    assert [(m.ofs, m.count) for m in drain(ctx, svc)] == [(180, 90), (270, 10)]

    before = {p: p.read_bytes() for p in logs.rglob("*") if p.is_file()}
    feed(svc, g.log_request_data_encode(1, 1, 3, 0, 0xFFFFFFFF))  # unknown id: no answer, as PX4
    assert drain(ctx, svc) == []
    feed(svc, g.log_request_data_encode(1, 1, 2, len(blob), 90))  # at the end: one empty LOG_DATA
    assert [(m.id, m.ofs, m.count) for m in drain(ctx, svc)] == [(2, len(blob), 0)]
    feed(svc, g.log_request_data_encode(1, 1, 2, 10**9, 90))
    assert [(m.ofs, m.count) for m in drain(ctx, svc)] == [(10**9, 0)]
    feed(svc, g.log_request_data_encode(1, 1, 2, 0, 0xFFFFFFFF))
    feed(svc, g.log_request_end_encode(1, 1))  # stops the transfer
    assert drain(ctx, svc) == []
    assert {p: p.read_bytes() for p in logs.rglob("*") if p.is_file()} == before


def test_erase_keeps_the_log_being_written(autopilot, logs):
    writing = logs / NAMES[2]
    ctx, svc = make(autopilot, logs, lambda: writing)
    g = new_encoder(255, 190)
    feed(svc, g.log_erase_encode(1, 1))
    assert sorted(p.relative_to(logs).as_posix() for p in logs.rglob("*.ulg")) == [NAMES[2]]
    assert not (logs / "2026-01-01").exists() and (logs / "2026-01-02" / "notes.txt").exists()
    feed(svc, g.log_request_list_encode(1, 1, 0, 0xFFFF))
    assert [(e.id, e.num_logs) for e in drain(ctx, svc)] == [(0, 1)]

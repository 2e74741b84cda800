"""The ULog writer (docs/ulog.md §1) read back by pyulog: every base type, arrays, INFO,
PARAMETER and LOGGING messages; and the topic table's rows fit their formats."""

from __future__ import annotations

import io
import math

import pytest
from pyulog import ULog

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.ulog.topics import LOGGED
from firmware_bridge.ulog.writer import Topic, UlogWriter
from sitl.airframe import Airframe
from sitl.geodesy import Home

ALL = Topic(
    "all_types",
    (
        ("uint64_t", "timestamp"),
        ("int8_t", "a"),
        ("uint8_t", "b"),
        ("int16_t", "c"),
        ("uint16_t", "d"),
        ("int32_t", "e"),
        ("uint32_t", "f"),
        ("int64_t", "g"),
        ("double", "h"),
        ("bool", "i"),
        ("float[3]", "v"),
    ),
)


def test_pyulog_reads_what_the_writer_writes():
    out = io.BytesIO()
    w = UlogWriter(out)
    w.header(1234)
    w.format(ALL)
    w.info("sys_name", "PX4")
    w.info("ver_sw_release", 0x010F0000, "uint32_t")
    w.info("time_ref_utc", -3600)
    w.param("MPC_XY_VEL_MAX", 12.5, is_int=False)
    w.param("COM_ARM_WO_GPS", 1, is_int=True)
    msg_id = w.add_logged_msg(ALL)
    extremes = (-5, 250, -30000, 60000, -(2**31), 2**32 - 1, -(2**62), math.pi)
    rows = [(2000 + k, *extremes, k % 2 == 0, k, 0.5, -1e3) for k in range(3)]
    for r in rows:
        w.data(msg_id, ALL, r)
    w.logging(4, 2500, "Armed by external command")
    assert w.bytes_written == len(out.getvalue())

    ulog = ULog(io.BytesIO(out.getvalue()))
    assert ulog.start_timestamp == 1234
    assert ulog.msg_info_dict == {"sys_name": "PX4", "ver_sw_release": 0x010F0000, "time_ref_utc": -3600}
    assert ulog.initial_parameters == {"MPC_XY_VEL_MAX": 12.5, "COM_ARM_WO_GPS": 1}
    (data,) = ulog.data_list
    assert data.name == "all_types" and data.multi_id == 0
    for k, r in enumerate(rows):
        got = tuple(data.data[n][k] for n in ("timestamp", "a", "b", "c", "d", "e", "f", "g", "h", "i"))
        assert got == r[:10]
        assert [data.data[f"v[{j}]"][k] for j in range(3)] == [r[10], 0.5, -1000.0]
    (line,) = ulog.logged_messages
    assert (line.log_level, line.timestamp, line.message) == (ord("4"), 2500, "Armed by external command")


def test_a_topic_starts_with_its_timestamp():
    with pytest.raises(ValueError):
        Topic("bad", (("float", "x"),))


def test_every_logged_topic_builds_rows_that_pack():
    ap = Autopilot(Airframe.load("x500"), Home())
    out = io.BytesIO()
    w = UlogWriter(out)
    w.header(0)
    for logged in LOGGED:
        w.format(logged.topic)
    ids = [w.add_logged_msg(logged.topic) for logged in LOGGED]
    for t_us in range(0, 2_000_000, 4000):
        ap.tick(t_us, [])
        for i, logged in enumerate(LOGGED):
            row = logged.build(ap, t_us)
            if row is not None:
                w.data(ids[i], logged.topic, row)
    assert {d.name for d in ULog(io.BytesIO(out.getvalue())).data_list} >= {"vehicle_status", "actuator_outputs"}

"""`sitl bench abuse` at its smallest (docs/abuse.md §5): a fuzz of 20,000 hostile datagrams after
which the vehicle flies, a flood during a mission with every probe acked, a short soak of a
looping mission (5 minutes); each against `sitl run`'s vehicle (a child process, real UDP, ephemeral ports).
Figures are printed by the benches, never asserted on."""

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.param_defs import SetStatus, check_value
from sitl_cli.abuse_frames import EXCLUDED_COMMANDS, EXCLUDED_MESSAGES, VEHICLE_SYSID, HostileDatagrams
from sitl_cli.bench_abuse import bench_fuzz
from sitl_cli.bench_abuse_load import SQUARE_NE_M, bench_flood, bench_soak

pytestmark = pytest.mark.timeout(300)


def _decode_all(datagrams):
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    for d in datagrams:
        p.buf, p.buf_index, p.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = p.parse_buffer(d) or []
        except Exception:  # pymavlink raises on some of them: the node catches that
            continue
        yield from (m for m in msgs if m.get_type() != "BAD_DATA")


def _obeyed_param_set(gen, m) -> bool:
    import struct

    d = gen.param_by_name.get(m.param_id if isinstance(m.param_id, str) else "")
    own = mavlink.MAV_PARAM_TYPE_INT32 if d is not None and d.type == "INT32" else mavlink.MAV_PARAM_TYPE_REAL32
    if d is None or m.param_type != own:
        return False
    value = struct.unpack("<i" if d.type == "INT32" else "<f", struct.pack("<f", m.param_value))[0]
    return check_value(d, value)[0] == SetStatus.OK


def test_the_same_seed_gives_the_same_datagrams_and_nothing_excluded_reaches_the_vehicle():
    a, b = HostileDatagrams(7).batch(20_000), HostileDatagrams(7).batch(20_000)
    assert a == b
    assert a != HostileDatagrams(8).batch(20_000)
    gen = HostileDatagrams(7)
    msgs = list(_decode_all(gen.batch(20_000)))
    kinds = {m.get_type() for m in msgs}
    assert len(msgs) > 20_000 and len(kinds) > 100  # most of the common dialect, with valid CRCs
    leaked = []
    for m in msgs:
        if getattr(m, "target_system", None) not in (0, VEHICLE_SYSID):
            continue
        kind = m.get_type()
        if (
            kind in ("COMMAND_LONG", "COMMAND_INT")
            and m.command in EXCLUDED_COMMANDS
            or kind in EXCLUDED_MESSAGES
            or (kind == "PARAM_SET" and _obeyed_param_set(gen, m))
        ):
            leaked.append(m)
    assert not leaked, leaked[:5]
    # and they are sent, to other systems
    others = [m for m in msgs if m.get_type() == "COMMAND_LONG" and m.command in EXCLUDED_COMMANDS]
    assert others


def test_after_20000_hostile_datagrams_the_vehicle_flies():
    r = bench_fuzz(20_000, seed=3, speed=5.0, flight_wall_s=90.0)
    c = r["child"]
    assert r["exit_code"] in (0, -15), r["log_tail"]
    assert c["errors"] == 0, c["first_errors"]
    assert c["by_port"][str(r["port"])] == r["sent"] == 20_000  # the windows lose none
    assert c["rx_count"] > 20_000 and c["rx_errors"] > 1_000
    assert sum(c["command_acks"].values()) > 100 and c["mission_acks"]  # refusals went out
    assert r["flight_passed"], r["flight_stage"]


def test_the_fuzz_catches_a_handler_that_raises():
    r = bench_fuzz(2_000, seed=3, speed=5.0, flight_wall_s=60.0, child_config={"raise_in": "PARAM_REQUEST_READ"})
    c = r["child"]
    assert c["errors"] > 0
    assert any("handler for PARAM_REQUEST_READ failed" in line for line in c["first_errors"]), c["first_errors"]


def test_a_flood_during_a_mission_every_probe_is_acked_and_the_mission_completes():
    # the vehicle's receive buffer overflows on a busy machine: a probe is resent up to 5 times
    r = bench_flood(rate=2_000, seconds=60.0, sources=4, speed=3.0, probe_tries=5)
    assert r["errors"] == 0, r["first_errors"]
    assert r["sent"] > 10_000 and r["received"] > 0
    assert r["probes"] > 5 and r["timeouts"] == 0 and r["not_accepted"] == 0
    assert r["mission_done"] and r["reached"] >= len(SQUARE_NE_M)


def test_a_looping_mission_keeps_flying_for_5_simulated_minutes():
    samples = []
    r = bench_soak(hours=5 / 60, sample_s=60.0, report=samples.append, wall_limit_s=200.0)
    assert r["stopped"] == "", r["stopped"]
    assert r["errors"] == 0, r["first_errors"]
    assert len(samples) == 5 and all(s["flying"] for s in samples), samples
    assert r["growth_kb"] < 50 * 1024  # loose: a leak of this size in 5 minutes would be plain

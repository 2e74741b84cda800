"""End to end with bad input on the wire: a real `sitl run` subprocess is flooded with random
and mutated MAVLink over loopback UDP, then must still heartbeat, arm, take off and land;
in flight, NaN/infinite setpoints and an out-of-range reposition change nothing; an unknown
command is UNSUPPORTED.

The flood (FUZZ_PACKETS datagrams, seeded, so a failure replays) is random bytes, valid
frames with flipped bits, truncated frames, frames with a wrong CRC, valid messages of every
common-dialect type with random field values (NaN, infinities, huge and extreme values),
MAVLink 1 frames, several frames per datagram, and valid state-changing messages for another
system. It goes out from its own socket as fast as the vehicle takes it: a PING (which the
vehicle echoes) follows every FUZZ_BATCH datagrams and at most FUZZ_WINDOW of them are
unanswered, so the vehicle's socket buffer does not overflow and every datagram is parsed.

Random-valued messages for this vehicle leave out what legitimately changes it for good
(DO_SET_HOME, parameter values it would accept, a signing key, ...) and send arming, mission start,
termination, reboot, motor test and message-interval commands only with values that must be
refused; the checks after the flood rely on that: still disarmed, not terminated, every
parameter and the home position unchanged.
"""

from __future__ import annotations

import math
import random
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import (
    HOLD,
    LAND,
    NAN,
    OFFBOARD,
    ON_GROUND,
    OTHER_SYSTEM,
    TAKEOFF,
    Gcs,
    connected_gcs,
    distance_m,
    int32_as_float,
    is_,
    offset_deg,
    param_decoded,
    param_raw,
    running_vehicle,
)

M = mavlink
SEED = 20261213
FUZZ_PACKETS = 100_000
FUZZ_BATCH = 100  # datagrams between flow-control PINGs
FUZZ_WINDOW = 2  # PINGs that may be unanswered at a time
FUZZ_BUDGET_S = 90.0  # the flood must be done within this (wall seconds)
PING_MARK = 0x5A000000  # seq of our flow-control PINGs
FUZZ_ID = (255, 191)  # source ids of the flow-control PINGs
ACK_TIMEOUT_S = 1.2

pytestmark = pytest.mark.timeout(150)

F32_MAX = 3.4028234663852886e38
SPECIAL_FLOATS = [
    math.nan,
    math.inf,
    -math.inf,
    F32_MAX,
    -F32_MAX,
    1e38,
    -1e38,
    1e-45,
    -0.0,
    0.0,
    1.0,
    -1.0,
    0.5,
    1e10,
    -1e10,
    2.0**31,
    65535.0,
]
INVALID_FLOATS = [math.inf, -math.inf, F32_MAX, -F32_MAX]  # refused by any command parameter that is used
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
HANDLED = [
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "MANUAL_CONTROL",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET",
    "SET_ACTUATOR_CONTROL_TARGET",
    "HEARTBEAT",
    "PING",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
]
# commands the vehicle implements, fuzzed with any values (nothing they accept outlives the flood)
FREE_COMMANDS = [22, 21, 20, 192, 34, 178, 224, 183, 420, 401, 512, 520, 519, 410, 176, 31000, 0, 65535]
# commands fuzzed only with values that must be refused (else they would arm, terminate, reboot, ...)
REFUSE_ONLY_COMMANDS = [400, 300, 185, 246, 209, 511]
KEEP_OUT_COMMANDS = {179}  # DO_SET_HOME: accepted with many values, and home must stay for the checks
MSG_CLASSES = {c.msgname: c for c in M.mavlink_map.values()}


def _float(rng: random.Random) -> float:
    r = rng.random()
    if r < 0.45:
        return rng.choice(SPECIAL_FLOATS)
    if r < 0.7:
        return float(rng.randint(-10, 100))
    return rng.uniform(-1e6, 1e6)


def _int(rng: random.Random, kind: str) -> int:
    lo, hi = INT_RANGES[kind]
    r = rng.random()
    if r < 0.3:
        return rng.choice((lo, hi, 0, 1, hi // 2 + 1))
    if r < 0.5:
        return max(lo, min(hi, rng.randint(-5, 300)))
    return rng.randint(lo, hi)


def _value(rng: random.Random, kind: str, n: int):
    if kind == "char":
        n = rng.randint(0, n)
        return rng.randbytes(n) if rng.random() < 0.3 else bytes(rng.randrange(0x20, 0x7F) for _ in range(n))
    one = (lambda: _float(rng)) if kind in ("float", "double") else (lambda: _int(rng, kind))
    return [one() for _ in range(n)] if n else one()


def random_message(rng: random.Random, cls, target_system: int):
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = {f: _value(rng, t, lengths.get(f, 0)) for f, t in zip(cls.fieldnames, cls.fieldtypes)}
    for f in ("target_system", "target"):
        if f in values:
            values[f] = target_system
    if "target_component" in values and rng.random() < 0.8:
        values["target_component"] = rng.choice((0, 1, 1, 190))
    name = cls.msgname
    for_us = target_system in (0, TARGET_SYSTEM[0])
    if name in ("COMMAND_LONG", "COMMAND_INT"):
        if rng.random() < 0.75:
            values["command"] = rng.choice(FREE_COMMANDS + REFUSE_ONLY_COMMANDS)
        for p in ("param2", "param3", "param4", "param5", "param6", "param7"):
            if p in values and rng.random() < 0.3:
                values[p] = rng.choice((math.nan, 0.0, 1.0))
        if for_us and values["command"] in REFUSE_ONLY_COMMANDS:
            values["param1"] = rng.choice(INVALID_FLOATS)  # every one of them refuses this param1
        elif for_us and values["command"] in KEEP_OUT_COMMANDS:
            values["command"] = 31000
    if name == "PARAM_SET" and target_system in (0, TARGET_SYSTEM[0]):
        real = rng.choice(PARAM_NAMES) if PARAM_NAMES else b"MPC_XY_CRUISE"
        kind = PARAM_TYPES.get(real, M.MAV_PARAM_TYPE_REAL32)
        r = rng.random()
        if r < 0.35:  # a real name, a value it must refuse
            values["param_id"] = real
            if kind == M.MAV_PARAM_TYPE_REAL32 and rng.random() < 0.6:
                values["param_type"], values["param_value"] = kind, rng.choice((math.nan, math.inf, -math.inf))
            else:
                values["param_type"] = rng.choice([t for t in range(0, 12) if t != kind])
        elif r < 0.6:  # a name one character off
            i = rng.randrange(len(real))
            values["param_id"] = real[:i] + bytes([rng.randrange(256)]) + real[i + 1 :]
            if values["param_id"].split(b"\0")[0] in PARAM_TYPES:
                values["param_id"] = b"X" + real[1:]
        elif values["param_id"].split(b"\0")[0] in PARAM_TYPES:
            values["param_id"] = b"\x01"
    if name == "SETUP_SIGNING" and for_us:  # a key it took would outlive the flood: only timestamps it must refuse
        values["initial_timestamp"] = rng.choice((1 << 48, 2**64 - 1))
    if name == "PARAM_SET" and values["param_id"].split(b"\0")[0] == b"_HASH_CHECK":
        values["param_id"] = b"_HASH_CHECX"
    return cls(*[values[f] for f in cls.fieldnames])


# filled in by the test before the flood (names and types from the vehicle's own list)
TARGET_SYSTEM = [1]
PARAM_NAMES: list[bytes] = []
PARAM_TYPES: dict[bytes, int] = {}


def other_system_messages(mav: M.MAVLink, rng: random.Random, home: tuple[float, float]) -> list:
    """Valid messages that would change this vehicle, addressed to another system."""
    o = rng.choice((OTHER_SYSTEM, 2, 254, 200))
    c = rng.choice((1, 0))
    far = offset_deg(home[0], home[1], 500, 500)
    return [
        mav.command_long_encode(o, c, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(o, c, 400, 0, 1, 21196, 0, 0, 0, 0, 0),
        mav.command_long_encode(o, c, 185, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(o, c, 246, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(o, c, 22, 0, -1, 0, 0, 0, NAN, NAN, 600.0),
        mav.command_long_encode(o, c, 179, 0, 0, 0, 0, 0, far[0], far[1], 600.0),
        mav.command_long_encode(o, c, 511, 0, 33, -1, 0, 0, 0, 0, 0),
        mav.command_long_encode(o, c, 209, 0, 1, 0, 50, 2, 0, 0, 0),
        mav.command_int_encode(o, c, 0, 179, 0, 0, 0, 0, 0, 0, round(far[0] * 1e7), round(far[1] * 1e7), 600.0),
        mav.command_int_encode(o, c, 0, 192, 0, 0, -1, 1, 0, NAN, round(far[0] * 1e7), round(far[1] * 1e7), 600.0),
        mav.set_mode_encode(o, 1, rng.choice((0x00030000, 0x05040000, 0x00010000))),
        mav.param_set_encode(o, c, b"MPC_XY_CRUISE", 7.5, M.MAV_PARAM_TYPE_REAL32),
        mav.param_set_encode(o, c, b"COM_DL_LOSS_T", int32_as_float(60), M.MAV_PARAM_TYPE_INT32),
        mav.param_request_list_encode(o, c),
        mav.mission_clear_all_encode(o, 1, rng.choice((0, 1, 2, 255))),
        mav.mission_count_encode(o, 1, 3, 0),
        mav.mission_request_list_encode(o, 1, 0),
        mav.manual_control_encode(o, 1000, -1000, 1000, 1000, 0),
        mav.set_position_target_local_ned_encode(0, o, c, 1, 0, 0, 0, -50, 0, 0, 0, 0, 0, 0, 0, 0),
    ]


def build_flood(rng: random.Random, count: int, V: int, home: tuple[float, float]) -> tuple[list[bytes], dict]:
    """`count` datagrams of every kind; returns them and how many of each kind."""
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    mav1 = M.MAVLink(None, srcSystem=255, srcComponent=190)
    handled = [MSG_CLASSES[n] for n in HANDLED if n in MSG_CLASSES]
    every = list(MSG_CLASSES.values())
    TARGET_SYSTEM[0] = V

    def valid_frame(target: int | None = None, v1: bool = False) -> bytes:
        cls = rng.choice(handled) if rng.random() < 0.6 else rng.choice(every)
        if target is None:
            target = V if rng.random() < 0.85 else 0
        m = random_message(rng, cls, target)
        enc = mav1 if v1 else mav
        enc.srcSystem, enc.srcComponent = rng.choice(
            ((255, 190), (255, 190), (245, 190), (1, 1), (V, 200), (rng.randrange(256), rng.randrange(256)))
        )
        try:
            return bytes(m.pack(enc, force_mavlink1=v1))
        except Exception:  # a value this message type cannot carry: an empty datagram instead
            return b""

    out: list[bytes] = []
    kinds = dict.fromkeys(
        (
            "random bytes",
            "bit flips",
            "truncated",
            "wrong crc",
            "random fields",
            "mavlink1",
            "several per datagram",
            "other system",
            "signed garbage",
        ),
        0,
    )
    weights = [
        ("random bytes", 12),
        ("bit flips", 16),
        ("truncated", 12),
        ("wrong crc", 10),
        ("random fields", 30),
        ("mavlink1", 5),
        ("several per datagram", 5),
        ("other system", 8),
        ("signed garbage", 2),
    ]
    names, w = zip(*weights)
    pool: list[bytes] = []
    others = [bytes(m.pack(mav)) for _ in range(6) for m in other_system_messages(mav, rng, home)]
    while len(out) < count:
        kind = rng.choices(names, w)[0]
        if kind == "random bytes":
            n = rng.choice((1, 2, 3, 5, 8, 10, 11, 12, 20, 64, 255, 263, 280, rng.randint(1, 1400)))
            data = rng.randbytes(n)
            if rng.random() < 0.5:
                data = bytes([rng.choice((0xFD, 0xFE))]) + data
        elif kind in ("bit flips", "truncated", "wrong crc", "signed garbage"):
            base = rng.choice(pool) if pool and rng.random() < 0.5 else valid_frame()
            if not base:
                continue
            b = bytearray(base)
            if kind == "bit flips":
                for _ in range(rng.randint(1, 4)):
                    i = rng.randrange(len(b))
                    b[i] ^= 1 << rng.randrange(8)
            elif kind == "truncated":
                del b[rng.randint(1, len(b) - 1) :]
            elif kind == "wrong crc":
                old = b[-2:]
                while b[-2:] == old:
                    b[-2:] = bytes((rng.randrange(256), rng.randrange(256)))
            else:  # the MAVLink 2 signing flag and 13 bytes of garbage signature
                if b[0] == 0xFD:
                    b[2] |= 0x01
                b += rng.randbytes(13)
            data = bytes(b)
        elif kind == "random fields":
            data = valid_frame()
            if data and len(pool) < 5000:
                pool.append(data)
        elif kind == "mavlink1":
            data = valid_frame(v1=True)
        elif kind == "several per datagram":
            data = b"".join(valid_frame() if rng.random() < 0.7 else rng.randbytes(9) for _ in range(rng.randint(2, 5)))
        else:
            data = rng.choice(others)
        if not data:
            continue
        out.append(data)
        kinds[kind] += 1
    return out, kinds


def download_params(gcs: Gcs, timeout: float = 10.0) -> dict[str, object]:
    """The whole parameter list (by index re-reads for any missing), name -> PARAM_VALUE."""
    since = gcs.mark()
    gcs.send(gcs.mav.param_request_list_encode(gcs.V, 1))
    got: dict[int, object] = {}
    count = None
    deadline = time.monotonic() + timeout
    while (count is None or len(got) < count) and time.monotonic() < deadline:
        try:
            m, _, since = gcs.wait_t(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index != 65535, 3.0, since)
        except AssertionError:
            break
        count = m.param_count
        got.setdefault(m.param_index, m)
    assert count is not None, "no parameter list"
    for i in sorted(set(range(count)) - set(got)):
        for _ in range(5):
            s = gcs.mark()
            gcs.send(gcs.mav.param_request_read_encode(gcs.V, 1, b"", i))
            try:
                got[i] = gcs.wait(is_("PARAM_VALUE", param_index=i), 1.0, s)
                break
            except AssertionError:
                continue
    assert len(got) == count
    return {m.param_id: m for m in got.values()}


vehicle = pytest.fixture(scope="module", name="vehicle")(running_vehicle)


gcs = pytest.fixture(scope="module", name="gcs")(connected_gcs)


def ack_is(ack, result: int) -> None:
    assert ack.result == result, f"COMMAND_ACK({ack.command}): result {ack.result}, expected {result}"


def wait_ground_disarmed(gcs: Gcs, timeout: float = 60.0) -> None:
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND, timeout, "on the ground")
    try:
        gcs.wait_until(lambda: not gcs.armed(), 3.0, "auto-disarm")
    except AssertionError:
        ack_is(gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0), M.MAV_RESULT_ACCEPTED)
        gcs.wait_until(lambda: not gcs.armed(), 1.5, "disarmed")


def test_flood_then_fly(vehicle, gcs):
    V = gcs.V
    before = download_params(gcs)
    home0 = gcs.last["HOME_POSITION"]
    PARAM_NAMES[:] = sorted(n.encode() for n in before)
    PARAM_TYPES.clear()
    PARAM_TYPES.update({n.encode(): m.param_type for n, m in before.items()})
    rng = random.Random(SEED)
    t_build = time.monotonic()
    packets, kinds = build_flood(rng, FUZZ_PACKETS, V, (home0.latitude / 1e7, home0.longitude / 1e7))
    t_build = time.monotonic() - t_build

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    ping_mav = M.MAVLink(None, srcSystem=FUZZ_ID[0], srcComponent=FUZZ_ID[1])
    dec = M.MAVLink(None)
    dec.robust_parsing = True
    target = gcs.vehicle
    outstanding: set[int] = set()
    answered = lost = 0
    lost_seqs: list[int] = []
    hb_mark = gcs.mark()

    def drain(block_s: float) -> None:
        nonlocal answered
        end = time.monotonic() + block_s
        while True:
            try:
                data = sock.recv(65535)
            except BlockingIOError:
                if time.monotonic() >= end:
                    return
                time.sleep(0.0005)
                continue
            except ConnectionRefusedError:
                continue
            if len(data) > 10 and data[0] == 0xFD and data[7] == 4 and data[8] == 0 and data[9] == 0:
                dec.buf, dec.buf_index = bytearray(), 0
                for m in dec.parse_buffer(data) or []:
                    if (
                        m.get_type() == "PING"
                        and (m.target_system, m.target_component) == FUZZ_ID
                        and m.seq in outstanding
                    ):
                        outstanding.discard(m.seq)
                        answered += 1
                        end = 0.0  # one answer is enough to go on

    t0 = time.monotonic()
    sent = 0
    k = 0
    try:
        for start in range(0, len(packets), FUZZ_BATCH):
            assert time.monotonic() - t0 < FUZZ_BUDGET_S, f"flood not done in {FUZZ_BUDGET_S} s ({sent} sent)"
            for data in packets[start : start + FUZZ_BATCH]:
                try:
                    sock.sendto(data, target)
                except (BlockingIOError, ConnectionRefusedError):
                    time.sleep(0.001)
                    sock.sendto(data, target)
                sent += 1
            k += 1
            seq = PING_MARK + k
            outstanding.add(seq)
            sock.sendto(ping_mav.ping_encode(int(time.time() * 1e6), seq, 0, 0).pack(ping_mav), target)
            drain(0.0)
            waited = time.monotonic()
            while len(outstanding) >= FUZZ_WINDOW:
                drain(0.05)
                if time.monotonic() - waited > 2.0:  # an answer lost: give up on the oldest
                    lost_seqs.append(min(outstanding) - PING_MARK)
                    outstanding.discard(min(outstanding))
                    lost += 1
        end_wait = time.monotonic()
        while outstanding and time.monotonic() - end_wait < 3.0:
            drain(0.05)
        lost += len(outstanding)
        lost_seqs.extend(q - PING_MARK for q in outstanding)
    finally:
        sock.close()
    elapsed = time.monotonic() - t0
    rate = sent / elapsed
    print(
        f"\nflood: {sent} datagrams in {elapsed:.1f} s ({rate:,.0f}/s; built in {t_build:.1f} s), "
        f"{k} flow-control PINGs, {answered} answered, {lost} lost {lost_seqs[:10]}; kinds {kinds}"
    )
    assert sent >= FUZZ_PACKETS
    assert answered >= 0.95 * k, f"only {answered} of {k} PINGs answered during the flood"

    # the vehicle is alive and kept its link: heartbeats throughout, never QGC's 3.5 s comm loss
    assert vehicle.alive(), vehicle.log()[-3000:]
    beats = [t for t, m in gcs.msgs[hb_mark:] if m.get_type() == "HEARTBEAT"]
    assert beats and max(b - a for a, b in zip([t0] + beats, beats + [time.monotonic()])) < 3.5
    gcs.wait(is_("HEARTBEAT"), 2.0, what="a heartbeat after the flood")
    # nothing the flood was not allowed to change has changed
    time.sleep(2.0)  # let the vehicle's protocol timeouts (5 s of its time) run out
    hb = gcs.heartbeat()
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "armed by the flood"
    assert hb.system_status != M.MAV_STATE_FLIGHT_TERMINATION, "terminated by the flood"
    after = download_params(gcs)
    changed = {
        n: (param_decoded(before[n]), param_decoded(after[n]))
        for n in before
        if n in after and param_raw(before[n]) != param_raw(after[n])
    }
    assert set(after) == set(before) and not changed, f"parameters changed by the flood: {changed}"
    home = gcs.wait(is_("HOME_POSITION"), 5.0, what="HOME_POSITION")
    assert distance_m(home.latitude / 1e7, home.longitude / 1e7, home0.latitude / 1e7, home0.longitude / 1e7) < 1.0
    assert abs(home.altitude - home0.altitude) < 1000
    gcs.wait(is_("GLOBAL_POSITION_INT"), 1.0, what="GLOBAL_POSITION_INT still streaming")
    gcs.state["flooded"] = True

    # and it still flies: guided takeoff to 5 m, Hold, land, disarm
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND, 10, "on the ground")
    amsl = gcs.amsl()
    since = gcs.mark()
    ack_is(gcs.command_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, 0, NAN, NAN, amsl + 5.0), M.MAV_RESULT_ACCEPTED)
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == TAKEOFF, 1.3, since, "mode Takeoff")
    ack_is(gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), M.MAV_RESULT_ACCEPTED)
    gcs.wait_until(lambda: gcs.armed(), 1.5, "armed")
    gcs.wait_until(lambda: gcs.mode() == HOLD and abs(gcs.rel_alt() - 5.0) < 0.5, 40, "takeoff to 5 m, Hold")
    bad_inputs_in_flight(gcs)
    gcs.set_mode(LAND)
    wait_ground_disarmed(gcs)
    assert "Traceback" not in vehicle.log()


def bad_inputs_in_flight(gcs: Gcs) -> None:
    """In Hold at 5 m: NaN/infinite offboard setpoints are dropped (mode and position kept, and
    they do not count as the setpoint stream Offboard needs); DO_REPOSITION to latitude 91 is
    DENIED and the vehicle stays put."""
    V = gcs.V
    p0 = gcs.position()
    nan, inf = math.nan, math.inf
    pos_only = 0b0000_1111_1111_1000  # use x, y, z (PX4 "position" mask)
    vel_only = 0b0000_1111_1100_0111
    bad = [
        (pos_only, (nan, 0.0, -5.0), (0.0, 0.0, 0.0)),
        (pos_only, (0.0, inf, -5.0), (0.0, 0.0, 0.0)),
        (pos_only, (0.0, 0.0, -inf), (0.0, 0.0, 0.0)),
        (vel_only, (0.0, 0.0, 0.0), (nan, nan, nan)),
        (vel_only, (0.0, 0.0, 0.0), (inf, 0.0, 0.0)),
        (vel_only, (0.0, 0.0, 0.0), (0.0, -inf, 0.0)),
    ]
    for _ in range(8):
        for mask, (x, y, z), (vx, vy, vz) in bad:
            gcs.send(
                gcs.mav.set_position_target_local_ned_encode(
                    0, V, 1, M.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, vy, vz, 0, 0, 0, 0, 0
                )
            )
        time.sleep(0.05)
    since = gcs.mark()
    hb = gcs.heartbeat()
    gcs.send(gcs.mav.set_mode_encode(V, (hb.base_mode & ~1) | 1, OFFBOARD))
    ack = gcs.wait(
        lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_SET_MODE,
        ACK_TIMEOUT_S,
        since,
        "COMMAND_ACK(DO_SET_MODE) for Offboard",
    )
    assert ack.result != M.MAV_RESULT_ACCEPTED, "Offboard accepted on NaN/infinite setpoints only"
    time.sleep(0.5)
    assert gcs.mode() == HOLD, f"mode changed to {gcs.mode():#x}"
    p = gcs.position()
    assert (
        distance_m(p0.lat / 1e7, p0.lon / 1e7, p.lat / 1e7, p.lon / 1e7) < 0.5
        and abs(p.relative_alt - p0.relative_alt) < 500
    ), (p0, p)
    # DO_REPOSITION beyond the pole, both encodings
    ack = gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 91.0, p.lon / 1e7, gcs.amsl())
    ack_is(ack, M.MAV_RESULT_DENIED)
    ack = gcs.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 1, 0, NAN, 910_000_000, p.lon, gcs.amsl())
    ack_is(ack, M.MAV_RESULT_DENIED)
    time.sleep(0.5)
    assert gcs.mode() == HOLD
    q = gcs.position()
    assert (
        distance_m(p.lat / 1e7, p.lon / 1e7, q.lat / 1e7, q.lon / 1e7) < 0.5
        and abs(q.relative_alt - p.relative_alt) < 500
    ), (p, q)


def test_unknown_command_unsupported(gcs):
    ack_is(gcs.command_long(31000, 1, 2, 3), M.MAV_RESULT_UNSUPPORTED)
    ack = gcs.command_int(31001, M.MAV_FRAME_GLOBAL, 0, 0, 0, 0, 0, 0, 0)
    ack_is(ack, M.MAV_RESULT_UNSUPPORTED)

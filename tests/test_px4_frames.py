"""The lockstep's frames without pymavlink's message objects (firmware_bridge/px4/frames.py) are
pymavlink's bytes and values: checked against pymavlink's encode + pack and parse_buffer on
random values, random stream splits and broken frames."""

from __future__ import annotations

import random
import socket
import struct

import pytest
from pymavlink.dialects.v20 import common as M

from firmware_bridge.px4 import frames
from firmware_bridge.px4.frames import FrameWriter, split_actuator_frames
from firmware_bridge.px4.link import Px4Connection


def _value(rng: random.Random, fmt: str):
    if fmt in "fd":
        return rng.choice([0.0, -0.0, 1.5, rng.uniform(-1e4, 1e4), float("nan"), float("inf")])
    lo, hi = {"B": (0, 255), "h": (-(1 << 15), (1 << 15) - 1), "H": (0, 65535), "i": (-(1 << 31), (1 << 31) - 1)}.get(
        fmt, (0, (1 << 32) - 1)
    )
    return rng.choice([0, lo, hi, rng.randint(lo, hi)])


def _random_fields(rng: random.Random, cls) -> list:
    """Values for cls's struct (wire order, arrays flattened), often with trailing zeros."""
    fmts = [c for c in "".join(ch * int(n or 1) for n, ch in _parts(cls.unpacker.format[1:]))]
    values = [_value(rng, f) for f in fmts]
    cut = rng.randrange(len(values) + 1)  # the tail zero: MAVLink 2 truncates it
    return values[:cut] + [0.0 if f in "fd" else 0 for f in fmts[cut:]]


def _parts(fmt: str):
    out, num = [], ""
    for ch in fmt:
        if ch.isdigit():
            num += ch
        else:
            out.append((num, ch))
            num = ""
    return out


def _pymavlink_frame(mav: M.MAVLink, cls, values: list) -> bytes:
    """pymavlink's own frame of those struct values: the message built from its fields, packed."""
    fields, i = [], 0
    for name in cls.ordered_fieldnames:
        n = cls.array_lengths[cls.fieldnames.index(name)]
        fields.append(values[i : i + n] if n else values[i])
        i += n or 1
    msg = cls(**dict(zip(cls.ordered_fieldnames, fields)))
    return msg.pack(mav)


@pytest.mark.parametrize("cls", [M.MAVLink_hil_sensor_message, M.MAVLink_hil_state_quaternion_message])
def test_frame_writer_packs_pymavlinks_bytes(cls):
    rng = random.Random(cls.id)
    mav = M.MAVLink(None, srcSystem=3, srcComponent=200)
    writer = FrameWriter(cls, mav)
    for k in range(400):
        mav.seq = k % 256
        values = _random_fields(rng, cls)
        assert writer.frame(*values) == _pymavlink_frame(mav, cls, values), values
    zeros = [0] * len(cls.unpacker.unpack(bytes(cls.unpacker.size)))
    assert writer.frame(*zeros) == _pymavlink_frame(mav, cls, zeros)  # one payload byte kept


def _actuators(rng: random.Random, px4: M.MAVLink) -> bytes:
    controls = [rng.choice([0.0, rng.random(), -rng.random(), float("nan")]) for _ in range(16)]
    return px4.hil_actuator_controls_encode(
        rng.randrange(1 << 40), controls, rng.randrange(256), rng.randrange(4)
    ).pack(px4)


def _same(ours, theirs) -> bool:
    if ours.get_type() != theirs.get_type() or ours.get_msgbuf() != theirs.get_msgbuf():
        return False
    if ours.get_type() != "HIL_ACTUATOR_CONTROLS":
        return True
    return (
        struct.pack("<QQB", ours.time_usec, ours.flags, ours.mode)
        == struct.pack("<QQB", theirs.time_usec, theirs.flags, theirs.mode)
        and struct.pack("<16f", *ours.controls) == struct.pack("<16f", *theirs.controls)  # NaN too
    )


def test_the_connection_decodes_what_pymavlink_decodes_however_the_stream_is_cut():
    rng = random.Random(7)
    px4 = M.MAVLink(None, srcSystem=1, srcComponent=1)
    stream = bytearray()
    for _ in range(300):
        kind = rng.random()
        if kind < 0.7:
            stream += _actuators(rng, px4)
        elif kind < 0.8:
            stream += px4.heartbeat_encode(2, 12, 0, 0, 3).pack(px4)
        elif kind < 0.85:
            bad = bytearray(_actuators(rng, px4))
            bad[-1] ^= 0x55  # bad CRC
            stream += bad
        elif kind < 0.9:
            stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30)))  # garbage
        elif kind < 0.95:
            stream += px4.hil_actuator_controls_encode(5, [0.5] * 16, 129, 1).pack(px4, force_mavlink1=True)
        else:
            stream += px4.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0).pack(px4)
    parser = M.MAVLink(None)
    parser.robust_parsing = True  # as the connection's
    reference = [m for m in (parser.parse_buffer(bytes(stream)) or []) if m.get_type() != "BAD_DATA"]
    for split_seed in range(3):
        cuts = random.Random(split_seed)
        ours, theirs = socket.socketpair()
        with ours, theirs:
            conn = Px4Connection(ours, ("local", 0), M.MAVLink(None))
            got: list = []
            pos = 0
            while pos < len(stream):
                n = cuts.choice([1, 7, 93, 200, 1000, len(stream)])
                theirs.sendall(stream[pos : pos + n])
                pos += n
                got += conn.receive()
            assert len(got) == len(reference) and all(_same(a, b) for a, b in zip(got, reference))
            assert conn.rx_messages == len(reference) and conn.rx_bad > 0


def test_split_actuator_frames_takes_whole_good_frames_only():
    px4 = M.MAVLink(None, srcSystem=1, srcComponent=1)
    a = px4.hil_actuator_controls_encode(4000, [0.25] * 4 + [0.0] * 12, 129, 1).pack(px4)
    hb = px4.heartbeat_encode(2, 12, 0, 0, 3).pack(px4)
    msgs, used = split_actuator_frames(a + a + hb + a)
    assert used == 2 * len(a) and [m.time_usec for m in msgs] == [4000, 4000]
    assert msgs[0].controls == (0.25,) * 4 + (0.0,) * 12 and msgs[0].mode == 129 and msgs[0].flags == 1
    assert split_actuator_frames(a[:-1]) == ([], 0)  # cut by a read: pymavlink's parser keeps it


def test_the_crc_called_directly_is_pymavlinks_x25crc():
    rng = random.Random(3)
    for n in range(0, 300, 7):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert frames._crc16(data) == frames._x25crc_of(data) == M.x25crc(data).crc

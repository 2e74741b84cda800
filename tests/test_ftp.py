"""MAVLink FTP, sans-I/O: a pymavlink encoder plays the client (255/190), FILE_TRANSFER_PROTOCOL
frames go through a real pack and parse both ways, the tree is a tmp dir (docs/ftp_shell.md)."""

import os
import struct
import zlib

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.ftp_paths import FtpError
from firmware_bridge.mavlink.services.ftp import BURST_PER_TICK, MAX_DATA, SESSION_IDLE_US, FtpService, Op, crc32_px4
from sitl.airframe import Airframe
from sitl.geodesy import Home

PEER = ("127.0.0.1", 14550)
HEADER = struct.Struct("<HBBBBBxI")


class Client:
    """A minimal FTP client over the service: one request, the replies it gets."""

    def __init__(self, svc: FtpService, ctx: NodeContext):
        self.svc, self.ctx, self.mav, self.seq = svc, ctx, new_encoder(255, 190), 0

    def send(self, opcode, data=b"", offset=0, session=0, size=None):
        self.seq += 1
        n = len(data) if size is None else size
        payload = (HEADER.pack(self.seq, session, opcode, n, 0, 0, offset) + data).ljust(251, b"\0")
        msg = self.mav.file_transfer_protocol_encode(0, 1, 1, list(payload))
        parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(self.mav))[0]
        self.svc.handlers["FILE_TRANSFER_PROTOCOL"](parsed, PEER, 0)
        return self.replies()

    def replies(self):
        out = []
        for msg, to in self.ctx.outbox:
            parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(self.ctx.mav))[0]
            raw = bytes(parsed.payload)
            seq, session, opcode, size, req, burst, offset = HEADER.unpack_from(raw)
            out.append(dict(seq=seq, opcode=opcode, req=req, burst=burst, offset=offset, data=raw[12 : 12 + size]))
            assert to == PEER and parsed.target_system == 255 and parsed.target_component == 190
        self.ctx.outbox.clear()
        return out

    def ok(self, opcode, data=b"", **kw):
        (r,) = self.send(opcode, data, **kw)
        assert r["opcode"] == Op.ACK, (opcode, data, r)
        assert r["seq"] == self.seq + 1 and r["req"] == opcode
        return r

    def nak(self, opcode, data=b"", **kw):
        (r,) = self.send(opcode, data, **kw)
        assert r["opcode"] == Op.NAK, (opcode, data, r)
        return FtpError(r["data"][0])


@pytest.fixture(scope="module")
def autopilot():
    return Autopilot(Airframe.load("x500"), Home())


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "state"
    (root / "log" / "sess001").mkdir(parents=True)
    (root / "parameters.tsv").write_text("# params\n")
    (root / "log" / "sess001" / "log001.ulg").write_bytes(bytes(range(256)) * 20)  # 5120 bytes
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret").write_text("secret")
    return root


@pytest.fixture
def client(tree, autopilot):
    ctx = NodeContext(new_encoder(1), autopilot)
    return Client(FtpService(ctx, root=tree), ctx)


def bitwise_crc32_init0(data):
    """PX4's crc32part / MAVSDK's Crc32 written out: reflected 0xEDB88320, start 0, no final xor."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
    return crc


def listing(client, path):
    entries, offset = [], 0
    while True:
        (r,) = client.send(Op.LIST, path, offset=offset)
        if r["opcode"] == Op.NAK:
            assert r["data"][0] == FtpError.EOF
            return entries
        got = [e.decode() for e in r["data"].split(b"\0") if e]
        entries += got
        offset += len(got)


def test_list_read_burst_crc(client, tree):
    assert listing(client, b"/") == ["Dlog", "Fparameters.tsv\t9"]
    assert listing(client, b"/fs/microsd/log") == ["Dsess001"]  # PX4's SD card prefix maps to the root
    assert listing(client, b"log/sess001") == ["Flog001.ulg\t5120"]
    assert client.nak(Op.LIST, b"/nope") is FtpError.FILE_NOT_FOUND
    want = (tree / "log" / "sess001" / "log001.ulg").read_bytes()

    r = client.ok(Op.OPEN_RO, b"/log/sess001/log001.ulg")
    assert struct.unpack("<I", r["data"])[0] == len(want)
    assert client.nak(Op.OPEN_RO, b"/parameters.tsv") is FtpError.NO_SESSIONS_AVAILABLE  # one session, as PX4
    got = b""
    while True:
        (r,) = client.send(Op.READ, offset=len(got), size=MAX_DATA)
        if r["opcode"] == Op.NAK:
            assert r["data"][0] == FtpError.EOF
            break
        assert r["offset"] == len(got)
        got += r["data"]
    assert got == want
    assert client.nak(Op.READ, session=3) is FtpError.INVALID_SESSION

    assert client.send(Op.BURST_READ, offset=1000, size=MAX_DATA) == []  # paced: nothing before a tick
    packets = []
    for _ in range(100):
        client.svc.tick(0)
        tick = client.replies()
        assert len(tick) <= BURST_PER_TICK
        packets += tick
        if packets and packets[-1]["burst"]:
            break
    assert b"".join(p["data"] for p in packets) == want[1000:]
    assert [p["offset"] for p in packets] == list(range(1000, len(want), MAX_DATA))
    assert packets[-1]["burst"] == 1 and all(p["req"] == Op.BURST_READ for p in packets)
    client.ok(Op.TERMINATE)
    assert client.nak(Op.TERMINATE) is FtpError.INVALID_SESSION

    r = client.ok(Op.CRC32, b"/log/sess001/log001.ulg")
    crc = struct.unpack("<I", r["data"])[0]
    assert crc == crc32_px4(want) == zlib.crc32(want, 0xFFFFFFFF) ^ 0xFFFFFFFF
    assert crc32_px4(b"123456789") == bitwise_crc32_init0(b"123456789") != zlib.crc32(b"123456789")

    # a retry with the same sequence number gets the same answer again
    client.seq -= 1
    (again,) = client.send(Op.CRC32, b"/log/sess001/log001.ulg")
    assert again["data"] == r["data"]
    assert client.nak(200) is FtpError.UNKNOWN_COMMAND
    assert client.nak(Op.LIST, b"/", size=240) is FtpError.INVALID_DATA_SIZE


def test_write_create_remove_rename(client, tree):
    client.ok(Op.CREATE_DIR, b"/missions")
    assert client.nak(Op.CREATE_DIR, b"/missions") is FtpError.FILE_EXISTS
    client.ok(Op.CREATE, b"/missions/a.plan")
    client.ok(Op.WRITE, b"hello ", offset=0)
    client.ok(Op.WRITE, b"world", offset=6)
    client.ok(Op.TERMINATE)
    assert (tree / "missions" / "a.plan").read_bytes() == b"hello world"
    r = client.ok(Op.OPEN_WO, b"/missions/a.plan")
    assert struct.unpack("<I", r["data"])[0] == 11
    client.ok(Op.WRITE, b"W", offset=6)
    client.ok(Op.TERMINATE)
    client.ok(Op.OPEN_RO, b"/missions/a.plan")
    assert client.nak(Op.WRITE, b"x") is FtpError.FAIL  # a read session takes no writes
    client.ok(Op.RESET)
    client.ok(Op.TRUNCATE, b"/missions/a.plan", offset=5)
    assert (tree / "missions" / "a.plan").read_bytes() == b"hello"
    client.ok(Op.RENAME, b"/missions/a.plan\0/missions/b.plan")
    assert sorted(os.listdir(tree / "missions")) == ["b.plan"]
    (r,) = client.send(Op.REMOVE_DIR, b"/missions")
    assert r["opcode"] == Op.NAK and r["data"][0] == FtpError.FAIL_ERRNO  # not empty: errno
    client.ok(Op.REMOVE_FILE, b"/missions/b.plan")
    assert client.nak(Op.REMOVE_FILE, b"/missions/b.plan") is FtpError.FILE_NOT_FOUND
    client.ok(Op.REMOVE_DIR, b"/missions")
    assert not (tree / "missions").exists()
    client.ok(Op.OPEN_RO, b"/parameters.tsv")
    client.svc.tick(SESSION_IDLE_US + 1)  # the client went away without TerminateSession
    assert client.svc.session is None
    client.ok(Op.OPEN_RO, b"/parameters.tsv")


def snapshot(path):
    files = [p for p in path.rglob("*") if not p.is_dir()]
    return sorted((str(p.relative_to(path)), p.is_symlink() or p.read_bytes()) for p in files)


HOSTILE_READS = [
    (b"../outside/secret", FtpError.FILE_PROTECTED),
    (b"../../etc/passwd", FtpError.FILE_PROTECTED),
    (b"a/../../x", FtpError.FILE_PROTECTED),
    (b"/etc/passwd", FtpError.FILE_NOT_FOUND),  # absolute paths are read under the root
    (b"etc_link/passwd", FtpError.FILE_PROTECTED),  # a symlinked directory out of the tree
    (b"secret_link", FtpError.FILE_PROTECTED),  # a symlink to a file outside
    (b"log\0/../../outside/secret", FtpError.FAIL),  # NUL inside
    (b"x" * 150, FtpError.FAIL_ERRNO),  # a name over the limit
    (b"/".join([b"d"] * 110), FtpError.FAIL_ERRNO),  # a path over the limit
    (b"\xff\xfe", FtpError.FAIL),  # not UTF-8
    (b"/signing_key", FtpError.FILE_PROTECTED),  # the MAVLink signing secret is never served
]


def test_hostile_paths_refused_and_nothing_changes(client, tree):
    outside = tree.parent / "outside"
    (tree / "etc_link").symlink_to("/etc")
    (tree / "secret_link").symlink_to(outside / "secret")
    (tree / "out_dir").symlink_to(outside)
    (tree / "inner_link").symlink_to(tree / "log")  # a symlink inside the tree is followed
    (tree / "signing_key").write_text("secret key")
    before, before_out = snapshot(tree), snapshot(outside)
    for path, code in HOSTILE_READS:
        for op in (Op.OPEN_RO, Op.CRC32):
            assert client.nak(op, path) is code, (op, path)
        assert client.svc.session is None
    assert client.nak(Op.LIST, b"out_dir") is FtpError.FILE_PROTECTED
    assert client.nak(Op.LIST, b"../outside") is FtpError.FILE_PROTECTED
    assert listing(client, b"inner_link") == ["Dsess001"]
    top = listing(client, b"/")
    assert not [e for e in top if "link" in e or "signing_key" in e]  # symlinks are not listed (PX4), nor the key
    writes = [
        (Op.CREATE, b"../outside/new"),
        (Op.CREATE, b"out_dir/new"),
        (Op.CREATE, b"secret_link"),
        (Op.OPEN_WO, b"secret_link"),
        (Op.CREATE_DIR, b"out_dir/newdir"),
        (Op.REMOVE_FILE, b"out_dir/secret"),
        (Op.REMOVE_FILE, b"secret_link"),
        (Op.REMOVE_FILE, b"../outside/secret"),
        (Op.TRUNCATE, b"secret_link"),
        (Op.TRUNCATE, b"out_dir/secret"),
        (Op.RENAME, b"parameters.tsv\0../outside/p"),
        (Op.RENAME, b"parameters.tsv\0out_dir/p"),
        (Op.RENAME, b"out_dir/secret\0stolen"),
        (Op.RENAME, b"/\0/moved"),
        (Op.REMOVE_DIR, b"/"),
        (Op.REMOVE_DIR, b"/fs/microsd"),
        (Op.REMOVE_DIR, b"."),
        (Op.REMOVE_FILE, b"signing_key"),
        (Op.CREATE, b"/fs/microsd/signing_key"),
        (Op.RENAME, b"parameters.tsv\0signing_key"),
        (Op.RENAME, b"signing_key\0k"),
    ]
    for op, path in writes:
        assert client.nak(op, path) is FtpError.FILE_PROTECTED, (op, path)
    assert snapshot(tree) == before and snapshot(outside) == before_out
    assert client.svc.session is None


def test_random_requests_never_raise_nor_touch_outside(client, tree):
    """Seeded random requests (every opcode, hostile and plain paths, random sizes, offsets and
    sessions): the service answers each one or stays silent, and nothing outside the tree changes."""
    import random

    outside = tree.parent / "outside"
    (tree / "out_dir").symlink_to(outside)
    before_out = snapshot(outside)
    rng = random.Random(7)
    paths = [p for p, _ in HOSTILE_READS] + [b"/", b"log", b"new", b"log/x", b"out_dir/y", b"a\0b", b""]
    for _ in range(1500):
        opcode = rng.choice([*range(0, 18), 128, 129, 255])
        data = rng.choice(paths)
        if opcode == Op.RENAME:
            data = rng.choice(paths) + b"\0" + rng.choice(paths)
        if rng.random() < 0.1:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(240)))
        replies = client.send(
            opcode,
            data[:MAX_DATA],
            offset=rng.choice([0, 1, 239, 2**31, 2**32 - 1]),
            session=rng.choice([0, 0, 1, 255]),
        )
        assert len(replies) <= 1
        client.svc.tick(0)
        client.replies()
    assert snapshot(outside) == before_out

"""MAVLink 2 signing against a real built-in vehicle over loopback UDP with pymavlink clients
(docs/signing.md): what a key lets through and what it drops, SETUP_SIGNING, the key file."""

from __future__ import annotations

import os
import stat
import struct
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.mavlink.signing import (
    KEY_FILE_NAME,
    LOG_EVERY_S,
    SigningKeyError,
    key_from_passphrase,
    read_passphrase,
    wall_timestamp,
)
from signing_support import KEY, OTHER_KEY, PASSPHRASE, Bench, Client, key_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REQUEST_MESSAGE, AUTOPILOT_VERSION = 512, 148


@pytest.fixture
def bench(tmp_path):
    b = Bench(tmp_path, key_file=key_file(tmp_path), state_dir=tmp_path / "state")
    yield b
    b.close()


def request_version(client: Client) -> bytes:
    return client.send(client.mav.command_long_encode(1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))


def acks(client: Client, command: int) -> list[int]:
    return [m.result for m in client.take("COMMAND_ACK") if m.command == command]


# ---------------------------------------------------------------------- the key
def test_the_key_is_the_sha256_of_the_passphrase_as_mavproxy_derives_it(tmp_path):
    import hashlib

    assert key_from_passphrase("abc") == hashlib.sha256(b"abc").digest()
    assert read_passphrase(key_file(tmp_path, "secret\n")) == "secret"  # one trailing newline stripped
    assert read_passphrase(key_file(tmp_path, "secret \n\n")) == "secret \n"
    for text in ("", "\n"):
        with pytest.raises(SigningKeyError, match="empty"):
            read_passphrase(key_file(tmp_path, text))
    with pytest.raises(SigningKeyError, match="cannot read"):
        read_passphrase(tmp_path / "missing")


def test_the_timestamp_counts_10_us_since_2015():
    assert wall_timestamp(1420070400.0) == 0
    assert wall_timestamp(1420070401.5) == 150_000
    assert wall_timestamp(0.0) == 0


@pytest.mark.parametrize("text", [None, ""])
def test_sitl_run_refuses_a_missing_or_empty_key_file_at_start(tmp_path, text):
    path = tmp_path / "key"
    if text is not None:
        path.write_text(text)
    r = subprocess.run(
        [sys.executable, "-m", "sitl_cli.main", "run", "--signing-key-file", str(path), "--duration", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert f"--signing-key-file {path}" in r.stderr and ("empty" in r.stderr or "cannot read" in r.stderr)


# ---------------------------------------------------------------------- with a key
def test_an_unsigned_arm_is_dropped_and_a_signed_one_is_accepted(bench):
    gcs, stranger = bench.client(key=KEY), Client(bench.addr)
    stranger.arm()
    bench.pump(20)
    assert stranger.take("COMMAND_ACK") == [] and not bench.armed
    assert bench.node.signing.counters().rejected_unsigned == 1
    gcs.arm()
    bench.pump(20)
    assert acks(gcs, 400) == [mavlink.MAV_RESULT_ACCEPTED] and bench.armed
    assert bench.node.signing.counters().accepted_signed >= 1
    assert bench.vehicle.autopilot.params.get("MAV_SIGN_CFG") == 1  # a key on the command line enforces it


def test_everything_we_send_verifies_with_the_key(bench):
    gcs = bench.client(key=KEY)  # refuses any unsigned or badly signed frame
    bench.pump(300)
    request_version(gcs)
    bench.pump(10)
    gcs.drain()
    kinds = {m.get_type() for m in gcs.msgs}
    assert {"HEARTBEAT", "SYS_STATUS", "ATTITUDE", "AUTOPILOT_VERSION", "COMMAND_ACK"} <= kinds
    assert gcs.bad == 0 and all(m.get_signed() for m in gcs.msgs)
    assert all(f[0] == 0xFD and f[2] & mavlink.MAVLINK_IFLAG_SIGNED for f in gcs.frames)


def test_a_message_signed_with_another_key_is_dropped_and_counted(bench):
    intruder = Client(bench.addr, key=OTHER_KEY, allow_unsigned=True)
    intruder.arm()
    bench.pump(20)
    assert intruder.take("COMMAND_ACK") == [] and not bench.armed
    assert bench.node.signing.counters().rejected_bad_signature == 1


def test_a_replayed_frame_is_refused(bench):
    gcs = bench.client(key=KEY)
    frame = request_version(gcs)
    bench.pump(10)
    assert acks(gcs, REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED]
    gcs.send_raw(frame)  # the same bytes again: same timestamp
    bench.pump(10)
    assert acks(gcs, REQUEST_MESSAGE) == []
    assert bench.node.signing.counters().rejected_replay == 1
    request_version(gcs)  # a fresh frame of the same stream still passes
    bench.pump(10)
    assert acks(gcs, REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED]


def test_a_forged_future_timestamp_does_not_lock_the_real_sender_out(bench):
    gcs = bench.client(key=KEY)
    forger = Client(bench.addr, key=OTHER_KEY)  # same sysid/compid/link id as the ground station
    forger.mav.signing.timestamp = 2**47
    request_version(forger)
    bench.pump(10)
    assert bench.node.signing.counters().rejected_bad_signature == 1
    request_version(gcs)
    bench.pump(10)
    assert acks(gcs, REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED]


def test_a_frame_accepted_on_one_link_cannot_be_replayed_on_the_other(bench):
    gcs = bench.client(key=KEY)
    frame = request_version(gcs)
    bench.pump(10)
    assert acks(gcs, REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED]
    gcs.sock.sendto(frame, bench.node.links[1].local)  # the API link
    bench.pump(10)
    assert acks(gcs, REQUEST_MESSAGE) == []
    assert bench.node.signing.counters().rejected_replay == 1


def test_a_flood_of_unsigned_commands_is_counted_and_logged_once(bench, caplog):
    stranger = Client(bench.addr)
    started = time.monotonic()
    for _ in range(20):  # in bursts the socket's receive buffer holds
        for _ in range(10):
            stranger.arm()
            setup_signing(stranger, OTHER_KEY)
        bench.pump(2)
    assert bench.node.signing.counters().rejected_unsigned == 400 and not bench.armed
    warnings = [r for r in caplog.records if r.name.endswith("signing") and r.levelname == "WARNING"]
    allowed = 1 + int((time.monotonic() - started) / LOG_EVERY_S)  # one per LOG_EVERY_S of wall time
    assert 1 <= len(warnings) <= allowed, [r.getMessage() for r in warnings]


def test_heartbeats_pass_unsigned(bench):
    gcs = Client(bench.addr)
    gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
    bench.pump(5)
    c = bench.node.signing.counters()
    assert (c.accepted_unsigned, c.rejected_unsigned) == (1, 0)


# ---------------------------------------------------------------------- SETUP_SIGNING
def setup_signing(client: Client, key: bytes, timestamp: int | None = None) -> None:
    stamp = wall_timestamp() if timestamp is None else timestamp
    client.send(client.mav.setup_signing_encode(1, 1, list(key), stamp))


def test_setup_signing_from_an_unsigned_peer_is_ignored_when_a_key_is_set(bench):
    stranger = Client(bench.addr)
    setup_signing(stranger, OTHER_KEY)
    bench.pump(5)
    assert bench.node.signing.state.secret_key == KEY
    assert not (bench.node.signing.key_file_path.exists())  # nothing stored: the command-line key stands


def test_setup_signing_signed_with_the_current_key_changes_the_key(bench):
    gcs = bench.client(key=KEY)
    setup_signing(gcs, OTHER_KEY)
    bench.pump(5)
    assert bench.node.signing.state.secret_key == OTHER_KEY
    assert bench.node.signing.counters().setup_accepted == 1
    gcs.arm()  # the old key no longer works
    bench.pump(10)
    assert not bench.armed
    new = Client(bench.addr, key=OTHER_KEY)
    new.arm()
    bench.pump(10)
    assert acks(new, 400) == [mavlink.MAV_RESULT_ACCEPTED] and new.bad == 0


def test_an_unsigned_setup_signing_under_enforced_signing_is_dropped_as_any_unsigned_message(bench):
    setup_signing(Client(bench.addr), bytes(32), 0)  # even the disabling form
    bench.pump(5)
    assert bench.node.signing.enabled and bench.node.signing.counters().rejected_unsigned == 1


def test_a_signed_all_zero_key_disables_signing(bench):
    gcs = bench.client(key=KEY, allow_unsigned=True)
    setup_signing(gcs, bytes(32), 0)
    bench.pump(5)
    assert not bench.node.signing.enabled
    gcs.frames.clear()
    bench.pump(300)
    gcs.drain()
    assert gcs.frames and not any(f[2] & mavlink.MAVLINK_IFLAG_SIGNED for f in gcs.frames)
    stranger = Client(bench.addr)
    stranger.arm()
    bench.pump(10)
    assert acks(stranger, 400) == [mavlink.MAV_RESULT_ACCEPTED]


def test_a_setup_signing_whose_timestamp_does_not_fit_48_bits_is_ignored(tmp_path):
    b = Bench(tmp_path)  # no key yet: any SETUP_SIGNING would be taken, but not this one
    try:
        setup_signing(Client(b.addr), KEY, timestamp=1 << 48)  # the signature has 48 bits for it
        b.pump(5)
        assert not b.node.signing.enabled and b.node.signing.counters().setup_refused == 1
        gcs = Client(b.addr)  # and the vehicle still answers unsigned, packing every message
        gcs.arm()
        b.pump(10)
        assert acks(gcs, 400) == [mavlink.MAV_RESULT_ACCEPTED]
    finally:
        b.close()


def test_a_key_set_by_setup_signing_is_stored_0600_and_reloads_after_restart(tmp_path):
    state = tmp_path / "state"
    b = Bench(tmp_path, state_dir=state)
    try:
        assert not b.node.signing.enabled
        setup_signing(Client(b.addr), KEY)  # no key yet: anyone may set the first one (as PX4)
        b.pump(5)
        assert b.node.signing.enabled
    finally:
        b.close()
    path = state / KEY_FILE_NAME
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    b = Bench(tmp_path, state_dir=state)
    try:
        assert b.node.signing.state.secret_key == KEY
        assert b.node.signing.state.timestamp >= wall_timestamp() - 100_000
        gcs = b.client(key=KEY)  # we sign: a client with the key verifies us
        b.pump(300)
        assert gcs.take("HEARTBEAT") and gcs.bad == 0
        # MAV_SIGN_CFG 0 (PX4's default, no key on the command line): unsigned still accepted
        stranger = Client(b.addr)
        stranger.arm()
        b.pump(10)
        assert acks(stranger, 400) == [mavlink.MAV_RESULT_ACCEPTED]
        setup_signing(stranger, OTHER_KEY)  # decoded (MAV_SIGN_CFG 0) but not signed: ignored
        b.pump(5)
        assert b.node.signing.state.secret_key == KEY and b.node.signing.counters().setup_refused == 1
        stranger.arm(False)
        b.pump(10)
        assert acks(stranger, 400) == [mavlink.MAV_RESULT_ACCEPTED] and not b.armed
        set_param = gcs.mav.param_set_encode(1, 1, b"MAV_SIGN_CFG", struct.unpack("<f", struct.pack("<i", 2))[0], 6)
        gcs.send(set_param)
        b.pump(10)
        assert b.vehicle.autopilot.params.get("MAV_SIGN_CFG") == 2
        stranger.arm()
        b.pump(10)
        assert acks(stranger, 400) == [] and not b.armed
    finally:
        b.close()


def test_a_restart_signs_after_the_timestamps_it_already_used(tmp_path):
    state = tmp_path / "state"
    b = Bench(tmp_path, state_dir=state)
    setup_signing(Client(b.addr), KEY, wall_timestamp() + 10**9)  # far ahead of the wall clock
    b.pump(300)
    reached = b.node.signing.state.timestamp
    b.close()
    b = Bench(tmp_path, state_dir=state)
    try:
        assert b.node.signing.state.timestamp >= reached > wall_timestamp()
    finally:
        b.close()


def test_the_command_line_key_wins_over_a_stored_one(tmp_path):
    state = tmp_path / "state"
    b = Bench(tmp_path, state_dir=state)
    setup_signing(Client(b.addr), OTHER_KEY)
    b.pump(5)
    b.close()
    b = Bench(tmp_path, key_file=key_file(tmp_path), state_dir=state)
    try:
        assert b.node.signing.state.secret_key == KEY
    finally:
        b.close()


def test_without_a_key_nothing_is_signed_and_everything_is_accepted(tmp_path):
    b = Bench(tmp_path)
    try:
        gcs = b.client()
        b.pump(300)
        gcs.arm()
        b.pump(10)
        assert acks(gcs, 400) == [mavlink.MAV_RESULT_ACCEPTED]
        assert gcs.frames and not any(f[0] == 0xFD and f[2] & mavlink.MAVLINK_IFLAG_SIGNED for f in gcs.frames)
        assert b.node.signing.counters() == type(b.node.signing.counters())()
    finally:
        b.close()


def test_the_passphrase_file_gives_the_key_mavproxy_would_use(tmp_path):
    b = Bench(tmp_path, key_file=key_file(tmp_path, PASSPHRASE + "\n"))
    try:
        assert b.node.signing.state.secret_key == key_from_passphrase(PASSPHRASE)
    finally:
        b.close()


def test_sitl_run_with_a_key_file_signs_and_drops_unsigned_commands(tmp_path):
    """The whole path: `sitl run --signing-key-file` as a process, a ground station on its port."""
    from fake_qgc import VehicleProcess

    vehicle = VehicleProcess("--signing-key-file", str(key_file(tmp_path)))
    try:
        vehicle.gcs_sock.setblocking(False)
        gcs = Client(("127.0.0.1", 0), key=KEY, sock=vehicle.gcs_sock)
        deadline = time.monotonic() + 30
        while not gcs.take("HEARTBEAT") and time.monotonic() < deadline:  # verified with the key
            time.sleep(0.05)
        assert gcs.heard_from is not None, "no heartbeat that verifies with the key"
        gcs.vehicle_addr = gcs.heard_from  # as QGroundControl learns the vehicle
        stranger = Client(gcs.vehicle_addr)
        stranger.arm()
        time.sleep(1.0)
        assert acks(stranger, 400) == []
        gcs.arm()
        deadline = time.monotonic() + 10
        results: list[int] = []
        while not results and time.monotonic() < deadline:
            time.sleep(0.05)
            results = acks(gcs, 400)
        assert results == [mavlink.MAV_RESULT_ACCEPTED] and gcs.bad == 0
        assert "MAV_SIGN_CFG 1" in vehicle.log()
    finally:
        vehicle.stop()
        vehicle.cleanup()


def test_a_saved_mav_sign_cfg_wins_over_the_key_files_default(tmp_path):
    state = tmp_path / "state"
    b = Bench(tmp_path, key_file=key_file(tmp_path), state_dir=state)
    gcs = b.client(key=KEY)
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MAV_SIGN_CFG", struct.unpack("<f", struct.pack("<i", 0))[0], 6))
    b.pump(10)
    assert b.vehicle.autopilot.params.get("MAV_SIGN_CFG") == 0
    b.close()
    b = Bench(tmp_path, key_file=key_file(tmp_path), state_dir=state)
    try:
        assert b.vehicle.autopilot.params.get("MAV_SIGN_CFG") == 0
        stranger = Client(b.addr)  # signing optional again: unsigned commands obeyed, replies signed
        stranger.arm()
        b.pump(10)
        (ack,) = stranger.take("COMMAND_ACK")
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED
    finally:
        b.close()

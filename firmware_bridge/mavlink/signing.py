"""MAVLink 2 message signing for one vehicle, through pymavlink's own signing support.

Why it looks like this: pymavlink signs and checks frames (MAVLinkSigning: secret_key,
link_id, timestamp, sign_outgoing, allow_unsigned_callback, per-stream replay check), so
this module only decides policy as PX4 does (docs/signing.md): where the key comes from
(§2: SHA-256 of a passphrase, as MAVProxy's `signing setup` and QGroundControl derive it),
which unsigned messages pass (§3: MAV_SIGN_CFG and the HEARTBEAT/RADIO_STATUS list), who may
change the key (§4: SETUP_SIGNING), where it is kept (§5: a 0600 file in the state dir) and
what is counted (§6). One MAVLinkSigning object is shared by the node's encoder and every
decoder, so a frame accepted on one link cannot be replayed on another and our outgoing
timestamp stays ahead of everything we accepted. Without a key it is pymavlink's default
state (no key, nothing signed): decoding and packing cost what they did before.

Timestamps are MAVLink's: units of 10 us since 2015-01-01 00:00 UTC.
"""

from __future__ import annotations

import hashlib
import logging
import os
import struct
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

log = logging.getLogger(__name__)

MAVLINK_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # one timestamp tick is 10 us
MAX_TIMESTAMP = (1 << 48) - 1  # the signature carries 48 bits of it: a larger one could never be sent
KEY_LENGTH = 32
ALLOWED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})  # PX4's
SIGN_CFG_PARAM = "MAV_SIGN_CFG"  # 0 disabled, 1 enabled except on USB, 2 always (no USB in SITL: 1 == 2)
KEY_FILE_NAME = "signing_key"  # in the vehicle's state dir (docs/signing.md §5)
KEY_FILE_HEADER = "# MAVLink signing key v1: <64 hex digits of the key> <initial timestamp, 10 us since 2015>"
LOG_EVERY_S = 5.0  # rejections are logged at most this often (wall clock), with the counts so far


class SigningKeyError(ValueError):
    """A key file that cannot be used; the message names the file and the reason."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key of a passphrase: SHA-256 of its UTF-8 bytes (MAVProxy, QGC)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def read_passphrase(path: Path | str) -> str:
    """The passphrase in `path` (one trailing newline stripped); SigningKeyError if the file is
    missing, unreadable, not UTF-8 or empty."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SigningKeyError(f"--signing-key-file {path}: cannot read it ({e})") from None
    if text.endswith("\n"):
        text = text[:-2] if text.endswith("\r\n") else text[:-1]
    if not text:
        raise SigningKeyError(f"--signing-key-file {path}: the file is empty (it must hold a passphrase)")
    return text


def wall_timestamp(now_unix_s: float | None = None) -> int:
    """Now in MAVLink signing units (10 us since 2015-01-01 UTC), never negative."""
    now = time.time() if now_unix_s is None else now_unix_s
    return int((max(now, MAVLINK_EPOCH_UNIX_S) - MAVLINK_EPOCH_UNIX_S) * TICKS_PER_S)


def _timestamp_of(frame: bytes | bytearray) -> int:
    """The 48-bit timestamp of a signed MAVLink 2 frame (bytes -12..-6)."""
    low, high = struct.unpack("<IH", bytes(frame[-12:-6]))
    return low | high << 32


@dataclass(frozen=True)
class SigningCounters:
    """What the signing layer let through and refused since start (docs/signing.md §6)."""

    accepted_signed: int = 0  # a good signature from a fresh timestamp
    accepted_unsigned: int = 0  # unsigned (or badly signed) but let through: allowed list, or MAV_SIGN_CFG 0
    rejected_unsigned: int = 0  # unsigned and not allowed: dropped
    rejected_bad_signature: int = 0  # signed with another key (or corrupted) and not allowed: dropped
    rejected_replay: int = 0  # a timestamp not newer than the stream's last one, or over a minute old: dropped
    setup_accepted: int = 0  # SETUP_SIGNING that set or cleared the key
    setup_refused: int = 0  # SETUP_SIGNING not signed with the current key, or its timestamp past 48 bits: ignored


class KeyFile:
    """The key and its initial timestamp in the state dir, owner-only (0600), replaced atomically."""

    def __init__(self, state_dir: Path):
        self.path = state_dir / KEY_FILE_NAME

    def load(self) -> tuple[bytes, int] | None:
        """(key, timestamp), or None when there is no usable file (a bad one is logged)."""
        try:
            text = self.path.read_text(encoding="ascii")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as e:
            log.error("signing: cannot read %s (%s); no stored key", self.path, e)
            return None
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
        try:
            key_hex, stamp = lines[0].split()
            key, timestamp = bytes.fromhex(key_hex), int(stamp)
            if len(key) != KEY_LENGTH or timestamp < 0:
                raise ValueError("bad length or timestamp")
        except (IndexError, ValueError) as e:
            log.error("signing: %s is not a key file (%s); no stored key", self.path, e)
            return None
        return key, timestamp

    def save(self, key: bytes, timestamp: int) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{KEY_FILE_NAME}.", dir=self.path.parent)  # mode 0600
        try:
            with os.fdopen(fd, "w", encoding="ascii") as f:
                f.write(f"{KEY_FILE_HEADER}\n{key.hex()} {timestamp}\n")
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o600)
            os.replace(tmp, self.path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise

    def remove(self) -> None:
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


class SigningDecoder(mavlink.MAVLink):
    """pymavlink's decoder with one repair: a frame whose signature does not match no longer moves
    its stream's last timestamp (pymavlink stores it before comparing the signature, so one forged
    frame with a far-future timestamp would lock the real sender out), and it tells why a signed
    frame failed (replay or bad signature). Only called with a key set: no cost without one."""

    def __init__(self, signing: Signing):
        super().__init__(None)
        self.robust_parsing = True
        self.signing = signing.state
        self._policy = signing

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        streams = self.signing.stream_timestamps
        stream = (msgbuf[-13], srcSystem, srcComponent)
        before = streams.get(stream)
        timestamp = _timestamp_of(msgbuf)
        ok = bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        if ok:
            self._policy.failure = ""
            self._policy.count("accepted_signed")
            return True
        stale = timestamp <= before if before is not None else timestamp + 6000 * 1000 < self.signing.timestamp
        self._policy.failure = "replay" if stale else "bad_signature"
        if before is None:
            streams.pop(stream, None)
        else:
            streams[stream] = before
        return False


class Signing:
    """The vehicle's signing state and policy: the shared pymavlink MAVLinkSigning, MAV_SIGN_CFG,
    SETUP_SIGNING, the key file and the counters (docs/signing.md)."""

    def __init__(
        self,
        key: bytes | None = None,
        *,
        sign_cfg: Callable[[], float] = lambda: 0,
        state_dir: Path | None = None,
        sysid: int = 1,
        compid: int = 1,
    ):
        self.state = mavlink.MAVLinkSigning()
        self.state.link_id = 0
        self.state.allow_unsigned_callback = self._allow_unsigned
        self._sign_cfg = sign_cfg
        self._file = KeyFile(state_dir) if state_dir is not None else None
        self.sysid, self.compid = sysid, compid
        self.failure = ""  # why the last signed frame failed its check: "replay", "bad_signature" or ""
        self._counts = dict.fromkeys(SigningCounters.__dataclass_fields__, 0)
        self._logged_at = self._setup_logged_at = -LOG_EVERY_S
        self._stored = False  # whether the key in force is the state dir's (then close() keeps its timestamp)
        stored = self._file.load() if self._file is not None else None
        if key is not None:
            if stored is not None and stored[0] != key:
                log.info("signing: --signing-key-file wins over the key stored in %s", self._file and self._file.path)
            self._set(key, wall_timestamp(), persist=False)
            log.info("signing: key from --signing-key-file; %s", self._mode_text())
        elif stored is not None:
            self._set(stored[0], max(stored[1], wall_timestamp()), persist=False)
            self._stored = True
            log.info("signing: key loaded from %s; %s", self._file and self._file.path, self._mode_text())

    # ------------------------------------------------------------------ state
    @property
    def enabled(self) -> bool:
        """Whether a key is set (then everything we send is signed)."""
        return self.state.secret_key is not None

    @property
    def key_file_path(self) -> Path | None:
        """Where a key set by SETUP_SIGNING is kept (None without a state dir)."""
        return self._file.path if self._file is not None else None

    def counters(self) -> SigningCounters:
        return SigningCounters(**self._counts)

    def count(self, name: str) -> None:
        self._counts[name] += 1

    def _set(self, key: bytes | None, timestamp: int, *, persist: bool) -> None:
        s = self.state
        s.secret_key = key
        s.timestamp = timestamp if key is not None else 0
        s.sign_outgoing = key is not None
        s.stream_timestamps.clear()  # a new key starts new streams; old-key frames fail anyway
        if persist and self._file is not None:
            self._stored = key is not None
            try:
                if key is None:
                    self._file.remove()
                else:
                    self._file.save(key, timestamp)
            except OSError as e:
                log.error("signing: could not store the key in %s: %s", self._file.path, e)

    def close(self) -> None:
        """Keep the stored key's timestamp where signing got to, so that a restart never signs
        with a timestamp a peer has already seen (we may run ahead of the wall clock)."""
        key = self.state.secret_key
        if self._stored and self._file is not None and key is not None:
            try:
                self._file.save(key, self.state.timestamp)
            except OSError as e:
                log.error("signing: could not store the timestamp in %s: %s", self._file.path, e)

    def _mode_text(self) -> str:
        cfg = int(self._sign_cfg())
        if cfg == 0:
            return "we sign what we send; MAV_SIGN_CFG 0: unsigned messages are still accepted"
        return f"we sign what we send; MAV_SIGN_CFG {cfg}: unsigned messages are dropped but HEARTBEAT and RADIO_STATUS"

    # ------------------------------------------------------------------ incoming
    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        """pymavlink's allow_unsigned_callback: for an unsigned frame, and for a signed one whose
        check failed (as in PX4's C library). Counts and rate-limited logs every decision."""
        failure, self.failure = self.failure, ""
        if msg_id in ALLOWED_UNSIGNED or int(self._sign_cfg()) == 0:
            self._counts["accepted_unsigned"] += 1
            return True
        self._counts[f"rejected_{failure}" if failure else "rejected_unsigned"] += 1
        self._log_rejection()
        return False

    def _log_rejection(self) -> None:
        now = time.monotonic()
        if now - self._logged_at < LOG_EVERY_S:
            return
        self._logged_at = now
        c = self.counters()
        log.warning(
            "signing: dropped messages so far: %d unsigned, %d bad signature, %d replayed (%d signed accepted)",
            c.rejected_unsigned,
            c.rejected_bad_signature,
            c.rejected_replay,
            c.accepted_signed,
        )

    def on_setup_signing(self, msg: Any, peer: tuple[str, int], t_us: int) -> None:
        """SETUP_SIGNING (docs/signing.md §4): taken when no key is set, or when it came signed
        with the current key; an all-zero key with timestamp 0 clears the key. MAVLink has no
        reply to it; a refusal is logged and counted."""
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, self.compid):
            return
        if self.enabled and not msg.get_signed():
            self._counts["setup_refused"] += 1
            now = time.monotonic()
            if now - self._setup_logged_at >= LOG_EVERY_S:  # a flood of them must not flood the log
                self._setup_logged_at = now
                log.warning(
                    "signing: SETUP_SIGNING from %s ignored: not signed with the current key (%d so far)",
                    peer,
                    self._counts["setup_refused"],
                )
            return
        key = bytes(int(b) & 0xFF for b in msg.secret_key).ljust(KEY_LENGTH, b"\0")[:KEY_LENGTH]
        timestamp = int(msg.initial_timestamp)
        if not 0 <= timestamp <= MAX_TIMESTAMP:  # a 48-bit field on the wire: nothing could be signed after it
            self._counts["setup_refused"] += 1
            log.warning("signing: SETUP_SIGNING from %s ignored: initial timestamp %d is not 48-bit", peer, timestamp)
            return
        self._counts["setup_accepted"] += 1
        if timestamp == 0 and not any(key):
            self._set(None, 0, persist=True)
            log.warning("signing: disabled by SETUP_SIGNING from %s (all-zero key)", peer)
            return
        self._set(key, timestamp, persist=True)
        log.warning("signing: new key set by SETUP_SIGNING from %s; %s", peer, self._mode_text())

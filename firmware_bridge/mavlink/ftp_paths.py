"""Where a MAVLink FTP path lands: confinement of client paths to the vehicle's tree.

A path from the network is bytes. It is decoded, split into components and mapped under the
tree's root (docs/ftp_shell.md §2): "/" and "" are the root, a PX4 prefix ("/fs/microsd") is
dropped, any other absolute path is read as relative to the root (so "/etc/passwd" is
ROOT/etc/passwd, which does not exist). A ".." component, a NUL byte, bytes that are not UTF-8,
an over-long name or path, and anything whose real location (symlinks resolved) is outside the
root are refused with the FTP error code the client gets. Nothing here changes the disk.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

from .signing import KEY_FILE_NAME


class FtpError(IntEnum):
    """The FTP error codes in a NAK's first data byte (PX4's mavlink_ftp.h, the MAVLink spec)."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


MAX_PATH_BYTES = 200  # a path fits one FTP data field (239 bytes) with room to spare
MAX_NAME_BYTES = 128  # one component: far below NAME_MAX; our tree has short names only
PX4_PREFIXES = ("fs/microsd",)  # NuttX's SD card mount point: the root of PX4's log and param tree
# the MAVLink signing secret (docs/signing.md §5) and its temporary files: never read, written or listed
PROTECTED_PREFIXES = (KEY_FILE_NAME, f".{KEY_FILE_NAME}.")


@dataclass(frozen=True)
class Refused(Exception):
    """A path refused: the FTP error for the NAK (and an errno with FAIL_ERRNO), and why."""

    error: FtpError
    reason: str
    errno_code: int = 0

    def __str__(self) -> str:
        return self.reason


@dataclass(frozen=True)
class Resolved:
    """A path accepted: the host path, and whether it is the root itself (never removed or renamed)."""

    path: Path
    is_root: bool
    display: str  # the client's path as we read it, for logs


def components(raw: bytes) -> list[str]:
    """The path's components below the root; Refused for a hostile or malformed path."""
    raw = raw.rstrip(b"\0")  # clients send the path NUL-terminated, or not
    if b"\0" in raw:
        raise Refused(FtpError.FAIL, "NUL byte inside the path")
    if len(raw) > MAX_PATH_BYTES:
        raise Refused(FtpError.FAIL_ERRNO, f"path longer than {MAX_PATH_BYTES} bytes", errno.ENAMETOOLONG)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise Refused(FtpError.FAIL, "path is not UTF-8") from None
    parts = [p for p in text.replace("\\", "/").split("/") if p not in ("", ".")]
    if ".." in parts:
        raise Refused(FtpError.FILE_PROTECTED, "'..' in the path")
    for prefix in PX4_PREFIXES:
        n = len(prefix.split("/"))
        if "/".join(parts[:n]) == prefix:
            parts = parts[n:]
            break
    for p in parts:
        if len(p.encode()) > MAX_NAME_BYTES:
            raise Refused(FtpError.FAIL_ERRNO, f"name longer than {MAX_NAME_BYTES} bytes", errno.ENAMETOOLONG)
        if any(ord(c) < 32 for c in p):
            raise Refused(FtpError.FAIL, "control character in the path")
        if is_protected(p):
            raise Refused(FtpError.FILE_PROTECTED, f"{p}: the signing key is not served")
    return parts


def is_protected(name: str) -> bool:
    """A name FTP never touches nor lists, wherever it is."""
    return name == KEY_FILE_NAME or name.startswith(PROTECTED_PREFIXES[1])


def _inside(real: str, root_real: str) -> bool:
    return real == root_real or real.startswith(root_real.rstrip(os.sep) + os.sep)


def resolve(root: Path, raw: bytes, *, follow: bool = True) -> Resolved:
    """Map a client path under `root`. follow=True (read, list, CRC): the path's real location,
    every symlink resolved, must be inside the root. follow=False (create, remove, rename,
    mkdir, truncate): the parent's real location must be, and a symlink as the last component
    must also point inside (the operation then acts on the link, opened with O_NOFOLLOW)."""
    parts = components(raw)
    root_real = os.path.realpath(root)
    path = Path(root_real, *parts)
    display = "/" + "/".join(parts)
    if not parts:
        return Resolved(Path(root_real), True, display)
    parent_real = os.path.realpath(path.parent)
    if not _inside(parent_real, root_real):
        raise Refused(FtpError.FILE_PROTECTED, f"{display}: leads outside the vehicle's tree")
    if follow or os.path.islink(path):
        real = os.path.realpath(path)
        if not _inside(real, root_real):
            raise Refused(FtpError.FILE_PROTECTED, f"{display}: a symlink out of the vehicle's tree")
        if follow:
            return Resolved(Path(real), real == root_real, display)
    return Resolved(Path(parent_real, path.name), False, display)

"""The MAVLink shell over SERIAL_CONTROL (device SERIAL_CONTROL_DEV_SHELL), as PX4's nsh.

What QGroundControl's MAVLink Console and MAVSDK's shell plugin send (SERIAL_CONTROL, device 10,
flags RESPOND | EXCLUSIVE | MULTI, up to 70 bytes of typed text) is echoed and collected into
lines; each line runs one command of shell_commands (Python functions over the autopilot API,
never a system shell, never eval). Output goes back as SERIAL_CONTROL with the REPLY flag to the
peer that wrote last, at most CHUNKS_PER_TICK messages of 70 bytes per control tick, ending with
the "nsh> " prompt (docs/ftp_shell.md §4).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...autopilot.events import Event, StatusText
from ..context import IDLE_US, NodeContext, Peer
from .shell_commands import Job, Shell

log = logging.getLogger(__name__)

DEV_SHELL = mavlink.SERIAL_CONTROL_DEV_SHELL  # 10
CHUNK = 70  # SERIAL_CONTROL.data
CHUNKS_PER_TICK = 4
MAX_LINE = 256  # longer input lines are dropped with a message
MAX_PENDING_OUT = 64 * 1024  # output not yet sent; more is cut with a note
PROMPT = "nsh> "


class ShellService:
    def __init__(self, ctx: NodeContext):
        self.ctx = ctx
        self.shell = Shell(ctx.autopilot, sysid=ctx.sysid)
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {"SERIAL_CONTROL": self.handle}
        self._line = bytearray()
        self._out = bytearray()
        self._peer: Peer | None = None
        self._started = False
        self._job: Job | None = None
        self._job_next_us = 0
        self._t_us = 0
        self._after_cr = False

    def handle(self, msg: Any, peer: Peer, t_us: int) -> None:
        if msg.device != DEV_SHELL or msg.flags & mavlink.SERIAL_CONTROL_FLAG_REPLY:
            return
        if getattr(msg, "target_system", 0) not in (0, self.ctx.sysid):  # a dialect with the extension
            return
        self._peer = peer
        self._t_us = t_us
        if not self._started:
            self._started = True
            self._write("\n" + PROMPT)
        data = bytes(msg.data[: min(msg.count, CHUNK)])
        for b in data:
            self._key(b, t_us)

    def _key(self, b: int, t_us: int) -> None:
        after_cr, self._after_cr = self._after_cr, b == 0x0D
        if b in (0x0D, 0x0A):  # Enter: CR, LF or CR LF
            if b == 0x0A and after_cr:
                return
            line, self._line = self._line.decode("utf-8", "replace"), bytearray()
            self._write("\n")
            self._run(line, t_us)
        elif b in (0x08, 0x7F):  # backspace
            if self._line:
                self._line.pop()
                self._write("\b \b")
        elif b == 0x03:  # Ctrl-C stops a running listener
            self._job = None
            self._line.clear()
            self._write("^C\n" + PROMPT)
        elif b >= 0x20 or b == 0x09:
            if len(self._line) >= MAX_LINE:
                self._line.clear()
                self._write(f"\nnsh: line too long (max {MAX_LINE})\n" + PROMPT)
                return
            self._line.append(b)
            self._out.append(b)  # echo, as nsh does

    def _run(self, line: str, t_us: int) -> None:
        if self._job is not None:
            self._job = None  # a new command ends a running listener
        try:
            text, job = self.shell.run(line, t_us)
        except Exception:  # a command bug must not take the vehicle down
            log.exception("shell command %r failed", line)
            text, job = "nsh: command failed\n", None
        self._write(text)
        if job is None:
            self._write(PROMPT)
        else:
            self._job, self._job_next_us = job, t_us + job.period_us

    def _write(self, text: str) -> None:
        room = MAX_PENDING_OUT - len(self._out)
        data = text.replace("\r\n", "\n").replace("\n", "\r\n").encode()
        if len(data) > room:
            data = data[: max(room - 20, 0)] + b"\r\n[output cut]\r\n"
        self._out += data

    def next_tick_us(self, t_us: int) -> int:
        """At the next tick while a command runs or output waits, else never (input brings work)."""
        if self._job is None and (self._peer is None or not self._out):
            return IDLE_US
        return t_us + 1

    def tick(self, t_us: int) -> None:
        self._t_us = t_us
        job = self._job
        if job is not None and t_us >= self._job_next_us:
            self._write(job.sample(t_us))
            job.remaining -= 1
            self._job_next_us = t_us + job.period_us
            if job.remaining <= 0:
                self._job = None
                self._write(PROMPT)
        if self._peer is None or not self._out:
            return
        for _ in range(CHUNKS_PER_TICK):
            if not self._out:
                break
            chunk, self._out = bytes(self._out[:CHUNK]), self._out[CHUNK:]
            msg = self.ctx.mav.serial_control_encode(
                DEV_SHELL,
                mavlink.SERIAL_CONTROL_FLAG_REPLY,
                0,
                0,
                len(chunk),
                list(chunk.ljust(CHUNK, b"\0")),
            )  # this dialect's SERIAL_CONTROL has no target fields: sent to the peer's address only
            self.ctx.send(msg, to=self._peer)

    def on_event(self, event: Event, t_us: int) -> None:
        if isinstance(event, StatusText):
            self.shell.note(t_us, event.text)

"""Live progress of the scenarios being flown, from `scenario_jobs` events.

On a terminal: one status line refreshed in place (at most 10 times a second), e.g.
`[2/5 done] hover 12 s | rtl 48 s (again)` (with the mode when the runner reports one),
cleared whenever a result line is printed.
Elsewhere (CI logs): a line when a scenario starts, then one line listing the running
scenarios and their simulated time every `every_wall_s` seconds; the result lines as usual.
"""

from __future__ import annotations

import shutil
import time
from typing import TextIO


class ProgressDisplay:
    def __init__(self, out: TextIO, names: list[str], tty: bool | None = None, every_wall_s: float = 10.0):
        self.out, self.names = out, names
        self.tty = bool(getattr(out, "isatty", lambda: False)()) if tty is None else tty
        self.every_wall_s = every_wall_s
        self.running: dict[int, list] = {}  # index -> [sim_s, phase, mode]
        self.finished: set[int] = set()
        self._shown = ""  # the status line on screen (tty)
        self._last_draw = 0.0
        self._last_line = time.monotonic()

    def event(self, event: tuple) -> None:
        kind, i = event[0], event[1]
        if i in self.finished:
            return  # a late event from a worker whose result is already in
        if kind == "start":
            self.running[i] = [0.0, "", ""]
            if not self.tty:
                self._print(f"start {self.names[i]}")
        elif kind == "again":
            self.running[i] = [0.0, "again", ""]
            if not self.tty:
                self._print(f"start {self.names[i]} (determinism: the second flight)")
        elif kind == "time":
            state = self.running.setdefault(i, [0.0, "", ""])
            state[0] = event[2]
            state[2] = str(event[3]) if len(event) > 3 else state[2]
        self._status(force=kind != "time")

    def done(self, i: int, lines: list[str]) -> None:
        """Scenario i finished: print its result lines above the status line."""
        self.finished.add(i)
        self.running.pop(i, None)
        for line in lines:
            self._print(line)
        self._status(force=True)

    def close(self) -> None:
        self._clear()

    def _status(self, force: bool) -> None:
        now = time.monotonic()
        if self.tty:
            if force or now - self._last_draw >= 0.1:
                self._last_draw = now
                self._draw(self._line())
        elif self.running and now - self._last_line >= self.every_wall_s:
            self._print("... " + self._line())

    def _line(self) -> str:
        parts = [
            f"{self.names[i]} {t:.0f} s" + (f" {mode}" if mode else "") + (f" ({phase})" if phase else "")
            for i, (t, phase, mode) in sorted(self.running.items())
        ]
        return f"[{len(self.finished)}/{len(self.names)} done] " + " | ".join(parts)

    def _draw(self, line: str) -> None:
        width = shutil.get_terminal_size((100, 24)).columns - 1
        line = line if len(line) <= width else line[: max(0, width - 3)] + "..."
        if line != self._shown:
            self.out.write("\r\x1b[K" + line)
            self.out.flush()
            self._shown = line

    def _clear(self) -> None:
        if self.tty and self._shown:
            self.out.write("\r\x1b[K")
            self.out.flush()
            self._shown = ""

    def _print(self, line: str) -> None:
        self._clear()
        print(line, file=self.out, flush=True)
        self._last_line = time.monotonic()

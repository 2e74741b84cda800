"""What the pytest plugin's user-level tests share (tests/test_pytest_plugin.py and
tests/test_pytest_plugin_firmware.py; not collected itself): a user's pytest run in a subprocess
of a session of its own, and the processes of that session left after it ended.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEFT_WAIT_S = 2.0  # how long the session's processes may take to end after pytest did


def plugin_args() -> list[str]:
    """`-p sitl_pytest.plugin` unless the installed package's entry point loads it already
    (pytest refuses a plugin registered twice)."""
    installed = any(ep.value == "sitl_pytest.plugin" for ep in metadata.entry_points(group="pytest11"))
    return [] if installed else ["-p", "sitl_pytest.plugin"]


def session_processes(sid: int) -> list[str]:
    """`pid command` of every process in session sid (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # gone meanwhile
            continue
        fields = text[text.rindex(")") + 2 :].split()
        if int(fields[3]) == sid:
            out.append(f"{stat.parent.name} {text[text.index('(') + 1 : text.rindex(')')]}")
    return out


def run_user_suite(
    folder: Path,
    *args: str,
    env_over: Mapping[str, str] | None = None,
    unset: Sequence[str] = (),
    pytest_timeout_s: float = 120.0,
    run_timeout_s: float = 240.0,
) -> tuple[int, str, list[str], float]:
    """Run pytest in folder as a user would (the worktree's packages first on the path), its
    environment without `unset` and with env_over; its exit code, its output, the processes of its
    session still there LEFT_WAIT_S after it ended (then killed: its group and any group of their
    own, as a firmware's) and its wall time (s). The test fails if it takes over run_timeout_s."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "COV_")) and k not in unset}
    env.update(env_over or {})
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    cmd = [sys.executable, "-m", "pytest", *plugin_args(), "-p", "no:cacheprovider"]
    cmd += ["--basetemp", str(folder / "basetemp"), "--timeout", f"{pytest_timeout_s:g}", *args]
    t0 = time.monotonic()
    proc = subprocess.Popen(
        cmd,
        cwd=folder,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = proc.communicate(timeout=run_timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the group of the session we started
        out, _ = proc.communicate()
        pytest.fail(f"the user's pytest did not finish within {run_timeout_s:g} s:\n{out[-4000:]}")
    wall_s = time.monotonic() - t0
    deadline = time.monotonic() + LEFT_WAIT_S
    left = session_processes(proc.pid)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = session_processes(proc.pid)
    if left:
        for group in {proc.pid, *(int(line.split()[0]) for line in left)}:
            try:
                os.killpg(group, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    return proc.returncode, out, left, wall_s

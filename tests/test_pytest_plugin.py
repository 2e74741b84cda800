"""The pytest plugin as a user meets it (docs/pytest_plugin.md): a test file of the user's own,
in a folder outside the repository, run by `python -m pytest` in a subprocess.

The subprocess starts a session of its own, so that afterwards every process it left can be
found by its session id: none may remain (pytest-xdist's workers, anything the vehicles or
MAVSDK started). The first run is README's example, two MAVSDK takeoffs under `-n 2`; the
second, tests/pytest_plugin_user_tests.py, a failing test whose report must name its tlog,
truth CSV and plot, a passing one whose logs --sitl-keep-logs keeps, and two refused markers.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

import pytest

pytest.importorskip("xdist")
pytest.importorskip("mavsdk")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
USER_TESTS = Path(__file__).with_name("pytest_plugin_user_tests.py")
RUN_TIMEOUT_S = 240.0


def readme_example() -> str:
    """The Python block of README's "Testing your own code with pytest"."""
    text = README.read_text(encoding="utf-8")
    start = text.index("## Testing your own code with pytest")
    block = text[text.index("```python\n", start) + len("```python\n") :]
    return block[: block.index("```")]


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


def run_user_suite(folder: Path, *args: str) -> tuple[int, str, list[str]]:
    """Run pytest in folder as a user would (the worktree's packages first on the path); its exit
    code, its output and the processes of its session still there 2 s after it ended."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "COV_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    cmd = [sys.executable, "-m", "pytest", *plugin_args(), "-p", "no:cacheprovider"]
    cmd += ["--basetemp", str(folder / "basetemp"), "--timeout", "120", *args]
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
        out, _ = proc.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the group of the session we started
        out, _ = proc.communicate()
        pytest.fail(f"the user's pytest did not finish within {RUN_TIMEOUT_S:g} s:\n{out[-4000:]}")
    deadline = time.monotonic() + 2.0
    left = session_processes(proc.pid)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = session_processes(proc.pid)
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, out, left


def test_the_readme_example_flies_two_mavsdk_takeoffs_under_xdist_and_leaves_no_process(tmp_path):
    user = tmp_path / "user_project"
    user.mkdir()
    (user / "test_takeoff.py").write_text(readme_example())
    rc, out, left = run_user_suite(user, "-n", "2", "-v")
    assert rc == 0 and "2 passed" in out, out[-4000:]
    passed = re.findall(r"^\[gw\d\] .*PASSED test_takeoff.py::(\w+)", out, re.MULTILINE)
    assert sorted(passed) == ["test_takeoff", "test_takeoff_in_wind"], out[-2000:]  # each on an xdist worker
    assert not left, f"processes left behind: {left}"


def _section_paths(out: str) -> dict[str, Path]:
    """The paths of the failure's "sitl vehicle" section."""
    section = out[out.index("sitl vehicle -") :]
    return {
        m.group(1): Path(m.group(2).strip())
        for m in re.finditer(r"^  (tlog|truth CSV|plot):\s+(\S.*)$", section, re.MULTILINE)
    }


def test_a_failing_test_reports_its_flight_and_bad_markers_are_refused(tmp_path):
    user = tmp_path / "user_project"
    user.mkdir()
    (user / "test_user.py").write_text(USER_TESTS.read_text())
    rc, out, left = run_user_suite(
        user, "-q", "--sitl-speed", "max", "--sitl-keep-logs", "--sitl-log-dir", "logs", "--junitxml", "junit.xml"
    )
    assert rc == 1 and "1 failed, 1 passed, 2 errors" in out, out[-6000:]
    assert "AssertionError: on purpose" in out, out[-6000:]  # every check before it held
    assert not left, f"processes left behind: {left}"

    paths = _section_paths(out)
    assert set(paths) == {"tlog", "truth CSV", "plot"}, out[-3000:]
    for what, path in paths.items():
        assert path.is_file() and path.stat().st_size > 0, (what, path)
        assert path.parent.parent == user / "logs"
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paths["truth CSV"].read_text().count("\n") > 10

    props = {
        p.get("name"): p.get("value")
        for case in ET.parse(user / "junit.xml").iter("testcase")
        if case.get("name") == "test_fails_on_purpose"
        for p in case.iter("property")
    }
    assert props["sitl_tlog"] == str(paths["tlog"]) and props["sitl_plot"] == str(paths["plot"]), props
    assert props["sitl_truth_csv"] == str(paths["truth CSV"]), props

    kept = [d for d in (user / "logs").iterdir() if d.name.endswith("test_passes")]
    assert len(kept) == 1 and sorted(p.suffix for p in kept[0].iterdir()) == [".csv", ".tlog"], kept
    assert "test_user.py::test_bad_marker: @pytest.mark.sitl: unknown keyword 'sped'" in out, out[-3000:]
    assert "test_user.py::test_unknown_firmware: firmware='betaflight': expected one of 'builtin', 'px4'" in out


def test_a_bad_option_is_a_usage_error(tmp_path):
    (tmp_path / "test_nothing.py").write_text("def test_nothing():\n    pass\n")
    rc, out, left = run_user_suite(tmp_path, "-q", "--sitl-speed", "fast")
    assert rc == pytest.ExitCode.USAGE_ERROR and "--sitl-speed='fast': expected a factor in (0, 100] or 'max'" in out
    assert not left

"""The pytest plugin as a user meets it (docs/pytest_plugin.md): a test file of the user's own,
in a folder outside the repository, run by `python -m pytest` in a subprocess.

The subprocess starts a session of its own, so that afterwards every process it left can be
found by its session id: none may remain (pytest-xdist's workers, anything the vehicles or
MAVSDK started). The first run is README's example, two MAVSDK takeoffs under `-n 2`; the
second, tests/pytest_plugin_user_tests.py, a failing test whose report must name its tlog,
truth CSV and plot, a passing one whose logs --sitl-keep-logs keeps, and two refused markers.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from pytest_plugin_support import run_user_suite

pytest.importorskip("xdist")
pytest.importorskip("mavsdk")

README = Path(__file__).resolve().parents[1] / "README.md"
USER_TESTS = Path(__file__).with_name("pytest_plugin_user_tests.py")


def readme_example() -> str:
    """The Python block of README's "Testing your own code with pytest"."""
    text = README.read_text(encoding="utf-8")
    start = text.index("## Testing your own code with pytest")
    block = text[text.index("```python\n", start) + len("```python\n") :]
    return block[: block.index("```")]


def test_the_readme_example_flies_two_mavsdk_takeoffs_under_xdist_and_leaves_no_process(tmp_path):
    user = tmp_path / "user_project"
    user.mkdir()
    (user / "test_takeoff.py").write_text(readme_example())
    rc, out, left, _ = run_user_suite(user, "-n", "2", "-v")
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
    rc, out, left, _ = run_user_suite(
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
    rc, out, left, _ = run_user_suite(tmp_path, "-q", "--sitl-speed", "fast")
    assert rc == pytest.ExitCode.USAGE_ERROR and "--sitl-speed='fast': expected a factor in (0, 100] or 'max'" in out
    assert not left

"""`sitl scenario run --report DIR --jobs N`: PNG plots, JUnit, exit codes, the same flights with
one job or two, live progress on a terminal and in a log, and `sitl bench scenarios`."""

from __future__ import annotations

import io
import os
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from scenarios import load_scenario
from scenarios.plots import write_plots
from scenarios.runner import CheckResult, run_scenario
from short_flights import takeoff_then
from sitl_cli.scenario_cli import run_cli

PLOTS = ("track", "altitude", "attitude", "speed", "setpoints")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

SHORT = takeoff_then(
    "{name}",
    """
[[steps]]
action = "wait"
s = 3
[[expect]]
type = "max_tilt_deg"
value = 15

[[expect]]
type = "altitude_band"
min_m = 2.0
max_m = 4.0
from_s = 5
{extra}
""",
    seed="{seed}",
    time_limit_s=60,
)
TOO_HIGH = '[[expect]]\ntype = "reach"\nnorth_m = 0\neast_m = 0\nalt_m = 50\nradius_m = 1\n'


def _scenario(folder: Path, name: str, seed: int = 1, extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / f"{name}.toml"
    f.write_text(SHORT.format(name=name, seed=seed, extra=extra))
    return f


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("scenarios")
    return [_scenario(d, "short_hover"), _scenario(d, "too_high", seed=2, extra=TOO_HIGH)]


@pytest.fixture(scope="module")
def two_jobs(files, tmp_path_factory):
    """One pass and one fail, flown two at once with a report: (exit code, output, report dir)."""
    report = tmp_path_factory.mktemp("report2")
    out = io.StringIO()
    code = run_cli([str(f) for f in files], report=report, out=out, jobs=2)
    return code, out.getvalue(), report


def test_a_failure_exits_1_and_the_summary_is_in_file_order(two_jobs):
    code, out, _ = two_jobs
    assert code == 1
    assert "PASS short_hover" in out and "FAIL too_high" in out and "1 passed, 1 failed" in out
    table = out[out.index("scenario  ") :]
    assert table.index("short_hover") < table.index("too_high")


def test_progress_names_each_scenario(two_jobs):
    _, out, _ = two_jobs
    assert "start short_hover" in out and "start too_high" in out


def test_every_plot_is_a_real_png(two_jobs):
    _, _, report = two_jobs
    for name in ("short_hover", "too_high"):
        for plot in PLOTS:
            path = report / name / f"{plot}.png"
            assert path.read_bytes()[:8] == PNG_SIGNATURE, path
            height, width = mpimg.imread(path).shape[:2]
            assert 400 <= width <= 2000 and 300 <= height <= 2000, (path, width, height)


def test_junit_counts_tests_and_failures_and_names_the_failed_expectation(two_jobs):
    _, _, report = two_jobs
    suite = ET.parse(report / "junit.xml").getroot()
    assert suite.get("tests") == "2" and suite.get("failures") == "1"
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert [c.get("name") for c in suite.iter("testcase")] == ["short_hover", "too_high"]
    assert cases["short_hover"].find("failure") is None
    message = cases["too_high"].find("failure").get("message")
    assert message.startswith("reach") and "alt_m=50" in message and "closest" in message


def test_one_job_flies_the_same_traces_as_two(files, two_jobs, tmp_path):
    _, out2, report2 = two_jobs
    out = io.StringIO()
    assert run_cli([str(f) for f in files], report=tmp_path, out=out, jobs=1) == 1
    for name in ("short_hover", "too_high"):
        one, two = (tmp_path / name / "trace.csv").read_text(), (report2 / name / "trace.csv").read_text()
        assert one.count("\n") > 50 and one == two, name
    assert (tmp_path / "junit.xml").exists() and all((tmp_path / "short_hover" / f"{p}.png").exists() for p in PLOTS)


def test_all_passing_exits_0_with_determinism_checked_in_two_jobs(tmp_path):
    fs = [_scenario(tmp_path, "calm_a", seed=4), _scenario(tmp_path, "calm_b", seed=5)]
    out = io.StringIO()
    assert run_cli([str(f) for f in fs], out=out, jobs=2, check_determinism=True) == 0
    text = out.getvalue()
    assert "2 passed, 0 failed" in text and text.count("identical") == 2


def _red_pixels(path: Path) -> int:
    img = mpimg.imread(path)[..., :3]  # tab:red is (0.84, 0.15, 0.16)
    return int(((img[..., 0] > 0.7) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)).sum())


def test_a_failed_expectation_and_a_crash_are_marked_on_the_plots(files, tmp_path):
    r = run_scenario(load_scenario(files[0]))
    assert r.passed
    clean = write_plots(r, tmp_path / "clean")
    assert [p.name for p in clean] == [f"{p}.png" for p in PLOTS]
    r.checks.append(
        CheckResult("reach (north_m=20, east_m=10)", False, "closest 22 m", at_s=4.0, where_ned=(20.0, 10.0, -3.0))
    )
    r.crashed, r.passed = True, False
    marked = write_plots(r, tmp_path / "marked")
    for a, b in zip(clean, marked):
        assert _red_pixels(a) == 0 and _red_pixels(b) > 50, b.name


def test_a_terminal_gets_one_status_line_refreshed_in_place(files):
    master, slave = os.openpty()
    chunks: list[bytes] = []

    def read() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    with open(slave, "w", closefd=True) as tty:
        assert run_cli([str(files[0])], out=tty, jobs=1) == 0
    reader.join(timeout=5)
    os.close(master)
    text = b"".join(chunks).decode()
    assert "\r\x1b[K[0/1 done] short_hover" in text and "PASS short_hover" in text
    assert "start short_hover" not in text  # the log-style lines are for non-terminals


def test_bench_scenarios_prints_the_speed_up_and_each_ratio(files, capsys):
    from sitl_cli.bench_scenarios import library, print_scenarios

    assert {"hover.toml", "rtl.toml"} <= {f.name for f in library()}
    print_scenarios(jobs=(1, 2), files=files)
    out = capsys.readouterr().out
    assert "short_hover" in out and "too_high" in out and "speed-up" in out and "x real time" in out

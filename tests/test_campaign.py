"""Campaigns (`sitl scenario sweep`): a grid on a 2-worker LocalCluster gives the rows of the
same flights flown one by one in-process; a killed worker loses and duplicates no row; a
rerun flies only the missing rows; bad --vary input is refused before anything flies."""

from __future__ import annotations

import copy
import csv
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scenarios.campaign import CampaignError, build_campaign, parse_vary
from scenarios.runner import run_scenario
from scenarios.schema import scenario_from_data
from short_flights import takeoff_then
from sitl_cli.main import main

# ~10 s simulated, ~0.5 s wall: take off to 3 m in a westerly wind, hover, check
SHORT_HOVER = takeoff_then(
    "short_hover",
    """
[[steps]]
action = "wait"
s = 6
[[expect]]
type = "altitude_band"
min_m = 2.5
max_m = 3.5
from_s = 7

[[expect]]
type = "max_tilt_deg"
value = 10
""",
    alt_m=3.0,
    reached_m=2.7,
    timeout_s=15,
    time_limit_s=40,
    tables="[environment.wind]\nfrom_deg = 270.0",
)

WIND = "environment.wind.steady_m_s"
GRID = ["--vary", f"{WIND}=0:8:4", "--vary", "vehicle.params.MPC_XY_CRUISE=uniform(4,8)", "--runs", "2"]


def sweep(*argv: str, timeout: float = 150) -> subprocess.CompletedProcess:
    """The real command in its own process."""
    return subprocess.run(
        [sys.executable, "-m", "sitl_cli.main", "scenario", "sweep", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def read_rows(report: Path) -> list[dict[str, str]]:
    with open(report / "rows.csv", newline="") as f:
        return list(csv.DictReader(f))


def in_process(file: Path, argv: list[str]) -> dict[str, dict[str, str]]:
    """The campaign's flights flown one by one here: what each row must say."""
    vary = [argv[i + 1] for i, a in enumerate(argv) if a == "--vary"]
    runs = int(argv[argv.index("--runs") + 1]) if "--runs" in argv else 1
    c = build_campaign(file, vary, runs)
    out = {}
    for f in c.flights:
        r = run_scenario(scenario_from_data(copy.deepcopy(f.data), str(file), file.parent))
        row = {
            "passed": "1" if r.passed else "0",
            "reason": r.reason,
            "sim_time_s": f"{r.sim_time_s:.7g}",
            "final_dist_home_m": f"{math.hypot(r.trace[-1][1], r.trace[-1][2]):.7g}",
            "seed": str(f.seed),
        }
        for i, check in enumerate(r.checks):
            name = f"expect[{i}].{check.expectation.split()[0]}"
            row[name], row[f"{name}.detail"] = "1" if check.passed else "0", check.detail
        out[f.row_id] = row
    return out


def same_flights(rows: list[dict[str, str]], expected: dict[str, dict[str, str]]) -> None:
    ids = [r["row_id"] for r in rows]
    assert sorted(ids) == sorted(expected), "each flight exactly once"
    for r in rows:
        want = expected[r["row_id"]]
        assert {k: r[k] for k in want} == want, r["row_id"]


@pytest.fixture(scope="module")
def hover(tmp_path_factory) -> Path:
    f = tmp_path_factory.mktemp("campaign") / "short_hover.toml"
    f.write_text(SHORT_HOVER)
    return f


@pytest.fixture(scope="module")
def expected(hover) -> dict[str, dict[str, str]]:
    return in_process(hover, GRID)


@pytest.fixture(scope="module")
def report(hover) -> tuple[Path, subprocess.CompletedProcess]:
    out = hover.parent / "report"
    return out, sweep(str(hover), *GRID, "--workers", "2", "--report", str(out))


# ---------------------------------------------------------------------------- the grid on a cluster
@pytest.mark.timeout(200)
def test_cluster_rows_are_the_in_process_rows(report, expected):
    out, p = report
    assert p.returncode == 0, p.stderr
    assert "3 grid points x 2 seeds = 6 flights; 0 in the report already, 6 to fly" in p.stdout
    rows = read_rows(out)
    same_flights(rows, expected)
    assert len({r["worker"] for r in rows}) == 2, "both workers flew"
    draws = {r["row_id"]: float(r["vehicle.params.MPC_XY_CRUISE"]) for r in rows}
    assert all(4 <= v <= 8 for v in draws.values())
    by_seed = {r["seed"]: set() for r in rows}
    for r in rows:
        by_seed[r["seed"]].add(r["vehicle.params.MPC_XY_CRUISE"])
    assert all(len(v) == 1 for v in by_seed.values()), "a per-flight draw comes from the flight's seed"
    # the pass-rate table: one line per wind, 2 flights each
    table = [line.split() for line in p.stdout.splitlines() if line.split()[:1] in (["0"], ["4"], ["8"])]
    assert [t[:2] for t in table] == [["0", "2"], ["4", "2"], ["8", "2"]]
    for name in ("campaign.json", f"pass_rate_vs_{WIND}.png", f"metrics_vs_{WIND}.png"):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "logs").exists(), "logs only with --keep-logs"


# ---------------------------------------------------------------------------- resume
@pytest.mark.timeout(200)
def test_a_rerun_flies_only_the_missing_rows(report, expected, tmp_path):
    out0, p0 = report
    assert p0.returncode == 0, p0.stderr
    out = tmp_path / "resumed"
    shutil.copytree(out0, out)
    lines = (out / "rows.csv").read_text().splitlines(keepends=True)
    kept = lines[:3]  # the header and two rows, then half a line as a kill would leave it
    (out / "rows.csv").write_text("".join(kept) + lines[3][:25])
    first = {r["row_id"]: r for r in read_rows(out0)}
    argv = [str(report[0].parent / "short_hover.toml"), *GRID, "--workers", "2", "--report", str(out)]

    p = sweep(*argv)
    assert p.returncode == 0, p.stderr
    assert "6 flights; 2 in the report already, 4 to fly" in p.stdout
    rows = read_rows(out)
    same_flights(rows, expected)
    assert (out / "rows.csv").read_text().startswith("".join(kept)), "rows already there are kept as they were"
    for r in rows[2:]:
        assert r["worker"] != first[r["row_id"]]["worker"], "the missing flights flew again, on the new cluster"

    again = sweep(*argv)
    assert again.returncode == 0, again.stderr
    assert "6 in the report already, 0 to fly" in again.stdout and "workers ready" not in again.stdout
    assert read_rows(out) == rows


@pytest.mark.timeout(60)
def test_another_campaign_in_the_same_report_is_refused(report):
    out, p0 = report
    before = (out / "rows.csv").read_text()
    p = sweep(str(out.parent / "short_hover.toml"), *GRID[:-1], "3", "--report", str(out))
    assert p.returncode == 2
    assert "campaign.json" in p.stderr and "runs: 2 there, 3 here" in p.stderr
    assert (out / "rows.csv").read_text() == before


# ---------------------------------------------------------------------------- a worker dies
@pytest.mark.timeout(240)
def test_a_killed_worker_loses_and_duplicates_no_row(hover, tmp_path):
    from distributed import Client, LocalCluster

    argv = ["--vary", f"{WIND}=0,6", "--vary", "vehicle.params.MPC_XY_CRUISE=4,6", "--runs", "2"]
    out = tmp_path / "report"
    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=40,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        ) as cluster,
        Client(cluster) as client,
    ):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sitl_cli.main",
                "scenario",
                "sweep",
                str(hover),
                *argv,
                "--scheduler",
                cluster.scheduler_address,
                "--report",
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            killed, rows_then = None, 0
            deadline = time.monotonic() + 120
            while killed is None and time.monotonic() < deadline and proc.poll() is None:
                rows_then = len(read_rows(out)) if (out / "rows.csv").exists() else 0
                busy = [w for w, keys in client.processing().items() if any("flight-" in str(k) for k in keys)]
                if rows_then >= 1 and busy:
                    killed = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                    os.kill(killed, signal.SIGKILL)  # mid-flight
                time.sleep(0.05)
            stdout, stderr = proc.communicate(timeout=150)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert killed is not None and rows_then < 8, "a worker was killed mid-campaign"
    assert proc.returncode == 0, stderr
    rows = read_rows(out)
    same_flights(rows, in_process(hover, argv))
    assert "8 flights:" in stdout and "0 not flown" in stdout
    assert (out / "heatmap_pass_rate.png").stat().st_size > 0, "two grid keys: heat maps"


# ---------------------------------------------------------------------------- refused input
@pytest.mark.parametrize(
    "vary, expected",
    [
        (f"{WIND}=1:x:2", [f"--vary {WIND}", "expected a range start:stop:step"]),
        (f"{WIND}=5:0:1", [f"--vary {WIND}", "expected a range start:stop:step"]),
        (f"{WIND}=normal(5)", [f"--vary {WIND}", "expected normal(mu,sigma) or uniform(a,b)"]),
        (f"{WIND}=uniform(3,1)", [f"--vary {WIND}", "a <= b"]),
        (f"{WIND}=3,3", [f"--vary {WIND}", "repeated values"]),
        (WIND, ["expected KEY=SPEC"]),
        ("environment.wind.stedy_m_s=1,2", ["unknown key 'environment.wind.stedy_m_s'"]),
        (f"{WIND}=-2:2:2", [f"{WIND}: expected a speed >= 0 m/s"]),
        ("seed=0.5,1", ["metadata.seed: expected an integer"]),
        ("vehicle.params.MPC_XY_CRUISE=fast", ["vehicle.params.MPC_XY_CRUISE: expected a finite number"]),
        ("vehicle.params.NOT_A_PARAM=1", ["vehicle.params.NOT_A_PARAM: unknown PX4 parameter"]),
        ("steps[9].s=1", ["--vary steps[9].s", "out of range"]),
    ],
)
def test_bad_vary_is_refused_before_anything_is_submitted(hover, tmp_path, capsys, vary, expected):
    out = tmp_path / "report"
    t0 = time.monotonic()
    # a scheduler nobody listens on: had the campaign tried to reach it, it would say so instead
    rc = main(
        ["scenario", "sweep", str(hover), "--vary", vary, "--scheduler", "tcp://127.0.0.1:9", "--report", str(out)]
    )
    err = capsys.readouterr().err
    assert rc == 2
    for text in expected:
        assert text in err
    assert "cannot connect" not in err and not out.exists()
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--vary", f"{WIND}=0,4", "--runs", "0"], "--runs: expected at least 1"),
        (["--vary", "seed=1:4:1", "--runs", "2"], "--vary metadata.seed"),
        (["--vary", f"{WIND}=0,4", "--vary", f"{WIND}=1,2"], f"--vary {WIND}: given twice"),
        (["--vary", f"{WIND}=0,4", "--keep-logs"], "--keep-logs: expected --report"),
    ],
)
def test_bad_options_are_refused(hover, capsys, argv, expected):
    assert main(["scenario", "sweep", str(hover), *argv, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert expected in capsys.readouterr().err


# ---------------------------------------------------------------------------- specs
def test_ranges_include_stop_and_are_float_safe():
    assert parse_vary("k=0:1:0.1").values == tuple(i / 10 for i in range(11))
    assert parse_vary("k=0:12:5").values == (0, 5, 10)
    assert parse_vary("k=10:0:-5").values == (10, 5, 0)
    assert parse_vary("seed=3").key == "metadata.seed"
    assert parse_vary("k=3, 5.5,true,light").values == (3, 5.5, True, "light")


def test_distributions_are_seeded():
    a, b = parse_vary("k=normal(5,1)x4", seed_base=7), parse_vary("k=normal(5,1)x4", seed_base=7)
    assert a.values == b.values and len(set(a.values)) == 4
    assert parse_vary("k=normal(5,1)x4", seed_base=8).values != a.values
    per_flight = parse_vary("k=uniform(2,3)")
    assert per_flight.per_flight and per_flight.draw(4) == per_flight.draw(4) != per_flight.draw(5)
    assert 2 <= per_flight.draw(4) <= 3
    with pytest.raises(CampaignError, match="xN"):
        parse_vary("k=normal(5,1)x0")

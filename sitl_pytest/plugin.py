"""The pytest plugin (entry point pytest11 `sitl`): the `sitl_vehicle` fixture, the `sitl` marker,
the `--sitl-*` options and a failed test's flight artifacts in its report (docs/pytest_plugin.md).

Marker beats option beats default. A failing test's vehicle is stopped when its report is made,
so that its tlog and truth CSV are complete; a plot is drawn from the CSV and the three paths go
into the report (a "sitl vehicle" section, printed with the failure, and user_properties, which
JUnit XML carries). A passing test's logs are removed unless --sitl-keep-logs.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Generator, Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from .settings import MARKER_HELP, SettingsError, VehicleSettings, check_airframe, parse_speed, resolve

if TYPE_CHECKING:  # imported when a test first asks for a vehicle: pytest starts as fast without one
    from .vehicle import Vehicle

DEFAULTS = pytest.StashKey[VehicleSettings]()
VEHICLE = pytest.StashKey["Vehicle"]()
FAILED = pytest.StashKey[bool]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("sitl", "simulated vehicle (the sitl_vehicle fixture, docs/pytest_plugin.md)")
    group.addoption(
        "--sitl-speed",
        default=None,
        metavar="X|max",
        help="speed factor of every test's vehicle (default 1: real time; max: as fast as possible)",
    )
    group.addoption("--sitl-airframe", default=None, metavar="NAME|FILE", help="airframe preset or TOML file")
    group.addoption(
        "--sitl-keep-logs",
        action="store_true",
        default=False,
        help="keep passing tests' tlogs and truth CSVs too (failing tests' are always kept)",
    )
    group.addoption(
        "--sitl-log-dir",
        default=None,
        metavar="DIR",
        help="write each test's logs into DIR/TEST (default: under pytest's basetemp)",
    )
    builds = (("px4", "PX4's bin/px4", "SITL_PX4_BIN"), ("ardupilot", "arducopter", "SITL_ARDUPILOT_BIN"))
    for name, what, env in builds:
        group.addoption(
            f"--sitl-{name}-bin",
            default=None,
            metavar="PATH",
            help=f"{what} of the SITL build firmware='{name}' tests fly (default: ${env}; none: they are skipped)",
        )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", MARKER_HELP)
    defaults = VehicleSettings()
    try:
        speed = config.getoption("sitl_speed")
        if speed is not None:
            defaults = replace(defaults, speed=parse_speed(speed, "--sitl-speed"))
        airframe = config.getoption("sitl_airframe")
        if airframe is not None:
            defaults = replace(defaults, airframe=check_airframe(airframe, "--sitl-airframe"))
        for name in ("px4", "ardupilot"):
            path = config.getoption(f"sitl_{name}_bin")
            if path is not None:
                if not Path(path).is_file():
                    raise SettingsError(f"--sitl-{name}-bin={path!r}: no such file")
                found = str(Path(path).resolve())
                defaults = replace(defaults, px4_bin=found) if name == "px4" else replace(defaults, ardupilot_bin=found)
    except SettingsError as e:
        raise pytest.UsageError(str(e)) from None
    config.stash[DEFAULTS] = defaults


def _settings(item: pytest.Item) -> VehicleSettings:
    """The options' defaults overridden by the sitl markers, the farthest (module, class) first."""
    settings = item.config.stash[DEFAULTS]
    for marker in reversed(list(item.iter_markers("sitl"))):
        settings = resolve(settings, marker.args, marker.kwargs)
    return settings


def _log_dir(item: pytest.Item, factory: pytest.TempPathFactory) -> Path:
    """A new folder of this test's own (unique under pytest-xdist too: a basetemp per worker)."""
    name = re.sub(r"[^\w.-]+", "_", item.nodeid).strip("_")[-80:] or "test"
    root = item.config.getoption("sitl_log_dir")
    if root is None:
        return factory.mktemp(f"sitl-{name}", numbered=True)
    base = Path(root).resolve()
    base.mkdir(parents=True, exist_ok=True)
    for n in range(1000):
        path = base / (name if n == 0 else f"{name}-{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise pytest.UsageError(f"--sitl-log-dir {root}: no free folder name for {item.nodeid}")


def _start(item: pytest.Item, settings: VehicleSettings, factory: pytest.TempPathFactory) -> Vehicle:
    """The test's vehicle; for real firmware (§7) skipped when no build is named, and a test
    failure without a traceback when the one named is not there or its ports are taken."""
    from .vehicle import launch

    if settings.firmware == "builtin":
        return launch(settings, _log_dir(item, factory))
    from .firmware import FirmwareError, missing_build

    try:
        reason = missing_build(settings)
        if reason is None:
            return launch(settings, _log_dir(item, factory))
    except FirmwareError as e:
        error = f"{item.nodeid}: {e}"
    else:
        pytest.skip(reason)
    pytest.fail(error, pytrace=False)  # outside the except: no "during handling ..." chain


@pytest.fixture
def sitl_vehicle(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Vehicle]:
    """One simulated vehicle for this test, with the built-in autopilot or real SITL firmware,
    stopped after it (docs/pytest_plugin.md §1, §7); skipped for firmware with no build named."""
    item = request.node
    assert isinstance(item, pytest.Item)
    try:
        settings = _settings(item)
    except SettingsError as e:
        pytest.fail(f"{item.nodeid}: {e}", pytrace=False)
    vehicle = _start(item, settings, tmp_path_factory)
    log_dir = vehicle.log_dir
    item.stash[VEHICLE] = vehicle
    try:
        yield vehicle
    finally:
        vehicle.stop()
        del item.stash[VEHICLE]
    vehicle.check()
    if not item.stash.get(FAILED, False) and not item.config.getoption("sitl_keep_logs"):
        shutil.rmtree(log_dir, ignore_errors=True)


def attach(vehicle: Vehicle, title: str) -> tuple[str, list[tuple[str, object]]]:
    """Stop the vehicle, draw its plot; the report section's text and the user properties."""
    from .artifacts import write_plot

    vehicle.stop()
    paths: list[tuple[str, Path | None]] = [("tlog", vehicle.tlog_path), ("truth CSV", vehicle.truth_csv_path)]
    paths.append(("firmware", vehicle.firmware_log))  # real firmware's output (None: the built-in)
    csv = vehicle.truth_csv_path
    note = ""
    if csv is not None and csv.is_file():
        try:
            paths.append(("plot", write_plot(csv, title)))
        except Exception as e:  # a plot that cannot be drawn must not hide the test's own failure
            note = f"\n  (no plot: {e!r})"
    s = vehicle.settings
    speed = "as fast as possible" if s.speed is None else f"{s.speed:g}x real time"
    t_s = vehicle.t_s
    flown = s.airframe if s.firmware == "builtin" else f"{s.firmware}, {s.airframe}"
    lines = [f"vehicle sysid {vehicle.sysid} ({flown}, seed {s.seed}, {speed}) stopped at t = {t_s:.1f} s simulated"]
    lines += [f"  {what + ':':<11}{path}" for what, path in paths if path is not None]
    props: list[tuple[str, object]] = [("sitl_log_dir", str(vehicle.log_dir))]
    props += [(f"sitl_{what.replace(' ', '_').lower()}", str(path)) for what, path in paths if path is not None]
    return "\n".join(lines) + note, props


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    report = yield
    vehicle = item.stash.get(VEHICLE, None)
    if vehicle is not None and report.when in ("setup", "call") and report.failed:
        item.stash[FAILED] = True
        text, props = attach(vehicle, item.nodeid)
        report.sections.append(("sitl vehicle", text))
        item.user_properties.extend(props)  # the teardown report, which JUnit XML reads them from, copies them
        report.user_properties.extend(props)
    return report

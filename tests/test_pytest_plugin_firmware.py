"""The pytest plugin with real SITL firmware (docs/pytest_plugin.md §7), as a user meets it: a test
file of the user's own in a folder outside the repository, run by `python -m pytest` in a
subprocess of a session of its own, after which no process of that session may remain (the
firmware runs in a process group of its own, but in that session).

The flights need real builds and are opt-in: skipped unless SITL_PX4_BIN (PX4's
build/px4_sitl_*/bin/px4) or SITL_ARDUPILOT_BIN (build/sitl/bin/arducopter) names one (CI sets
neither; docs/firmware_builds.md says how to make them). Their ports are the firmware's own
(14540+N, 5760+10N, ...): run them where no other PX4 or ArduPilot SITL runs, or in a network
namespace of their own. The first test needs no build: without one a firmware test is skipped
with a reason that names the variable, and a named build that is not there fails its test.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
from pathlib import Path

import pytest

from pytest_plugin_support import run_user_suite

pytest.importorskip("xdist")
pytest.importorskip("mavsdk")

RUN_TIMEOUT_S = 300.0
BIN_VARS = ("SITL_PX4_BIN", "SITL_ARDUPILOT_BIN", "SITL_ARDUPILOT_DEFAULTS")

# The user's file: MAVSDK takes off to 3 m; the simulator's truth and the fixture's addresses are
# checked too. PX4 is armable (MAVSDK's health) at once; ArduCopter refuses to arm and GUIDED
# until its EKF uses GPS (~40 s simulated) and MAVSDK shows no health for it: retry until accepted.
USER_TESTS = '''
import asyncio
import os
import re
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

N = int(re.sub(r"\\D", "", os.environ.get("PYTEST_XDIST_WORKER", "")) or 0)


async def until(check, timeout_s, what):
    """await check() until it is true; a refused command (an exception) is tried again."""
    deadline = time.monotonic() + timeout_s
    error = None
    while time.monotonic() < deadline:
        try:
            if await check():
                return
        except Exception as e:
            error = e
        await asyncio.sleep(0.5)
    raise AssertionError(f"{what} within {timeout_s} s (last error: {error})")


async def take_off(url, ardupilot):
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        drone = await mavsdk.first_autopilot(timeout_s=30.0)
        assert drone is not None, "no autopilot heard"
        telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
        await action.set_takeoff_altitude(3.0)

        async def armable():
            return (await telemetry.health()).is_armable

        async def go():
            if not await telemetry.armed():
                await action.arm()
            await action.takeoff()
            return True

        async def climbed():
            return (await telemetry.position()).relative_altitude_m > 2.0

        if ardupilot:
            await telemetry.set_rate_position(5.0)  # ArduPilot sends it to MAVSDK only when asked
        else:
            await until(armable, 30.0, "PX4 armable")
        await until(go, 120.0, "armed and taking off")
        await until(climbed, 60.0, "climbed above 2 m")


def fly(sitl_vehicle, firmware):
    sitl_vehicle.wait_ready(timeout_s=60.0)
    asyncio.run(take_off(sitl_vehicle.mavsdk_url, firmware == "ardupilot"))
    truth = sitl_vehicle.truth
    assert truth.armed and not truth.on_ground and truth.altitude_above_home_m > 2.0, truth


@pytest.mark.sitl(firmware="px4", speed=4)
def test_px4_takeoff(sitl_vehicle):
    assert sitl_vehicle.sysid == N + 1 and sitl_vehicle.mavsdk_url == f"udpin://127.0.0.1:{14540 + N}"
    assert sitl_vehicle.gcs_address == ("127.0.0.1", 14550)
    fly(sitl_vehicle, "px4")


@pytest.mark.sitl(firmware="px4", speed="max", wind=(2.0, 0.0, 0.0))
def test_px4_takeoff_in_wind(sitl_vehicle):
    fly(sitl_vehicle, "px4")
    assert sitl_vehicle.truth.wind_ned_m_s == (2.0, 0.0, 0.0)
    sitl_vehicle.set_wind(0.0, 3.0, 0.0)
    t0 = sitl_vehicle.truth.t_s
    while sitl_vehicle.truth.t_s < t0 + 0.5:
        time.sleep(0.05)
    assert sitl_vehicle.truth.wind_ned_m_s == (0.0, 3.0, 0.0)


@pytest.mark.sitl(firmware="ardupilot", speed="max")
def test_ardupilot_takeoff(sitl_vehicle):
    assert sitl_vehicle.sysid == 1 and sitl_vehicle.mavsdk_url == f"tcpout://127.0.0.1:{5760 + 10 * N}"
    fly(sitl_vehicle, "ardupilot")
'''


def run_firmware_suite(folder: Path, env_over: dict[str, str], *args: str) -> tuple[int, str, list[str], float]:
    """The user's pytest with env_over for the firmware variables (any other of BIN_VARS unset),
    skip reasons shown; exit code, output, its session's processes left, wall time."""
    return run_user_suite(
        folder, "-rs", *args, env_over=env_over, unset=BIN_VARS, pytest_timeout_s=240.0, run_timeout_s=RUN_TIMEOUT_S
    )


def user_folder(tmp_path: Path) -> Path:
    user = tmp_path / "user_project"
    user.mkdir()
    (user / "test_firmware.py").write_text(USER_TESTS)
    return user


def build(var: str) -> str:
    path = os.environ.get(var)
    if not path:
        pytest.skip(f"{var} names no SITL build (docs/pytest_plugin.md §7)")
    return path


def test_without_a_build_firmware_tests_are_skipped_and_a_missing_build_fails(tmp_path):
    user = user_folder(tmp_path)
    rc, out, left, _ = run_firmware_suite(user, {"SITL_ARDUPILOT_BIN": str(tmp_path / "no-such-arducopter")}, "-q")
    assert rc == 1 and "2 skipped, 1 error" in out, out[-4000:]
    assert "firmware='px4' needs a PX4 SITL (build/px4_sitl_*/bin/px4) build: set SITL_PX4_BIN" in out, out[-3000:]
    assert re.search(r"test_ardupilot_takeoff: \$SITL_ARDUPILOT_BIN='.*no-such-arducopter': no executable", out)
    assert not left, f"processes left behind: {left}"


def test_a_firmware_port_in_use_fails_the_test_before_anything_starts(tmp_path):
    """Instance 37 (as on xdist worker gw37), whose PX4 API link port 14580+37 a socket holds; the
    "build" is /bin/true, never started: the ports are checked first."""
    user = user_folder(tmp_path)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", 14580 + 37))
        env = {"SITL_PX4_BIN": shutil.which("true") or "/bin/true", "PYTEST_XDIST_WORKER": "gw37"}
        rc, out, left, _ = run_firmware_suite(user, env, "-q", "-k", "px4_takeoff and not wind")
    assert rc == 1 and "1 error" in out, out[-4000:]
    assert "px4 instance 37: ports in use: UDP 14617 (PX4's API link). Is a px4 SITL" in out, out[-3000:]
    assert not left, f"processes left behind: {left}"


def test_px4_flies_two_mavsdk_takeoffs_under_xdist(tmp_path):
    px4 = build("SITL_PX4_BIN")
    user = user_folder(tmp_path)
    rc, out, left, wall_s = run_firmware_suite(user, {"SITL_PX4_BIN": px4}, "-n", "2", "-v", "-k", "px4")
    print(f"two PX4 takeoffs under -n 2: {wall_s:.1f} s wall")
    assert rc == 0 and "2 passed" in out, out[-6000:]
    workers = set(re.findall(r"^\[(gw\d)\] .*PASSED test_firmware.py::test_px4", out, re.MULTILINE))
    assert workers == {"gw0", "gw1"}, out[-3000:]  # instances 0 and 1 side by side
    assert not left, f"processes left behind: {left}"
    assert not list((user / "basetemp").glob("*/sitl-*")), "a passing test's logs (and PX4's rootfs) were kept"


def test_ardupilot_flies_a_mavsdk_takeoff(tmp_path):
    arducopter = build("SITL_ARDUPILOT_BIN")
    env = {"SITL_ARDUPILOT_BIN": arducopter}
    if os.environ.get("SITL_ARDUPILOT_DEFAULTS"):
        env["SITL_ARDUPILOT_DEFAULTS"] = os.environ["SITL_ARDUPILOT_DEFAULTS"]
    user = user_folder(tmp_path)
    rc, out, left, wall_s = run_firmware_suite(user, env, "-q", "-k", "ardupilot")
    print(f"ArduCopter takeoff: {wall_s:.1f} s wall")
    assert rc == 0 and "1 passed" in out, out[-6000:]
    assert not left, f"processes left behind: {left}"

"""Fly a Scenario through the real MAVLink path, in lockstep, deterministically.

The vehicle is sitl_runtime's built-in one, in-process on ephemeral loopback ports; the
ground station is a UDP socket speaking pymavlink (HEARTBEAT at 1 Hz of simulated time,
COMMAND_LONG/COMMAND_INT answered by COMMAND_ACK, PARAM_SET answered by PARAM_VALUE, the
MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK upload, and the
streams: SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET and MANUAL_CONTROL at 20 Hz of
simulated time). Per control tick: the client acts (steps, then the streams send) ->
node.poll -> physics and autopilot one control period -> node.tick -> the client reads the
replies. Loopback datagrams are queued at once, so the flight depends only on the scenario
(and its seed).

Nothing raises out of `run_scenario`: a crash, a refused command, a timeout or a bug is a
failed ScenarioResult with its reason.
"""

from __future__ import annotations

import csv
import math
import socket
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from sitl.clock import Pacer
from sitl.loop import run_loop
from sitl_runtime.builtin import BuiltinPart, BuiltinVehicle, build_vehicle
from sitl_runtime.lockstep import SimClient
from sitl_runtime.options import CONTROL_PERIOD_US, RunOptions

from .client import ACK_TIMEOUT_US, ACK_TRIES, STREAM_LEAD_US, STREAM_PERIOD_US, Client, StepFailed, Stream
from .expectations import TRACE_FIELDS, evaluate
from .expectations.record import failsafes
from .ground import ARMED, HEARTBEAT_PERIOD_US, STATUSTEXT_CHUNK, GroundStation
from .results import CheckResult, ScenarioResult
from .schema import Scenario
from .steps.streams import figure_eight_velocity

__all__ = [
    "ACK_TIMEOUT_US",
    "ACK_TRIES",
    "ARMED",
    "HEARTBEAT_PERIOD_US",
    "STATUSTEXT_CHUNK",
    "STREAM_LEAD_US",
    "STREAM_PERIOD_US",
    "TRACE_FIELDS",
    "TRACE_PERIOD_US",
    "CheckResult",
    "Client",
    "GroundStation",
    "ScenarioResult",
    "StepFailed",
    "Stream",
    "check_determinism",
    "evaluate",
    "failsafes",
    "figure_eight_velocity",
    "report_name",
    "run_scenario",
    "skipped_result",
]

TRACE_PERIOD_US = 100_000  # truth trace at 10 Hz
CRASH_GRACE_US = 500_000  # a crash ends the flight this much later: the vehicle's report of it is in the record


# ---------------------------------------------------------------------------- flying
def _build_vehicle(sc: Scenario, gcs_port: int, api_port: int, log_dir: Path | None) -> BuiltinVehicle:
    opts = RunOptions(
        airframe=sc.vehicle.airframe,
        home=sc.vehicle.home,
        seed=sc.metadata.seed,
        wind_ned_m_s=sc.environment.steady_ned_m_s,
        turbulence=sc.environment.turbulence,
        speed=None,
        gcs=("127.0.0.1", gcs_port),
        api=("127.0.0.1", api_port),
        gcs_bind_port=0,
        api_bind_port=0,
        log_dir=log_dir,
        gusts=sc.environment.gusts,
        battery_remaining=sc.vehicle.battery_remaining,
        battery=sc.vehicle.battery,
    )
    return build_vehicle(opts, 0)


def _fly(
    sc: Scenario, result: ScenarioResult, log_dir: Path | None, speed: float | None, progress: Progress | None = None
) -> None:
    """The ground station and the script (a SimClient) before the vehicle (a BuiltinPart) on one
    sitl.loop.run_loop; speed None: lockstep as fast as possible."""
    gcs = GroundStation()
    # The API link's peer: a port held (no one else can bind it) that looks closed to the vehicle,
    # connected to itself so that no datagram from the vehicle is taken: the kernel answers each
    # with port-unreachable, as for an API port nobody listens on, and nothing is read here.
    api_sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api_sink.bind(("127.0.0.1", 0))
    api_sink.connect(api_sink.getsockname())
    veh = client = None
    try:
        veh = _build_vehicle(sc, gcs.port, api_sink.getsockname()[1], log_dir)
        sim = veh.sim
        result.airframe = sim.vehicle.airframe.name
        client = Client(gcs, sc, veh, CONTROL_PERIOD_US)
        script = client.script()
        limit_us = round(sc.metadata.time_limit_s * 1e6)
        next_hb = 0
        next_trace = 0
        done = False
        crash_end: int | None = None  # the flight ends here, CRASH_GRACE_US after a crash

        def act(t: int) -> bool:
            """One control tick of the client at t: read the replies, sample, act; False: the flight is over."""
            nonlocal next_hb, next_trace, done, crash_end
            gcs.receive(t)  # what the vehicle answered at the last tick
            client.t_us = t
            if t >= next_trace:
                _sample(result, veh, t)
                next_trace += TRACE_PERIOD_US
                if sim.vehicle.contact.crashed and crash_end is None:
                    n, e, d = sim.vehicle.state.position_ned
                    result.crashed, result.crash_t_s = True, t * 1e-6
                    result.crash_detail = (
                        f"impact {sim.vehicle.contact.last_impact_speed_m_s:.1f} m/s at ({n:.1f}, {e:.1f}) m"
                    )
                    crash_end = t + CRASH_GRACE_US
            if crash_end is not None:  # no more steps: what the vehicle says of the crash comes in meanwhile
                if t < crash_end:
                    return True
                if sc.expects_crash:  # the outcome the scenario asked for: the flight ends here
                    return False
                raise StepFailed(f"the vehicle crashed at t={result.crash_t_s:.2f} s ({result.crash_detail})")
            if done:
                return False
            if t >= limit_us:
                raise StepFailed(f"time limit of {sc.metadata.time_limit_s:g} s reached ({gcs.summary()})")
            if t >= next_hb and gcs.vehicle is not None and not gcs.cut:
                gcs.heartbeat()
                next_hb = t + HEARTBEAT_PERIOD_US
            if progress is not None and t % 1_000_000 == 0:
                progress(t * 1e-6, gcs.mode())
            try:
                next(script)
            except StopIteration:
                done = True  # one last tick, then the trace's final sample
            client.pump()
            return True

        vehicle = BuiltinPart([veh], Pacer(speed), poll_each_tick=True)
        run_loop([SimClient(vehicle, act), vehicle])
    finally:
        result.sim_time_s = veh.sim.t_us * 1e-6 if veh is not None else 0.0
        result.modes = list(gcs.modes)
        result.statustexts = list(gcs.statustexts)
        result._gcs = gcs  # type: ignore[attr-defined]
        if client is not None:
            result.waypoints_ned = list(client.waypoints_ned)
            fence = client.params_set.get("GF_MAX_HOR_DIST")
            result.fence_radius_m = float(fence) if fence is not None and fence > 0 else None
        if veh is not None:
            veh.close()
        gcs.sock.close()
        api_sink.close()


_NAN3 = (math.nan, math.nan, math.nan)


def _sample(result: ScenarioResult, veh: BuiltinVehicle, t_us: int) -> None:
    sim = veh.sim
    s = sim.vehicle.state
    roll, pitch, yaw = s.euler
    sp = getattr(veh.autopilot.setpoint, "position_ned", _NAN3)
    battery = sim.vehicle.battery
    result.trace.append(
        (
            round(t_us * 1e-6, 6),
            *s.position_ned,
            *s.velocity_ned,
            roll,
            pitch,
            yaw,
            bool(s.on_ground),
            *sp,
            battery.remaining if battery is not None else math.nan,
        )
    )


# ---------------------------------------------------------------------------- entry points
def report_name(name: str) -> str:
    """The folder of a scenario in a report: its name with anything unsafe for a path replaced."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "scenario"


Progress = Callable[[float, str], None]  # (simulated s, the mode the ground station sees)


def run_scenario(
    scenario: Scenario,
    report_dir: str | Path | None = None,
    speed: float | None = None,
    progress: Progress | None = None,
) -> ScenarioResult:
    """Fly `scenario` and check its expectations. Never raises. speed: times real time
    (paced on the wall clock); None: lockstep as fast as possible (the flight is the same).
    progress(sim_time_s, mode), if given, is called once per simulated second."""
    t0 = time.perf_counter()
    result = ScenarioResult(scenario.name, scenario.source, passed=False, seed=scenario.metadata.seed)
    log_dir = Path(report_dir) / report_name(scenario.name) if report_dir is not None else None
    try:
        try:
            _fly(scenario, result, log_dir, speed, progress)
        except StepFailed as e:
            result.reason = str(e)
        except Exception as e:  # a bug or a broken vehicle is an outcome, not a crash of the runner
            result.reason = (
                f"error: {type(e).__name__}: {e} ({traceback.format_exc(limit=-3).strip().splitlines()[-3:]})"
            )
        for expectation in scenario.expect:
            try:
                result.checks.append(evaluate(expectation, result, scenario))
            except Exception as err:
                result.checks.append(CheckResult(expectation.describe(), False, f"error: {type(err).__name__}: {err}"))
        result.passed = not result.reason and all(c.passed for c in result.checks)
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            path = log_dir / "trace.csv"
            with open(path, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(TRACE_FIELDS)
                for r in result.trace:
                    w.writerow(
                        [f"{r[0]:.3f}", *(f"{v:.6g}" for v in r[1:10]), int(r[10]), *(f"{v:.6g}" for v in r[11:])]
                    )
            result.files = sorted(log_dir.iterdir())
    except Exception as e:
        result.passed = False
        result.reason = result.reason or f"error: {type(e).__name__}: {e}"
    if hasattr(result, "_gcs"):
        del result._gcs  # type: ignore[attr-defined]
    result.wall_time_s = time.perf_counter() - t0
    return result


def skipped_result(scenario: Scenario, reason: str, airframe: str = "") -> ScenarioResult:
    """The result of a scenario that does not apply to the airframe: not flown, not failed."""
    return ScenarioResult(
        scenario.name, scenario.source, passed=False, airframe=airframe, skipped=reason, seed=scenario.metadata.seed
    )


def check_determinism(scenario: Scenario) -> tuple[bool, str]:
    """Fly twice; (True, '') when the truth traces are identical, else the first difference."""
    a, b = run_scenario(scenario), run_scenario(scenario)
    if a.trace == b.trace:
        return True, f"{len(a.trace)} samples identical"
    for ra, rb in zip(a.trace, b.trace):
        if ra != rb:
            return False, f"traces differ first at t={ra[0]:.2f} s: {ra} vs {rb}"
    return False, f"traces differ in length: {len(a.trace)} vs {len(b.trace)}"

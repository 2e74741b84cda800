"""The scenario's client: what a ground station does for the steps (commands with their ACK,
modes, parameters, setpoint streams), in simulated time; each step's own part is its class
in scenarios.steps, looked up by `run_step`."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.autopilot.modes import Mode
from sitl.geodesy import ned_to_geodetic

from .ground import GroundStation
from .schema import Scenario, Step
from .steps import STEPS, StepFailed, Ticks

ACK_TIMEOUT_US = 1_000_000
ACK_TRIES = 3
STREAM_PERIOD_US = 50_000  # offboard setpoints and sticks at 20 Hz of simulated time, as MAVSDK's offboard plugin
STREAM_LEAD_US = 500_000  # setpoints (sticks) sent before a stream step's DO_SET_MODE
RESULTS = {v: e.name.removeprefix("MAV_RESULT_") for v, e in mavlink.enums["MAV_RESULT"].items()}


@dataclass
class Stream:
    """A message sent every STREAM_PERIOD_US of simulated time from t0_us."""

    build: Callable[[int, float], Any]  # (t_us, seconds since t0) -> message
    t0_us: int
    next_us: int


class Client:
    def __init__(self, gcs: GroundStation, scenario: Scenario, vehicle: Any, period_us: int):
        self.gcs, self.sc, self.veh, self.period_us = gcs, scenario, vehicle, period_us
        self.home = scenario.vehicle.home
        self.target = 1 + vehicle.index
        self.t_us = 0
        self.streams: dict[str, Stream] = {}  # 'offboard', 'manual'
        self.waypoints_ned: list[tuple[float, float, float]] = []  # of the last uploaded mission
        self.params_set: dict[str, float | int] = {}  # values the vehicle confirmed

    def pump(self) -> None:
        """Send what the streams owe at this tick (after the step ran: a new stream sends at once)."""
        for stream in self.streams.values():
            if self.t_us >= stream.next_us:
                self.gcs.send(stream.build(self.t_us, (self.t_us - stream.t0_us) * 1e-6))
                while stream.next_us <= self.t_us:
                    stream.next_us += STREAM_PERIOD_US

    def stream_step(self, kind: str, build: Callable[[int, float], Any], step: Step, mode: str | None) -> Ticks:
        """Stream for the step's duration_s; switch to `mode` after STREAM_LEAD_US of it unless the
        vehicle is in it already; stop at the end unless keep (then it goes on until replaced or stopped)."""
        t0 = self.t_us
        stream = Stream(build, t0, t0)
        self.streams[kind] = stream
        end = t0 + round(step.get("duration_s") * 1e6)
        if mode is not None and self.gcs.mode() != mode:
            while self.t_us < t0 + STREAM_LEAD_US:
                yield
            yield from self.set_mode(mode)
        while self.t_us < end:
            yield
        if not step.get("keep") and self.streams.get(kind) is stream:
            del self.streams[kind]

    def now(self) -> float:
        return self.t_us * 1e-6

    def _wait_for(self, pred, timeout_us: int) -> Generator[None, None, Any]:
        deadline = self.t_us + timeout_us
        while True:
            for m in self.gcs.inbox:
                if pred(m):
                    self.gcs.inbox.remove(m)
                    return m
            self.gcs.inbox.clear()
            if self.t_us >= deadline:
                return None
            yield

    def command(
        self, what: str, command: int, params: tuple, *, frame: int | None = None, x: int = 0, y: int = 0
    ) -> Ticks:
        """COMMAND_LONG (or COMMAND_INT with a frame); fails the step unless ACCEPTED."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(ACK_TRIES):
            self.gcs.inbox.clear()
            if frame is None:
                self.gcs.send(self.gcs.mav.command_long_encode(self.target, 1, command, attempt, *p))
            else:
                self.gcs.send(
                    self.gcs.mav.command_int_encode(
                        self.target, 1, frame, command, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6]
                    )
                )
            ack = yield from self._wait_for(
                lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, ACK_TIMEOUT_US
            )
            if ack is None:
                continue
            if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                ack = yield from self._wait_for(
                    lambda m: (
                        m.get_type() == "COMMAND_ACK"
                        and m.command == command
                        and m.result != mavlink.MAV_RESULT_IN_PROGRESS
                    ),
                    10 * ACK_TIMEOUT_US,
                )
                if ack is None:
                    raise StepFailed(f"{what}: no final COMMAND_ACK after IN_PROGRESS")
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                texts = [t for ts, t in self.gcs.statustexts if ts >= self.now() - 1.0]
                raise StepFailed(
                    f"{what}: {RESULTS.get(ack.result, ack.result)}" + (f" ({'; '.join(texts)})" if texts else "")
                )
            return
        raise StepFailed(f"{what}: no COMMAND_ACK within {ACK_TIMEOUT_US / 1e6:g} s x {ACK_TRIES}")

    def set_mode(self, name: str) -> Ticks:
        mode = Mode.from_short_name(name)
        assert mode is not None, f"unknown mode {name!r}"  # the schema checked the name
        main, sub = mode.main, mode.sub
        yield from self.command(
            f"set_mode {name}", mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        )

    def set_param(self, name: str, value: float) -> Ticks:
        from firmware_bridge.params import encode_bytewise_bytes

        d = self.veh.autopilot.params.definition(name) if hasattr(self.veh.autopilot, "params") else None
        ptype = d.type if d is not None else ("INT32" if isinstance(value, int) else "FLOAT")
        if ptype == "INT32":
            wire = struct.unpack("<f", encode_bytewise_bytes(int(value), "INT32"))[0]
            mtype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, mtype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        for _ in range(ACK_TRIES):
            self.gcs.inbox.clear()
            self.gcs.send(self.gcs.mav.param_set_encode(self.target, 1, name.encode(), wire, mtype))
            reply = yield from self._wait_for(
                lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, ACK_TIMEOUT_US
            )
            if reply is None:
                continue
            got = (
                struct.unpack("<i", struct.pack("<f", reply.param_value))[0] if ptype == "INT32" else reply.param_value
            )
            if (ptype == "INT32" and got != int(value)) or (
                ptype != "INT32" and not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-6)
            ):
                raise StepFailed(f"set_param {name} = {value}: the vehicle kept {got}")
            self.params_set[name] = value
            return
        raise StepFailed(f"set_param {name}: no PARAM_VALUE within {ACK_TIMEOUT_US / 1e6:g} s x {ACK_TRIES}")

    def _latlon(self, north, east, lat, lon) -> tuple[float | None, float | None]:
        if lat is not None:
            return lat, lon
        if north is None:
            here = self.gcs.last.get("GLOBAL_POSITION_INT")
            return (here.lat / 1e7, here.lon / 1e7) if here is not None else (None, None)
        la, lo, _ = ned_to_geodetic(self.home, north, east, 0.0)
        return la, lo

    def run_step(self, step: Step) -> Ticks:
        """The step's class flies it (the loader refused unknown actions)."""
        kind = STEPS.get(step.action)
        if kind is None:
            raise StepFailed(f"unknown step {step.action!r}")
        yield from kind.run(self, step)

    def script(self) -> Ticks:
        for name, value in self.sc.vehicle.params:
            yield from self.set_param(name, value)
        for step in self.sc.steps:
            try:
                yield from self.run_step(step)
            except StepFailed as e:
                raise StepFailed(f"{step.where} ({step.action}) failed at t={self.now():.2f} s: {e}") from None

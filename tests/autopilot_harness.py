"""Fly the built-in autopilot in lockstep on the real physics and sensors (no sockets)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, TypeVar

from firmware_bridge.airframe_params import px4_defaults
from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.mission import MissionItem
from firmware_bridge.param_defs import load_definitions
from firmware_bridge.params import ParamStore
from sitl import Airframe, Environment, SensorConfig, Simulation
from sitl.geodesy import ned_to_geodetic

E = TypeVar("E")
X500_DEFAULTS = px4_defaults(Airframe.load("x500"))  # what the built-in autopilot flies the x500 with


@dataclass
class Flight:
    sim: Simulation
    ap: Autopilot
    trace: list = field(default_factory=list)  # (t_s, truth position_ned, velocity_ned)

    @property
    def t(self) -> float:
        return self.sim.t_us * 1e-6

    @property
    def truth(self):
        return self.sim.vehicle.state

    @property
    def alt(self) -> float:
        return -self.truth.position_ned[2]

    def run(self, seconds: float, every_s: float = 0.1) -> None:
        n = max(1, round(seconds / every_s))
        for _ in range(n):
            self.sim.advance(every_s)
            s = self.truth
            self.trace.append((self.t, s.position_ned, s.velocity_ned))

    def run_until(self, cond, timeout_s: float, every_s: float = 0.1) -> float:
        """Fly until cond() holds; returns the time it took. Fails the test on timeout."""
        start = self.t
        while not cond():
            if self.t - start > timeout_s:
                raise AssertionError(f"condition not met within {timeout_s} s (t = {self.t:.1f} s)")
            self.run(every_s, every_s)
        return self.t - start

    def events(self, kind: type[E] | str) -> list[Any]:
        """The events of a class (events.py) queued so far; by kind name (e.g. "statustext"),
        their fields as dicts."""
        if isinstance(kind, str):
            return [asdict(e) for e in self.ap.events if e.kind == kind]
        return [e for e in self.ap.events if isinstance(e, kind)]

    def geodetic(self, north: float, east: float, alt_rel_m: float):
        home = self.sim.environment.home
        lat, lon, _ = ned_to_geodetic(home, north, east, 0.0)
        return lat, lon, home.alt_m + alt_rel_m

    def waypoint(
        self,
        seq: int,
        north: float,
        east: float,
        alt_rel_m: float,
        command: int = 16,
        mission_type: int | None = None,
        **params,
    ):
        lat, lon, _ = self.geodetic(north, east, alt_rel_m)
        p = {"param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": math.nan, **params}
        if mission_type is None:  # fence items are 5001-5004, rally points 5100
            mission_type = 1 if 5000 <= command < 5100 else 2 if command == 5100 else 0
        return MissionItem(
            seq=seq,
            frame=6,
            command=command,
            current=0,
            autocontinue=1,
            x=round(lat * 1e7),
            y=round(lon * 1e7),
            z=alt_rel_m,
            mission_type=mission_type,
            **p,
        )


def fly(
    *,
    noise: bool = True,
    environment: Environment | None = None,
    estimator: str = "ekf",
    params: dict | None = None,
    state_dir=None,
    seed: int = 1,
    battery=None,
    settle_s: float = 1.0,
    airframe: Airframe | None = None,
) -> Flight:
    """The x500 (or `airframe`) on the ground with the built-in autopilot, settled for settle_s."""
    af = airframe if airframe is not None else Airframe.load("x500")
    env = environment or Environment()
    kwargs = {"battery": battery} if battery is not None else {}
    sim = Simulation(af, env, SensorConfig() if noise else SensorConfig.noise_free(), seed=seed, **kwargs)
    defaults = X500_DEFAULTS if airframe is None else px4_defaults(af)
    store = ParamStore(load_definitions(defaults), (state_dir / "parameters.tsv") if state_dir else None)
    for k, v in (params or {}).items():
        r = store.set(k, v)
        assert r.ok, r.reason
    ap = Autopilot(af, env.home, params=store, magnetic=env.magnetic, estimator=estimator)
    sim.attach(ap)
    f = Flight(sim, ap)
    f.run(settle_s)  # let the estimator settle on the ground
    return f


def takeoff(f: Flight, alt: float = 2.5, timeout_s: float = 30.0) -> None:
    assert f.ap.arm().ok
    assert f.ap.takeoff(f.sim.environment.home.alt_m + alt).ok
    f.run_until(lambda: f.ap.mode.name == "AUTO_LOITER" and abs(f.alt - alt) < 0.3, timeout_s)

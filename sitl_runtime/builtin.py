"""The built-in autopilot's vehicles: how one is built from RunOptions, and the loop part
that flies the vehicles of one process on one clock.

A vehicle is its world (sitl.world.build_world), the Autopilot attached at CONTROL_RATE_HZ,
a VehicleNode on two UDP links (ground station and API, ports as PX4 SITL: from
gcs_bind_port + i to gcs, from api_bind_port + i to api + i), MAV_CMD_INJECT_FAILURE onto
the world (firmware_bridge.inject_failure) and, with a log_dir, a tlog and a truth CSV.

Per control tick (BuiltinPart.advance): physics steps one control period (the autopilot
ticks inside, the truth CSV takes a row at 50 Hz), then the node sends its telemetry and
answers. What comes in between ticks is read as soon as it arrives (take_in), so answers go
out at once rather than at the next tick.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, Literal

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.battery_estimator import connect_sim_battery
from firmware_bridge.inject_failure import FaultInjector
from firmware_bridge.mavlink.link import UdpLink
from firmware_bridge.mavlink.node import VehicleNode
from sitl import SensorConfig, Simulation
from sitl.battery import BatteryConfig
from sitl.clock import Pacer
from sitl.sim_battery import SimBattery
from sitl.truth_csv import TruthCsv, log_paths
from sitl.world import build_world

from .options import CONTROL_PERIOD_US, CONTROL_RATE_HZ, RunOptions, speed_scaled_timeouts

log = logging.getLogger("sitl.run")


def bind_port(base: int, index: int) -> int:
    """Bind port of instance `index`: base + index, or 0 (an ephemeral port for every instance)."""
    return 0 if base == 0 else base + index


def build_flight(
    opts: RunOptions, index: int = 0, battery: BatteryConfig | None | Literal["airframe"] = "airframe"
) -> tuple[Simulation, Autopilot]:
    """The world of instance `index` with the built-in autopilot attached, nothing on the network.

    The pack is the airframe file's [battery] (the autopilot's BAT1_* are derived from it, so
    what it estimates and what drains agree), PX4's simulated pack driven by the autopilot's
    SIM_BAT_* and arming state or the real LiPo, as opts.battery says (docs/battery.md);
    `battery` None is an ideal supply (bench flight).
    """
    sensors = SensorConfig() if opts.noise else SensorConfig.noise_free()
    sim = build_world(opts.world_spec(), index, sensors=sensors, battery=battery)
    state_dir = opts.state_dir / f"vehicle{index + 1}" if opts.state_dir and opts.instances > 1 else opts.state_dir
    scaled = speed_scaled_timeouts(opts.speed) if opts.scale_timeouts else {}
    env = sim.environment
    autopilot = Autopilot(
        sim.vehicle.airframe,
        env.home,
        magnetic=env.magnetic,
        estimator=opts.estimator,
        state_dir=state_dir,
        defaults=scaled,
    )
    sim.attach(autopilot, CONTROL_RATE_HZ)
    pack = sim.vehicle.battery
    if isinstance(pack, SimBattery):
        connect_sim_battery(pack, autopilot.params, lambda: autopilot.armed)
    return sim, autopilot


class BuiltinVehicle:
    """One simulated vehicle with the built-in autopilot, its MAVLink node and logs."""

    def __init__(self, opts: RunOptions, index: int):
        self.index = index
        sysid = 1 + index
        self.sim, self.autopilot = build_flight(opts, index)
        links = [
            UdpLink(f"gcs{sysid}", (opts.bind, bind_port(opts.gcs_bind_port, index)), opts.gcs),
            UdpLink(
                f"api{sysid}", (opts.bind, bind_port(opts.api_bind_port, index)), (opts.api[0], opts.api[1] + index)
            ),
        ]
        tlog = None
        self.truth: TruthCsv | None = None
        if opts.log_dir is not None:
            opts.log_dir.mkdir(parents=True, exist_ok=True)
            tlog, truth = log_paths(opts.log_dir, index)
            self.truth = TruthCsv(truth, self.sim.vehicle.airframe.num_rotors)
        try:
            self.node = VehicleNode(self.autopilot, links, sysid=sysid, faults=FaultInjector(self.sim), tlog=tlog)
        except BaseException:
            for link in links:
                link.close()
            raise
        self.node.commands.on_reboot = self.reboot

    def reboot(self) -> None:
        log.info("vehicle %d: reboot requested (parameters and missions are kept)", self.index + 1)

    def close(self) -> None:
        self.node.close()
        if self.truth is not None:
            self.truth.close()


def build_vehicle(opts: RunOptions, index: int = 0) -> BuiltinVehicle:
    """Vehicle `index` of a run with the built-in autopilot (what `sitl run`, the scenario runner
    and the benches fly)."""
    return BuiltinVehicle(opts, index)


class BuiltinPart:
    """The vehicles of one process on one clock, as a sitl.loop part: all advance together.

    poll_each_tick: take in what came before every tick instead of listening (a client in the
    same process and the same simulated time, the scenario runner's, sends just before the
    vehicle's tick); the part then has no sockets for the loop to wait on.
    """

    def __init__(
        self,
        vehicles: Sequence[BuiltinVehicle],
        pacer: Pacer,
        *,
        end_us: int | None = None,
        poll_each_tick: bool = False,
    ):
        self.vehicles = list(vehicles)
        self.pacer = pacer
        self.end_us = end_us  # stop once simulated time reaches this (us); None: until stopped
        self.poll_each_tick = poll_each_tick
        self._sim0 = self.vehicles[0].sim
        self._steps = CONTROL_PERIOD_US // self._sim0.physics_dt_us
        self._owner = {link.sock: (v, link) for v in self.vehicles for link in v.node.links}
        self._sockets: tuple[Any, ...] = () if poll_each_tick else tuple(self._owner)

    @property
    def sockets(self) -> Sequence[Any]:
        return self._sockets

    @property
    def finished(self) -> bool:
        return self.end_us is not None and self._sim0.t_us >= self.end_us

    @property
    def t_us(self) -> int:
        return self._sim0.t_us

    def due_us(self) -> int:
        return self._sim0.t_us

    def stop_at(self, t_us: int) -> None:
        """Advance no further than simulated time t_us."""
        self.end_us = t_us

    def take_in(self, readable: Sequence[Any]) -> None:
        owner = self._owner
        for sock in readable:  # only the links with datagrams; answers go out at once
            v, link = owner[sock]
            v.node.poll(v.sim.t_us, [link])
            v.node.flush()

    def advance(self) -> None:
        steps = self._steps
        for v in self.vehicles:
            sim, node = v.sim, v.node
            if self.poll_each_tick:
                node.poll(sim.t_us)
                node.flush()
            truth = v.truth
            if truth is not None:
                for _ in range(steps):
                    sim.step()
                    truth.write(sim)
            else:
                for _ in range(steps):
                    sim.step()
            node.tick(sim.t_us)

    def close(self) -> None:
        for v in self.vehicles:
            v.close()

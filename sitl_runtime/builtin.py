"""The built-in autopilot's vehicles: how one is built from RunOptions, and the loop part
that flies the vehicles of one process on one clock.

A vehicle is its world (sitl.world.build_world), the Autopilot attached at CONTROL_RATE_HZ,
a VehicleNode on two UDP links (ground station and API, ports as PX4 SITL: from
gcs_bind_port + i to gcs, from api_bind_port + i to api + i), MAV_CMD_INJECT_FAILURE onto
the world (firmware_bridge.inject_failure) and, with a log_dir, a tlog and a truth CSV; with a
state dir or a ulog_dir, a ULog file per flight served over the log protocol (docs/ulog.md §3).

Per control tick (BuiltinPart.advance): physics steps one control period (the autopilot
ticks inside, the truth CSV takes a row at 50 Hz), then the node sends its telemetry and
answers. What comes in between ticks is read as soon as it arrives (take_in), so answers go
out at once rather than at the next tick.
"""

from __future__ import annotations

import logging
import select
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.battery_estimator import connect_sim_battery
from firmware_bridge.inject_failure import FaultInjector
from firmware_bridge.mavlink.link import PortInUse, UdpLink
from firmware_bridge.mavlink.node import VehicleNode
from firmware_bridge.mavlink.signing import SIGN_CFG_PARAM, key_from_passphrase, read_passphrase
from firmware_bridge.params import ParamStore
from firmware_bridge.ulog.logger import FlightLogger
from sitl import SensorConfig, Simulation
from sitl.battery import BatteryConfig
from sitl.clock import Pacer
from sitl.sim_battery import SimBattery
from sitl.truth_csv import TRUTH_CSV_PERIOD_US, TruthCsv, log_paths
from sitl.world import build_world

from .options import CONTROL_PERIOD_US, CONTROL_RATE_HZ, RunOptions, speed_scaled_timeouts
from .ports import BUILTIN_HINT

log = logging.getLogger("sitl.run")
# Datagrams one link hands its vehicle per pass of the loop (about 2 ms of decoding): under a
# flood the rest wait in the kernel's buffer, and beyond it are dropped, so the control tick
# keeps its time as PX4's controllers do under a busy receiver (docs/running.md §4).
RECEIVE_BATCH = 32


def bind_port(base: int, index: int) -> int:
    """Bind port of instance `index`: base + index, or 0 (an ephemeral port for every instance)."""
    return 0 if base == 0 else base + index


def build_flight(
    opts: RunOptions,
    index: int = 0,
    battery: BatteryConfig | None | Literal["airframe"] = "airframe",
    params: ParamStore | None = None,
) -> tuple[Simulation, Autopilot]:
    """The world of instance `index` with the built-in autopilot attached, nothing on the network.

    The pack (docs/battery.md): PX4's simulated one, driven by the autopilot's SIM_BAT_* and
    arming state, or with opts.battery "real" the airframe file's [battery] LiPo (the autopilot's
    BAT1_* are derived from it, so what it estimates and what drains agree); `battery` None is an
    ideal supply (bench flight).
    `params`: the autopilot's parameter store (a reboot's; default a new one, from the state dir).
    """
    sensors = SensorConfig() if opts.noise else SensorConfig.noise_free()
    sim = build_world(opts.world_spec(), index, sensors=sensors, battery=battery)
    state_dir = opts.state_dir / f"vehicle{index + 1}" if opts.state_dir and opts.instances > 1 else opts.state_dir
    scaled = speed_scaled_timeouts(opts.speed) if opts.scale_timeouts else {}
    if opts.signing_key_file is not None:  # a key given means enforce it, unless a saved MAV_SIGN_CFG says otherwise
        scaled = {**scaled, SIGN_CFG_PARAM: 1}  # docs/signing.md §3
    env = sim.environment
    autopilot = Autopilot(
        sim.vehicle.airframe,
        env.home,
        params=params,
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


def ulog_root(opts: RunOptions, index: int, state_dir: Path | None) -> Path | None:
    """Where vehicle `index` writes its .ulg flight logs (docs/ulog.md §3): STATE_DIR/log as PX4,
    else ULOG_DIR/ulog-vehicleN (`sitl run --log`); None (no flight logs) without either."""
    if state_dir is not None:
        return state_dir / "log"
    if opts.ulog_dir is not None:
        return opts.ulog_dir / f"ulog-vehicle{index + 1}"
    return None


def _kept_params(old: ParamStore) -> ParamStore:
    """A new store with old's definitions and values (a reboot without a state dir keeps them in memory)."""
    store = ParamStore(old.definitions)
    for name, value in old.items():
        if value != store.get(name):
            store.set(name, value)
    return store


class BuiltinVehicle:
    """One simulated vehicle with the built-in autopilot, its MAVLink node and logs.

    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (docs/running.md §3): a reboot rebuilds the world and the
    autopilot as at start (a new boot at simulated time 0, on the ground at home) with the
    parameters and missions kept, and a new node on the same sockets; a shutdown closes it all.
    Both wait for BuiltinPart.advance (after the ACK has gone out).
    """

    def __init__(self, opts: RunOptions, index: int):
        self.opts = opts
        self.index = index
        self.sysid = 1 + index
        self.boots = 1
        self.boot_us = 0  # the run's simulated time (us) when this boot began: run time = sim.t_us + boot_us
        self.pending: str | None = None  # "reboot" / "shutdown", done at the next tick
        self.shut_down = False
        self.sim, self.autopilot = build_flight(opts, index)
        # docs/signing.md: the key given on the command line (a reboot keeps the one in use)
        self.signing_key = (
            key_from_passphrase(read_passphrase(opts.signing_key_file)) if opts.signing_key_file else None
        )
        self.links = open_links(opts, index)
        try:
            self.tlog: Path | None = None
            self.truth: TruthCsv | None = None
            if opts.log_dir is not None:
                opts.log_dir.mkdir(parents=True, exist_ok=True)
                self.tlog, truth = log_paths(opts.log_dir, index)
                self.truth = TruthCsv(truth, self.sim.vehicle.airframe.num_rotors)
            self.ulog: FlightLogger | None = None
            self.node = self._new_node()
        except BaseException:
            for link in self.links:
                link.close()
            raise

    def _new_node(self) -> VehicleNode:
        root = ulog_root(self.opts, self.index, self.autopilot.state_dir)
        if self.ulog is not None:
            self.ulog.stop()
        self.ulog = FlightLogger(root, self.autopilot) if root is not None else None
        ulog = self.ulog
        node = VehicleNode(
            self.autopilot,
            self.links,
            sysid=self.sysid,
            faults=FaultInjector(self.sim),
            tlog=self.tlog,
            signing_key=self.signing_key,
            state_dir=self.autopilot.state_dir,
            log_root=root,
            log_writing=(lambda: ulog.path) if ulog is not None else None,
        )
        node.commands.on_reboot = self.request_reboot
        node.commands.on_shutdown = self.request_shutdown
        return node

    def request_reboot(self) -> None:
        self.pending = "reboot"

    def request_shutdown(self) -> None:
        self.pending = "shutdown"

    def reboot(self, run_t_us: int) -> None:
        """Boot again at run time run_t_us: a new world and autopilot, parameters and missions kept."""
        opts, old = self.opts, self.autopilot
        missions = dict(old.missions) if old.state_dir is None else {}  # with a state dir the new one loads them
        params = _kept_params(old.params) if old.params.state_file is None else None
        self.sim, self.autopilot = build_flight(opts, self.index, params=params)
        for kind, items in missions.items():
            if items:
                self.autopilot.upload(items, kind)
        node = self.node
        if self.signing_key is None and old.state_dir is None:  # a key set by SETUP_SIGNING: kept in memory
            self.signing_key = node.signing.state.secret_key
        node.links = []  # the sockets stay: only its tlog closes
        node.close()
        self.node = self._new_node()
        self.boots += 1
        self.boot_us = run_t_us
        if self.truth is not None and opts.log_dir is not None:
            self.truth.close()
            truth = log_paths(opts.log_dir, self.index, f"boot{self.boots}")[1]
            self.truth = TruthCsv(truth, self.sim.vehicle.airframe.num_rotors)
        log.info(
            "vehicle %d: rebooted (boot %d at t = %.1f s of simulated time; parameters and missions kept)",
            self.index + 1,
            self.boots,
            run_t_us * 1e-6,
        )

    def shutdown(self, run_t_us: int) -> None:
        self.close()
        self.shut_down = True
        log.info("vehicle %d: shut down at t = %.1f s of simulated time", self.index + 1, run_t_us * 1e-6)

    def close(self) -> None:
        self.node.close()
        if self.ulog is not None:
            self.ulog.stop()
        if self.truth is not None:
            self.truth.close()


def open_links(opts: RunOptions, index: int) -> list[UdpLink]:
    """Vehicle `index`'s ground-station and API links, bound as PX4 SITL binds them; a taken port
    raises PortInUse saying what it is for and how to choose others (docs/running.md §2)."""
    sysid = index + 1
    wanted = (
        (f"gcs{sysid}", bind_port(opts.gcs_bind_port, index), opts.gcs, "ground-station"),
        (f"api{sysid}", bind_port(opts.api_bind_port, index), (opts.api[0], opts.api[1] + index), "API"),
    )
    links: list[UdpLink] = []
    try:
        for name, port, remote, what in wanted:
            try:
                links.append(UdpLink(name, (opts.bind, port), remote))
            except PortInUse as e:
                purpose = f"the {what} link of vehicle {sysid}, sending to {remote[0]}:{remote[1]}"
                raise PortInUse(e.link, e.host, e.port, e.protocol, purpose, BUILTIN_HINT) from None
    except BaseException:
        for link in links:
            link.close()
        raise
    return links


def check_ports(opts: RunOptions) -> None:
    """Raise PortInUse now if a link of any of opts' vehicles could not bind (before worker
    processes start, so that none flies and the error comes once)."""
    for i in range(opts.instances):
        for link in open_links(opts, i):
            link.close()


def build_vehicle(opts: RunOptions, index: int = 0) -> BuiltinVehicle:
    """Vehicle `index` of a run with the built-in autopilot (what `sitl run`, the scenario runner
    and the benches fly)."""
    return BuiltinVehicle(opts, index)


class BuiltinPart:
    """The vehicles of one process on one clock, as a sitl.loop part: all advance together.

    The part's simulated time is the run's: a vehicle that rebooted counts its own from its boot
    (run time = sim.t_us + boot_us); a vehicle that shut down no longer advances, and the part
    is finished once all have (docs/running.md §3).

    poll_each_tick: take in what came before every tick instead of listening (a client in the
    same process and the same simulated time, the scenario runner's, sends just before the
    vehicle's tick); the part then has no sockets for the loop to wait on. Each tick asks one
    `poll` per vehicle which of its links has a datagram or an ICMP error queued (most ticks:
    none) instead of a receive on each link that raises (docs/speed.md §8).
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
        assert TRUTH_CSV_PERIOD_US % CONTROL_PERIOD_US == 0, "truth rows fall on control ticks"
        self._period_s = CONTROL_PERIOD_US * 1e-6
        self._live = list(self.vehicles)
        self._clock = self._live[0]  # the vehicle whose sim tells the run's time
        self._sockets: tuple[Any, ...] = ()
        self._owner: dict[Any, tuple[BuiltinVehicle, UdpLink]] = {}
        self._polls: dict[int, Any] = {}  # poll_each_tick: id(vehicle) -> a select.poll of its links
        self._listen()

    def _listen(self) -> None:
        self._owner = {link.sock: (v, link) for v in self._live for link in v.node.links}
        self._sockets = () if self.poll_each_tick else tuple(self._owner)
        if self.poll_each_tick:
            self._polls = {}
            for v in self._live:
                p = select.poll()
                for link in v.node.links:
                    p.register(link.sock, select.POLLIN)  # POLLERR (a queued ICMP error) comes unasked
                self._polls[id(v)] = p

    @property
    def sockets(self) -> Sequence[Any]:
        return self._sockets

    @property
    def finished(self) -> bool:
        return not self._live or (self.end_us is not None and self.t_us >= self.end_us)

    @property
    def t_us(self) -> int:
        clock = self._clock
        return clock.sim.t_us + clock.boot_us

    def due_us(self) -> int:
        return self.t_us

    def stop_at(self, t_us: int) -> None:
        """Advance no further than simulated time t_us."""
        self.end_us = t_us

    def take_in(self, readable: Sequence[Any]) -> None:
        owner = self._owner
        for sock in readable:  # only the links with datagrams; answers go out at once
            v, link = owner[sock]
            v.node.poll(v.sim.t_us, [link], RECEIVE_BATCH)
            v.node.flush()

    def _boot_or_stop(self) -> None:
        """Reboots and shutdowns asked for since the last tick (their ACKs have gone out)."""
        t_us = self.t_us
        for v in [v for v in self._live if v.pending is not None]:
            action, v.pending = v.pending, None
            if action == "reboot":
                v.reboot(t_us)
            else:
                v.shutdown(t_us)
                self._live.remove(v)
        if self._live and self._clock not in self._live:
            self._clock = self._live[0]
        self._listen()

    def advance(self) -> None:
        period_s = self._period_s
        for v in self._live:
            if v.pending is not None:
                self._boot_or_stop()
                break
        polls = self._polls if self.poll_each_tick else None
        for v in self._live:
            sim, node = v.sim, v.node
            if polls is not None and polls[id(v)].poll(0):  # what came since the last tick, link by link in order
                node.poll(sim.t_us)
                node.flush()
            # one call for the period, so the physics between control ticks runs as one batch; the
            # truth CSV's 50 Hz grid lies on control-period boundaries, so its row is due only here
            sim.advance(period_s)
            if v.truth is not None:
                v.truth.write(sim)
            if v.ulog is not None:
                v.ulog.tick(sim.t_us)
            node.tick(sim.t_us)

    def close(self) -> None:
        for v in self.vehicles:
            v.close()

"""The composition root's half for real firmware: `sitl run --firmware px4|ardupilot`.

From one RunOptions this builds, for each vehicle, what a bridge gets (an
firmware_bridge.external.ExternalVehicle): the world factory, the parsed failures with their
motors in our rotor order, the ports, the log folder, the duration and the speed; then the
bridges themselves, which are sitl.loop parts. px4_parts and ardupilot_parts return the parts
and the banner that tells the user how to start the firmware; the caller drives the parts with
sitl.loop.run_loop and closes them afterwards (run_parts does all of that).

Every vehicle is its own lockstep clock with its own firmware (its own pacer), so several of
one kind run in one run_loop, in one thread.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Protocol, TypeVar

from firmware_bridge.ardupilot.frames import match_frame
from firmware_bridge.ardupilot.instance import Instance, instance_port, motor_injections
from firmware_bridge.external import ExternalVehicle, firmware_file_hint, sensor_config
from firmware_bridge.mavlink.link import PortInUse
from firmware_bridge.px4.actuators import px4_motor_map
from firmware_bridge.px4.bridge import Px4Bridge
from sitl import Airframe, Simulation
from sitl.battery import BatteryConfig
from sitl.faults import Injection, parse_injection
from sitl.loop import Part, run_loop
from sitl.world import build_world

from .options import RunOptions
from .ports import ARDUPILOT_HINT, PX4_HINT, in_use

log = logging.getLogger(__name__)


class BridgePart(Part, Protocol):
    """A bridge's vehicle: a sitl.loop part that holds ports and files until closed."""

    def close(self) -> None:
        """Release the sockets and logs (again: nothing)."""
        ...


P = TypeVar("P", bound=BridgePart)


def firmware_world(opts: RunOptions, index: int) -> Callable[[], Simulation]:
    """The start state of vehicle `index` for a firmware, built anew at every call: the floored
    sensors of sensor_config(opts.noise) (never noise-free: PX4 would call them stale) and the
    BatteryConfig defaults, which the BAT1_* / BATT_* of the firmware parameter files describe."""
    spec = opts.world_spec()

    def make_world() -> Simulation:
        return build_world(spec, index, sensors=sensor_config(opts.noise), battery=BatteryConfig())

    return make_world


def _in_our_order(injections: Sequence[Injection], mapping: Sequence[int]) -> tuple[Injection, ...]:
    """Injections whose motors are a firmware's (0-based) with those motors as our rotors:
    the firmware's motor k is our rotor mapping[k]."""
    return tuple(replace(j, motors=tuple(mapping[m] for m in j.motors)) for j in injections)


def _vehicle(opts: RunOptions, index: int, port: int, injections: tuple[Injection, ...]) -> ExternalVehicle:
    return ExternalVehicle(
        index=index,
        make_world=firmware_world(opts, index),
        port=port,
        bind=opts.bind,
        injections=injections,
        log_dir=opts.log_dir,
        duration_s=opts.duration_s,
        speed=opts.speed,
    )


def _built(make: Callable[[int], P], count: int) -> list[P]:
    """make(i) for i < count; if one fails, the ones already built are closed (their ports freed)."""
    parts: list[P] = []
    try:
        for i in range(count):
            parts.append(make(i))
    except BaseException:
        for p in parts:
            p.close()
        raise
    return parts


def _named_port(
    make: Callable[[int], P], host: str, port_of: Callable[[int], int], protocol: str, what: str, hint: str
) -> Callable[[int], P]:
    """make, with a taken port raised as PortInUse naming it and what it is for (sitl_runtime.ports)."""

    def build(i: int) -> P:
        try:
            return make(i)
        except OSError as e:
            if not in_use(e):
                raise
            purpose = f"the {what} of vehicle {i + 1}"
            raise PortInUse(f"{what} {i + 1}", host, port_of(i), protocol, purpose, hint) from None

    return build


def px4_parts(opts: RunOptions) -> tuple[list[Px4Bridge], str]:
    """The PX4 bridges of opts (vehicle i on TCP opts.px4_port + i, where PX4's `simulator_mavlink
    start -c 4560+i` connects) and the banner. PX4's ground-station and API ports (14550, 14540)
    stay PX4's: we open none of them. Raises ValueError for a bad --inject, PortInUse (an OSError) for a busy port."""
    airframe = Airframe.load(opts.airframe)
    mapping = px4_motor_map(airframe)
    injections = _in_our_order([parse_injection(s, len(mapping)) for s in opts.inject], mapping)
    make = _named_port(
        lambda i: Px4Bridge(_vehicle(opts, i, opts.px4_port + i, injections)),
        opts.bind,
        lambda i: opts.px4_port + i,
        "TCP",
        "PX4 simulator link",
        PX4_HINT,
    )
    bridges = _built(make, opts.instances)
    speed = "as fast as PX4 answers (lockstep)" if opts.speed is None else f"{opts.speed:g}x real time"
    lines = [
        f"vehicle {b.index + 1}: waiting for PX4 on TCP {b.listener.address[0]}:{b.listener.address[1]} "
        f"(PX4_SYS_AUTOSTART=10016 px4 -i {b.index}); its GCS and API links are PX4's own "
        f"(14550, {14540 + b.index})"
        for b in bridges
    ]
    lines.append(
        f"PX4's parameters for this airframe: {firmware_file_hint(airframe, 'px4')}, "
        "as px4-rc.params in a folder first on PX4's PATH (README, 'PX4')"
    )
    if opts.inject:
        lines.append("failures: " + ", ".join(opts.inject))
    return bridges, "\n".join([*lines, f"running at {speed}; Ctrl-C to stop"])


def ardupilot_parts(opts: RunOptions) -> tuple[list[Instance], str]:
    """The ArduPilot JSON backends of opts (vehicle i on UDP opts.ardupilot_port + 10 i; port 0: an
    ephemeral one each) and the banner. Raises ValueError for an airframe that is no ArduCopter
    frame or an --inject that is not a motor, PortInUse (an OSError) for a busy port."""
    airframe = Airframe.load(opts.airframe)
    specs = motor_injections(opts.inject, airframe.num_rotors)  # ArduPilot's motor numbers
    _, mapping = match_frame(airframe)
    injections = _in_our_order(specs, mapping)
    make = _named_port(
        lambda i: Instance(_vehicle(opts, i, instance_port(opts.ardupilot_port, i), injections)),
        opts.bind,
        lambda i: instance_port(opts.ardupilot_port, i),
        "UDP",
        "ArduPilot JSON backend",
        ARDUPILOT_HINT,
    )
    instances = _built(make, opts.instances)
    speed = "as fast as ArduPilot goes" if opts.speed is None else f"at {opts.speed:g}x real time at most"
    lines = [inst.describe() for inst in instances]
    lines.append(
        f"start ArduCopter with --model JSON:{opts.bind} and the parameters of "
        f"{firmware_file_hint(airframe, 'ardupilot')} (README, 'ArduPilot'); it runs once a MAVLink "
        "client is on its TCP 5760+10i; Ctrl-C to stop"
    )
    if opts.inject:
        lines.append(f"failures: {', '.join(opts.inject)}")
    return instances, "\n".join([*lines, f"running {speed}"])


def run_parts(parts: Sequence[BridgePart], banner: str) -> None:
    """Print the banner, drive the parts with run_loop until SIGINT/SIGTERM or every part is
    finished (each at its vehicle's duration_s), then close them.

    What `sitl run --firmware px4|ardupilot` comes to (root.run_external_firmware).
    """
    stopping = False

    def on_signal(*_: object) -> None:
        nonlocal stopping
        stopping = True

    sys.stdout.write(banner + "\n")
    sys.stdout.flush()
    main_thread = threading.current_thread() is threading.main_thread()  # signals are only for the main thread
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if main_thread else {}
    try:
        run_loop(parts, lambda: stopping)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for p in parts:
            p.close()

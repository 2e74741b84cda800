"""`sitl` command line: run the vehicle, run benchmarks."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sitl_runtime.options import RunOptions


def _speed(text: str) -> float | None:
    if text == "max":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'max', got {text!r}") from None
    if not 0.5 <= v <= 100:
        raise argparse.ArgumentTypeError("speed must be between 0.5 and 100, or 'max'")
    return v


def _floats(n: int, what: str):
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != n:
            raise argparse.ArgumentTypeError(f"{what}: expected {n} comma-separated numbers, got {text!r}")
        return values

    return parse


def _items(parse_one):
    """A comma-separated list of values, each read by parse_one (empty: none)."""

    def parse(text: str) -> tuple:
        try:
            return tuple(parse_one(v.strip()) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated values, got {text!r}") from None

    return parse


def parse_pair(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """HOST:PORT (or :PORT, PORT on default_host) as (host, port)."""
    host, _, port = text.rpartition(":")
    p = int(port)
    if not 0 < p < 65536:
        raise ValueError(f"port out of range in {text!r}")
    return (host or default_host, p)


def _peer(text: str) -> tuple[str, int]:
    try:
        return parse_pair(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from None


def _bind_ports(text: str) -> tuple[int, int]:
    """GCS,API local ports (0 or 1..65535), or one 0 for any free ports on both."""
    try:
        ports = tuple(int(v) for v in text.split(","))
    except ValueError:
        ports = ()
    if ports == (0,):
        return (0, 0)
    if len(ports) != 2 or not all(0 <= p < 65536 for p in ports):
        raise argparse.ArgumentTypeError(f"--bind-ports: expected GCS,API ports (0: any free), got {text!r}")
    return (ports[0], ports[1])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description="MAVLink SITL multirotor in pure Python")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the vehicle for QGroundControl and MAVSDK, as PX4 SITL")
    run.add_argument("--airframe", default="x500", help="preset name or TOML file (default x500)")
    run.add_argument(
        "--home",
        type=_floats(3, "--home"),
        default=None,
        metavar="LAT,LON,ALT",
        help="home in degrees and metres AMSL (default PX4's 47.397742,8.545594,488)",
    )
    run.add_argument("--seed", type=int, default=0, help="seed of all noise and turbulence")
    run.add_argument(
        "--wind",
        type=_floats(3, "--wind"),
        default=(0.0, 0.0, 0.0),
        metavar="N,E,D",
        help="steady wind in m/s, NED (the direction it blows toward)",
    )
    run.add_argument("--turbulence", default="none", help="none, light, moderate, severe, or W20 in m/s")
    run.add_argument("--speed", type=_speed, default=1.0, help="times real time (0.5..100), or 'max'")
    run.add_argument("--instances", type=int, default=1, help="vehicles in this process (sysid 1..N)")
    run.add_argument(
        "--gcs",
        type=_peer,
        default=("127.0.0.1", 14550),
        metavar="HOST:PORT",
        help="ground station peer (default 127.0.0.1:14550)",
    )
    run.add_argument(
        "--api",
        type=_peer,
        default=("127.0.0.1", 14540),
        metavar="HOST:PORT",
        help="API peer of vehicle 1; vehicle i uses PORT+i-1 (default 127.0.0.1:14540)",
    )
    run.add_argument("--bind", default="127.0.0.1", help="local address to bind (default loopback)")
    run.add_argument(
        "--bind-ports",
        type=_bind_ports,
        default=(18570, 14580),
        metavar="GCS,API",
        help="local UDP ports vehicle 1 sends from (vehicle i: +i-1); default 18570,14580 as PX4 SITL; "
        "0: any free ports (a port in use is an error)",
    )
    run.add_argument(
        "--log", type=Path, default=None, metavar="DIR", help="write a .tlog, a truth CSV and .ulg flight logs"
    )
    run.add_argument(
        "--state-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep parameters and the last missions here across restarts",
    )
    run.add_argument("--estimator", choices=["ekf", "truth"], default="ekf")
    run.add_argument("--no-noise", action="store_true", help="noise-free sensors")
    run.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    run.add_argument(
        "--processes",
        type=int,
        default=None,
        metavar="N",
        help="split the instances over N processes (default: as many as they need, one per core "
        "at most; one as fast as possible)",
    )
    run.add_argument(
        "--battery",
        choices=["sim", "real"],
        default=None,
        help="the built-in autopilot's pack: sim (default), PX4's simulated pack, which never drains "
        "below SIM_BAT_MIN_PCT; real, a LiPo that empties and then stops the motors (docs/battery.md)",
    )
    run.add_argument(
        "--firmware",
        choices=["builtin", "px4", "ardupilot"],
        default="builtin",
        help="who flies: the built-in autopilot (default), PX4 SITL over its simulator MAVLink "
        "API (TCP 4560+i), or ArduPilot SITL over its JSON backend (UDP 9002+10i)",
    )
    run.add_argument(
        "--px4-port",
        type=int,
        default=4560,
        metavar="PORT",
        help="--firmware px4: vehicle i listens for PX4 on TCP PORT+i (default 4560, PX4's)",
    )
    run.add_argument(
        "--ardupilot-port",
        type=int,
        default=9002,
        metavar="PORT",
        help="--firmware ardupilot: vehicle i listens for ArduPilot on UDP PORT+10i (default 9002, "
        "ArduPilot's --sim-port-out; 0: ephemeral ports)",
    )
    run.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="WHAT:FAULT[@S]",
        help="--firmware px4/ardupilot: a failure at S simulated seconds after the firmware connects: "
        "WHAT gps, mag, baro, accel, gyro, imu, motor or motor1..motorN (N rotors); FAULT off, stuck (sensors) "
        "or ok; e.g. gps:off@30 motor2:off@20 (repeat the option for several)",
    )
    run.add_argument(
        "--signing-key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds a passphrase, the key is its SHA-256 (as MAVProxy's `signing setup`); "
        "sets MAV_SIGN_CFG to 1 unless a saved value says otherwise (docs/signing.md)",
    )
    sub.add_parser(
        "compile", help="compile the hot path into the cache now (a machine's first start would; docs/speed.md §1)"
    )
    bench = sub.add_parser("bench", help="print performance figures")
    bench.add_argument("what", choices=["physics", "flight", "link", "mavsdk", "scenarios", "campaign", "abuse", "px4"])
    bench.add_argument("abuse", nargs="?", choices=["fuzz", "flood", "soak"], help="abuse: which (docs/abuse.md)")
    bench.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="physics: simulated seconds (20); abuse flood: wall seconds at most (120); px4: hover seconds (20)",
    )
    bench.add_argument(
        "--airframe",
        default="x500",
        metavar="NAME|FILE",
        help="physics: the airframe to step (a preset name or a TOML file; default x500)",
    )
    bench.add_argument("--commands", type=int, default=500, help="link: COMMAND_LONGs timed to their ACK")
    bench.add_argument(
        "--stream-seconds", type=float, default=10.0, help="link: simulated seconds of telemetry measured at 1x and 10x"
    )
    bench.add_argument(
        "--flight-speeds",
        type=_items(_speed),
        default="5,10,20,40,max",
        help="link: speed factors of the MAVSDK flight, comma-separated ('' to skip)",
    )
    bench.add_argument("--flight-wall", type=float, default=90.0, help="link: wall seconds allowed per flight")
    bench.add_argument(
        "--cpu-instances",
        type=_items(int),
        default="1,50,100,200",
        help="link: vehicle counts for CPU at 1x, comma-separated ('' to skip)",
    )
    bench.add_argument("--cpu-seconds", type=float, default=10.0, help="link: wall seconds of CPU measured per count")
    bench.add_argument("--mavsdk-runs", type=int, default=3, help="mavsdk: flights of the script (the best counts)")
    bench.add_argument(
        "--scenario-jobs",
        type=_items(int),
        default="1,2",
        help="scenarios: job counts to fly the library with, comma-separated (default 1,2)",
    )
    bench.add_argument(
        "--px4-bin", default=None, metavar="FILE", help="px4: PX4's build/px4_sitl_*/bin/px4 (else $SITL_PX4_BIN)"
    )
    bench.add_argument("--px4-instance", type=int, default=0, metavar="N", help="px4: PX4's -i N (its ports + N)")
    from .bench_abuse_cli import add_arguments as add_abuse_arguments

    add_abuse_arguments(bench)
    from .airframe_cli import add_parser as add_airframe_parser

    add_airframe_parser(sub)
    scenario = sub.add_parser("scenario", help="regression flights from TOML files (scenarios/)")
    scenario_sub = scenario.add_subparsers(dest="scenario_command", required=True)
    scenario_run = scenario_sub.add_parser("run", help="fly scenario files and check their expectations")
    scenario_run.add_argument(
        "paths", nargs="*", metavar="PATH", help="scenario .toml files or folders of them (with --library: names)"
    )
    scenario_run.add_argument(
        "--library",
        action="store_true",
        help="fly the shipped scenarios (`sitl scenario list`): all, or those named as the PATHs",
    )
    scenario_run.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="DIR",
        help="write per-scenario truth CSV and .tlog, and DIR/junit.xml",
    )
    scenario_run.add_argument(
        "--check-determinism", action="store_true", help="fly each scenario twice and require identical truth traces"
    )
    scenario_run.add_argument(
        "--jobs", type=int, default=1, metavar="N", help="fly N scenarios at once, each in its own process (default 1)"
    )
    scenario_run.add_argument(
        "--speed", type=_speed, default=None, help="times real time (0.5..100); default: lockstep as fast as possible"
    )
    scenario_run.add_argument(
        "--airframe",
        default=None,
        metavar="NAME|FILE",
        help="fly every scenario on this preset or airframe TOML file instead of its "
        "[vehicle] airframe; scenarios that declare it out of scope are skipped",
    )
    scenario_sub.add_parser("list", help="the shipped scenario library: name, airframe, description, file")
    sweep = scenario_sub.add_parser("sweep", help="a campaign: one scenario over a grid of keys and seeds, on Dask")
    sweep.add_argument("file", type=Path, metavar="FILE", help="the scenario .toml file")
    sweep.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="KEY=SPEC",
        help="a dotted scenario key and its values: a range 0:12:2 (stop included), a list "
        "3,5,8, or normal(5,1) / uniform(0,8) (one draw per flight; xN: N grid values); "
        "several make a grid",
    )
    sweep.add_argument("--runs", type=int, default=1, metavar="N", help="flights per grid point, seeds S, S+1, ...")
    sweep.add_argument(
        "--seed-base", type=int, default=None, metavar="S", help="first seed (default: the file's metadata.seed)"
    )
    sweep.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://host:8786); default: a LocalCluster here",
    )
    sweep.add_argument(
        "--workers", type=int, default=None, metavar="N", help="LocalCluster worker processes (default: the CPU count)"
    )
    sweep.add_argument(
        "--report", type=Path, default=None, metavar="DIR", help="rows (CSV), plots, and where a rerun resumes from"
    )
    sweep.add_argument("--keep-logs", action="store_true", help="keep each flight's .tlog and traces")
    return p


def _flies_builtin(args: argparse.Namespace) -> bool:
    """Whether the command flies the built-in autopilot, so needs the whole compiled hot path (an
    external firmware's run compiles only the physics, when it imports it)."""
    if args.command == "run":
        return bool(args.firmware == "builtin")
    if args.command == "bench":
        return bool(args.what != "px4")  # link and mavsdk: their children find the cache warm
    return bool(args.command == "scenario" and args.scenario_command != "list")


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        if _flies_builtin(args):
            from sitl_runtime.compiled import warm

            warm()  # a cold cache compiles here, in two processes when it can (docs/speed.md §1)
        if args.command == "run":
            from sitl_runtime.root import run

            run(run_options(args))
        elif args.command == "compile":
            from sitl_runtime.compiled import load_all

            print(load_all())
        elif args.command == "bench" and args.what == "link":
            from .bench_link import print_link

            print_link(
                commands=args.commands,
                stream_s=args.stream_seconds,
                speeds=args.flight_speeds,
                instances=args.cpu_instances,
                cpu_s=args.cpu_seconds,
                flight_wall_s=args.flight_wall,
            )
        elif args.command == "bench" and args.what == "mavsdk":
            from .bench_mavsdk import print_mavsdk

            print_mavsdk(runs=args.mavsdk_runs)
        elif args.command == "airframe":
            from .airframe_cli import airframe_cli

            return airframe_cli(args)
        elif args.command == "scenario" and args.scenario_command == "sweep":
            from .sweep_cli import sweep_cli

            return sweep_cli(args)
        elif args.command == "scenario" and args.scenario_command == "list":
            from .scenario_cli import list_cli

            return list_cli()
        elif args.command == "scenario":
            from .scenario_cli import library_paths, run_cli

            if args.jobs < 1:
                raise ValueError("--jobs must be at least 1")
            return run_cli(
                library_paths(args.paths) if args.library else args.paths,
                args.report,
                args.check_determinism,
                jobs=args.jobs,
                speed=args.speed,
                airframe=args.airframe,
            )
        elif args.command == "bench" and args.what == "abuse":
            from .bench_abuse_cli import abuse_cli

            return abuse_cli(args)
        elif args.command == "bench" and args.what == "scenarios":
            from .bench_scenarios import print_scenarios

            print_scenarios(jobs=args.scenario_jobs)
        elif args.command == "bench" and args.what == "px4":
            from .bench_px4 import print_px4

            return print_px4(args.px4_bin, args.airframe, args.px4_instance, args.seconds or 20.0)
        elif args.command == "bench" and args.what == "campaign":
            from .bench_campaign import print_campaign

            print_campaign()
        elif args.command == "bench":
            from .bench import print_flight, print_physics

            print_physics(args.seconds or 20.0, args.airframe) if args.what == "physics" else print_flight()
    except KeyboardInterrupt:
        return 130
    except (ValueError, OSError) as e:  # bad files, options and ports: a clear message, no traceback
        print(f"sitl: error: {e}", file=sys.stderr)
        return 2
    return 0


def run_options(args: argparse.Namespace) -> RunOptions:
    """`sitl run`'s arguments as RunOptions, checked (ValueError with the reason)."""
    from sitl import Home
    from sitl.faults import parse_injection
    from sitl_runtime.options import RunOptions

    if args.instances < 1 or args.instances > 250:
        raise ValueError("--instances must be between 1 and 250")
    if args.processes is not None and args.processes < 1:
        raise ValueError("--processes must be at least 1")
    if args.inject and args.firmware == "builtin":
        raise ValueError(
            "--inject is for --firmware px4 or ardupilot; the built-in autopilot takes "
            "MAV_CMD_INJECT_FAILURE (e.g. MAVSDK's failure plugin)"
        )
    for port in args.bind_ports:
        if port and port + args.instances - 1 > 65535:
            raise ValueError(f"--bind-ports: {port} + {args.instances - 1} instances is out of range")
    if args.battery is not None and args.firmware != "builtin":
        raise ValueError(
            "--battery is for the built-in autopilot; PX4 and ArduPilot fly the pack of their parameter files"
        )
    if args.firmware == "px4":
        if not 0 < args.px4_port < 65536 - args.instances:
            raise ValueError(f"--px4-port {args.px4_port} is out of range")
        for spec in args.inject:
            parse_injection(spec)  # a bad spec: one clear error before anything starts
    if args.firmware == "ardupilot" and not 0 <= args.ardupilot_port <= 65535 - 10 * (args.instances - 1):
        raise ValueError(f"--ardupilot-port {args.ardupilot_port} is out of range")
    # ardupilot's --inject is checked before anything binds (ardupilot.instance.motor_injections)
    if args.signing_key_file is not None:
        from firmware_bridge.mavlink.signing import read_passphrase

        if args.firmware != "builtin":
            raise ValueError("--signing-key-file is for the built-in autopilot (PX4 and ArduPilot SITL do their own)")
        read_passphrase(args.signing_key_file)  # a missing, unreadable or empty file: one clear error now
    return RunOptions(
        airframe=args.airframe,
        home=Home(*args.home) if args.home else Home(),
        seed=args.seed,
        wind_ned_m_s=args.wind,
        turbulence=_turbulence(args.turbulence),
        speed=args.speed,
        instances=args.instances,
        gcs=args.gcs,
        api=args.api,
        bind=args.bind,
        gcs_bind_port=args.bind_ports[0],
        api_bind_port=args.bind_ports[1],
        log_dir=args.log,
        state_dir=args.state_dir,
        ulog_dir=args.log,  # sitl run --log also keeps the flights' .ulg (docs/ulog.md §3)
        estimator=args.estimator,
        noise=not args.no_noise,
        duration_s=args.duration,
        processes=args.processes,
        scale_timeouts=True,
        firmware=args.firmware,
        px4_port=args.px4_port,
        ardupilot_port=args.ardupilot_port,
        inject=tuple(args.inject),
        signing_key_file=args.signing_key_file,
        battery=args.battery or "sim",
    )


def _turbulence(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


if __name__ == "__main__":
    sys.exit(main())

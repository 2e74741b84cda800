"""`sitl` command line: run the vehicle, run benchmarks."""

from __future__ import annotations

import argparse
import logging
import sys


def _speed(text: str) -> float:
    if text == "max":
        return 0.0
    v = float(text)
    if not 0.01 <= v <= 1000:
        raise argparse.ArgumentTypeError("speed must be between 0.01 and 1000, or 'max'")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description="MAVLink SITL quadrotor in pure Python")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the vehicle (for now: a physics demo, hover then motors off)")
    run.add_argument("--airframe", default="x500", help="preset name or TOML file")
    run.add_argument("--speed", type=_speed, default=1.0, help="times real time, or 'max'")
    bench = sub.add_parser("bench", help="print performance figures")
    bench.add_argument("what", choices=["physics", "flight"])
    bench.add_argument("--seconds", type=float, default=20.0, help="simulated seconds to run")
    return p


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        if args.command == "run":
            from .demo import run_demo
            run_demo(args.airframe, args.speed)
        elif args.command == "bench":
            from .bench import print_flight, print_physics
            print_physics(args.seconds) if args.what == "physics" else print_flight()
    except KeyboardInterrupt:
        return 130
    except ValueError as e:  # bad airframe files and options: a clear message, no traceback
        print(f"sitl: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

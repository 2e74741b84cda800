"""`sitl bench abuse fuzz|flood|soak`: its options and dispatch (docs/abuse.md)."""

from __future__ import annotations

import argparse
import sys


def add_arguments(bench: argparse.ArgumentParser) -> None:
    """The abuse benches' options on `sitl bench`'s parser."""
    g = bench.add_argument_group("abuse (docs/abuse.md)")
    g.add_argument("--datagrams", type=int, default=1_000_000, help="abuse fuzz: hostile datagrams (1,000,000)")
    g.add_argument("--seed", type=int, default=1, help="abuse fuzz: seed of the datagrams (1)")
    g.add_argument(
        "--direct", action="store_true", help="abuse fuzz: also feed them to a node in-process, for comparison"
    )
    g.add_argument("--rate", type=float, default=20_000, help="abuse flood: messages/s from all sources (20,000)")
    g.add_argument("--sources", type=int, default=4, help="abuse flood: sending sockets (4)")
    g.add_argument("--hours", type=float, default=24.0, help="abuse soak: simulated hours (24)")
    g.add_argument(
        "--sample-hours", type=float, default=1.0, help="abuse soak: simulated hours between RSS samples (1)"
    )


def abuse_cli(args: argparse.Namespace) -> int:
    """Run one abuse bench; 1 if the vehicle did not come through (the reason is printed)."""
    from .bench_abuse import AbuseFailed, print_fuzz
    from .bench_abuse_load import print_flood, print_soak

    if args.abuse is None:
        raise ValueError("sitl bench abuse: say which: fuzz, flood or soak")
    try:
        if args.abuse == "fuzz":
            if args.datagrams < 1:
                raise ValueError("--datagrams must be at least 1")
            print_fuzz(args.datagrams, args.seed, direct=args.direct)
        elif args.abuse == "flood":
            if args.rate <= 0 or args.sources < 1:
                raise ValueError("--rate must be positive and --sources at least 1")
            print_flood(args.rate, 120.0 if args.seconds is None else args.seconds, args.sources)
        else:
            if args.hours <= 0 or args.sample_hours <= 0:
                raise ValueError("--hours and --sample-hours must be positive")
            print_soak(args.hours, args.sample_hours * 3600.0)
    except AbuseFailed as e:
        print(f"sitl bench abuse {args.abuse}: FAILED: {e}", file=sys.stderr)
        return 1
    return 0

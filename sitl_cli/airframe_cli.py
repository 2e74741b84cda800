"""`sitl airframe`: the preset airframes, and the firmware parameter files one airframe file implies.

    sitl airframe list
    sitl airframe export NAME|FILE --px4|--ardupilot [-o FILE]

`export --px4` writes the px4-rc.params real PX4 SITL needs to fly the airframe through
`sitl run --firmware px4` (firmware_bridge/px4/params_file.py); `--ardupilot` the .parm for
ArduCopter over `--firmware ardupilot` (firmware_bridge/ardupilot/params.py). Both come from
the airframe file alone; the shipped firmware_bridge/airframes/* are this command's output.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `sitl airframe ...` on the top-level subparsers."""
    p = sub.add_parser("airframe", help="list the preset airframes, export firmware parameter files from one")
    cmds = p.add_subparsers(dest="airframe_command", required=True)
    cmds.add_parser("list", help="the presets: rotors, mass, hover, which firmware frame each is")
    exp = cmds.add_parser("export", help="the PX4 px4-rc.params or ArduPilot .parm for an airframe file")
    exp.add_argument("airframe", metavar="NAME|FILE", help="preset name or airframe TOML file")
    which = exp.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--px4",
        dest="firmware",
        action="store_const",
        const="px4",
        help="PX4 SITL (airframe 10016 none_iris): param set lines, for px4-rc.params",
    )
    which.add_argument(
        "--ardupilot",
        dest="firmware",
        action="store_const",
        const="ardupilot",
        help="ArduCopter SITL over the JSON backend: a .parm for --defaults",
    )
    exp.add_argument("-o", "--output", type=Path, default=None, metavar="FILE", help="write here (default: stdout)")


def export_text(airframe: str, firmware: str) -> str:
    """The file `sitl airframe export AIRFRAME --<firmware>` writes (ValueError for a bad or unsupported airframe)."""
    from sitl import Airframe

    af = Airframe.load(airframe)
    if firmware == "px4":
        from firmware_bridge.px4.params_file import params_file

        return params_file(af)
    from firmware_bridge.ardupilot.params import parm_file

    return parm_file(af)


def list_text() -> str:
    from firmware_bridge.ardupilot.frames import match_frame
    from sitl import Airframe
    from sitl.airframe import presets

    rows = [("name", "rotors", "mass kg", "hover u", "ArduCopter frame", "description")]
    for name in presets():
        af = Airframe.load(name)
        try:
            frame = match_frame(af)[0]
            ap = f"{frame.frame_class}/{frame.frame_type} {frame.name}"
        except ValueError:
            ap = "none (PX4 only)"
        rows.append((name, str(af.num_rotors), f"{af.mass_kg:g}", f"{af.hover_command:.3f}", ap, af.description))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return "".join("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1] + "\n" for r in rows)


def airframe_cli(args: argparse.Namespace) -> int:
    if args.airframe_command == "list":
        sys.stdout.write(list_text())
        return 0
    text = export_text(args.airframe, args.firmware)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text)
        print(f"wrote {args.output}", file=sys.stderr)
    return 0

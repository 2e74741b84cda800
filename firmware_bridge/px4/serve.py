"""`sitl run --firmware px4`: our physics, sensors, wind and failures flown by real PX4 SITL.

Vehicle i listens on TCP opts.px4_port + i (4560 + i, where PX4's `simulator_mavlink
start -c 4560+i` connects; start PX4 with PX4_SYS_AUTOSTART=10016 or `make px4_sitl
none_iris`, README "### PX4"). Each vehicle is its own lockstep clock with its own PX4,
so several run in threads of this process. PX4's ground-station and API ports (14550,
14540) stay PX4's: we open none of them.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from typing import Any

from firmware_bridge.external import firmware_file_hint

from .bridge import Px4Bridge

log = logging.getLogger("firmware_bridge.px4")


def run_px4(opts: Any) -> None:
    """Serve PX4 for every instance until SIGINT/SIGTERM or opts.duration_s (per vehicle)."""
    bridges: list[Px4Bridge] = []
    try:
        for i in range(opts.instances):
            bridges.append(Px4Bridge(opts, i))
    except BaseException:
        for b in bridges:
            b.close()
        raise
    speed = "as fast as PX4 answers (lockstep)" if opts.speed is None else f"{opts.speed:g}x real time"
    lines = [f"vehicle {b.index + 1}: waiting for PX4 on TCP {b.listener.address[0]}:{b.listener.address[1]} "
             f"(PX4_SYS_AUTOSTART=10016 px4 -i {b.index}); its GCS and API links are PX4's own (14550, {14540 + b.index})"
             for b in bridges]
    lines.append(f"PX4's parameters for this airframe: {firmware_file_hint(bridges[0].sim.vehicle.airframe, 'px4')}, "
                 "as px4-rc.params in a folder first on PX4's PATH (README, 'PX4')")
    if opts.inject:
        lines.append("failures: " + ", ".join(opts.inject))
    sys.stdout.write("\n".join(lines + [f"running at {speed}; Ctrl-C to stop"]) + "\n")
    sys.stdout.flush()

    def on_signal(*_: object) -> None:
        for b in bridges:
            b.stop()

    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
    if len(bridges) == 1:
        bridges[0].serve()
        return
    threads = [threading.Thread(target=b.serve, name=f"px4-bridge-{b.index + 1}", daemon=True) for b in bridges]
    for t in threads:
        t.start()
    try:
        while any(t.is_alive() for t in threads):
            for t in threads:
                t.join(0.2)  # short joins: the main thread keeps taking signals
    finally:
        on_signal()
        for t in threads:
            t.join(5.0)

"""What each local port of `sitl run` is for, and the one-line error when one is taken.

A port in use is an error that names the port, what it is for and the options that pick
others (docs/running.md §2); never a silent fallback to another port.
"""

from __future__ import annotations

import errno

BUILTIN_HINT = (
    "is another `sitl run` (or PX4 SITL) running? For several vehicles use one run with --instances N; "
    "to run beside it, choose other local ports with --bind-ports GCS,API (0: any free ports) and "
    "other peers with --gcs HOST:PORT / --api HOST:PORT, so that no ground station hears two vehicles "
    "with one system id"
)
PX4_HINT = (
    "is another `sitl run --firmware px4` running? For several vehicles use one run with --instances N; "
    "to run beside it, choose other ports with --px4-port PORT (PX4: simulator_mavlink start -c PORT+i)"
)
ARDUPILOT_HINT = (
    "is another `sitl run --firmware ardupilot` running? For several vehicles use one run with "
    "--instances N; to run beside it, choose other ports with --ardupilot-port PORT (0: any free ports; "
    "ArduPilot: --sim-port-out)"
)


def in_use(e: OSError) -> bool:
    """e (or the error it was raised from) is EADDRINUSE."""
    cause = e.__cause__ or e.__context__
    return e.errno == errno.EADDRINUSE or (isinstance(cause, OSError) and cause.errno == errno.EADDRINUSE)

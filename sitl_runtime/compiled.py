"""Every module of the compiled hot path, loaded at once (docs/speed.md §1).

`sitl compile` (and `make test` before its workers start) calls `load_all`, so a machine's first
compile happens once, in one process, rather than in every process that starts before the cache
is written.
"""

from __future__ import annotations

import importlib
import time

from sitl import jit

# the modules that define @jit functions (tests/test_jit_modules.py keeps this list whole)
MODULES = (
    "sitl.physics_kernel",
    "firmware_bridge.autopilot.estimator_kernel",
    "firmware_bridge.autopilot.control.position_kernel",
    "firmware_bridge.autopilot.control.inner_kernel",
    "firmware_bridge.autopilot.control.allocation_kernel",
    "firmware_bridge.autopilot.control.cascade_kernel",
)


def load_all() -> str:
    """Import every compiled module (compiling what the cache lacks); one line saying what it took."""
    t0 = time.perf_counter()
    for name in MODULES:
        importlib.import_module(name)
    if not jit.ENABLED:
        return "SITL_JIT=0: the hot path runs uncompiled, nothing to compile"
    report = jit.compile_report()
    if report is not None:
        return report
    return f"the hot path's {len(MODULES)} modules loaded from the cache in {time.perf_counter() - t0:.1f} s"

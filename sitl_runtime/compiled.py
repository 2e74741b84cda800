"""Every module of the compiled hot path, loaded at once (docs/speed.md §1).

`sitl compile` (and `make test` before its workers start) calls `load_all`, and a command that
flies calls `warm` first, so a machine's first compile happens once, in one start, rather than in
every process that starts before the cache is written. On a cold cache with two cores or more,
that start compiles in two processes: a helper (`python -m sitl_runtime.compiled MODULE...`)
compiles HELPER while this process compiles the rest, and then loads the helper's part from the
cache. A start whose cache is complete (a stamp says so) imports nothing here.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

from sitl import jit

# the modules that define @jit functions (tests/test_jit_modules.py keeps this list whole)
MODULES = (
    "sitl.physics_kernel",
    "sitl.air_kernel",
    "sitl.flight_kernel",
    "firmware_bridge.autopilot.estimator_kernel",
    "firmware_bridge.autopilot.control.position_kernel",
    "firmware_bridge.autopilot.control.inner_kernel",
    "firmware_bridge.autopilot.control.allocation_kernel",
    "firmware_bridge.autopilot.control.cascade_kernel",
)
# What the helper compiles at a cold start, in this order, while this process compiles the other
# modules: about half of the CPU each (measured cold, CPU s: physics 6.3, inner 2.8, estimator
# 1.5 | position 4.4, allocation 4.5, then the cascade 1.9). A module listed in NEEDS imports
# helper modules (a Python import compiles them), so it waits until the helper has cached them.
HELPER = (
    "firmware_bridge.autopilot.control.inner_kernel",
    "sitl.physics_kernel",
    "firmware_bridge.autopilot.estimator_kernel",
)
NEEDS = {"firmware_bridge.autopilot.control.cascade_kernel": ("firmware_bridge.autopilot.control.inner_kernel",)}


def load_all() -> str:
    """Import every compiled module (compiling what the cache lacks); one line saying what it took."""
    t0 = time.perf_counter()
    warm()
    for name in MODULES:
        importlib.import_module(name)
    if not jit.ENABLED:
        return "SITL_JIT=0: the hot path runs uncompiled, nothing to compile"
    report = jit.compile_report()
    if report is not None:
        return report
    return f"the hot path's {len(MODULES)} modules loaded from the cache in {time.perf_counter() - t0:.1f} s"


def warm() -> None:
    """Make sure the cache holds every compiled function: nothing to do when the stamp says it
    does (or SITL_JIT=0); else compile, in two processes when there are two cores, and stamp."""
    if not jit.ENABLED:
        return
    stamp = _stamp()
    if stamp is not None and stamp.exists():
        return
    if _cores() >= 2 and stamp is not None:
        _compile_with_helper()
    for name in MODULES:
        importlib.import_module(name)
    if stamp is not None:
        try:
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.touch()
        except OSError:
            pass  # a cache folder that cannot be written: numba warns and compiles at each start


def _cores() -> int:
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else os.cpu_count() or 1


def _stamp() -> Path | None:
    """The file that says the cache holds the code of these sources for this numba and Python
    (None when a module's source cannot be read: then every start just imports)."""
    h = hashlib.sha256(f"{sys.version} {sys.executable}".encode())
    try:
        import importlib.metadata

        h.update(importlib.metadata.version("numba").encode())
        for name in MODULES:
            spec = importlib.util.find_spec(name)
            if spec is None or spec.origin is None:
                return None
            h.update(spec.origin.encode())  # numba's cache is kept by source path
            h.update(Path(spec.origin).read_bytes())
    except (ImportError, OSError):
        return None
    return jit.cache_dir() / f"complete-{h.hexdigest()[:16]}"


def _compile_with_helper() -> None:
    """Compile HELPER in a helper process and the other modules here; back when both are done.
    A helper that fails leaves its modules to this process (imported afterwards, so compiled)."""
    t0 = time.perf_counter()
    env = {**os.environ, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR") or str(jit.cache_dir())}
    try:
        helper = subprocess.Popen(
            [sys.executable, "-m", "sitl_runtime.compiled", *HELPER],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            text=True,
        )
    except OSError:
        return  # no helper: this process compiles everything
    done: set[str] = set()
    functions = 0
    assert helper.stdout is not None

    def wait_for(names: tuple[str, ...]) -> None:
        nonlocal functions
        while not set(names) <= done:
            line = helper.stdout.readline() if helper.stdout is not None else ""
            if not line:
                return  # the helper ended: this process imports (compiles) what it lacks
            word, _, rest = line.partition(" ")
            if word == "done":
                done.add(rest.strip())
            elif word == "functions":
                functions = int(rest)

    for name in MODULES:
        if name not in HELPER:
            wait_for(NEEDS.get(name, ()))
            importlib.import_module(name)
    own = jit.compile_seconds()
    wait_for((*HELPER, "end"))
    helper.wait()
    helper.stdout.close()
    jit.note_helper(functions, time.perf_counter() - t0 - own)


def _helper(names: list[str]) -> None:
    """The helper process: import (compile) each module, saying `done NAME` after each, then
    how many functions it compiled."""
    for name in names:
        importlib.import_module(name)
        print("done", name, flush=True)
    print("functions", jit.compile_functions(), flush=True)
    print("done end", flush=True)


if __name__ == "__main__":
    _helper(sys.argv[1:])

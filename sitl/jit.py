"""The compiled hot path's one switch (docs/speed.md §1).

`jit(signature)` compiles a pure numeric function with numba: nopython mode, no fastmath, so the
machine code does IEEE double arithmetic in the order it is written and the compiled and the
uncompiled function give the same numbers (docs/speed.md §2). The signature is given, so the
function is compiled (or loaded from the cache) when its module is imported, never in the middle
of a flight. The machine code is cached on disk (NUMBA_CACHE_DIR, else ~/.cache/sitl/numba): only a
machine's first start compiles, and `compile_seconds()` says how long that took in this process.

SITL_JIT=0 in the environment leaves every such function plain Python: the same code, uncompiled,
for a debugger or a print (and slower).
"""

from __future__ import annotations

import functools
import hashlib
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

ENABLED = os.environ.get("SITL_JIT", "1").strip().lower() not in ("0", "off", "false", "no")


def cache_dir() -> Path:
    """Where compiled code is kept: NUMBA_CACHE_DIR, else $XDG_CACHE_HOME (or ~/.cache)/sitl/numba."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sitl" / "numba"


class _CompileTimer:
    """Wall seconds numba spent compiling in this process (a cache load is not a compile)."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.functions = 0
        self.helpers = 0  # helper processes that compiled for this start (sitl_runtime.compiled)
        self._depth = 0
        self._t0 = 0.0

    def on_start(self, _event: Any) -> None:
        if self._depth == 0:
            self._t0 = time.perf_counter()
        self._depth += 1

    def on_end(self, _event: Any) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.functions += 1


_timer = _CompileTimer()  # one per process, as numba's own dispatcher registry is


@functools.cache
def _load_numba() -> Any:
    """numba, imported once with the cache directory set and the compile timer listening."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))  # read by numba at its import
    # LLVM at -O1 rather than numba's -O3: a cold compile takes about 15% less CPU, and the code
    # runs as fast (scalar code, no loops to vectorize: docs/speed.md §1); the same IEEE operations
    # either way (no fastmath), so the same numbers. NUMBA_OPT in the environment still decides.
    os.environ.setdefault("NUMBA_OPT", "1")
    import numba
    from numba.core import event

    config: Any = numba.config
    if not config.CACHE_DIR:  # numba was imported first, NUMBA_CACHE_DIR unset then: say it now
        config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]  # read as each function is decorated

    class _Listener(event.Listener):
        def on_start(self, e: Any) -> None:
            _timer.on_start(e)

        def on_end(self, e: Any) -> None:
            _timer.on_end(e)

    event.register("numba:compile", _Listener())  # type: ignore[no-untyped-call]
    return numba


def jit(signature: str) -> Callable[[F], F]:
    """Compile the decorated function for `signature` (numba's type string), cached on disk; with
    SITL_JIT=0 return it unchanged. The function must be numeric code numba's nopython mode takes."""

    def wrap(fn: F) -> F:
        if not ENABLED:
            return fn
        numba = _load_numba()
        key = _source_key(fn)
        numba.config.CACHE_DIR = str(Path(os.environ["NUMBA_CACHE_DIR"]) / key)  # read as it is decorated
        # no C-ABI wrapper (numba's cfunc, for passing the function as a pointer; nothing here does):
        # one function less per module for LLVM to optimise and emit
        compiled: F = numba.njit(signature, cache=True, nogil=True, no_cfunc_wrapper=True)(fn)
        _keys[id(compiled)] = key
        return compiled

    return wrap


_keys: dict[int, str] = {}  # id of each compiled function -> the source key its cache is kept under


def _source_key(fn: Callable[..., Any]) -> str:
    """A digest of fn's source file and of the keys of the compiled functions it calls.

    numba's own cache checks only the file of the function it compiled, but a compiled caller
    inlines its compiled callees: after an edit to a callee's module the caller's cached code
    would be stale. Each function's cache therefore lives in a folder named by this key, which
    changes with any file its machine code came from (docs/speed.md §1)."""
    h = hashlib.sha256(Path(fn.__code__.co_filename).read_bytes())
    for name in sorted(set(fn.__code__.co_names)):
        dep = fn.__globals__.get(name)
        if dep is not None and id(dep) in _keys:
            h.update(_keys[id(dep)].encode())
    return h.hexdigest()[:16]


def compile_seconds() -> float:
    """Seconds this process spent compiling (0.0 when everything came from the cache)."""
    return _timer.seconds


def compile_functions() -> int:
    """How many functions this process compiled (0 when everything came from the cache)."""
    return _timer.functions


def note_helper(functions: int, waited_s: float) -> None:
    """Count a helper process's compile as this start's: the functions it compiled and the wall
    seconds this process waited for it beyond its own compiling."""
    _timer.helpers += 1
    _timer.functions += functions
    _timer.seconds += max(0.0, waited_s)


def compile_report() -> str | None:
    """One line for a start that compiled (None when nothing was compiled): printed once by the
    composition root, so a user sees why the first start on a machine was slow."""
    if _timer.seconds <= 0.0:
        return None
    where = f", in {_timer.helpers + 1} processes" if _timer.helpers else ""
    return (
        f"compiled the hot path in {_timer.seconds:.1f} s ({_timer.functions} functions{where}; cached in "
        f"{os.environ.get('NUMBA_CACHE_DIR', cache_dir())}, later starts load it)"
    )

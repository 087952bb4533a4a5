"""Compile the kernels a run needs in a background thread.

The first run on a machine (no numba cache yet) compiles every kernel it
calls, several seconds in all.  ``compile_in_background`` starts that work
while the caller goes on (building the pymunk world, the first steps'
numpy work): numba's compiler holds the GIL for its Python passes but
releases it in LLVM, and a kernel called before its compilation ends just
waits for it (numba's compiler lock).  With a warm cache the thread loads
the kernels from disk instead, also off the main thread.
"""

from __future__ import annotations

import atexit
import threading
from collections.abc import Sequence

from numba import typeof

_stop = threading.Event()
_threads: list[threading.Thread] = []


def signature(args: Sequence[object]) -> tuple:
    """The numba types of ``args``: the signature a call with them compiles."""
    return tuple(typeof(a) for a in args)


def compile_in_background(calls: Sequence[tuple[object, Sequence[object]]]) -> threading.Thread:
    """Compile (or load from the cache) each ``kernel`` of ``calls`` =
    [(kernel, args), ...] for the types of its stand-in ``args``, in order, in
    a daemon thread; returns the thread.  A failure is left to the real call
    (which compiles again and raises in the caller's thread)."""

    def work() -> None:
        for kernel, args in calls:
            if _stop.is_set():
                return
            try:
                kernel.compile(signature(args))  # type: ignore[attr-defined]
            except Exception:  # noqa: BLE001, S112 - the call itself will say what is wrong
                continue

    t = threading.Thread(target=work, name="colswarm-compile", daemon=True)
    _threads[:] = [old for old in _threads if old.is_alive()]
    _threads.append(t)
    t.start()
    return t


@atexit.register
def _finish() -> None:
    # a process that ends early (an error before its first step) waits for the
    # kernel being compiled, not for all of them, and never tears down the
    # interpreter under a running compilation
    _stop.set()
    for t in _threads:
        t.join()

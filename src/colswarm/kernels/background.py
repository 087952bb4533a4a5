"""Compile the kernels a run needs in the background: a thread, and on a cold
cache a second process beside it.

The first run on a machine (no numba cache yet) compiles every kernel it
calls, about 11 s of one core in all.  ``compile_in_background`` starts that
work while the caller goes on (building the pymunk world, the first steps'
numpy work): numba's compiler holds the GIL for its Python passes but
releases it in LLVM, and a kernel called before its compilation ends just
waits for it (numba's compiler lock).  With a warm cache the thread loads the
kernels from disk instead, also off the main thread.

numba compiles one kernel at a time per process (its compiler lock), so on a
cold cache the thread alone keeps one core busy.  When two or more kernels are
missing from the cache and the machine has a second core, a helper process
(``_helper_main``, a fresh interpreter) compiles from the end of the list
(the smallest kernels, by bytecode size) while the thread compiles from its
start (the largest); each claims a kernel before
compiling it (a file created exclusively), so they meet in the middle without
compiling one twice.  The helper writes what it compiled to numba's cache and
says so on its stdout; the thread then loads those kernels from the cache (the
same machine code as compiling them here).  A run's first controller call
waits for the thread (:func:`wait`), so that it does not compile a kernel the
helper is still compiling.  A kernel that another of the list calls stays
with the thread (it is compiled with its caller).  If the helper fails, is killed
or does not answer within HELPER_WAIT_S of the thread's own share, the thread
compiles what it left; with no second core, not on POSIX, a kernel numba
cannot cache, no writable temporary folder for the claims, or
``COLSWARM_COMPILE_PROCESS=0``, the thread works alone.  The helper imports
the package by the same path as this process (numba names its cache folders
after it), ignores Ctrl-C (the parent stops it) and removes the claim folder
itself if the parent dies first.
"""

from __future__ import annotations

import atexit
import os
import pickle
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence

from numba import typeof

_stop = threading.Event()
_threads: list[CompileThread] = []
_helpers: list[subprocess.Popen] = []
# guards _threads and _helpers: Simulations are built in several threads at once,
# and a thread listed in _threads must already be started (wait() joins it)
_lock = threading.Lock()

# the helper's interpreter: the package's folder on its path only if it is not
# there already (an installed package: site-packages, which must not go before
# the standard library), then _helper_main(folder, parent pid, package folder)
HELPER_CODE = ("import sys\n"
               "if sys.argv[3] not in sys.path: sys.path.insert(0, sys.argv[3])\n"
               "from colswarm.kernels.background import _helper_main\n"
               "_helper_main(sys.argv[1], int(sys.argv[2]), sys.argv[4])\n")

#: seconds the thread waits for its helper before it compiles the rest itself
HELPER_WAIT_S = 60.0


def signature(args: Sequence[object]) -> tuple:
    """The numba types of ``args``: the signature a call with them compiles."""
    return tuple(typeof(a) for a in args)


def _in_memory(kernel: object, sig: tuple) -> bool:
    try:
        return tuple(sig) in kernel.overloads  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001
        return False


def _compiled(kernel: object, sig: tuple) -> bool | None:
    """True if ``kernel`` has ``sig`` in memory or in numba's disk cache (then
    compiling it only loads it), False if it must be compiled; None if numba's
    cache cannot tell (a kernel without a cache, numba's internals moved): then
    a helper could not hand it over either."""
    if _in_memory(kernel, sig):
        return True
    try:
        cache = kernel._cache  # type: ignore[attr-defined]
        key = cache._index_key(sig, kernel.targetctx.codegen())  # type: ignore[attr-defined]
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001
        return None


def _reachable(kernel: object) -> list:
    """The Python functions of ``kernel`` and of every kernel it calls, found
    through the global names its bytecode uses (each once)."""
    from numba.core.registry import CPUDispatcher

    out: list = []
    todo = [kernel]
    while todo:
        func = getattr(todo.pop(), "py_func", None)
        if func is None or func in out:
            continue
        out.append(func)
        todo += [callee for name in func.__code__.co_names
                 if isinstance(callee := func.__globals__.get(name), CPUDispatcher)]
    return out


def _size(kernel: object) -> int:
    """The bytecode size of ``kernel`` and of the kernels it calls: what its
    compilation costs, roughly (measured: about 1 ms per byte, plus ~0.2 s)."""
    return sum(len(func.__code__.co_code) for func in _reachable(kernel))


def _name(kernel: object) -> str:
    func = getattr(kernel, "py_func", kernel)  # a plain function under NUMBA_DISABLE_JIT
    return f"{getattr(func, '__module__', '?')}.{getattr(func, '__name__', repr(func))}"


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _claim(folder: str | None, i: int, unsure: bool = True) -> bool:
    """Claim entry i of the list (True: this side compiles it); no folder: no
    helper.  ``unsure``: the answer when the claim cannot be made (the thread
    then compiles it, the helper leaves it)."""
    if folder is None:
        return True
    try:
        os.close(os.open(os.path.join(folder, str(i)), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return True
    except FileExistsError:
        return False
    except OSError:
        return unsure


def _start_helper(entries: list[tuple[int, str, str, tuple]],
                  folder: str) -> subprocess.Popen | None:
    """The helper process, given ``entries`` [(i, module, name, sig), ...] on its
    stdin; None if it cannot start.  It must import this very copy of the
    package, by the same path (numba's cache folder under NUMBA_CACHE_DIR is
    named after the path a module was imported from; a resolved symlink would
    cache where this process never looks)."""
    package = os.path.dirname(os.path.abspath(__file__))  # .../colswarm/kernels
    root = os.path.dirname(os.path.dirname(package))
    try:
        data = pickle.dumps(entries)
        proc = subprocess.Popen(
            [sys.executable, "-c", HELPER_CODE, folder, str(os.getpid()), root, package],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            start_new_session=True)  # a Ctrl-C in the terminal is the parent's to handle
    except (OSError, pickle.PicklingError, AttributeError, TypeError, ValueError):
        return None
    with _lock:
        _helpers.append(proc)
    try:
        assert proc.stdin is not None
        proc.stdin.write(data)
        proc.stdin.close()
    except OSError:
        _end(proc)
        return None
    return proc


def _plan(todo: list[tuple[object, tuple]], before: dict[int, str]
          ) -> tuple[list[tuple[object, tuple]], dict[int, str], list[tuple[int, str, str, tuple]]]:
    """The order of the list and the helper's share: (todo, before) sorted by
    size, largest first (the thread takes the largest first, the helper, which
    starts later, the smallest: they meet where the work left is smallest), and
    the helper's entries [(i, module, name, sig), ...], smallest first: the
    cold kernels that no other kernel of the list calls (one that another
    calls is compiled with it: it stays with the thread, or both sides would
    compile it)."""
    order = sorted(range(len(todo)), key=lambda i: -_size(todo[i][0]))
    todo = [todo[i] for i in order]
    before = {new: before[old] for new, old in enumerate(order)}
    inner = {func for kernel, _ in todo for func in _reachable(kernel)[1:]}
    entries = []
    for i in reversed(range(len(todo))):
        func = getattr(todo[i][0], "py_func", None)
        if before[i] == "cold" and func is not None and func not in inner:
            entries.append((i, func.__module__, func.__name__, todo[i][1]))
    return todo, before, entries


class CompileThread(threading.Thread):
    """The thread of :func:`compile_in_background`.  ``report`` says, once it
    ended, how each kernel of its list came to be ready: ``"memory"`` (already
    in this process), ``"cache"`` (loaded from numba's cache), ``"thread"``
    (compiled here), ``"helper"`` (compiled by the helper process and loaded
    from the cache it wrote) or ``"failed"`` (left to the call); keys
    ``module.name``."""

    report: dict[str, str]
    cold: int  # how many of its kernels were in neither memory nor numba's cache


def compile_in_background(calls: Sequence[tuple[object, Sequence[object]]]) -> CompileThread:
    """Compile (or load from the cache) each ``kernel`` of ``calls`` =
    [(kernel, args), ...] for the types of its stand-in ``args`` in a daemon
    thread, with a helper process for the cold ones (module docstring);
    returns the thread (:func:`wait` joins it).  A failure is left to the real
    call (which compiles again and raises in the caller's thread)."""
    todo = []
    for kernel, args in calls:
        try:
            sig = signature(args)
        except Exception:  # noqa: BLE001, S112 - the call itself will say what is wrong
            continue
        todo.append((kernel, sig))
    found = {i: _compiled(kernel, sig) for i, (kernel, sig) in enumerate(todo)}
    before = {i: ("memory" if _in_memory(*todo[i]) else "cache" if found[i] else "cold")
              for i in found}
    cold = [i for i in before if before[i] == "cold"]
    folder: str | None = None
    helper = None
    if len(cold) >= 2 and None not in found.values() and _cores() >= 2 and os.name == "posix" \
            and os.environ.get("COLSWARM_COMPILE_PROCESS") != "0":
        todo, before, entries = _plan(todo, before)
        try:
            folder = tempfile.mkdtemp(prefix="colswarm-compile-")
        except OSError:  # no writable temporary folder: the thread alone
            folder = None
        helper = _start_helper(entries, folder) if folder is not None else None
        if helper is None and folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
            folder = None
    report: dict[str, str] = {}

    def ready(i: int, how: str) -> None:
        kernel, sig = todo[i]
        try:
            kernel.compile(sig)  # type: ignore[attr-defined]
        except Exception:  # noqa: BLE001 - the call itself will say what is wrong
            how = "failed"
        report[_name(kernel)] = before[i] if before[i] != "cold" and how != "failed" else how

    def work() -> None:
        try:
            theirs = []
            for i in range(len(todo)):
                if _stop.is_set():
                    return
                if before[i] != "cold" or _claim(folder, i):
                    ready(i, "thread")
                else:
                    theirs.append(i)
            done = _helper_done(helper, set(theirs)) if helper is not None else set()
            if helper is not None:
                _end(helper)  # done, or silent past HELPER_WAIT_S: the rest is the thread's
            for i in theirs:  # loads what the helper cached, compiles what it did not
                if _stop.is_set():
                    return
                ready(i, "helper" if i in done and _compiled(*todo[i]) else "thread")
        finally:
            if helper is not None:
                _end(helper)
            if folder is not None:
                shutil.rmtree(folder, ignore_errors=True)

    t = CompileThread(target=work, name="colswarm-compile", daemon=True)
    t.report = report
    t.cold = len(cold)
    with _lock:  # started before it is listed: wait() in another thread may join it at once
        t.start()
        _threads[:] = [old for old in _threads if old.is_alive()]
        _threads.append(t)
    return t


def wait() -> None:
    """Wait for the compile threads started so far (each is bounded: it waits
    at most HELPER_WAIT_S for its helper).  A run calls this before its first
    kernel call: a kernel that the helper is compiling would otherwise be
    compiled here a second time meanwhile."""
    with _lock:  # another thread may start one meanwhile
        threads = _threads.copy()
    for t in threads:
        if t is not threading.current_thread():
            t.join()


def _helper_done(helper: subprocess.Popen, theirs: set[int]) -> set[int]:
    """The entries of ``theirs`` the helper says it cached ("i" lines on its
    stdout), waiting until it has them all, ends, or HELPER_WAIT_S pass."""
    done: set[int] = set()
    assert helper.stdout is not None
    fd = helper.stdout.fileno()
    deadline = time.monotonic() + HELPER_WAIT_S
    buf = b""
    while not theirs <= done and not _stop.is_set():
        left = deadline - time.monotonic()
        if left <= 0:
            break
        if not select.select([fd], [], [], min(left, 0.25))[0]:
            continue
        chunk = os.read(fd, 4096)
        if not chunk:  # it ended
            break
        buf += chunk
        *lines, buf = buf.split(b"\n")
        for line in lines:
            if line.strip().isdigit():
                done.add(int(line))
    return done


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=1)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


@atexit.register
def _finish() -> None:
    # a process that ends early (an error before its first step) waits for the
    # kernel being compiled, not for all of them, and never tears down the
    # interpreter under a running compilation; the helper is stopped
    _stop.set()
    with _lock:
        helpers, threads = _helpers.copy(), _threads.copy()
    for proc in helpers:
        if proc.poll() is None:
            proc.terminate()
    for t in threads:
        t.join()
    for proc in helpers:
        _end(proc)


def _helper_main(folder: str, parent: int, package: str) -> None:
    """The helper process: compile the entries on stdin, claimed in their
    order, and print each one's index once numba has cached it.  It gives up
    when it is not the parent's copy of the package, and removes the claim
    folder itself when the parent is gone."""
    import importlib

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        entries = pickle.loads(sys.stdin.buffer.read())
        if os.path.dirname(os.path.abspath(__file__)) != package:
            return  # another copy: its cache would be elsewhere
        for i, module, name, sig in entries:
            if os.getppid() != parent or not _claim(folder, i, unsure=False):
                return  # the parent is gone, or its thread got here first
            try:
                kernel = getattr(importlib.import_module(module), name)
                if not _compiled(kernel, sig):  # (another run may have cached it meanwhile)
                    kernel.compile(sig)
            except Exception:  # noqa: BLE001, S112 - the thread compiles it again and sees
                continue
            print(i, flush=True)
    except BrokenPipeError:  # the parent is gone
        pass
    finally:
        if os.getppid() != parent:  # nobody else removes it
            shutil.rmtree(folder, ignore_errors=True)

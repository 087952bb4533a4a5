"""Running independent cases in parallel on Dask distributed, with progress.

One mechanism for every batch of runs (``colswarm sweep``, ``table2``,
``reproduce``): with no address an embedded ``LocalCluster`` of single-
threaded worker processes sized to the machine; with a scheduler address or
a scheduler file, an existing Dask cluster (e.g. one started on SLURM with
dask-jobqueue).  Only the small return values travel back to the client;
large arrays stay in the run folders the cases write.

Each worker runs one case at a time on one core: its BLAS (used by ARPACK in
the stability analysis) must not start threads of its own, or the cores are
oversubscribed and every case runs about twice as slow (measured with two
Table 2 cases side by side), so the local workers are started with the
BLAS thread variables set to 1, and without the helper process that compiles
kernels beside a lone run on a cold numba cache (colswarm.kernels.background:
the workers already use every core).

Signals: the local workers ignore SIGINT (a Ctrl-C in the terminal reaches
the whole process group; the client process stops them), and a LocalCluster
is started and closed with SIGINT and SIGTERM held (:func:`held_signals`):
a signal that comes meanwhile is handed on once the cluster is up or down, so
that no half-started cluster or worker process is left behind.  A batch
stopped by a signal (a KeyboardInterrupt through :func:`dask_client`) closes
its client and cluster without distributed's log lines about the connections
the closing cuts.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Generator, Iterator, Sequence
from contextlib import closing, contextmanager, suppress
from pathlib import Path
from typing import Any

from tqdm import tqdm

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: what the local workers inherit: one thread each, no compile helper process
WORKER_ENV = {**dict.fromkeys(BLAS_VARS, "1"), "COLSWARM_COMPILE_PROCESS": "0"}


#: seconds to wait for an existing scheduler to answer: long enough for a busy
#: cluster's scheduler, short enough that a mistyped host fails while one waits
CONNECT_TIMEOUT_S = 10.0


#: the signals a batch stops on (held while a cluster starts or closes)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def cores() -> int:
    """The CPU cores this process may run on (its affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return os.cpu_count() or 1


@contextmanager
def held_signals() -> Iterator[list[int]]:
    """SIGINT and SIGTERM held in the block: one that comes meanwhile is recorded
    (in the list yielded) and raised again once the block ends, with the
    handlers of before restored, so that it does what it would have done (a
    KeyboardInterrupt, the caller's own handler, SIGTERM's default).  Used
    around what must not be cut half-way: starting a LocalCluster (its worker
    processes would be left running) and closing it.  Outside the main thread
    (where handlers cannot be set) the block runs as it is."""
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def hold(signum: int, frame: object) -> None:
        got.append(signum)

    old = {s: signal.signal(s, hold) for s in STOP_SIGNALS}
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if got:
            signal.raise_signal(got[0])


def dask_setup(worker: object) -> None:
    """Run in each local worker process as it starts (a Dask preload: the
    workers are started with ``preload=["colswarm.experiments.parallel"]``): ignore SIGINT,
    and exit cleanly at once on SIGTERM (:func:`_worker_exit`).
    A Ctrl-C in a terminal reaches every process of the group; the workers'
    KeyboardInterrupts would print tracebacks and lose their connections
    while the client process, which handles the signal, closes them."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, _worker_exit)


def _worker_exit(signum: int, frame: object) -> None:
    """SIGTERM in a local worker (its nanny ends it so when it does not stop in
    time, e.g. while a case computes under a closing cluster): exit at once,
    after multiprocessing's finalizers, so that the semaphores it made (tqdm's
    lock) are unregistered and the resource tracker reports none as leaked."""
    try:
        from multiprocessing import util

        util._run_finalizers(0)  # type: ignore[attr-defined]
    finally:
        os._exit(128 + signum)


@contextmanager
def _quiet_logs(quiet: bool) -> Iterator[None]:
    """distributed's and tornado's log lines off (``quiet``) for the block: the
    connections a closing cuts under running tasks (CommClosedError, a worker
    "died") are what an interrupted batch expects."""
    if not quiet:
        yield
        return
    # every logger of those libraries: some (distributed.client) have a level of
    # their own and would still pass an ERROR with its traceback
    names = [n for n in list(logging.root.manager.loggerDict)
             if n.split(".")[0] in ("distributed", "tornado", "asyncio")]
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio", *names)]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


class SchedulerError(Exception):
    """A --scheduler that names no reachable scheduler (a bad address, a file that
    is not a scheduler file, a host that does not answer).  One line."""


def scheduler_address(scheduler: str) -> str:
    """The address in ``scheduler``: the ``address`` of a scheduler JSON file (as
    ``dask scheduler --scheduler-file`` writes it) if it names a file, else itself."""
    path = Path(scheduler)
    if not path.exists():
        return scheduler
    where = f"--scheduler {scheduler}"
    if path.is_dir():
        raise SchedulerError(f"{where}: is a folder, not a scheduler address or JSON file")
    # read here rather than by Client(scheduler_file=...): on a file that is not
    # JSON that fails with a bare AssertionError and leaves a client thread behind
    try:
        cfg = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as e:
        raise SchedulerError(f"{where}: cannot be read ({e.strerror or e})") from None
    except (UnicodeDecodeError, ValueError):
        raise SchedulerError(f"{where}: not a scheduler JSON file (not JSON)") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("address"), str):
        raise SchedulerError(f"{where}: not a scheduler JSON file (no \"address\")")
    return cfg["address"]


def _probe(address: str, timeout: float) -> None:
    """Open and close one connection to ``address`` (raising like distributed.Client
    would).  Done before the Client is made so that a bad or silent address never
    leaves a half-started Client behind: one made with set_as_default=False
    printed a traceback from its finaliser at exit, after the one-line error."""
    import asyncio

    from distributed.comm import connect as open_comm

    async def probe() -> None:
        comm = await open_comm(address, timeout=timeout)
        await comm.close()

    try:
        asyncio.get_running_loop()
    except RuntimeError:  # no loop running here (the CLI): probe
        asyncio.run(probe())


def connect(scheduler: str, timeout: float | None = None) -> Any:
    """A distributed.Client to an existing scheduler, or SchedulerError saying why not."""
    from distributed import Client

    address = scheduler_address(scheduler)
    shown = scheduler if address == scheduler else f"{scheduler} ({address})"
    wait = CONNECT_TIMEOUT_S if timeout is None else timeout
    try:
        _probe(address, wait)
        return Client(address, timeout=wait)
    except (ValueError, TypeError) as e:  # distributed's parse of the address
        raise SchedulerError(f"--scheduler {shown}: not a scheduler address such as "
                             f"tcp://host:8786, nor a scheduler JSON file ({e})") from None
    except (OSError, TimeoutError) as e:  # refused, unknown host, no answer in time
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise SchedulerError(f"--scheduler {shown}: the scheduler could not be reached "
                             f"({first})") from None


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A distributed.Client: to ``scheduler`` (an address, or a scheduler JSON file)
    if given, else to a LocalCluster of ``workers`` single-threaded processes.

    The cluster starts and closes with SIGINT and SIGTERM held
    (:func:`held_signals`); a block ended by a KeyboardInterrupt (a signal)
    closes the client, then the cluster, with distributed's logging silenced."""
    if scheduler:
        client = None
        try:
            with held_signals():  # a signal meanwhile: raised here, once it is made
                client = connect(scheduler)
            yield client
        except BaseException as e:
            if client is not None:
                _close(client, None, quiet=isinstance(e, KeyboardInterrupt))
            raise
        _close(client, None, quiet=False)
        return
    if workers is not None and workers < 1:
        # LocalCluster would take 0 for "as many as cores": refuse instead of guessing
        raise ValueError(f"workers: must be >= 1, not {workers}")
    cluster = client = None
    try:
        with held_signals():  # a signal meanwhile: raised once both are made, then closed
            cluster, client = _local_cluster(workers)
        yield client
    except BaseException as e:
        if cluster is not None:
            _close(client, cluster, quiet=isinstance(e, KeyboardInterrupt))
        raise
    _close(client, cluster, quiet=False)


def _local_cluster(workers: int | None) -> tuple[Any, Any]:
    """A LocalCluster of ``workers`` processes (one per core if None) and its Client."""
    import dask
    from distributed import Client, LocalCluster

    saved = {v: os.environ.get(v) for v in WORKER_ENV}
    os.environ.update(WORKER_ENV)  # inherited by the worker processes
    try:
        # Dask sets MALLOC_TRIM_THRESHOLD_ for its workers, which also fixes glibc's
        # mmap threshold: every numpy temporary over 128 KiB is then mapped and
        # unmapped anew (page faults at every step; measured 6-40 % slower here).
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
                warnings.catch_warnings():
            # the scheduler's HTTP server (health checks, no dashboard) moves to
            # another port when 8787 is taken, and says so on stderr even with --quiet
            warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40,
                                   preload=[__name__],  # dask_setup: no SIGINT
                                   env=dict(WORKER_ENV))  # also for a restarted worker
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return cluster, client


def _close(client: Any, cluster: Any, quiet: bool) -> None:
    """Close ``client``, then ``cluster`` (None: an existing scheduler's, not
    ours), with the stop signals held; ``quiet``: after an interruption, with
    distributed's logging off (running tasks are cut)."""
    with held_signals(), _quiet_logs(quiet):
        try:
            if client is not None and quiet:
                # an interrupted batch: a scheduler still holding many tasks may
                # not answer in time; the cluster is closed next whatever happens
                with suppress(Exception):
                    client.close(timeout=3)
            elif client is not None:
                client.close()
        finally:
            if cluster is not None:
                if quiet:
                    _end_workers(cluster)
                cluster.close()


def _end_workers(cluster: Any) -> None:
    """SIGTERM to a LocalCluster's worker processes, their nannies told not to
    restart them: a worker computing a case would otherwise be waited for
    (4 s), then SIGKILLed, leaving the semaphores it made registered (the
    resource tracker's "leaked semaphore" warning); :func:`_worker_exit`
    ends it at once, cleanly."""
    try:
        from distributed.core import Status

        nannies = list(getattr(cluster, "workers", {}).values())
    except Exception:  # noqa: BLE001 - distributed's internals moved: close as before
        return
    for nanny in nannies:
        pid = getattr(nanny, "pid", None)
        if not isinstance(pid, int) or getattr(nanny, "status", None) != Status.running:
            continue
        nanny.status = Status.closing_gracefully  # its worker's exit is not restarted
        try:
            os.kill(pid, signal.SIGTERM)
        except OSError:
            pass


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


class Batch:
    """Submits cases to a Dask client and yields (index, result) as they finish,
    keeping the scheduling overhead: the time from submission to result minus
    the time the case computed on its worker."""

    def __init__(self, client: Any):
        self.client = client
        self.compute_s = 0.0
        self.elapsed_s = 0.0

    def run(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            progress: bool = True, desc: str = "cases") -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        t0 = time.perf_counter()
        if args and len({len(a) for a in args}) == 1:  # one map, not a submit per case
            with warnings.catch_warnings():  # a large sweep is one large graph: expected
                warnings.filterwarnings("ignore", message="Sending large graph")
                futures = self.client.map(_timed, [fn] * len(args),
                                          *[list(c) for c in zip(*args)], pure=False)
        else:
            futures = [self.client.submit(_timed, fn, *a, pure=False) for a in args]
        index = {f.key: i for i, f in enumerate(futures)}
        bar = tqdm(total=len(futures), disable=not progress, unit="case", desc=desc)
        try:
            for fut in as_completed(futures):
                out, seconds = fut.result()
                self.compute_s += seconds
                bar.update(1)
                yield index[fut.key], out
        finally:
            bar.close()
            self.elapsed_s += time.perf_counter() - t0

    def overhead(self, workers: int) -> dict[str, float]:
        """Scheduling vs compute: the wall time the workers were not computing."""
        capacity = self.elapsed_s * max(workers, 1)
        idle = max(capacity - self.compute_s, 0.0)
        return {"elapsed_s": self.elapsed_s, "compute_s": self.compute_s,
                "overhead_s": idle, "overhead_fraction": idle / capacity if capacity else 0.0}


def run_each(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], workers: int,
             progress: bool = True, desc: str = "cases",
             scheduler: str | None = None) -> Generator[tuple[int, Any], None, None]:
    """``(i, fn(*args[i]))`` for each case as it finishes, on Dask; in this process,
    in order, if workers <= 1 and no scheduler is given.  The cluster lives as
    long as the iterator: close it (``contextlib.closing``) when stopping early,
    e.g. on a KeyboardInterrupt, so that its workers are stopped at once."""
    if workers <= 1 and not scheduler:
        with tqdm(total=len(args), disable=not progress, unit="case", desc=desc) as bar:
            for i, a in enumerate(args):
                out = fn(*a)
                bar.update(1)
                yield i, out
        return
    with dask_client(workers, scheduler) as client:
        yield from Batch(client).run(fn, args, progress, desc)


def run_parallel(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], workers: int,
                 progress: bool = True, desc: str = "cases",
                 scheduler: str | None = None) -> list[Any]:
    """``[fn(*a) for a in args]`` on Dask (in order); in this process if workers <= 1
    and no scheduler is given."""
    results: list[Any] = [None] * len(args)
    with closing(run_each(fn, args, workers, progress, desc, scheduler)) as each:
        for i, out in each:
            results[i] = out
    return results

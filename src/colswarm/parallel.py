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
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tqdm import tqdm

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: what the local workers inherit: one thread each, no compile helper process
WORKER_ENV = {**dict.fromkeys(BLAS_VARS, "1"), "COLSWARM_COMPILE_PROCESS": "0"}


#: seconds to wait for an existing scheduler to answer: long enough for a busy
#: cluster's scheduler, short enough that a mistyped host fails while one waits
CONNECT_TIMEOUT_S = 10.0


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
    if given, else to a LocalCluster of ``workers`` single-threaded processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        client = connect(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    if workers is not None and workers < 1:
        # LocalCluster would take 0 for "as many as cores": refuse instead of guessing
        raise ValueError(f"workers: must be >= 1, not {workers}")
    import dask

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
                                   env=dict(WORKER_ENV))  # also for a restarted worker
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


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


def run_parallel(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], workers: int,
                 progress: bool = True, desc: str = "cases",
                 scheduler: str | None = None) -> list[Any]:
    """``[fn(*a) for a in args]`` on Dask (in order); in this process if workers <= 1
    and no scheduler is given."""
    if workers <= 1 and not scheduler:
        return [fn(*a) for a in tqdm(args, disable=not progress, unit="case", desc=desc)]
    results: list[Any] = [None] * len(args)
    with dask_client(workers, scheduler) as client:
        for i, out in Batch(client).run(fn, args, progress, desc):
            results[i] = out
    return results

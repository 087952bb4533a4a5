"""Running independent cases in parallel processes, with progress.

Each worker process runs one case at a time on one core: its BLAS (used by
ARPACK in the stability analysis) must not start threads of its own, or the
cores are oversubscribed and every case runs about twice as slow (measured
with two Table 2 cases side by side).  The variables are read when numpy
loads, so the workers are spawned, not forked.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Sequence

from tqdm import tqdm


def run_parallel(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], workers: int,
                 progress: bool = True, desc: str = "cases") -> list[Any]:
    """``[fn(*a) for a in args]``, computed in ``workers`` processes (in order)."""
    if workers <= 1:
        return [fn(*a) for a in tqdm(args, disable=not progress, unit="case", desc=desc)]
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("spawn")
    results: list[Any] = [None] * len(args)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(fn, *a): i for i, a in enumerate(args)}
        for fut in tqdm(as_completed(futures), total=len(futures), disable=not progress,
                        unit="case", desc=desc):
            results[futures[fut]] = fut.result()
    return results

"""Compiled kernels of the step loop (numba), one module per concern.

The numpy code of :mod:`colswarm.laws` and ``Controller(plain=True)`` is the
reference; these kernels compute the same quantities in one pass over the
robots each, with the same formulas, so they agree with it to rounding: the
robot-robot sums (17) run in the order of a cell sweep (kernels.cells) where
the reference sums by robot index, and the elementary functions exp and arccos
may differ in the last bit on other machines; the tests hold the kernels to
1e-12 of the reference per step and whole runs to 1e-9 over 100 steps.  Why compiled code: at 10,000 robots the numpy controller spends most
of its time making and gathering temporaries (pair lists, (N, c) arrays); the
loops touch each robot's data once, which the 200 steps/s floor of the step
loop needs (colswarm bench --reference gives the ratio).

=============  ==============================================================
``laws``       (13) formation, (18)+(26) obstacles, (17) over a pair list,
               u of (9) and the loop's checks
``graph``      (13) over any formation graph (links and a per-robot CSR)
``cells``      (17) summed in a cell sweep (``repulsion_sweep``, ``PairWork``),
               and the pair list within the cutoff on demand (``pair_list``)
``update``     the incremental update after the engine held robots back
               (Controller.update): the row-wise laws
``metrics``    the row of metrics.csv and the contact tally (colswarm.metrics)
``contacts``   the engine's arbiters to contacts (World.contacts)
``shapes``     scenes with segment or polygon obstacles: (18)+(26) with r = p - c(p)
               and the contact filter by the distance to the cores
``background`` compiles what a run needs in a thread, on a cold cache with a
               helper process beside it (Controller starts it)
``codes``      the named codes shared with the numpy side: weight laws,
               potentials, the slots of the metrics row
=============  ==============================================================

All kernels release the GIL (the engine steps in another thread meanwhile)
and are cached on disk by numba (``__pycache__`` of each module).  numba's
cache watches only the file of the kernel it caches: a kernel that calls a
helper of another module (update and cells call helpers of laws) would keep
the cached code of the old helper after that module is edited.  So the
package keeps a hash of all its sources beside the cache and drops every
cached kernel of the package when any source changed (``guard_cache``),
before numba loads one.  (With NUMBA_CACHE_DIR set, numba caches elsewhere
and this guard does not see it: give each checkout its own NUMBA_CACHE_DIR.)
"""

from __future__ import annotations

import hashlib
from pathlib import Path

STAMP = "colswarm-kernels.sha256"


def guard_cache(package: Path, also: tuple[Path, ...] = ()) -> bool:
    """Drop the package's cached kernels (``__pycache__/*.nbi``, ``*.nbc``) if any
    of its sources, or of the files ``also`` (whose constants the kernels
    compile in), changed since they were cached; True if it dropped them."""
    digest = hashlib.sha256()
    for src in (*sorted(package.glob("*.py")), *also):
        digest.update(src.name.encode() + b"\0" + src.read_bytes() + b"\0")
    cache = package / "__pycache__"
    stamp = cache / STAMP
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    dropped = False
    try:
        cache.mkdir(exist_ok=True)
        for f in (*cache.glob("*.nbi"), *cache.glob("*.nbc")):
            f.unlink(missing_ok=True)
            dropped = True
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass  # a read-only install: numba then does not cache here either
    return dropped


_HERE = Path(__file__).resolve().parent
# codes.py takes the law names and the distance floor from the numpy side
guard_cache(_HERE, (*sorted((_HERE.parent / "laws").glob("*.py")), _HERE.parent / "patterns.py"))

from .background import compile_in_background, signature
from .background import wait as wait_for_compilation
from .cells import PairWork, bin_cells, finish_sweep, pair_list, repulsion_sweep, sweep_stripe
from .codes import (
    FLOOR,
    METRIC_SLOTS,
    POTENTIAL_CODES,
    WEIGHT_CODES,
    WEIGHT_GIVEN,
    weight_code,
)
from .contacts import contact_pairs
from .graph import graph_formation, graph_formation_rows
from .laws import (
    accumulate_repulsion,
    combine,
    formation,
    obstacles,
    predict,
    same_and_finite,
    target,
)
from .metrics import step_metrics, tally_contacts
from .update import formation_rows, moved_rows, obstacles_rows

__all__ = [
    "FLOOR",
    "METRIC_SLOTS",
    "POTENTIAL_CODES",
    "WEIGHT_CODES",
    "WEIGHT_GIVEN",
    "PairWork",
    "accumulate_repulsion",
    "bin_cells",
    "combine",
    "compile_in_background",
    "contact_pairs",
    "finish_sweep",
    "formation",
    "formation_rows",
    "graph_formation",
    "graph_formation_rows",
    "moved_rows",
    "obstacles",
    "obstacles_rows",
    "pair_list",
    "predict",
    "repulsion_sweep",
    "same_and_finite",
    "signature",
    "step_metrics",
    "sweep_stripe",
    "tally_contacts",
    "target",
    "wait_for_compilation",
    "weight_code",
]

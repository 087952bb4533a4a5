"""The contact filter: the engine's arbiters to contacts (World.contacts)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def contact_pairs(ids, sorted_ids, sorted_index, n, x, y, po, r, R):
    """The engine's arbiters (K, 2) of body ids -> (robot-robot pairs (i < j),
    robot-obstacle pairs (i, l)), each unique, sorted and kept only where the
    circles overlap at the positions (x, y): the arithmetic of
    World._overlapping, without its numpy calls (a few hundred microseconds
    for the few dozen arbiters of a step)."""
    m = len(ids)
    c = len(R)
    base = max(c, 1)
    rr = np.empty(m, dtype=np.int64)
    ro = np.empty(m, dtype=np.int64)
    nrr = 0
    nro = 0
    top = len(sorted_ids) - 1
    lim = (2.0 * r) ** 2
    idx = np.empty(2, dtype=np.int64)
    for k in range(m):
        for s in range(2):
            pos = min(np.searchsorted(sorted_ids, ids[k, s]), top)
            idx[s] = sorted_index[pos] if sorted_ids[pos] == ids[k, s] else -1
        a = idx[0]
        b = idx[1]
        if 0 <= a < n and 0 <= b < n:
            i = min(a, b)
            j = max(a, b)
            dx = x[i] - x[j]
            dy = y[i] - y[j]
            if dx * dx + dy * dy < lim:
                rr[nrr] = i * n + j
                nrr += 1
        elif (0 <= a < n and b >= n) or (0 <= b < n and a >= n):
            i = a if a < n else b
            ll = (b if a < n else a) - n
            dx = x[i] - po[ll, 0]
            dy = y[i] - po[ll, 1]
            if dx * dx + dy * dy < (r + R[ll]) ** 2:
                ro[nro] = i * base + ll
                nro += 1
    rr = np.unique(rr[:nrr])
    ro = np.unique(ro[:nro])
    out_rr = np.empty((len(rr), 2), dtype=np.int64)
    for k in range(len(rr)):
        out_rr[k, 0] = rr[k] // n
        out_rr[k, 1] = rr[k] % n
    out_ro = np.empty((len(ro), 2), dtype=np.int64)
    for k in range(len(ro)):
        out_ro[k, 0] = ro[k] // base
        out_ro[k, 1] = ro[k] % base
    return out_rr, out_ro

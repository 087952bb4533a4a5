"""The contact filter: the engine's arbiters to contacts (World.contacts)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def _search(a, v):
    """np.searchsorted(a, v) (side "left") for a sorted: the first index with
    a[index] >= v (len(a) if none).  By hand, as :func:`_sort_unique`: numba's
    np.searchsorted and np.unique would compile several seconds of generic
    sorting code into the first run."""
    lo = 0
    hi = len(a)
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, error_model="numpy")
def _sort_unique(a):
    """Sort the int64 keys a in place (heapsort) and move the distinct ones to
    the front; returns how many: a[:count] is np.unique(a)."""
    n = len(a)
    for top in range(n // 2 - 1, -1, -1):
        _sift(a, top, n)
    for end in range(n - 1, 0, -1):
        v = a[0]
        a[0] = a[end]
        a[end] = v
        _sift(a, 0, end)
    count = 0
    for k in range(n):
        if count == 0 or a[k] != a[count - 1]:
            a[count] = a[k]
            count += 1
    return count


@njit(cache=True, nogil=True, error_model="numpy")
def _sift(a, top, end):
    """Sift a[top] down the max-heap a[:end]."""
    v = a[top]
    while True:
        child = 2 * top + 1
        if child >= end:
            break
        if child + 1 < end and a[child + 1] > a[child]:
            child += 1
        if a[child] <= v:
            break
        a[top] = a[child]
        top = child
    a[top] = v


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
            pos = min(_search(sorted_ids, ids[k, s]), top)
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
    rr = rr[:_sort_unique(rr[:nrr])]
    ro = ro[:_sort_unique(ro[:nro])]
    out_rr = np.empty((len(rr), 2), dtype=np.int64)
    for k in range(len(rr)):
        out_rr[k, 0] = rr[k] // n
        out_rr[k, 1] = rr[k] % n
    out_ro = np.empty((len(ro), 2), dtype=np.int64)
    for k in range(len(ro)):
        out_ro[k, 0] = ro[k] // base
        out_ro[k, 1] = ro[k] % base
    return out_rr, out_ro

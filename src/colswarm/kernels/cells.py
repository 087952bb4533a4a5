"""The neighbour search: the pairs within the repulsion cutoff from a cell list.

* :func:`repulsion_cells` -- (17) over the pairs within the cutoff, found
  exactly with a cell list (cells of half the cutoff and a hair more, a half
  shell, each pair once), put in lexicographic order (:func:`_sort_pairs`) and
  summed in the reference's order (kernels.laws.accumulate_repulsion).
* :class:`PairWork` -- its scratch arrays, kept between calls, and what the
  incremental update (kernels.update) starts from: the cell list (``meta``,
  slots named by kernels.codes.META_SLOTS; ``order``, ``start``) and the
  pair list.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .codes import META_CELL, META_NX, META_NY, META_SLOTS, META_VALID, META_XMIN, META_YMIN
from .laws import accumulate_repulsion


class PairWork:
    """Scratch arrays of :func:`repulsion_cells` for N robots, kept between calls
    (fresh multi-megabyte arrays at every step cost page faults: ~2.5 ms per
    step at 40,000 robots).  ``cap`` is the room for pairs (grown on demand).

    After a call it also holds what Controller.update starts from: the cell
    list (``meta``, slots named by codes.META_SLOTS: xmin, ymin, cell size, nx,
    ny, valid; ``order``,
    ``start``) and the pair list (``pi``, ``pj``, ``pd2``, ``count``)."""

    def __init__(self, n: int, max_cells: int, cap: int):
        self.n, self.max_cells = n, max_cells
        self.cell = np.empty(n, dtype=np.int64)
        self.order = np.empty(n, dtype=np.int64)
        self.xs = np.empty(n)
        self.ys = np.empty(n)
        self.start = np.empty(max_cells + 2, dtype=np.int64)
        self.row = np.empty(n + 1, dtype=np.int64)
        self.first = np.empty((n, 2))
        self.second = np.empty((n, 2))
        self.meta = np.zeros(len(META_SLOTS))
        self.count = 0
        self.resize(cap)

    def resize(self, cap: int) -> None:
        self.cap = cap
        self.pi = np.empty(cap, dtype=np.int64)
        self.pj = np.empty(cap, dtype=np.int64)
        self.pd2 = np.empty(cap)
        self.si = np.empty(cap, dtype=np.int64)
        self.sj = np.empty(cap, dtype=np.int64)
        self.sd = np.empty(cap)
        self.meta[META_VALID] = 0.0  # no pair list to update

    def args(self) -> tuple:
        return (self.max_cells, self.pi, self.pj, self.pd2, self.meta,
                self.cell, self.order, self.xs, self.ys, self.start, self.row, self.si, self.sj,
                self.sd, self.first, self.second)


@njit(cache=True, nogil=True, error_model="numpy")
def repulsion_cells(x, y, cutoff, kc, sigma_c, alpha, uc, max_cells, pi, pj, pd2, meta, cell, order, xs, ys, start, row, si, sj, sd, first, second):
    """uc of (17) over all pairs with |p_i - p_j| <= cutoff, found with a cell
    list; writes the pairs (i < j, in lexicographic order) and their squared
    distances into pi, pj, pd2 and uc (N, 2) in place (the other arrays are
    scratch: :class:`PairWork`).

    Returns the number of pairs P, or -1 if the swarm's bounding box needs more
    than ``max_cells`` cells (then use a KD-tree and
    :func:`accumulate_repulsion`).  The pair buffers need room for P + 1
    entries; if they are shorter, only the returned count is right: call
    again with longer ones."""
    nrob = len(x)
    meta[META_VALID] = 0.0
    for i in range(nrob):
        uc[i, 0] = 0.0
        uc[i, 1] = 0.0
    if nrob < 2:
        return 0
    xmin = x[0]
    xmax = x[0]
    ymin = y[0]
    ymax = y[0]
    for i in range(1, nrob):
        xmin = min(xmin, x[i])
        xmax = max(xmax, x[i])
        ymin = min(ymin, y[i])
        ymax = max(ymax, y[i])
    # cells of half the cutoff (a hair more: two points within the cutoff are at
    # most 2 cells apart in each axis despite the rounding of (x - xmin) / h)
    h = 0.5 * cutoff * (1.0 + 1e-9)
    fx = (xmax - xmin) / h + 1.0
    fy = (ymax - ymin) / h + 1.0
    if not (fx * fy <= max_cells):  # also catches non-finite extents
        return -1
    nx = int(fx)
    ny = int(fy)
    ncell = nx * ny
    for k in range(ncell + 2):
        start[k] = 0
    for i in range(nrob):
        cx = min(int((x[i] - xmin) / h), nx - 1)
        cy = min(int((y[i] - ymin) / h), ny - 1)
        cell[i] = cx * ny + cy
        start[cell[i] + 2] += 1
    for k in range(ncell):
        start[k + 2] += start[k + 1]
    for i in range(nrob):  # robots in index order within each cell (start[k + 1]: fill)
        s = start[cell[i] + 1]
        order[s] = i
        xs[s] = x[i]
        ys[s] = y[i]
        start[cell[i] + 1] = s + 1
    # now start[k] .. start[k + 1] are the robots of cell k.  Candidates of robot
    # i in cell (cx, cy) (a half shell, each pair once): the later robots of its
    # column's cells cy .. cy + 2, and the cells cy - 2 .. cy + 2 of columns
    # cx + 1 and cx + 2 (three contiguous ranges of the sorted robots).  Every
    # candidate is written to (si, sj, sd) and kept (count advanced) if within
    # the cutoff: no branch.  _sort_pairs then puts them in order into pi, pj, pd2.
    cut2 = cutoff * cutoff
    last = len(pi) - 1
    count = 0
    for cx in range(nx):
        for cy in range(ny):
            k = cx * ny + cy
            if start[k] == start[k + 1]:
                continue
            top = start[cx * ny + min(cy + 3, ny)]
            lo1 = hi1 = lo2 = hi2 = 0
            if cx + 1 < nx:
                q = (cx + 1) * ny
                lo1 = start[q + max(cy - 2, 0)]
                hi1 = start[q + min(cy + 3, ny)]
            if cx + 2 < nx:
                q = (cx + 2) * ny
                lo2 = start[q + max(cy - 2, 0)]
                hi2 = start[q + min(cy + 3, ny)]
            for s in range(start[k], start[k + 1]):
                i = order[s]
                xi = xs[s]
                yi = ys[s]
                for r in range(3):
                    if r == 0:
                        lo = s + 1
                        hi = top
                    elif r == 1:
                        lo = lo1
                        hi = hi1
                    else:
                        lo = lo2
                        hi = hi2
                    for t in range(lo, hi):
                        dx = xi - xs[t]
                        dy = yi - ys[t]
                        d2 = dx * dx + dy * dy
                        w = min(count, last)
                        si[w] = i
                        sj[w] = order[t]
                        sd[w] = d2
                        count += d2 <= cut2
    if count > last:
        return count
    _sort_pairs(nrob, count, si, sj, sd, row, pi, pj, pd2)
    accumulate_repulsion(x, y, pi[:count], pj[:count], pd2[:count], kc, sigma_c, alpha, uc,
                         first, second)
    meta[META_XMIN] = xmin
    meta[META_YMIN] = ymin
    meta[META_CELL] = h
    meta[META_NX] = nx
    meta[META_NY] = ny
    meta[META_VALID] = 1.0
    return count


@njit(cache=True, nogil=True, error_model="numpy")
def _sort_pairs(nrob, count, si, sj, sd, row, pi, pj, pd2):
    """The first ``count`` pairs (si, sj) with squared distances sd, put in
    lexicographic order (i < j, by i, then by j) into pi, pj, pd2: a counting
    sort by i straight into place and an insertion sort of each row (a few
    entries; stable).  row (N + 1) is scratch."""
    for a in range(nrob + 1):
        row[a] = 0
    for k in range(count):
        row[min(si[k], sj[k]) + 1] += 1
    for a in range(nrob):
        row[a + 1] += row[a]
    for k in range(count):  # row[a] advances to the end of row a - 1 ...
        a = min(si[k], sj[k])
        t = row[a]
        pi[t] = a
        pj[t] = max(si[k], sj[k])
        pd2[t] = sd[k]
        row[a] = t + 1
    lo = 0
    for a in range(nrob):  # ... so row a is lo .. row[a]
        hi = row[a]
        for t in range(lo + 1, hi):
            vj = pj[t]
            vd = pd2[t]
            q = t - 1
            while q >= lo and pj[q] > vj:
                pj[q + 1] = pj[q]
                pd2[q + 1] = pd2[q]
                q -= 1
            pj[q + 1] = vj
            pd2[q + 1] = vd
        lo = hi

"""The robot-robot term (17) from a cell list, and the pair list.

* :func:`repulsion_sweep` -- (17) summed inside the cell sweep: the robots
  binned into square cells a hair wider than the cutoff, each robot against
  the later robots of its own cell and the cell above it and against the three
  cells of the next column (a half shell: each pair once), the force of each
  pair within the cutoff added to both robots as it is found.  No pair list is
  built or sorted.  The order of the sums is fixed by the positions alone
  (NUMERICS_VERSION 3; see the module doc of colswarm.controller).
* :func:`pair_list` -- the pairs within the cutoff, in lexicographic order,
  with their squared distances: what the stability analysis and
  ``Geometry.pairs`` read, found on demand with the same cells.
* :class:`PairWork` -- the sweep's scratch arrays, kept between calls.
"""
from __future__ import annotations

import itertools
import math
from concurrent.futures import Executor

import numpy as np
from numba import njit

#: room of the per-robot buffer of the sweep's hits; a robot with more
#: candidates (a pile-up) is summed without it, in the same order
HIT_ROOM = 512
#: bands of cell columns the sweep is cut into (fewer where the grid has fewer
#: columns): fixed, so that the sums do not depend on which thread took which
STRIPES = 8
#: robots from which the stripes are shared with a helper thread (below,
#: handing a stripe over costs more than it saves)
SHARE_FROM = 2000


class PairWork:
    """Scratch arrays of the sweep for N robots, kept between calls (fresh
    multi-megabyte arrays at every step cost page faults: ~2.5 ms per step at
    40,000 robots): the cells, one accumulator per stripe, and a hit buffer
    per thread (``hit``, ``hit_d2`` for the calling thread, ``hit2``,
    ``hit2_d2`` for a helper)."""

    def __init__(self, n: int, max_cells: int):
        self.n, self.max_cells = n, max_cells
        self.cell = np.empty(n, dtype=np.int64)
        self.order = np.empty(n, dtype=np.int64)
        self.xs = np.empty(n)
        self.ys = np.empty(n)
        self.start = np.empty(max_cells + 2, dtype=np.int64)
        self.grid = np.zeros(3, dtype=np.int64)  # nx, ny, stripes
        self.accx = np.empty((STRIPES, n))
        self.accy = np.empty((STRIPES, n))
        self.stripe_out = np.empty((STRIPES, 2))
        self.total = np.zeros(2)  # the last call's (number of pairs, least squared distance)
        self.hit = np.empty(HIT_ROOM, dtype=np.int64)
        self.hit_d2 = np.empty(HIT_ROOM)
        self.hit2 = np.empty(HIT_ROOM, dtype=np.int64)
        self.hit2_d2 = np.empty(HIT_ROOM)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _bin(x, y, h, max_cells, cell, order, xs, ys, start):
    """Robots into cells of side h over their bounding box, column-major,
    in index order within each cell: order[s] is the robot in slot s, (xs, ys)
    its position, start[k] .. start[k + 1] the slots of cell k.  Returns
    (nx, ny), or (-1, -1) if more than max_cells cells would be needed."""
    nrob = len(x)
    xmin = x[0]
    xmax = x[0]
    ymin = y[0]
    ymax = y[0]
    for i in range(1, nrob):
        xmin = min(xmin, x[i])
        xmax = max(xmax, x[i])
        ymin = min(ymin, y[i])
        ymax = max(ymax, y[i])
    fx = (xmax - xmin) / h + 1.0
    fy = (ymax - ymin) / h + 1.0
    if not (fx * fy <= max_cells):  # also catches non-finite extents
        return -1, -1
    nx = int(fx)
    ny = int(fy)
    for k in range(nx * ny + 2):
        start[k] = 0
    for i in range(nrob):
        cx = min(int((x[i] - xmin) / h), nx - 1)
        cy = min(int((y[i] - ymin) / h), ny - 1)
        cell[i] = cx * ny + cy
        start[cell[i] + 2] += 1
    for k in range(nx * ny):
        start[k + 2] += start[k + 1]
    for i in range(nrob):  # start[k + 1] is the fill pointer of cell k meanwhile
        s = start[cell[i] + 1]
        order[s] = i
        xs[s] = x[i]
        ys[s] = y[i]
        start[cell[i] + 1] = s + 1
    return nx, ny


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _shell(start, cx, cy, nx, ny):
    """The slots of the half shell of cell (cx, cy) with cells of side >= the
    cutoff: up to ``top`` in its own column (the cell and the one above), and
    lo .. hi in the next column (the cells cy - 1 .. cy + 1)."""
    top = start[cx * ny + min(cy + 2, ny)]
    lo = 0
    hi = 0
    if cx + 1 < nx:
        q = (cx + 1) * ny
        lo = start[q + max(cy - 1, 0)]
        hi = start[q + min(cy + 2, ny)]
    return top, lo, hi


@njit(cache=True, nogil=True, error_model="numpy")
def bin_cells(x, y, cutoff, max_cells, cell, order, xs, ys, start, grid):
    """The sweep's cells (:func:`_bin`, side the cutoff and a hair more) into
    cell, order, xs, ys, start; grid = (nx, ny, stripes).  Returns False if
    more than max_cells cells would be needed (grid[0] = -1 then)."""
    grid[0] = -1
    if len(x) < 2:
        grid[0] = grid[1] = grid[2] = 0
        return True
    nx, ny = _bin(x, y, cutoff * (1.0 + 1e-9), max_cells, cell, order, xs, ys, start)
    if nx < 0:
        return False
    grid[0] = nx
    grid[1] = ny
    grid[2] = min(STRIPES, nx)
    return True


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _columns(q, nx, stripes):
    """The columns of stripe q: q nx // stripes .. (q + 1) nx // stripes."""
    return (q * nx) // stripes, ((q + 1) * nx) // stripes


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _pair_force(xi, yi, t, d2, xs, ys, g0, sigma_c, fx, fy):
    """The force g (p_s - p_t) of a pair at squared distance d2 on robot s at
    (xi, yi), subtracted from t's sum; returned for s's."""
    g = g0 * math.exp(-d2 / sigma_c)
    gx = g * (xi - xs[t])
    gy = g * (yi - ys[t])
    fx[t] -= gx
    fy[t] -= gy
    return gx, gy


@njit(cache=True, nogil=True, error_model="numpy")
def sweep_stripe(q, grid, cutoff, kc, sigma_c, xs, ys, start, accx, accy, hit, hit_d2, out):
    """The forces of the pairs whose first robot lies in stripe q (a band of
    cell columns, :func:`_columns`), summed into accx[q], accy[q] (slot-indexed)
    in the sweep's order: cells column by column, robots of a cell by slot;
    robot s against its candidates t (the later robots of its cell and the cell
    above, then the next column's cells below, level and above), each hit's
    force f = g (p_s - p_t) subtracted from t's sum as it comes and added to
    s's running sum, which joins s's own when s is done.  out[q] = (pairs,
    least squared distance).  Stripes touch disjoint accumulators: any thread
    may take any stripe, in any order, with the same sums."""
    nx, ny, stripes = grid[0], grid[1], grid[2]
    c0, c1 = _columns(q, nx, stripes)
    lo_slot = start[c0 * ny]
    hi_slot = start[min(c1 + 1, nx) * ny]  # the next column takes this stripe's forces too
    fx = accx[q]
    fy = accy[q]
    for t in range(lo_slot, hi_slot):
        fx[t] = 0.0
        fy[t] = 0.0
    cut2 = cutoff * cutoff
    g0 = -2.0 * kc / sigma_c
    room = len(hit)
    count = 0
    dmin = np.inf
    for cx in range(c0, c1):
        for cy in range(ny):
            k = cx * ny + cy
            if start[k] == start[k + 1]:
                continue
            top, lo, hi = _shell(start, cx, cy, nx, ny)
            for s in range(start[k], start[k + 1]):
                xi = xs[s]
                yi = ys[s]
                ax = 0.0
                ay = 0.0
                if top - s - 1 + hi - lo <= room:
                    # the hits first (no branch), then their forces
                    m = 0
                    for r in range(2):  # its own column's later robots, the next column's
                        for t in range(s + 1 if r == 0 else lo, top if r == 0 else hi):
                            dx = xi - xs[t]
                            dy = yi - ys[t]
                            d2 = dx * dx + dy * dy
                            hit[m] = t
                            hit_d2[m] = d2
                            m += d2 <= cut2
                    for u in range(m):
                        gx, gy = _pair_force(xi, yi, hit[u], hit_d2[u], xs, ys, g0, sigma_c,
                                             fx, fy)
                        ax += gx
                        ay += gy
                        dmin = min(dmin, hit_d2[u])
                    count += m
                else:  # a pile-up: the same sums in the same order, one by one
                    for r in range(2):
                        a = s + 1 if r == 0 else lo
                        b = top if r == 0 else hi
                        for t in range(a, b):
                            dx = xi - xs[t]
                            dy = yi - ys[t]
                            d2 = dx * dx + dy * dy
                            if d2 <= cut2:
                                gx, gy = _pair_force(xi, yi, t, d2, xs, ys, g0, sigma_c, fx,
                                                     fy)
                                ax += gx
                                ay += gy
                                dmin = min(dmin, d2)
                                count += 1
                fx[s] += ax
                fy[s] += ay
    out[q, 0] = count
    out[q, 1] = dmin


@njit(cache=True, nogil=True, error_model="numpy")
def finish_sweep(grid, alpha, order, start, accx, accy, out, uc, total):
    """uc = -alpha (the sums of the stripes) once every stripe is done: a robot
    in stripe q's first column adds stripe q - 1's sum to its own stripe's
    (the only robots two stripes reach).  total = (pairs, least squared
    distance) over the stripes."""
    nx, ny, stripes = grid[0], grid[1], grid[2]
    nrob = len(order)
    total[0] = 0.0
    total[1] = np.inf
    if nx <= 0:
        for i in range(nrob):
            uc[i, 0] = 0.0
            uc[i, 1] = 0.0
        return
    for q in range(stripes):
        total[0] += out[q, 0]
        total[1] = min(total[1], out[q, 1])
        c0, c1 = _columns(q, nx, stripes)
        first_end = start[min(c0 + 1, c1) * ny]
        for t in range(start[c0 * ny], start[c1 * ny]):
            sx = accx[q, t]
            sy = accy[q, t]
            if q > 0 and t < first_end:
                sx += accx[q - 1, t]
                sy += accy[q - 1, t]
            i = order[t]
            uc[i, 0] = -alpha * sx
            uc[i, 1] = -alpha * sy


def repulsion_sweep(x, y, cutoff, kc, sigma_c, alpha, uc, work: PairWork,
                    helper: Executor | None = None) -> bool:
    """uc of (17) over all pairs with dx^2 + dy^2 <= cutoff^2, in place: the
    cells (:func:`bin_cells`), the stripes (:func:`sweep_stripe`), the sums
    (:func:`finish_sweep`); work.total = (pairs, least squared distance, inf if
    none).  With a ``helper`` (the step loop's engine thread), from SHARE_FROM
    robots on, each stripe is taken by the first thread free for it: this one,
    and the helper once it is done with what it was given before (the
    engine's step); the sums do not depend on who took which.  Returns False,
    writing nothing, if the swarm's bounding box needs more than
    ``work.max_cells`` cells (then use
    :func:`colswarm.kernels.laws.accumulate_repulsion` over a KD-tree's pairs)."""
    w = work
    if not bin_cells(x, y, cutoff, w.max_cells, w.cell, w.order, w.xs, w.ys, w.start, w.grid):
        return False
    n = int(w.grid[2])
    args = (w.grid, cutoff, kc, sigma_c, w.xs, w.ys, w.start, w.accx, w.accy)
    claim = itertools.count()  # next() hands each stripe out once (under the GIL)

    def take(hit: np.ndarray, hit_d2: np.ndarray) -> None:
        while (q := next(claim)) < n:
            sweep_stripe(q, *args, hit, hit_d2, w.stripe_out)

    job = helper.submit(take, w.hit2, w.hit2_d2) \
        if helper is not None and n > 1 and w.n >= SHARE_FROM else None
    try:
        take(w.hit, w.hit_d2)
    finally:
        if job is not None and not job.cancel():  # it started: wait for its stripe
            job.result()
    finish_sweep(w.grid, alpha, w.order, w.start, w.accx, w.accy, w.stripe_out, uc, w.total)
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def pair_list(x, y, cutoff, max_cells, pi, pj, pd2):
    """The pairs (i, j), i < j, with dx^2 + dy^2 <= cutoff^2 (dx = x_i - x_j),
    in lexicographic order, and their squared distances, into pi, pj, pd2.
    Returns the number of pairs P, or -1 if the swarm needs more than
    ``max_cells`` cells.  The buffers need room for P + 1 entries; if they are
    shorter, only the count is right: call again with longer ones."""
    nrob = len(x)
    if nrob < 2:
        return 0
    cell = np.empty(nrob, dtype=np.int64)
    order = np.empty(nrob, dtype=np.int64)
    xs = np.empty(nrob)
    ys = np.empty(nrob)
    start = np.empty(max_cells + 2, dtype=np.int64)
    nx, ny = _bin(x, y, cutoff * (1.0 + 1e-9), max_cells, cell, order, xs, ys, start)
    if nx < 0:
        return -1
    cut2 = cutoff * cutoff
    last = len(pi) - 1
    count = 0
    for cx in range(nx):  # unordered first (si, sj, sd), no branch
        for cy in range(ny):
            k = cx * ny + cy
            top, lo, hi = _shell(start, cx, cy, nx, ny)
            for s in range(start[k], start[k + 1]):
                for r in range(2):
                    a = s + 1 if r == 0 else lo
                    b = top if r == 0 else hi
                    for t in range(a, b):
                        dx = xs[s] - xs[t]
                        dy = ys[s] - ys[t]
                        d2 = dx * dx + dy * dy
                        w = min(count, last)
                        pi[w] = min(order[s], order[t])
                        pj[w] = max(order[s], order[t])
                        pd2[w] = d2
                        count += d2 <= cut2
    if count > last:
        return count
    _sort_pairs(nrob, count, pi, pj, pd2)
    return count


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _counting_pass(nrob, count, by_j, ai, aj, ad, bi, bj, bd, row):
    """(ai, aj, ad) into (bi, bj, bd) in order of aj (by_j) or ai, stably."""
    for a in range(nrob + 1):
        row[a] = 0
    for k in range(count):
        row[(aj[k] if by_j else ai[k]) + 1] += 1
    for a in range(nrob):
        row[a + 1] += row[a]
    for k in range(count):
        a = aj[k] if by_j else ai[k]
        t = row[a]
        bi[t] = ai[k]
        bj[t] = aj[k]
        bd[t] = ad[k]
        row[a] = t + 1


@njit(cache=True, nogil=True, error_model="numpy")
def _sort_pairs(nrob, count, pi, pj, pd2):
    """The first ``count`` pairs (pi < pj) put in lexicographic order in place:
    a counting sort by pj, then a stable one by pi."""
    row = np.empty(nrob + 1, dtype=np.int64)
    ti = np.empty(count, dtype=np.int64)
    tj = np.empty(count, dtype=np.int64)
    td = np.empty(count)
    _counting_pass(nrob, count, True, pi, pj, pd2, ti, tj, td, row)
    _counting_pass(nrob, count, False, ti, tj, td, pi, pj, pd2, row)

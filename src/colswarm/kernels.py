"""Compiled kernels of the step loop (numba).

The numpy code of :mod:`colswarm.laws` and ``Controller(plain=True)`` is the
reference; these kernels compute the same quantities in one pass over the
robots each, with the same formulas in the same order of operations, so they
agree with it to rounding (on the development machine bit for bit; the
elementary functions exp and arccos may differ in the last bit elsewhere: the
tests hold the kernels to 1e-12 of the reference per step and whole runs to
1e-9).  Why compiled code: at 10,000 robots the numpy controller spends most
of its time making and gathering temporaries (pair lists, (N, c) arrays); the
loops below touch each robot's data once, which the 200 steps/s floor of the
step loop needs (colswarm bench --reference gives the ratio).

* :func:`formation` -- (13) over the grid's edges, with the weight laws (7),
  (19), (20), (21); also the edge vectors, lengths and weights.
* :func:`obstacles` -- detection (18) and the obstacle term (26) of the
  circular (22), angle-weighted (24) or elliptic (25) potential.
* :func:`repulsion_cells` -- (17) over the pairs within the cutoff, found
  exactly with a cell list (cells of half the cutoff and a hair more, a half
  shell, each pair once), put in lexicographic order and summed in the
  reference's order; :func:`accumulate_repulsion` is (17) over a given pair
  list, used when the swarm is too spread out for a dense cell grid.
* :func:`obstacles_rows`, :func:`formation_rows`, :func:`repulsion_touched`,
  :func:`merge_pairs` -- the same for a state where only a few robots moved
  (Controller.update, after the engine held back robots in contact).
* :func:`step_metrics` -- the row of metrics.csv (colswarm.metrics);
  :func:`contact_pairs` -- the engine's arbiters to contacts (World.contacts);
  :func:`combine`, :func:`same_and_finite` -- u of (9) and the loop's checks.

All kernels release the GIL (the engine steps in another thread meanwhile)
and are cached on disk by numba (compiled once per machine, about 15 s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: weight laws by code (the order of colswarm.laws.weights.WEIGHT_LAWS)
WEIGHT_CODES = {"7": 0, "19": 1, "20": 2, "21": 3}
#: obstacle potentials by code
POTENTIAL_CODES = {"circular": 0, "angle": 1, "elliptic": 2}

_FLOOR = 1e-12  # colswarm.laws.weights.DISTANCE_FLOOR (checked by the tests)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _weight(law: int, dist: float, d: float, rho: float, sigma: float, detecting: bool) -> float:
    if law == 0:  # (7)
        return 1.0 if dist <= rho else 0.0
    if law == 1:  # (19)
        return d / max(dist, _FLOOR)
    if law == 2:  # (20)
        ratio = d / max(dist, _FLOOR)
        a = ratio if dist <= rho else 0.0
        if detecting and ratio < sigma:
            a = 0.0
        return a
    return math.exp(-abs(dist - d))  # (21)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _edge(e, i, j, h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist, weights):
    """Edge e from robot i to robot j (i < j): p_i - p_j, its length and the
    weights of both directions (forward at e, reverse at h + e)."""
    hx = x[i] - x[j]
    hy = y[i] - y[j]
    dist = math.sqrt(hx * hx + hy * hy)
    edge_rel[e, 0] = hx
    edge_rel[e, 1] = hy
    edge_dist[e] = dist
    w = _weight(law, dist, d, rho, sigma, detecting[i])
    weights[e] = w
    # only (20) depends on the direction (ah of the source robot)
    weights[h + e] = _weight(law, dist, d, rho, sigma, detecting[j]) if law == 2 else w


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _edges_of(a, b, m, n, h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist,
              weights):
    """The back and right edges of robot (a, b)."""
    nb = (m - 1) * n
    i = a * n + b
    if a < m - 1:  # back edge (a, b) -> (a + 1, b)
        _edge(a * n + b, i, i + n, h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist,
              weights)
    if b < n - 1:  # right edge (a, b) -> (a, b + 1)
        _edge(nb + a * (n - 1) + b, i, i + 1, h, x, y, law, d, rho, sigma, detecting, edge_rel,
              edge_dist, weights)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _formation_sum(a, b, m, n, h, off, eps, edge_rel, weights, uf):
    """uf of robot (a, b): the sum over its neighbours in the order of
    Controller.scatter_edges: back, right (its forward edges), then front,
    left (the reverse edges into it)."""
    nb = (m - 1) * n
    i = a * n + b
    sx = 0.0
    sy = 0.0
    if a < m - 1:
        e = a * n + b
        w = weights[e]
        sx += w * (edge_rel[e, 0] - off[e, 0])
        sy += w * (edge_rel[e, 1] - off[e, 1])
    if b < n - 1:
        e = nb + a * (n - 1) + b
        w = weights[e]
        sx += w * (edge_rel[e, 0] - off[e, 0])
        sy += w * (edge_rel[e, 1] - off[e, 1])
    if a > 0:
        e = (a - 1) * n + b
        w = weights[h + e]
        sx += w * (-edge_rel[e, 0] - (-off[e, 0]))
        sy += w * (-edge_rel[e, 1] - (-off[e, 1]))
    if b > 0:
        e = nb + a * (n - 1) + b - 1
        w = weights[h + e]
        sx += w * (-edge_rel[e, 0] - (-off[e, 0]))
        sy += w * (-edge_rel[e, 1] - (-off[e, 1]))
    uf[i, 0] = -eps * sx
    uf[i, 1] = -eps * sy


@njit(cache=True, nogil=True, error_model="numpy")
def formation(x, y, m, n, off, law, d, rho, sigma, detecting, eps, edge_rel, edge_dist,
              weights, uf):
    """uf of (13) for an m x n grid (robot i = a n + b), in place.

    ``off`` (H, 2) are the desired offsets d_j of the undirected edges (src <
    dst) in the order of ``Grid.edges`` (back edges, then right edges); the
    reverse edge's offset is their negation.  Writes edge_rel (H, 2) = p_src -
    p_dst, edge_dist (H,), weights (2H,) a_ij of the directed edges (forward
    half, then reverse half) and uf (N, 2)."""
    h = len(edge_dist)
    nb = (m - 1) * n
    for e in range(nb):  # back edges (a, b) -> (a + 1, b): e = i = a n + b
        _edge(e, e, e + n, h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist, weights)
    for a in range(m):  # right edges (a, b) -> (a, b + 1)
        for b in range(n - 1):
            i = a * n + b
            _edge(nb + a * (n - 1) + b, i, i + 1, h, x, y, law, d, rho, sigma, detecting,
                  edge_rel, edge_dist, weights)
    for a in range(m):
        for b in range(n):
            _formation_sum(a, b, m, n, h, off, eps, edge_rel, weights, uf)


@njit(cache=True, nogil=True, error_model="numpy")
def formation_rows(rows, x, y, m, n, off, law, d, rho, sigma, detecting, eps, edge_rel,
                   edge_dist, weights, uf):
    """:func:`formation` where only the robots ``rows`` moved (or changed ah):
    their edges and the sums of their neighbours and themselves, in place."""
    h = len(edge_dist)
    for i in rows:
        a, b = i // n, i % n
        _edges_of(a, b, m, n, h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist,
                  weights)
        if a > 0:  # the front neighbour's back edge
            _edges_of(a - 1, b, m, n, h, x, y, law, d, rho, sigma, detecting, edge_rel,
                      edge_dist, weights)
        if b > 0:  # the left neighbour's right edge
            _edges_of(a, b - 1, m, n, h, x, y, law, d, rho, sigma, detecting, edge_rel,
                      edge_dist, weights)
    for i in rows:
        a, b = i // n, i % n
        _formation_sum(a, b, m, n, h, off, eps, edge_rel, weights, uf)
        if a > 0:
            _formation_sum(a - 1, b, m, n, h, off, eps, edge_rel, weights, uf)
        if a < m - 1:
            _formation_sum(a + 1, b, m, n, h, off, eps, edge_rel, weights, uf)
        if b > 0:
            _formation_sum(a, b - 1, m, n, h, off, eps, edge_rel, weights, uf)
        if b < n - 1:
            _formation_sum(a, b + 1, m, n, h, off, eps, edge_rel, weights, uf)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _obstacle_row(i, x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky,
                  alpha, diff, dist, detected, detecting, uo):
    c = len(R)
    near = False
    for ll in range(c):
        dx = x[i] - po[ll, 0]
        dy = y[i] - po[ll, 1]
        s = math.sqrt(dx * dx + dy * dy)
        diff[i, ll, 0] = dx
        diff[i, ll, 1] = dy
        dist[i, ll] = s
        det = s - r - R[ll] <= D
        detected[i, ll] = det
        near = near or det
    detecting[i] = near
    gx = 0.0
    gy = 0.0
    if near:
        for ll in range(c):
            if not detected[i, ll]:
                # strength 0: the reference adds a zero term here
                continue
            dx = diff[i, ll, 0]
            dy = diff[i, ll, 1]
            s = dist[i, ll]
            strength = ko[ll] * 1.0
            wx = sigma_o[ll]
            wy = sigma_o[ll]
            if potential != 0:
                cos = -dx / max(s, _FLOOR)
                theta = math.acos(min(max(cos, -1.0), 1.0))
                active = theta >= 0.0 and theta < theta_s
                strength = strength * (cw * math.exp(-cs * theta) + c0 if active else 0.0)
                if potential == 2:
                    gap = abs(theta_s - theta)
                    sxx = (kx / r) * R[ll] * gap
                    syy = (ky / r) * R[ll] / max(s, _FLOOR) - gap
                    wx = wx + (sxx if active else 0.0)
                    wy = wy + (syy if active else 0.0)
            if strength == 0.0:  # potentials._safe_widths
                wx = 1.0
                wy = 1.0
            v = strength * math.exp(-(dx * dx / wx + dy * dy / wy))
            tx = -2.0 * v * dx / wx
            ty = -2.0 * v * dy / wy
            gx += tx
            gy += ty
        uo[i, 0] = -alpha * gx
        uo[i, 1] = -alpha * gy
    else:
        uo[i, 0] = 0.0
        uo[i, 1] = 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def obstacles(x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky, alpha,
              diff, dist, detected, detecting, uo):
    """Detection (18) and uo of (26), in place.  Writes diff (N, c, 2) = p_i -
    p_o, dist (N, c), detected (N, c), detecting (N,) and uo (N, 2) (zero for
    robots that detect no obstacle)."""
    for i in range(len(x)):
        _obstacle_row(i, x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky,
                      alpha, diff, dist, detected, detecting, uo)


@njit(cache=True, nogil=True, error_model="numpy")
def obstacles_rows(rows, x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx,
                   ky, alpha, diff, dist, detected, detecting, uo):
    """:func:`obstacles` for the robots ``rows`` only, in place."""
    for i in rows:
        _obstacle_row(i, x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky,
                      alpha, diff, dist, detected, detecting, uo)


class PairWork:
    """Scratch arrays of :func:`repulsion_cells` for N robots, kept between calls
    (fresh multi-megabyte arrays at every step cost page faults: ~2.5 ms per
    step at 40,000 robots).  ``cap`` is the room for pairs (grown on demand).

    After a call it also holds what Controller.update starts from: the cell
    list (``meta`` = xmin, ymin, cell size, nx, ny, valid; ``order``,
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
        self.meta = np.zeros(6)
        self.count = 0
        self.resize(cap)

    def resize(self, cap: int) -> None:
        self.cap = cap
        self.pi = np.empty(cap, dtype=np.int64)
        self.pj = np.empty(cap, dtype=np.int64)
        self.pd2 = np.empty(cap)
        self.sj = np.empty(cap, dtype=np.int64)
        self.sd = np.empty(cap)
        self.meta[5] = 0.0  # no pair list to update

    def args(self) -> tuple:
        return (self.max_cells, self.pi, self.pj, self.pd2, self.meta,
                self.cell, self.order, self.xs, self.ys, self.start, self.row, self.sj, self.sd,
                self.first, self.second)


@njit(cache=True, nogil=True, error_model="numpy")
def repulsion_cells(x, y, cutoff, kc, sigma_c, alpha, uc, max_cells, pi, pj, pd2, meta, cell, order, xs, ys, start, row, sj, sd, first, second):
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
    meta[5] = 0.0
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
    # candidate is written and kept (count advanced) if within the cutoff: no
    # branch.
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
                        pi[w] = i
                        pj[w] = order[t]
                        pd2[w] = d2
                        count += d2 <= cut2
    if count > last:
        return count
    _sort_pairs(nrob, count, pi, pj, pd2, row, sj, sd)
    accumulate_repulsion(x, y, pi[:count], pj[:count], pd2[:count], kc, sigma_c, alpha, uc,
                         first, second)
    meta[0] = xmin
    meta[1] = ymin
    meta[2] = h
    meta[3] = nx
    meta[4] = ny
    meta[5] = 1.0
    return count


@njit(cache=True, nogil=True, error_model="numpy")
def moved_rows(px, py, q):
    """Indices of the robots whose positions q (N, 2) differ from (px, py)."""
    m = 0
    for i in range(len(q)):
        m += px[i] != q[i, 0] or py[i] != q[i, 1]
    rows = np.empty(m, dtype=np.int64)
    m = 0
    for i in range(len(q)):
        if px[i] != q[i, 0] or py[i] != q[i, 1]:
            rows[m] = i
            m += 1
    return rows


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _keep_if_near(j, xc, yc, x, y, cut2, nb, nd, k):
    """Append robot j to (nb, nd) if within the cutoff of (xc, yc); the new
    count, or -1 if the buffers are full."""
    dx = xc - x[j]
    dy = yc - y[j]
    d2 = dx * dx + dy * dy
    if d2 > cut2:
        return k
    if k == len(nb):
        return -1
    nb[k] = j
    nd[k] = d2
    return k + 1


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _window_pairs(c, xc, yc, x, y, moved, rows, cut2, meta, order, start, nb, nd):
    """The robots within the cutoff of the point (xc, yc) (robot c there, left
    out): the unmoved ones from the cell list, the moved ones directly.
    Writes their indices into nb and squared distances into nd; returns how
    many (-1 if more than fit)."""
    xmin = meta[0]
    ymin = meta[1]
    h = meta[2]
    nx = int(meta[3])
    ny = int(meta[4])
    fx = (xc - xmin) / h
    fy = (yc - ymin) / h
    k = 0
    if abs(fx) < 1e15 and abs(fy) < 1e15:
        cx = math.floor(fx)  # an int in numba, as in Python
        cy = math.floor(fy)
        ylo = max(cy - 2, 0)
        yhi = min(cy + 2, ny - 1)
        if ylo <= yhi:
            for qx in range(max(cx - 2, 0), min(cx + 2, nx - 1) + 1):
                for t in range(start[qx * ny + ylo], start[qx * ny + yhi + 1]):
                    j = order[t]
                    if not moved[j] and j != c:
                        k = _keep_if_near(j, xc, yc, x, y, cut2, nb, nd, k)
                        if k < 0:
                            return -1
    for j in rows:
        if j != c:
            k = _keep_if_near(j, xc, yc, x, y, cut2, nb, nd, k)
            if k < 0:
                return -1
    return k


@njit(cache=True, nogil=True, error_model="numpy")
def repulsion_touched(x, y, px, py, rows, cutoff, kc, sigma_c, alpha, uc, meta, order, start):
    """uc at positions (x, y) that differ from the last call's (px, py), whose
    cell list is given and whose uc is in ``uc``, only for the robots
    ``rows``: the uc of every robot that gains or loses a pair (the moved ones
    and their partners before and after) is summed again over its pairs in
    the order of the full call (by partner index: as first member, then as
    second), in place, so that uc equals the full call's bit for bit.
    Returns False if this cannot be done (then call repulsion_cells)."""
    nrob = len(x)
    if meta[5] != 1.0:
        return False
    moved = np.zeros(nrob, dtype=np.bool_)
    for c in rows:
        moved[c] = True
    cut2 = cutoff * cutoff
    nb = np.empty(512, dtype=np.int64)
    nd = np.empty(512)
    touched = moved.copy()
    for c in rows:  # partners before (old positions) and after (new positions)
        for xc, yc in ((px[c], py[c]), (x[c], y[c])):
            k = _window_pairs(c, xc, yc, x, y, moved, rows, cut2, meta, order, start, nb, nd)
            if k < 0:
                return False
            for t in range(k):
                touched[nb[t]] = True
    g0 = -2.0 * kc / sigma_c
    for i in range(nrob):
        if not touched[i]:
            continue
        k = _window_pairs(i, x[i], y[i], x, y, moved, rows, cut2, meta, order, start, nb, nd)
        if k < 0:
            return False
        for t in range(1, k):  # by partner index (insertion sort: a few entries)
            vj = nb[t]
            vd = nd[t]
            q = t - 1
            while q >= 0 and nb[q] > vj:
                nb[q + 1] = nb[q]
                nd[q + 1] = nd[q]
                q -= 1
            nb[q + 1] = vj
            nd[q + 1] = vd
        fx = 0.0
        fy = 0.0
        sx = 0.0
        sy = 0.0
        for t in range(k):  # i as first member: pairs (i, j), j > i, by j ...
            j = nb[t]
            if j > i:
                g = g0 * math.exp(-nd[t] / sigma_c)
                fx += g * (x[i] - x[j])
                fy += g * (y[i] - y[j])
        for t in range(k):  # ... and as second member: pairs (j, i), j < i, by j
            j = nb[t]
            if j < i:
                g = g0 * math.exp(-nd[t] / sigma_c)
                sx += g * (x[j] - x[i])
                sy += g * (y[j] - y[i])
        uc[i, 0] = -alpha * (fx - sx)
        uc[i, 1] = -alpha * (fy - sy)
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def merge_pairs(x, y, rows, cutoff, count, pi, pj, old_dist, meta, order, start):
    """The pair list (lexicographic) and distances at positions (x, y) that
    differ from the last call's only for the robots ``rows``, from that call's
    pair list (count, pi, pj, its distances old_dist) and cell list: its pairs
    of unmoved robots kept, those of the moved robots found again.  The same
    list as a full call's.  Returns (P, pairs (P', 2), distances (P',)), P = -1
    if a robot has too many neighbours for the search buffer."""
    nrob = len(x)
    none = np.empty((0, 2), dtype=np.int64)
    moved = np.zeros(nrob, dtype=np.bool_)
    for c in rows:
        moved[c] = True
    cut2 = cutoff * cutoff
    nb = np.empty(512, dtype=np.int64)
    nd = np.empty(512)
    room = 64 * len(rows) + 64
    key = np.empty(room, dtype=np.int64)
    kd2 = np.empty(room)
    m = 0
    for c in rows:
        k = _window_pairs(c, x[c], y[c], x, y, moved, rows, cut2, meta, order, start, nb, nd)
        if k < 0:
            return -1, none, np.empty(0)
        for t in range(k):
            j = nb[t]
            if moved[j] and j < c:  # a pair of two moved robots: found from both
                continue
            if m == room:
                return -1, none, np.empty(0)
            key[m] = min(c, j) * nrob + max(c, j)
            kd2[m] = nd[t]
            m += 1
    srt = np.argsort(key[:m])
    pairs = np.empty((count + m, 2), dtype=np.int64)
    dist = np.empty(count + m)
    out = 0
    k = 0
    t = 0
    while k < count or t < m:
        if k < count and (moved[pi[k]] or moved[pj[k]]):
            k += 1
            continue
        if t >= m or (k < count and pi[k] * nrob + pj[k] < key[srt[t]]):
            pairs[out, 0] = pi[k]
            pairs[out, 1] = pj[k]
            dist[out] = old_dist[k]
            k += 1
        else:
            q = srt[t]
            pairs[out, 0] = key[q] // nrob
            pairs[out, 1] = key[q] % nrob
            dist[out] = math.sqrt(kd2[q])
            t += 1
        out += 1
    return out, pairs, dist


@njit(cache=True, nogil=True, error_model="numpy")
def _sort_pairs(nrob, count, pi, pj, pd2, row, sj, sd):
    """Put the first ``count`` pairs in lexicographic order (i < j, by i, then
    by j), in place: a counting sort by i and an insertion sort of each row
    (a few entries).  row (N + 1), sj, sd (count) are scratch."""
    for a in range(nrob + 1):
        row[a] = 0
    for k in range(count):
        row[min(pi[k], pj[k]) + 1] += 1
    for a in range(nrob):
        row[a + 1] += row[a]
    for k in range(count):  # row[a] advances to the end of row a - 1 ...
        a = min(pi[k], pj[k])
        t = row[a]
        sj[t] = max(pi[k], pj[k])
        sd[t] = pd2[k]
        row[a] = t + 1
    lo = 0
    for a in range(nrob):  # ... so row a is lo .. row[a]
        hi = row[a]
        for t in range(lo + 1, hi):
            vj = sj[t]
            vd = sd[t]
            q = t - 1
            while q >= lo and sj[q] > vj:
                sj[q + 1] = sj[q]
                sd[q + 1] = sd[q]
                q -= 1
            sj[q + 1] = vj
            sd[q + 1] = vd
        for t in range(lo, hi):
            pi[t] = a
            pj[t] = sj[t]
            pd2[t] = sd[t]
        lo = hi


@njit(cache=True, nogil=True, error_model="numpy")
def accumulate_repulsion(x, y, pi, pj, pd2, kc, sigma_c, alpha, uc, first, second):
    """uc = -alpha grad Vc of (17) over the pairs (i, j) given, with the
    reference's order of operations (potentials.repulsion_gradient): per robot,
    the sum over its pairs as first member minus the sum over its pairs as
    second member, each in the order of the list.  first, second (N, 2) are
    scratch."""
    nrob = len(x)
    for i in range(nrob):
        first[i, 0] = 0.0
        first[i, 1] = 0.0
        second[i, 0] = 0.0
        second[i, 1] = 0.0
    g0 = -2.0 * kc / sigma_c
    for k in range(len(pi)):
        a = pi[k]
        b = pj[k]
        dx = x[a] - x[b]
        dy = y[a] - y[b]
        g = g0 * math.exp(-pd2[k] / sigma_c)
        fx = g * dx
        fy = g * dy
        first[a, 0] += fx
        first[a, 1] += fy
        second[b, 0] += fx
        second[b, 1] += fy
    for i in range(nrob):
        uc[i, 0] = -alpha * (first[i, 0] - second[i, 0])
        uc[i, 1] = -alpha * (first[i, 1] - second[i, 1])


#: slots of the array filled by :func:`step_metrics`
METRIC_SLOTS = ("formation_error_mean", "formation_error_max", "min_obstacle_clearance", "Vg",
                "head_x_mean", "step_max", "engine_correction_max", "engine_corrections",
                "x_min", "near_obstacle", "oscillation_near", "new_reversals", "ever_near",
                "stagnating")


@njit(cache=True, nogil=True, error_model="numpy")
def step_metrics(x, y, edge_rel, off, dist, R, r, detected, detecting, pox, xg, kg, files,
                 has_prev, prev_p, prev_u, has_prev_dp, prev_dp, d, deadband, speed,
                 stall_steps, lat_sign, ever_near, stall, dp, out):
    """The row of colswarm.metrics for state p = (x, y), in one pass per array
    (the numpy reference is ``MetricsRecorder(plain=True)``).  Updates the
    trackers lat_sign, ever_near, stall in place, writes dp = p - prev_p when
    ``has_prev`` and the values named by METRIC_SLOTS into ``out``."""
    n = len(x)
    c = len(R)
    h = len(edge_rel)
    # formation error over the undirected edges
    s = 0.0
    emax = 0.0
    for e in range(h):
        ex = edge_rel[e, 0] - off[e, 0]
        ey = edge_rel[e, 1] - off[e, 1]
        v = math.sqrt(ex * ex + ey * ey)
        s += v
        emax = max(emax, v)
    out[0] = s / h if h else 0.0
    out[1] = emax
    # clearance
    cmin = np.inf
    for i in range(n):
        for ll in range(c):
            cmin = min(cmin, dist[i, ll] - r - R[ll])
    out[2] = cmin if c else np.nan
    # target potential, head, x_min, near
    vg = 0.0
    xmin = np.inf
    near_count = 0
    for i in range(n):
        t = x[i] - xg[i]
        vg += kg * (t * t)
        xmin = min(xmin, x[i])
        near_count += detecting[i]
    out[3] = vg
    hs = 0.0
    for i in range(files):
        hs += x[i]
    out[4] = hs / files
    out[8] = xmin
    out[9] = near_count
    smax2 = 0.0
    cmax2 = 0.0
    ncorr = 0
    osc = 0.0
    flips = 0
    tol2 = (1e-9 * d) ** 2
    if has_prev:
        for i in range(n):
            dx = x[i] - prev_p[i, 0]
            dy = y[i] - prev_p[i, 1]
            dp[i, 0] = dx
            dp[i, 1] = dy
            smax2 = max(smax2, dx * dx + dy * dy)
            cx = dx - prev_u[i, 0]
            cy = dy - prev_u[i, 1]
            c2 = cx * cx + cy * cy
            cmax2 = max(cmax2, c2)
            ncorr += c2 > tol2
            near = detecting[i]
            if has_prev_dp and near:
                ox = dx - prev_dp[i, 0]
                oy = dy - prev_dp[i, 1]
                osc += math.sqrt(ox * ox + oy * oy)
            # lateral reversals while near an obstacle
            sign = 1 if dy > deadband * d else (-1 if dy < -deadband * d else 0)
            if near and sign != 0 and lat_sign[i] != 0 and sign != lat_sign[i]:
                flips += 1
            if sign != 0:
                lat_sign[i] = sign
            # stalls in front of an obstacle that the robot detects
            if c:
                behind = False
                for ll in range(c):
                    behind = behind or (x[i] < pox[ll] and detected[i, ll])
                stall[i] = stall[i] + 1 if behind and dx < speed * d else 0
    out[5] = math.sqrt(smax2)
    out[6] = math.sqrt(cmax2)
    out[7] = ncorr
    out[10] = osc / near_count if (has_prev and has_prev_dp and near_count) else 0.0
    out[11] = flips
    ever = 0
    stagnating = 0
    for i in range(n):
        ever_near[i] = ever_near[i] or detecting[i]
        ever += ever_near[i]
        stagnating += stall[i] >= stall_steps
    out[12] = ever
    out[13] = stagnating


@njit(cache=True, nogil=True, error_model="numpy")
def combine(uf, ug, uc, uo, bound, u):
    """u = uf + ug + uc + uo of (9) (summed in that order, as Control.u), in
    place; True if every |u_i| is finite and at most ``bound``."""
    ok = True
    for i in range(len(u)):
        ux = uf[i, 0] + ug[i, 0] + uc[i, 0] + uo[i, 0]
        uy = uf[i, 1] + ug[i, 1] + uc[i, 1] + uo[i, 1]
        u[i, 0] = ux
        u[i, 1] = uy
        ok = ok and math.sqrt(ux * ux + uy * uy) <= bound  # False for nan too
    return ok


@njit(cache=True, nogil=True, error_model="numpy")
def same_and_finite(a, b):
    """(a == b everywhere, b finite everywhere) for two (N, 2) arrays."""
    same = True
    finite = True
    for i in range(len(a)):
        for j in range(2):
            same = same and a[i, j] == b[i, j]
            finite = finite and math.isfinite(b[i, j])
    return same, finite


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

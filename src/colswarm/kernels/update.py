"""The incremental update: the controller at a state where only a few robots
moved (Controller.update, after the engine held back robots in contact).

* :func:`moved_rows` -- which robots moved;
* :func:`obstacles_rows`, :func:`formation_rows` -- kernels.laws' obstacles
  and formation for those robots and their grid neighbours only;
* :func:`repulsion_touched` -- (17) again for every robot that gains or loses
  a pair, bit for bit the full call's, from the last call's cell list;
* :func:`merge_pairs` -- the new pair list from the last one.

A few robots' neighbours are searched in the last full call's cell list
(:func:`_window_pairs`, at most codes.WINDOW_ROOM per robot).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .codes import META_CELL, META_NX, META_NY, META_VALID, META_XMIN, META_YMIN, WINDOW_ROOM
from .laws import _edges_of, _formation_sum, _obstacle_row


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


@njit(cache=True, nogil=True, error_model="numpy")
def obstacles_rows(rows, x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx,
                   ky, alpha, diff, dist, detected, detecting, uo):
    """:func:`obstacles` for the robots ``rows`` only, in place."""
    for i in rows:
        _obstacle_row(i, x, y, po, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky,
                      alpha, diff, dist, detected, detecting, uo)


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
    xmin = meta[META_XMIN]
    ymin = meta[META_YMIN]
    h = meta[META_CELL]
    nx = int(meta[META_NX])
    ny = int(meta[META_NY])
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
    if meta[META_VALID] != 1.0:
        return False
    moved = np.zeros(nrob, dtype=np.bool_)
    for c in rows:
        moved[c] = True
    cut2 = cutoff * cutoff
    nb = np.empty(WINDOW_ROOM, dtype=np.int64)
    nd = np.empty(WINDOW_ROOM)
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
    nb = np.empty(WINDOW_ROOM, dtype=np.int64)
    nd = np.empty(WINDOW_ROOM)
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

"""The incremental update: the controller at a state where only a few robots
moved (Controller.update, after the engine held back robots in contact).

* :func:`moved_rows` -- which robots moved;
* :func:`obstacles_rows`, :func:`formation_rows` -- kernels.laws' obstacles
  and formation for those robots and their grid neighbours only;

The robot-robot term (17) is summed afresh over all robots
(kernels.cells.repulsion_sweep): its order of summation follows the cells of
the positions, so that the update equals a full call bit for bit.
"""
from __future__ import annotations

import numpy as np
from numba import njit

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

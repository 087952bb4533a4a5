"""The formation term (13) over any formation graph (colswarm.scene.formation):
links (la, lb) and the per-robot CSR of the directed edges leaving each robot.

The layout is the grid kernel's (kernels.laws.formation): edge_rel (H, 2) =
p_la - p_lb and edge_dist (H,) per link, weights (2H,) per directed edge
(the links forward, then reversed: edge e < H runs la -> lb, edge H + e runs
lb -> la), and robot i's sum runs over start[i]:start[i + 1] of ``inc`` in
that order.  With the grid's links and CSR (back, right, front, left) the
sums are the grid kernel's bit for bit (tests/scene/test_formation.py).

* :func:`graph_formation` -- uf of (13) for every robot;
* :func:`graph_formation_rows` -- the same where only the robots ``rows``
  moved (Controller.update).
"""
from __future__ import annotations

from numba import njit

from .laws import _edge


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _graph_sum(i, h, start, inc, off, eps, edge_rel, weights, uf):
    """uf of robot i: the sum over its directed edges in CSR order."""
    sx = 0.0
    sy = 0.0
    for t in range(start[i], start[i + 1]):
        e = inc[t]
        w = weights[e]
        if e < h:  # i = la: p_i - p_j = edge_rel
            sx += w * (edge_rel[e, 0] - off[e, 0])
            sy += w * (edge_rel[e, 1] - off[e, 1])
        else:  # i = lb: the reverse of link e - h
            k = e - h
            sx += w * (-edge_rel[k, 0] - (-off[k, 0]))
            sy += w * (-edge_rel[k, 1] - (-off[k, 1]))
    uf[i, 0] = -eps * sx
    uf[i, 1] = -eps * sy


@njit(cache=True, nogil=True, error_model="numpy")
def graph_formation(x, y, la, lb, start, inc, off, law, d, rho, sigma, detecting, eps,
                    edge_rel, edge_dist, weights, uf):
    """uf of (13) over the links (la, lb) (H,) and the CSR (start, inc), in
    place.  ``off`` (H, 2) are the links' desired offsets q_la - q_lb (the
    reverse edge's is their negation).  Writes edge_rel, edge_dist, weights
    (2H,) a_ij (the weight of (20) by ah of each edge's source) and uf (N, 2)."""
    h = len(edge_dist)
    for k in range(h):
        _edge(k, la[k], lb[k], h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist,
              weights)
    for i in range(len(x)):
        _graph_sum(i, h, start, inc, off, eps, edge_rel, weights, uf)


@njit(cache=True, nogil=True, error_model="numpy")
def graph_formation_rows(rows, x, y, la, lb, start, inc, off, law, d, rho, sigma, detecting,
                         eps, edge_rel, edge_dist, weights, uf):
    """:func:`graph_formation` where only the robots ``rows`` moved (or changed
    ah): the links at them, and the sums of them and their neighbours, in
    place."""
    h = len(edge_dist)
    for i in rows:
        for t in range(start[i], start[i + 1]):
            e = inc[t]
            k = e if e < h else e - h
            _edge(k, la[k], lb[k], h, x, y, law, d, rho, sigma, detecting, edge_rel, edge_dist,
                  weights)
    for i in rows:
        _graph_sum(i, h, start, inc, off, eps, edge_rel, weights, uf)
        for t in range(start[i], start[i + 1]):
            e = inc[t]
            j = lb[e] if e < h else la[e - h]
            _graph_sum(j, h, start, inc, off, eps, edge_rel, weights, uf)

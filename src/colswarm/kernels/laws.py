"""The laws of (9) in compiled form, one pass over the robots each: the
formation term (13) with the weight laws (7), (19), (20), (21), the obstacle
term (26) with detection (18), the repulsion (17) over a given pair list, and
u = uf + ug + uc + uo with the loop's checks.

* :func:`formation` -- (13) over the grid's edges; also the edge vectors,
  lengths and weights.  The grid's specialised fast path (its m x n
  arithmetic); any other formation graph runs colswarm.kernels.graph, which
  gives a grid the same numbers bit for bit.
* :func:`obstacles` -- detection (18) and (26) of the circular (22),
  angle-weighted (24) or elliptic (25) potential.
* :func:`accumulate_repulsion` -- (17) over the pairs given, in the
  reference's order of operations.
* :func:`target` -- (15).
* :func:`predict` -- where the engine puts a robot that meets no contact.
* :func:`combine`, :func:`same_and_finite` -- u of (9) and the loop's checks.

The helpers ``_edge``, ``_edges_of``, ``_formation_sum``, ``_obstacle_row``
are shared with the row-wise versions of colswarm.kernels.update.
"""
from __future__ import annotations

import math

from numba import njit

from .codes import (
    FLOOR,
    POTENTIAL_CIRCULAR,
    POTENTIAL_ELLIPTIC,
    WEIGHT_DISCONNECT,
    WEIGHT_EXPONENTIAL,
    WEIGHT_GATED,
    WEIGHT_GIVEN,
    WEIGHT_INVERSE,
    WEIGHT_THRESHOLD,
)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _weight(law: int, dist: float, d: float, rho: float, sigma: float, detecting: bool) -> float:
    if law >= WEIGHT_GATED:  # (19), (21) gated by rho (codes.weight_code)
        if not dist <= rho:
            return 0.0
        law -= WEIGHT_GATED
    if law == WEIGHT_THRESHOLD:  # (7)
        return 1.0 if dist <= rho else 0.0
    if law == WEIGHT_INVERSE:  # (19)
        return d / max(dist, FLOOR)
    if law == WEIGHT_DISCONNECT:  # (20)
        ratio = d / max(dist, FLOOR)
        a = ratio if dist <= rho else 0.0
        if detecting and ratio < sigma:
            a = 0.0
        return a
    if law == WEIGHT_EXPONENTIAL:  # (21)
        return math.exp(-abs(dist - d))
    return math.nan  # a code with no branch here: the divergence check stops the run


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
    if law == WEIGHT_GIVEN:  # a user law's weights, filled by the caller
        return
    w = _weight(law, dist, d, rho, sigma, detecting[i])
    weights[e] = w
    # only (20) depends on the direction (ah of the source robot)
    weights[h + e] = _weight(law, dist, d, rho, sigma, detecting[j]) if law == WEIGHT_DISCONNECT else w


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
            if potential != POTENTIAL_CIRCULAR:
                cos = -dx / max(s, FLOOR)
                theta = math.acos(min(max(cos, -1.0), 1.0))
                active = theta >= 0.0 and theta < theta_s
                strength = strength * (cw * math.exp(-cs * theta) + c0 if active else 0.0)
                if potential == POTENTIAL_ELLIPTIC:
                    gap = abs(theta_s - theta)
                    sxx = (kx / r) * R[ll] * gap
                    syy = (ky / r) * R[ll] / max(s, FLOOR) - gap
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


@njit(cache=True, nogil=True, error_model="numpy")
def target(x, xg, two_kg, minus_alpha, ug):
    """ug of (15), in place: ug_i = -alpha grad Vg_i = (-alpha (2 kg (x_i -
    xg_i)), -alpha 0), the numpy reference's operations in its order
    (-c.alpha * potentials.target_gradient: the same bits, 0.25 ms less at
    10,000 robots); ``two_kg`` = 2.0 * kg and ``minus_alpha`` = -alpha as the
    caller's Python floats give them."""
    if len(xg) != len(x) or len(ug) != len(x):
        raise ValueError("target: x, xg and ug need one row per robot")
    for i in range(len(x)):
        ug[i, 0] = minus_alpha * (two_kg * (x[i] - xg[i]))
        ug[i, 1] = minus_alpha * 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def predict(p, u, dt, h, substeps, q):
    """q = where the engine puts robots that meet no contact (World.predict), in
    place: v = u / dt, then q = q + v * h once per substep from q = p -- the
    numpy expression's operations in its order (the same bits)."""
    if len(u) != len(p) or len(q) != len(p):
        raise ValueError("predict: p, u and q need one row per robot")
    for i in range(len(p)):
        for k in range(2):
            v = u[i, k] / dt
            a = p[i, k]
            for _ in range(substeps):
                a = a + v * h
            q[i, k] = a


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

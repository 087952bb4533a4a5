"""The obstacle laws for scenes with segment, polygon or polyline obstacles (colswarm.scene.shapes):
detection (18) and uo of (26) with r = p - c(p), c(p) the nearest point of the
core, and the gradient projected by J = dr/dp.  A scene of circles only never
calls these: it runs kernels.laws.obstacles, whose arithmetic is the paper's.

* :func:`obstacles_shaped`, :func:`obstacles_shaped_rows` -- as
  kernels.laws.obstacles / kernels.update.obstacles_rows, also writing which
  pairs are beside a face (J = n n^T with n = r / |r|; else J = I).
* :func:`contacts_shaped` -- which robot-obstacle pairs of the engine's
  arbiters overlap: signed distance to the core < r + R.

The cores are flat arrays: obstacle l has the vertices ``verts[start[l]:
start[l + 1]]`` relative to its reference point po[l] (none: a circle, 2: a
segment, >= 3: a counter-clockwise convex polygon or a polyline), and
``edges[k]`` = (u_x, u_y, length) of the edge from vertex k to the next one
(precomputed by shapes.Cores: no square root or division per robot on a face).
A polygon's last edge closes it (length > 0); an open chain's last row is
zeros (a segment's, a polyline's): that row tells a polyline from a polygon,
so the tables and the kernels' arguments are those of the other kinds.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .codes import FLOOR, POTENTIAL_CIRCULAR, POTENTIAL_ELLIPTIC


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _segment(px, py, ax, ay, ux, uy, length):
    """(rx, ry, s, nx, ny) of p to the segment from a along the unit vector u over
    ``length``: n the face normal on p's side, (0, 0) in an end point's region
    (J = I)."""
    wx = px - ax
    wy = py - ay
    t = wx * ux + wy * uy
    if t <= 0.0:
        return wx, wy, math.sqrt(wx * wx + wy * wy), 0.0, 0.0
    if t >= length:
        rx = wx - length * ux
        ry = wy - length * uy
        return rx, ry, math.sqrt(rx * rx + ry * ry), 0.0, 0.0
    h = wx * uy - wy * ux  # along n = (u_y, -u_x), the outward normal of a ccw edge
    if h < 0.0:
        return h * uy, -h * ux, -h, -uy, ux
    return h * uy, -h * ux, h, uy, -ux


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _chain(px, py, ox, oy, verts, edges, a, b):
    """(rx, ry, s, nx, ny) of p to the open chain of vertices a .. b - 1 (a
    polyline): its nearest piece's, the first of equally near ones (one
    obstacle, one term of the laws)."""
    rx = 0.0
    ry = 0.0
    s = math.inf
    nx = 0.0
    ny = 0.0
    for k in range(a, b - 1):
        qx, qy, qs, qnx, qny = _segment(px, py, ox + verts[k, 0], oy + verts[k, 1], edges[k, 0],
                                        edges[k, 1], edges[k, 2])
        if qs < s:
            rx, ry, s, nx, ny = qx, qy, qs, qnx, qny
    return rx, ry, s, nx, ny


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _core(px, py, ox, oy, verts, edges, a, b):
    """(rx, ry, signed s, nx, ny) of p to the core of one obstacle (colswarm.scene.shapes);
    edges[k] = (u_x, u_y, length) of the edge from vertex k to the next."""
    m = b - a
    if m == 0:
        rx = px - ox
        ry = py - oy
        return rx, ry, math.sqrt(rx * rx + ry * ry), 0.0, 0.0
    if m == 2:
        return _segment(px, py, ox + verts[a, 0], oy + verts[a, 1], edges[a, 0], edges[a, 1],
                        edges[a, 2])
    if edges[b - 1, 2] == 0.0:  # an open chain: a polyline
        return _chain(px, py, ox, oy, verts, edges, a, b)
    # polygon: the edge whose line is farthest on the outer side
    best = -math.inf
    bnx = 0.0
    bny = 0.0
    for k in range(a, b):
        nx = edges[k, 1]
        ny = -edges[k, 0]
        h = (px - ox - verts[k, 0]) * nx + (py - oy - verts[k, 1]) * ny
        if h > best:
            best = h
            bnx = nx
            bny = ny
    if best <= 0.0:  # inside (or on the boundary): r = depth n, outwards
        return -best * bnx, -best * bny, best, bnx, bny
    rx = 0.0
    ry = 0.0
    s = math.inf
    nx = 0.0
    ny = 0.0
    for k in range(a, b):
        qx, qy, qs, qnx, qny = _segment(px, py, ox + verts[k, 0], oy + verts[k, 1], edges[k, 0],
                                        edges[k, 1], edges[k, 2])
        if qs < s:
            rx, ry, s, nx, ny = qx, qy, qs, qnx, qny
    return rx, ry, s, nx, ny


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _store(i, ll, dx, dy, s, nx, ny, r, R, D, diff, dist, face, detected, detecting):
    """Write pair (i, ll)'s geometry and detection (18); sets detecting[i] if it detects."""
    diff[i, ll, 0] = dx
    diff[i, ll, 1] = dy
    dist[i, ll] = s
    face[i, ll] = nx != 0.0 or ny != 0.0
    det = s - r - R[ll] <= D
    detected[i, ll] = det
    if det:
        detecting[i] = True


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _segments(po, verts, edges, start):
    """(c, 5) table of every segment obstacle's (a_x, a_y, u_x, u_y, length): its
    first end point in the world (po + vertex, the sum :func:`_core` forms) and
    its edge; the rows of other obstacles are unused.  Also whether every
    obstacle is a segment."""
    c = len(start) - 1
    seg = np.zeros((c, 5))
    every = True
    for ll in range(c):
        a = start[ll]
        if start[ll + 1] - a == 2:
            seg[ll, 0] = po[ll, 0] + verts[a, 0]
            seg[ll, 1] = po[ll, 1] + verts[a, 1]
            seg[ll, 2] = edges[a, 0]
            seg[ll, 3] = edges[a, 1]
            seg[ll, 4] = edges[a, 2]
        else:
            every = False
    return seg, every


@njit(cache=True, nogil=True, error_model="numpy")
def _rows_segments(rows, x, y, seg, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky,
                   alpha, diff, dist, face, detected, detecting, uo):
    """:func:`obstacles_shaped_rows` where every obstacle is a segment (the rows
    of ``seg``): robot by robot, its row of the (N, c) arrays written while in
    cache, then its force (:func:`_shaped_force`)."""
    for i in rows:
        detecting[i] = False
        px = x[i]
        py = y[i]
        for ll in range(len(R)):
            dx, dy, s, nx, ny = _segment(px, py, seg[ll, 0], seg[ll, 1], seg[ll, 2], seg[ll, 3],
                                         seg[ll, 4])
            _store(i, ll, dx, dy, s, nx, ny, r, R, D, diff, dist, face, detected, detecting)
        _shaped_force(i, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky, alpha, diff,
                      dist, face, detected, detecting, uo)


@njit(cache=True, nogil=True, error_model="numpy")
def _rows_general(rows, x, y, po, verts, edges, start, seg, R, ko, sigma_o, r, D, potential, cs,
                  theta_s, cw, c0, kx, ky, alpha, diff, dist, face, detected, detecting, uo):
    """:func:`_rows_segments` for any cores: segments from ``seg``, the others
    through :func:`_core` (a separate loop: with the general core inlined the
    segments' loop ran 1.3x slower)."""
    for i in rows:
        detecting[i] = False
        px = x[i]
        py = y[i]
        for ll in range(len(R)):
            a = start[ll]
            b = start[ll + 1]
            if b - a == 2:
                dx, dy, s, nx, ny = _segment(px, py, seg[ll, 0], seg[ll, 1], seg[ll, 2],
                                             seg[ll, 3], seg[ll, 4])
            else:
                dx, dy, s, nx, ny = _core(px, py, po[ll, 0], po[ll, 1], verts, edges, a, b)
            _store(i, ll, dx, dy, s, nx, ny, r, R, D, diff, dist, face, detected, detecting)
        _shaped_force(i, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky, alpha, diff,
                      dist, face, detected, detecting, uo)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _shaped_force(i, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx, ky, alpha, diff,
                  dist, face, detected, detecting, uo):
    """uo of robot i from its geometry: the arithmetic of kernels.laws._obstacle_row,
    |s| in the angle and widths, each obstacle's term projected by its J."""
    c = len(R)
    near = detecting[i]
    gx = 0.0
    gy = 0.0
    if near:
        for ll in range(c):
            if not detected[i, ll]:
                continue
            dx = diff[i, ll, 0]
            dy = diff[i, ll, 1]
            s = abs(dist[i, ll])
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
                    # deep inside a core |r| may pass D + r + R, the largest distance
                    # of a detected circle, which the scenario's check of sigma_y assumes
                    syy = (ky / r) * R[ll] / max(min(s, D + r + R[ll]), FLOOR) - gap
                    wx = wx + (sxx if active else 0.0)
                    wy = wy + (syy if active else 0.0)
            if strength == 0.0:
                wx = 1.0
                wy = 1.0
            v = strength * math.exp(-(dx * dx / wx + dy * dy / wy))
            tx = -2.0 * v * dx / wx
            ty = -2.0 * v * dy / wy
            if face[i, ll] and s > 0.0:  # a face: J = n n^T, n = r / |r| (r = 0: t = 0)
                nx = dx / s
                ny = dy / s
                dot = tx * nx + ty * ny
                tx = dot * nx
                ty = dot * ny
            gx += tx
            gy += ty
        uo[i, 0] = -alpha * gx
        uo[i, 1] = -alpha * gy
    else:
        uo[i, 0] = 0.0
        uo[i, 1] = 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def obstacles_shaped(x, y, po, verts, edges, start, R, ko, sigma_o, r, D, potential, cs, theta_s,
                     cw, c0, kx, ky, alpha, diff, dist, face, detected, detecting, uo):
    """Detection (18) and uo of (26) for shaped obstacles, in place: diff (N, c, 2)
    = r, dist (N, c) the signed distance to the core, face (N, c) whether J = n n^T
    (n = r / |r|; else J = I).  Robot by robot (at 10,000 robots and 20 walls
    measured 1.4x faster than obstacle by obstacle, whose strided stores
    dominated): :func:`obstacles_shaped_rows` over every robot."""
    obstacles_shaped_rows(np.arange(len(x)), x, y, po, verts, edges, start, R, ko, sigma_o, r, D,
                          potential, cs, theta_s, cw, c0, kx, ky, alpha, diff, dist, face,
                          detected, detecting, uo)


@njit(cache=True, nogil=True, error_model="numpy")
def obstacles_shaped_rows(rows, x, y, po, verts, edges, start, R, ko, sigma_o, r, D, potential, cs,
                          theta_s, cw, c0, kx, ky, alpha, diff, dist, face, detected,
                          detecting, uo):
    """:func:`obstacles_shaped` for the robots ``rows`` only, in place."""
    seg, every = _segments(po, verts, edges, start)
    if every:
        _rows_segments(rows, x, y, seg, R, ko, sigma_o, r, D, potential, cs, theta_s, cw, c0, kx,
                       ky, alpha, diff, dist, face, detected, detecting, uo)
    else:
        _rows_general(rows, x, y, po, verts, edges, start, seg, R, ko, sigma_o, r, D, potential,
                      cs, theta_s, cw, c0, kx, ky, alpha, diff, dist, face, detected, detecting,
                      uo)


@njit(cache=True, nogil=True, error_model="numpy")
def contacts_shaped(ro, x, y, po, verts, edges, start, r, R):
    """The rows (i, l) of ro (M, 2) where robot i overlaps obstacle l: signed
    distance to the core < r + R_l (order kept)."""
    keep = np.zeros(len(ro), dtype=np.bool_)
    count = 0
    for k in range(len(ro)):
        i = ro[k, 0]
        ll = ro[k, 1]
        _, _, s, _, _ = _core(x[i], y[i], po[ll, 0], po[ll, 1], verts, edges, start[ll],
                          start[ll + 1])
        if s < r + R[ll]:
            keep[k] = True
            count += 1
    out = np.empty((count, 2), dtype=ro.dtype)
    j = 0
    for k in range(len(ro)):
        if keep[k]:
            out[j, 0] = ro[k, 0]
            out[j, 1] = ro[k, 1]
            j += 1
    return out

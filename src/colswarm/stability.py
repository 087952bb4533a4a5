"""Per-step linearisation A[k] of the closed loop and its spectrum (Sec. 5.2).

Reading (docs/model.md): write the step as p[k+1] ~ A[k] p[k] with

    A[k] = I - eps (L_a[k] kron I_2) - alpha H[k]

* L_a[k] is the weighted Laplacian of the formation graph (any shape: it is
  assembled from the directed edges (src, dst)), (L_a)_ii = sum_j a_ij and
  (L_a)_ij = -a_ij for j in N_i, with the weights a_ij frozen at p[k]; it is
  non-symmetric where a_ij != a_ji, which only (20) allows (pattern (c)).
* H[k] is the Jacobian of the gradient field the robots follow,
  d/dp (grad Vg + grad Vc + grad Vo), with the detection ah, the angle
  weight w and the widths sigma_x, sigma_y frozen at p[k] (as (26) freezes
  them): the Hessians of the target and obstacle potentials in each robot's
  own 2x2 diagonal block, and for the robot-robot Gaussians the blocks
  +H_phi(p_i - p_j) on the diagonal and -H_phi on the (i, j) blocks, over the
  pairs within the cutoff.

Why frozen: the weights, ah, w and the widths depend on p through
thresholds and angles; the paper linearises the dynamics as if they were
constants of the step, and so does A[k].  Where they are constant near p[k]
(pattern (a) away from the thresholds rho and D) A[k] is the exact Jacobian
of the one-step map p -> p + u(p); elsewhere the full Jacobian would add the
derivatives of the frozen quantities, which A[k] leaves out.  The tests check
both statements.

The state vector is interleaved, (x_0, y_0, x_1, y_1, ...), so A is 2N x 2N
and sparse.  Its spectral radius (largest |lambda|) is computed with ARPACK:
eigsh where A is symmetric, eigs otherwise, warm-started from the previous
step's eigenvector.  Where only the run's largest radius is wanted (Table 2,
studies), MaxSpectrum bounds every step without an eigensolve and solves only
the steps whose bound reaches the largest radius solved so far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs, eigsh

from .controller import Controller, Geometry
from .laws import potentials as pot
from .scene import shapes

STABILITY_COLUMNS = ("step", "spectral_radius", "max_real", "symmetric", "iterations")
#: columns of RunResult.stability (the rows of stability.csv), by name
S_STEP, S_RHO, S_MAX_REAL, S_SYMMETRIC, S_ITERATIONS = range(len(STABILITY_COLUMNS))


# ----------------------------------------------------------------- Hessians
def target_hessian_xx(kg: float) -> float:
    """d^2 Vg_i / dx_i^2 = 2 kg (the only non-zero entry of (14)'s Hessian)."""
    return 2.0 * kg


def repulsion_hessian(dx: np.ndarray, dy: np.ndarray, kc: float, sigma_c: float) -> np.ndarray:
    """Hessian of phi(delta) = kc exp(-|delta|^2 / sigma_c) at delta = (dx, dy):
    kc e (4 delta delta^T / sigma_c^2 - 2 I / sigma_c).  -> (P, 2, 2)."""
    e = kc * np.exp(-(dx * dx + dy * dy) / sigma_c)
    h = np.empty(dx.shape + (2, 2))
    h[:, 0, 0] = e * (4.0 * dx * dx / sigma_c**2 - 2.0 / sigma_c)
    h[:, 1, 1] = e * (4.0 * dy * dy / sigma_c**2 - 2.0 / sigma_c)
    h[:, 0, 1] = h[:, 1, 0] = e * 4.0 * dx * dy / sigma_c**2
    return h


def obstacle_hessian(diff: np.ndarray, strength: np.ndarray, width_x: np.ndarray,
                     width_y: np.ndarray) -> np.ndarray:
    """Hessian in r of (22)/(25) with the shape frozen, summed over obstacles:
    for G = S exp(-(dx^2 / Wx + dy^2 / Wy)),
    G_xx = G (4 dx^2 / Wx^2 - 2 / Wx), G_yy = G (4 dy^2 / Wy^2 - 2 / Wy),
    G_xy = G 4 dx dy / (Wx Wy).  diff (M, c, 2) -> (M, 2, 2)."""
    g = pot.obstacle_potential(diff, strength, width_x, width_y)
    active = strength != 0.0
    wx = np.where(active, width_x, 1.0)
    wy = np.where(active, width_y, 1.0)
    dx, dy = diff[:, :, 0], diff[:, :, 1]
    h = np.empty((diff.shape[0], 2, 2))
    h[:, 0, 0] = np.sum(g * (4.0 * dx * dx / wx**2 - 2.0 / wx), axis=1)
    h[:, 1, 1] = np.sum(g * (4.0 * dy * dy / wy**2 - 2.0 / wy), axis=1)
    h[:, 0, 1] = h[:, 1, 0] = np.sum(g * 4.0 * dx * dy / (wx * wy), axis=1)
    return h


# ---------------------------------------------------------- linearisation
@dataclass(frozen=True)
class Linearisation:
    A: sp.csr_matrix  # (2N, 2N)
    symmetric: bool


@njit(cache=True, nogil=True, error_model="numpy")
def _assemble(n: int, src: np.ndarray, dst: np.ndarray, a: np.ndarray, eps: float, gx: float,
              pi: np.ndarray, pj: np.ndarray, hp: np.ndarray, near: np.ndarray,
              ho: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR arrays of A = I - eps (L_a kron I_2) - alpha H in one O(nnz) pass.

    Every term of A lives in 2x2 blocks: the robot's own block (identity,
    Laplacian diagonal ``-eps a``, target ``gx`` on x, the pair blocks ``hp``
    of its pairs, its obstacle block ``ho``) and one block per neighbour (grid
    edge: ``eps a`` on the diagonal; pair: ``-hp``).  The off-diagonal blocks
    are bucketed by row (counting sort), sorted by column within the row
    (rows hold about ten blocks: insertion sort) and merged where an edge and a
    pair coincide; each block is stored whole (a grid-only block keeps its two
    zeros), so a robot's two rows share one column pattern.  A scipy COO -> CSR
    build from Python lists did the same in about 20 ms per step at N = 2,500
    (sorting and summing duplicates); this takes well under one."""
    own = _own_blocks(n, src, a, eps, gx, pi, pj, hp, near, ho)
    start, bcol, bval = _row_blocks(n, src, dst, a, eps, pi, pj, hp)
    order, ncol = _sort_rows(n, start, bcol)
    return _write_csr(n, start, order, bcol, bval, own, ncol)


@njit(cache=True, nogil=True, error_model="numpy")
def _own_blocks(n: int, src: np.ndarray, a: np.ndarray, eps: float, gx: float,
                pi: np.ndarray, pj: np.ndarray, hp: np.ndarray, near: np.ndarray,
                ho: np.ndarray) -> np.ndarray:
    """Each robot's own 2x2 block of A, entries (xx, xy, yx, yy) -> (n, 4): the
    identity, ``gx`` on x, ``-eps a`` per grid edge out of the robot, the pair
    blocks ``hp`` of its pairs and its obstacle block ``ho``, added in that order."""
    ne, npair = len(src), len(pi)
    own = np.zeros((n, 4))
    for i in range(n):
        own[i, 0] = 1.0 + gx
        own[i, 3] = 1.0
    for e in range(ne):
        w = eps * a[e]
        own[src[e], 0] -= w
        own[src[e], 3] -= w
    for q in range(npair):
        for r in range(4):
            own[pi[q], r] += hp[q, r // 2, r % 2]
            own[pj[q], r] += hp[q, r // 2, r % 2]
    for m in range(len(near)):
        for r in range(4):
            own[near[m], r] += ho[m, r // 2, r % 2]
    return own


@njit(cache=True, nogil=True, error_model="numpy")
def _row_blocks(n: int, src: np.ndarray, dst: np.ndarray, a: np.ndarray, eps: float,
                pi: np.ndarray, pj: np.ndarray,
                hp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The off-diagonal blocks bucketed by row (counting sort): row i's blocks
    are start[i]:start[i + 1] of bcol (block column) and bval (xx, xy, yx, yy),
    the grid edges first (``eps a`` on the diagonal), then the pairs (``-hp``,
    one copy in each of the two rows)."""
    ne, npair = len(src), len(pi)
    k = ne + 2 * npair
    start = np.zeros(n + 1, dtype=np.int64)
    for e in range(ne):
        start[src[e] + 1] += 1
    for q in range(npair):
        start[pi[q] + 1] += 1
        start[pj[q] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    bcol = np.empty(k, dtype=np.int64)
    bval = np.empty((k, 4))
    for e in range(ne):
        s = fill[src[e]]
        fill[src[e]] += 1
        bcol[s] = dst[e]
        w = eps * a[e]
        bval[s, 0] = w
        bval[s, 1] = 0.0
        bval[s, 2] = 0.0
        bval[s, 3] = w
    for q in range(npair):
        s = fill[pi[q]]
        fill[pi[q]] += 1
        bcol[s] = pj[q]
        for r in range(4):
            bval[s, r] = -hp[q, r // 2, r % 2]
        s = fill[pj[q]]
        fill[pj[q]] += 1
        bcol[s] = pi[q]
        for r in range(4):
            bval[s, r] = -hp[q, r // 2, r % 2]
    return start, bcol, bval


@njit(cache=True, nogil=True, error_model="numpy")
def _sort_rows(n: int, start: np.ndarray, bcol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: the order of its blocks by column (stable insertion sort, rows
    hold about ten) and ncol[i], the distinct block columns of row i with its
    own block (equal columns, an edge that is also a pair, merge into one)."""
    k = len(bcol)
    order = np.empty(k, dtype=np.int64)
    ncol = np.empty(n, dtype=np.int64)  # blocks of row i, own included
    for i in range(n):
        lo, hi = start[i], start[i + 1]
        for t in range(lo, hi):
            order[t] = t
        for t in range(lo + 1, hi):
            o = order[t]
            u = t - 1
            while u >= lo and bcol[order[u]] > bcol[o]:
                order[u + 1] = order[u]
                u -= 1
            order[u + 1] = o
        distinct = 1
        for t in range(lo + 1, hi):
            if bcol[order[t]] != bcol[order[t - 1]]:
                distinct += 1
        ncol[i] = (distinct if hi > lo else 0) + 1
    return order, ncol


@njit(cache=True, nogil=True, error_model="numpy")
def _write_csr(n: int, start: np.ndarray, order: np.ndarray, bcol: np.ndarray,
               bval: np.ndarray, own: np.ndarray,
               ncol: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR arrays (indptr, indices, data) of A: per row, the blocks in
    column order, equal columns summed, the own block in its place; each block
    is stored whole, so rows 2i and 2i + 1 share one column pattern (a
    grid-only block keeps its two zeros)."""
    indptr = np.zeros(2 * n + 1, dtype=np.int32)
    for i in range(n):
        indptr[2 * i + 1] = indptr[2 * i] + 2 * ncol[i]
        indptr[2 * i + 2] = indptr[2 * i + 1] + 2 * ncol[i]
    nnz = indptr[2 * n]
    indices = np.empty(nnz, dtype=np.int32)
    data = np.zeros(nnz)
    for i in range(n):
        w = 2 * ncol[i]  # row 2i at p, row 2i + 1 at p + w
        p = indptr[2 * i] - 2
        last = -1
        own_done = False
        for t in range(start[i], start[i + 1] + 1):
            if t < start[i + 1]:
                o = order[t]
                col = bcol[o]
            else:
                o = -1
                col = n  # past the end: the own block if still to go
            if not own_done and col > i:
                p += 2
                _put(indices, data, p, w, i, own[i])
                own_done = True
            if o < 0:
                break
            if col != last:
                p += 2
                last = col
            _put(indices, data, p, w, col, bval[o])
    return indptr, indices, data


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _put(indices: np.ndarray, data: np.ndarray, p: int, w: int, col: int,
         blk: np.ndarray) -> None:
    """Add block ``blk`` (xx, xy, yx, yy) at block column ``col``: row 2i at p,
    row 2i + 1 at p + w."""
    indices[p], indices[p + 1] = 2 * col, 2 * col + 1
    indices[p + w], indices[p + w + 1] = 2 * col, 2 * col + 1
    data[p] += blk[0]
    data[p + 1] += blk[1]
    data[p + w] += blk[2]
    data[p + w + 1] += blk[3]


def linearise(ctrl: Controller, p: np.ndarray, geom: Geometry | None = None) -> Linearisation:
    """A[k] at positions p (N, 2), from the laws' derivatives (see the module doc)."""
    if geom is None:
        _, geom = ctrl(p)
    c = ctrl.c
    n = len(p)
    src, dst, a = ctrl.src, ctrl.dst, geom.weights
    # robot-robot: the pair blocks of A (alpha H enters with a minus sign)
    i, j = geom.pairs[:, 0], geom.pairs[:, 1]
    dx, dy = pot.pair_deltas(p, i, j)
    hp = -c.alpha * repulsion_hessian(dx, dy, c.kc, c.sigma_c)
    # obstacles: the robots' own blocks
    near = np.nonzero(geom.detecting)[0]
    ho = np.zeros((0, 2, 2))
    if len(near) and ctrl.user_potential:  # your own potential: its Hessian (colswarm.laws.user)
        ho = -c.alpha * ctrl.user_obstacle_hessian(p, geom, near)
    elif len(near):
        diff, dist, det = geom.obstacle_diff[near], geom.obstacle_dist[near], geom.detected[near]
        strength, wx, wy = ctrl.obstacle_shape(diff, dist, det)
        if not ctrl.shaped:
            ho = -c.alpha * obstacle_hessian(diff, strength, wx, wy)
        else:  # segments/polygons: J^T H_r J per obstacle, the faces' normals afresh
            _, _, normal = shapes.core_offsets(p[near], ctrl.po, ctrl.cores)
            ho = -c.alpha * pot.face_obstacle_hessian(diff, normal, strength, wx, wy)
    gx = -c.alpha * target_hessian_xx(c.kg)
    indptr, indices, data = _assemble(n, src, dst, np.ascontiguousarray(a, dtype=float),
                                      float(c.eps), float(gx), i, j, hp, near, ho)
    A = sp.csr_matrix((data, indices, indptr), shape=(2 * n, 2 * n))
    A.has_sorted_indices = True  # by construction: no duplicates, columns ascending
    half = len(a) // 2
    symmetric = bool(np.array_equal(a[:half], a[half:]))
    return Linearisation(A, symmetric)


# ----------------------------------------------------------------- spectrum
@dataclass(frozen=True)
class Spectrum:
    spectral_radius: float
    max_real: float
    symmetric: bool
    iterations: int  # matrix-vector products used


# ----------------------------------------------------------- the bounds
#
# For symmetric A (every pattern but (c)) A has the form
#
#     A = I - sum_{i<j} (e_i - e_j)(e_i - e_j)^T kron C_ij + blockdiag(G_i)
#
# with C_ij = A_ij, the 2x2 off-diagonal block of robots i and j (eps a_ij I
# of a grid edge plus alpha H_phi of a robot pair), and G_i = A_ii - I +
# sum_j C_ij, the rest of robot i's own block (the target on x, the obstacle).
# Where every C_ij is positive semidefinite and no G_i has a positive
# eigenvalue, the sum is negative semidefinite and lambda_max(A) <= 1, while
# the common shift in y, e_y = (0, 1, 0, 1, ...) / sqrt(N), has Rayleigh
# quotient 1 (the Laplacian and the pair terms annihilate it, the target acts
# on x only): lambda_max = 1 exactly, the neutral mode that makes Krylov
# solvers crawl (the eigenvalues below it are 1 - eps lambda_2(L) ~ 0.9996,
# ...).  Where the pieces are not all of that sign, the parts of the wrong
# sign bound how far lambda_max can exceed 1: with C_ij = C+ - nu u u^T,
# block Gershgorin on the remainder gives
#
#     lambda_max(A) <= 1 + max_i (2 sum_j nu_ij + max(lambda_max(G_i), 0)).
#
# A robot pair that is not a grid edge (diagonal neighbours: the Gaussian's
# tangential curvature is negative) has nu > 0 at every step; its negative
# part is charged to a path i - k - j over a common neighbour k, since
# (u.(v_i - v_j))^2 <= 2 (u.(v_i - v_k))^2 + 2 (u.(v_k - v_j))^2, where the
# two couplings (grid edges, eps a ~ 0.1) have room to spare.  The bound is
# then tight to rounding wherever the obstacle is out of reach and no pair is
# squeezed, which is most steps of a run: there the analysis costs two O(nnz)
# passes instead of an eigensolve.  The same blocks give the block-Gershgorin
# lower bound of lambda_min, which says when the bottom end of the spectrum
# cannot decide the spectral radius.

@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _eig2(xx: float, xy: float, yy: float) -> tuple[float, float, float, float]:
    """Eigenvalues lo <= hi of [[xx, xy], [xy, yy]] and the unit eigenvector of lo."""
    m = 0.5 * (xx + yy)
    d = 0.5 * (xx - yy)
    r = math.sqrt(d * d + xy * xy)
    lo = m - r
    # (xy, lo - xx) and (lo - yy, xy) both solve it: take the longer (better conditioned)
    ax, ay = xy, lo - xx
    bx, by = lo - yy, xy
    if ax * ax + ay * ay >= bx * bx + by * by:
        ux, uy = ax, ay
    else:
        ux, uy = bx, by
    nn = math.sqrt(ux * ux + uy * uy)
    if nn == 0.0:  # a multiple of the identity: any direction
        return lo, m + r, 1.0, 0.0
    return lo, m + r, ux / nn, uy / nn


@njit(cache=True, nogil=True, error_model="numpy")
def _find(bcol: np.ndarray, lo: int, hi: int, c: int) -> int:
    """First position in the sorted bcol[lo:hi] that is >= c.  (The same search as
    kernels.contacts._search, kept here: numba's cache of this module would not
    see a change to a helper in that package.)"""
    while lo < hi:
        mid = (lo + hi) // 2
        if bcol[mid] < c:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, error_model="numpy")
def _block_bounds(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                  cap: float = math.inf) -> tuple[np.ndarray, np.ndarray, bool]:
    """Per robot i: excess_i (lambda_max(A) <= 1 + max_i excess_i) and low_i
    (lambda_min(A) >= min_i low_i), for symmetric A in the 2x2 block layout of
    linearise (rows 2i and 2i + 1 share their columns, in pairs 2c, 2c + 1).
    The flag is False (and the bounds void) for any other layout.

    Where some robot's own part G_i already has an eigenvalue above ``cap``, the
    bound cannot come out below 1 + cap whatever the charging does, and the
    charging of negative parts to paths (the costly part) is skipped: the
    bounds returned are then still bounds, only looser (every negative part
    counted where it is)."""
    m = (len(indptr) - 1) // 2
    excess = np.zeros(m)
    low = np.zeros(m)
    bptr, bcol, C, ok = _read_blocks(indptr, indices, data)
    if not ok:
        return excess, low, False
    can, ok = _canonical_copies(bptr, bcol)
    if not ok:
        return excess, low, False  # not structurally symmetric
    _own_parts(bptr, bcol, C, excess, low)
    charge = excess.max() <= cap
    load = _charge_paths(bptr, bcol, C, can, charge)
    _count_left(bptr, bcol, C, load, excess)
    return excess, low, True


@njit(cache=True, nogil=True, error_model="numpy")
def _read_blocks(indptr: np.ndarray, indices: np.ndarray,
                 data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The 2x2 blocks of A by robot row: row i's blocks are bptr[i]:bptr[i + 1]
    of bcol (block column, ascending) and C (xx, xy symmetrised, yy).  The flag
    is False (and the arrays void) where A is not in linearise's block layout."""
    m = (len(indptr) - 1) // 2
    bptr = np.zeros(m + 1, dtype=np.int64)
    bcol = np.empty(0, dtype=np.int64)
    C = np.empty((0, 3))
    for i in range(m):
        w = indptr[2 * i + 1] - indptr[2 * i]
        if indptr[2 * i + 2] - indptr[2 * i + 1] != w or w % 2:
            return bptr, bcol, C, False
        bptr[i + 1] = bptr[i] + w // 2
    nb = bptr[m]
    bcol = np.empty(nb, dtype=np.int64)
    C = np.empty((nb, 3))  # xx, xy (symmetrised), yy of each block
    for i in range(m):
        p = indptr[2 * i]
        w = indptr[2 * i + 1] - p
        for t in range(w // 2):
            c = indices[p + 2 * t]
            if (c % 2 or indices[p + 2 * t + 1] != c + 1 or indices[p + w + 2 * t] != c
                    or indices[p + w + 2 * t + 1] != c + 1):
                return bptr, bcol, C, False
            if t and c // 2 <= bcol[bptr[i] + t - 1]:
                return bptr, bcol, C, False  # columns must ascend
            s = bptr[i] + t
            bcol[s] = c // 2
            C[s, 0] = data[p + 2 * t]
            C[s, 1] = 0.5 * (data[p + 2 * t + 1] + data[p + w + 2 * t])
            C[s, 2] = data[p + w + 2 * t + 1]
    return bptr, bcol, C, True


@njit(cache=True, nogil=True, error_model="numpy")
def _canonical_copies(bptr: np.ndarray, bcol: np.ndarray) -> tuple[np.ndarray, bool]:
    """can[s]: the copy of coupling (i, j) that carries its loads, the one in
    row min(i, j).  The flag is False where A is not structurally symmetric."""
    m = len(bptr) - 1
    can = np.empty(len(bcol), dtype=np.int64)
    for i in range(m):
        for s in range(bptr[i], bptr[i + 1]):
            j = bcol[s]
            if j >= i:
                can[s] = s
            else:
                q = _find(bcol, bptr[j], bptr[j + 1], i)
                if q == bptr[j + 1] or bcol[q] != i:
                    return can, False
                can[s] = q
    return can, True


@njit(cache=True, nogil=True, error_model="numpy")
def _own_parts(bptr: np.ndarray, bcol: np.ndarray, C: np.ndarray, excess: np.ndarray,
               low: np.ndarray) -> None:
    """Per robot i, in place: excess[i] = max(lambda_max(G_i), 0) and low[i], the
    block-Gershgorin lower bound lambda_min(A_ii) - sum_j |A_ij|."""
    for i in range(len(bptr) - 1):
        gxx, gxy, gyy, off = 0.0, 0.0, 0.0, 0.0
        axx, axy, ayy = 0.0, 0.0, 0.0
        for s in range(bptr[i], bptr[i + 1]):
            if bcol[s] == i:
                axx, axy, ayy = C[s, 0], C[s, 1], C[s, 2]
                gxx += axx - 1.0
                gxy += axy
                gyy += ayy - 1.0
            else:
                gxx += C[s, 0]
                gxy += C[s, 1]
                gyy += C[s, 2]
                lo, hi, _, _ = _eig2(C[s, 0], C[s, 1], C[s, 2])
                off += max(-lo, hi)
        excess[i] = max(_eig2(gxx, gxy, gyy)[1], 0.0)
        low[i] = _eig2(axx, axy, ayy)[0] - off


@njit(cache=True, nogil=True, error_model="numpy")
def _charge_paths(bptr: np.ndarray, bcol: np.ndarray, C: np.ndarray, can: np.ndarray,
                  charge: bool) -> np.ndarray:
    """Charge each coupling's negative part -nu u u^T to a path i - k - j: the two
    couplings on it take 2 nu u u^T each (the common neighbour k that keeps the
    most room) and the pair keeps its positive part (C changed in place); one
    that fits nowhere stays and counts in the excess (_count_left).  -> the
    loads (xx, xy, yy) per block, all zero where ``charge`` is False."""
    load = np.zeros((len(bcol), 3))
    m = len(bptr) - 1
    mark = np.full(m, -1, dtype=np.int64)  # mark[k]: the block (i, k) of row i, or -1
    for i in range(m):
        if not charge:
            break
        for s in range(bptr[i], bptr[i + 1]):
            mark[bcol[s]] = s
        for s in range(bptr[i], bptr[i + 1]):
            j = bcol[s]
            if j <= i:
                continue
            lo, _, ux, uy = _eig2(C[s, 0], C[s, 1], C[s, 2])
            if lo >= 0.0:
                continue
            lxx, lxy, lyy = -2.0 * lo * ux * ux, -2.0 * lo * ux * uy, -2.0 * lo * uy * uy
            b1, b2 = _best_path(bptr, bcol, C, can, load, mark, i, j, lxx, lxy, lyy)
            if b1 >= 0:
                C[s, 0] -= lo * ux * ux  # the pair keeps its positive part
                C[s, 1] -= lo * ux * uy
                C[s, 2] -= lo * uy * uy
                for q in (b1, b2):
                    load[q, 0] += lxx
                    load[q, 1] += lxy
                    load[q, 2] += lyy
        for s in range(bptr[i], bptr[i + 1]):
            mark[bcol[s]] = -1
    return load


#: relative slack of the test that _eig2's smaller eigenvalue cannot exceed the
#: smaller diagonal entry: covers its rounding (a few units in the last place)
ROUNDING = 1e-14


@njit(cache=True, nogil=True, error_model="numpy")
def _best_path(bptr: np.ndarray, bcol: np.ndarray, C: np.ndarray, can: np.ndarray,
               load: np.ndarray, mark: np.ndarray, i: int, j: int, lxx: float, lxy: float,
               lyy: float) -> tuple[int, int]:
    """The canonical copies (i, k) and (k, j) of the path i - k - j over a common
    neighbour k whose two couplings keep the most room (the larger smallest
    eigenvalue, ties to the later k) after taking the load (lxx, lxy, lyy) on
    top of theirs; (-1, -1) where no k leaves room >= 0.  The common neighbours
    are row j's columns marked in ``mark`` (row i's blocks), in ascending order."""
    best, b1, b2 = 0.0, -1, -1
    for b in range(bptr[j], bptr[j + 1]):
        k = bcol[b]
        a = mark[k]
        if a < 0 or k == i or k == j:
            continue
        ca, cb = can[a], can[b]
        axx, axy, ayy = (C[ca, 0] - load[ca, 0] - lxx, C[ca, 1] - load[ca, 1] - lxy,
                         C[ca, 2] - load[ca, 2] - lyy)
        bxx, bxy, byy = (C[cb, 0] - load[cb, 0] - lxx, C[cb, 1] - load[cb, 1] - lxy,
                         C[cb, 2] - load[cb, 2] - lyy)
        # a smallest eigenvalue is at most the smaller diagonal entry (plus the
        # rounding of _eig2): a k that cannot reach ``best`` is passed over
        # without the two square roots, with the same choice
        if (min(axx, ayy) + ROUNDING * (abs(axx) + abs(ayy)) >= best and
                min(bxx, byy) + ROUNDING * (abs(bxx) + abs(byy)) >= best) or \
                not math.isfinite(axx + ayy + bxx + byy):
            room = min(_eig2(axx, axy, ayy)[0], _eig2(bxx, bxy, byy)[0])
            if room >= best:
                best, b1, b2 = room, ca, cb
    return b1, b2


@njit(cache=True, nogil=True, error_model="numpy")
def _count_left(bptr: np.ndarray, bcol: np.ndarray, C: np.ndarray, load: np.ndarray,
                excess: np.ndarray) -> None:
    """Add to excess, in place, twice the negative part of every coupling (i, j)
    left after the charging, C - load, at both ends i and j."""
    for i in range(len(bptr) - 1):
        for s in range(bptr[i], bptr[i + 1]):
            j = bcol[s]
            if j > i:
                lo = _eig2(C[s, 0] - load[s, 0], C[s, 1] - load[s, 1], C[s, 2] - load[s, 2])[0]
                if lo < 0.0:
                    excess[i] -= 2.0 * lo
                    excess[j] -= 2.0 * lo


class SpectrumSolver:
    """Largest |lambda| and largest real part of A[k], step after step.

    Symmetric A (all patterns but (c)): lambda_max from the bounds above where
    they pin it to ``CERTIFY`` (relative), else from ARPACK (eigsh);
    lambda_min only where the lower bound leaves it able to decide the
    spectral radius.  Non-symmetric A: eigs, largest magnitude and largest
    real part.  Each solve starts from the previous step's eigenvector(s)
    plus a fixed random vector weighted towards the robots that can move that
    end of the spectrum (the excess above, or the lower bound): the state is
    nearly mirror-symmetric about the obstacle, and a new extreme mode of the
    other parity has no component along the previous eigenvector (warm starts
    alone missed it at 27 of the first 400 steps of pattern (e), by up to
    1.8 %).  The random vector comes from a fixed seed, so runs stay
    reproducible.

    Accuracy: ARPACK stops when the Ritz residual ||A v - theta v|| is at most
    ``tol |theta|`` (tol 1e-8).  For symmetric A some eigenvalue then lies
    within that distance of theta (Weinstein's bound), but not necessarily the
    extreme one: the mirror-image modes come in nearly equal pairs (1.309733
    and 1.309451 at step 285 of (e)), and with tol 5e-7 the solve stopped on
    the pair's lower member at two of the first 400 steps of (e), 2e-4 off,
    before the other parity had grown out of the random part; asking for two
    Ritz pairs instead cost more products than it saved.  So the residual is
    driven well below what the 1e-6 accuracy alone would need.

    Two ends: where the bottom end decided the radius at the previous solved
    step (pattern (a) near the obstacle, most steps there), both ends come
    from one Krylov run (eigsh "BE", k = 2) started from both previous
    eigenvectors; a step whose radius the top decides goes back to one
    largest-|lambda| solve."""

    #: lambda_max is taken from the bounds where upper - lower <= CERTIFY |upper|
    CERTIFY = 2e-7
    #: weight of the random part of a start vector (the previous eigenvector has norm 1)
    MIX = 0.05
    #: ARPACK's Krylov subspace dimension, one end and both ends ("BE")
    NCV = 20
    NCV_BOTH = 20
    #: restarts a both-ends run may take before the ends are solved one by one
    #: (a converging one takes 2-3: about 40 products)
    BOTH_RESTARTS = 8
    #: Ritz pairs per one-end solve (see Accuracy above)
    K = 1

    def __init__(self, tol: float = 1e-8):
        self.tol = tol
        self._v: dict[str, np.ndarray] = {}  # the previous eigenvector per end ("LA", ...)
        self._bottom = False  # the bottom end decided the last solved radius

    def get_state(self) -> dict[str, np.ndarray]:
        state = {"v_" + k.lower(): v.copy() for k, v in self._v.items()}
        state["bottom"] = np.array(self._bottom)
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self._v = {k[2:].upper(): np.asarray(v) for k, v in state.items() if k.startswith("v_")}
        self._bottom = bool(state["bottom"]) if "bottom" in state else False

    def _random(self, n: int, weight: np.ndarray | None) -> np.ndarray:
        """The fixed random vector (unit norm), scaled per robot by sqrt(weight) where given."""
        r = np.random.default_rng(0).standard_normal(n)
        if weight is not None and weight.max() > 0.0:
            r *= np.repeat(np.sqrt(weight / weight.max()), 2)
        return r / np.linalg.norm(r)

    def _start(self, which: tuple[str, ...], n: int, weight: np.ndarray | None) -> np.ndarray:
        """Start vector: the previous eigenvectors of these ends (each of norm 1)
        plus MIX times the fixed random vector."""
        r = self._random(n, weight)
        v0 = np.zeros(n)
        for end in which:
            v = self._v.get(end)
            if v is None or v.shape != (n,) or not np.all(np.isfinite(v)) or not np.any(v):
                continue
            v = np.real(v)
            v0 += v / np.linalg.norm(v)
        return v0 + self.MIX * r if np.any(v0) else r

    def _eig(self, A: sp.csr_matrix, which: str, symmetric: bool, k: int, ncv: int,
             v0: np.ndarray, maxiter: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """ARPACK on A; ``maxiter`` restarts at most (default 20 n): with a
        ``maxiter`` given, a run that does not converge raises
        ArpackNoConvergence (carrying its products in ``e.products``) instead
        of returning its best estimate."""
        count = [0]

        def mv(x: np.ndarray) -> np.ndarray:
            count[0] += 1
            return A @ x

        n = A.shape[0]
        op = LinearOperator(A.shape, matvec=mv, dtype=float)
        kw = {"k": k, "which": which, "tol": self.tol, "v0": v0, "ncv": min(n, ncv),
              "maxiter": 20 * n if maxiter is None else maxiter}
        try:
            w, v = (eigsh if symmetric else eigs)(op, **kw)
        except ArpackNoConvergence as e:  # keep the best estimate, never fail a run
            if maxiter is not None:
                e.products = count[0]  # type: ignore[attr-defined]
                raise
            w, v = e.eigenvalues, e.eigenvectors
            if len(w) == 0:
                raise
        return w, v, count[0]

    def _solve(self, A: sp.csr_matrix, which: str, symmetric: bool,
               weight: np.ndarray | None) -> tuple[complex, int]:
        n = A.shape[0]
        k = self.K if symmetric else 1
        w, v, it = self._eig(A, which, symmetric, k, self.NCV, self._start((which,), n, weight))
        j = {"LM": np.argmax(np.abs(w)), "LA": np.argmax(w.real),
             "SA": np.argmin(w.real)}[which] if symmetric else 0
        self._v[which] = v[:, j].real if symmetric else v[:, j]
        return complex(w[j]), it

    def _solve_both(self, A: sp.csr_matrix,
                    weight: np.ndarray | None) -> tuple[float, float, int] | int:
        """lambda_min and lambda_max of symmetric A from one eigsh "BE" run, or,
        where that run does not converge within BOTH_RESTARTS restarts, the
        matrix-vector products it spent (the caller then solves each end on its
        own).  Without the cap a few steps of pattern (a) at rho = 15 took
        tens of thousands of products each: clustered eigenvalues at both ends
        slow a two-ended Krylov run far more than two one-ended ones."""
        n = A.shape[0]
        try:
            w, v, it = self._eig(A, "BE", True, 2, self.NCV_BOTH,
                                 self._start(("SA", "LA"), n, weight), self.BOTH_RESTARTS)
        except ArpackNoConvergence as e:
            return int(getattr(e, "products", 0))
        lo, hi = int(np.argmin(w)), int(np.argmax(w))
        self._v["SA"], self._v["LA"] = v[:, lo].real, v[:, hi].real
        self._v["LM"] = self._v["SA"] if -w[lo] > w[hi] else self._v["LA"]
        return float(w[lo]), float(w[hi]), it

    def __call__(self, lin: Linearisation,
                 bounds: tuple[np.ndarray, np.ndarray, bool] | None = None) -> Spectrum:
        """The spectrum of A[k]; ``bounds``: _block_bounds(A) already computed
        (without a cap: at least as tight as the capped ones computed here)."""
        A = lin.A
        n = A.shape[0]
        if n <= 2:
            w = np.linalg.eigvals(A.toarray())
            return Spectrum(float(np.abs(w).max()), float(w.real.max()), lin.symmetric, 0)
        if not lin.symmetric:
            lam, it = self._solve(A, "LM", False, None)
            lam_r, it_r = self._solve(A, "LR", False, None)
            # the largest real part can be no smaller than that of the largest |lambda|
            return Spectrum(abs(lam), max(lam_r.real, lam.real), False, it + it_r)
        A = A.tocsr()
        # lower bound of lambda_max: the Rayleigh quotient of the shift in y
        e_y = np.zeros(n)
        e_y[1::2] = 1.0 / math.sqrt(n // 2)
        lower = float(e_y @ (A @ e_y))
        it = 1
        # an excess above cap leaves upper - lower > CERTIFY upper whatever else
        cap = lower / (1.0 - self.CERTIFY) - 1.0
        excess, low, ok = (_block_bounds(A.indptr, A.indices, A.data, cap) if bounds is None
                           else bounds)
        upper = 1.0 + float(excess.max()) if ok else math.inf
        if upper - lower <= self.CERTIFY * abs(upper):
            lam_max = lower
            rho = abs(lam_max)
            if float(low.min()) < -lam_max:  # the bottom end may decide
                lam_min, it_s = self._solve(A, "SA", True, np.maximum(-lam_max - low, 0.0))
                rho = max(rho, -lam_min.real)
                it += it_s
            return Spectrum(float(rho), float(lam_max), True, it)
        weight = excess + np.maximum(-low, 0.0) if ok else None
        both: tuple[float, float, int] | int | None = None
        if self._bottom and ok and float(low.min()) < -lower:
            # the bottom end decided last time: both ends in one Krylov run
            both = self._solve_both(A, weight)
            if isinstance(both, int):  # it did not converge: one end at a time
                it += both
                both = None
        if isinstance(both, tuple):
            lam_min, lam_max, it_b = both
            it += it_b
        else:
            # One solve for the largest |lambda|: where it is positive it is
            # lambda_max as well; where not, lambda_max from a second solve.
            lam, it_m = self._solve(A, "LM", True, weight)
            it += it_m
            if lam.real > 0.0:
                lam_min, lam_max = -abs(lam.real), lam.real  # lam_min: only |.| <= rho matters
            else:  # the bottom end decides rho: lambda_max from a second solve
                lam_a, it_a = self._solve(A, "LA", True, excess if ok else None)
                lam_min, lam_max = lam.real, lam_a.real
                self._v["SA"] = self._v["LM"]
                it += it_a
        lam_max = max(lam_max, lower)  # never below a Rayleigh quotient in hand
        rho = max(abs(lam_min), abs(lam_max))
        self._bottom = -lam_min > lam_max
        return Spectrum(float(rho), float(lam_max), True, it)


def radius_bound(lin: Linearisation) -> float:
    """An upper bound of the spectral radius of A[k], in O(nnz) without an
    eigensolve.  Symmetric A: max(|1 + max excess|, |min low|) from the block
    bounds above (lambda_max <= 1 + max excess, lambda_min >= min low);
    otherwise (pattern (c)) the smaller of ||A||_1 and ||A||_inf, each >=
    rho(A).  inf where the bounds do not apply (a layout _block_bounds does not
    know, no robots) or are not finite (NaN entries of a diverging run)."""
    return _radius_bound(lin)[0]


def _radius_bound(lin: Linearisation) -> tuple[float, tuple[np.ndarray, np.ndarray, bool] | None]:
    """:func:`radius_bound` and, for symmetric A, the block bounds it came from."""
    A = lin.A.tocsr()
    if A.shape[0] == 0:
        return math.inf, None
    bounds = None
    if lin.symmetric:
        bounds = _block_bounds(A.indptr, A.indices, A.data)
        excess, low, ok = bounds
        if not ok:
            return math.inf, bounds
        b = max(abs(1.0 + float(excess.max())), abs(float(low.min())))
    else:
        Aa = abs(A)
        b = min(float(Aa.sum(axis=0).max()), float(Aa.sum(axis=1).max()))
    return (b if math.isfinite(b) else math.inf), bounds


def _uncharged_bound(lin: Linearisation) -> float:
    """:func:`radius_bound` of symmetric A without charging the couplings'
    negative parts to paths (each counted where it is): an upper bound of the
    spectral radius at least the charged one, at a fraction of its cost where
    robots have many pairs (3 ms against 25-40 ms at sigma_c = 0.55, 2,500
    robots).  inf where the bounds do not apply."""
    A = lin.A.tocsr()
    if A.shape[0] == 0:
        return math.inf
    excess, low, ok = _block_bounds(A.indptr, A.indices, A.data, -math.inf)
    if not ok:
        return math.inf
    b = max(abs(1.0 + float(excess.max())), abs(float(low.min())))
    return b if math.isfinite(b) else math.inf


class MaxSpectrum:
    """The largest spectral radius of A[k] over a run, exact, with few eigensolves.

    At each analysed step the cheap upper bound :func:`radius_bound` of
    rho(A[k]) is computed (for symmetric A first without charging paths,
    :func:`_uncharged_bound`, which is looser: a step that even it puts below
    the level is skipped without the charging); the eigensolver (:class:`SpectrumSolver`, warm
    started from the last solved step) runs only where that bound is not below
    ``(1 - MARGIN)`` times the largest radius solved so far.  A step it skips
    has rho(A[k]) <= bound < (1 - MARGIN) max, so it cannot hold the run's
    maximum: the maximum (and its step) is the one a solve at every step
    gives, to the solver's accuracy (MARGIN covers the rounding of the bound
    and the solver's own tolerance).  Skipped steps return None (they get no
    row in ``RunResult.stability``); on the stability scenario 150-300 of its
    1201 steps are solved.  Only the radius is exact on the rows it returns:
    ``max_real`` of a non-symmetric A is the real part of the largest-|lambda|
    eigenvalue (a lower bound of the largest real part), not a second solve."""

    #: relative slack of the skip test (the issue's accuracy, 1e-6)
    MARGIN = 1e-6

    def __init__(self, tol: float = 1e-8):
        self.solver = SpectrumSolver(tol)
        self.best = -math.inf
        self.bounded = 0  # steps analysed (bounded), solved or not

    def get_state(self) -> dict[str, np.ndarray]:
        return {**self.solver.get_state(), "best": np.array(self.best),
                "bounded": np.array(self.bounded)}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self.solver.set_state({k: v for k, v in state.items() if k not in ("best", "bounded")})
        self.best = float(state["best"]) if "best" in state else -math.inf
        self.bounded = int(state["bounded"]) if "bounded" in state else 0

    def __call__(self, lin: Linearisation) -> Spectrum | None:
        self.bounded += 1
        level = (1.0 - self.MARGIN) * self.best
        if lin.symmetric and level > 0.0 and _uncharged_bound(lin) < level:
            return None  # what the charged bound (below it, tighter) would decide too
        bound, blocks = _radius_bound(lin)
        if bound < level:
            return None
        if lin.symmetric or lin.A.shape[0] <= 2:
            # the solver reuses the block bounds (computed without a cap) instead of
            # computing them again: one O(nnz) pass less per solved step
            spec = self.solver(lin, blocks)
        else:  # the radius alone: one eigs solve
            lam, it = self.solver._solve(lin.A, "LM", False, None)
            spec = Spectrum(abs(lam), lam.real, False, it)
        self.best = max(self.best, spec.spectral_radius)
        return spec


def dense_spectrum(A: sp.spmatrix) -> np.ndarray:
    """All eigenvalues of A (small grids only: for the tests)."""
    return np.linalg.eigvals(A.toarray())

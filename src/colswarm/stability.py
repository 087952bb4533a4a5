"""Per-step linearisation A[k] of the closed loop and its spectrum (Sec. 5.2).

Reading (../shared/MODEL.md): write the step as p[k+1] ~ A[k] p[k] with

    A[k] = I - eps (L_a[k] kron I_2) - alpha H[k]

* L_a[k] is the weighted Laplacian of the grid, (L_a)_ii = sum_j a_ij and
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
step's eigenvector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs, eigsh

from .controller import Controller, Geometry
from .laws import potentials as pot

STABILITY_COLUMNS = ("step", "spectral_radius", "max_real", "symmetric", "iterations")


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
    ne, npair = len(src), len(pi)
    # own blocks, entries (xx, xy, yx, yy)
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
    # off-diagonal blocks (column, 4 entries), bucketed by row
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
    # per row: sort the blocks by column (stable insertion sort, rows hold about
    # ten), merge equal columns (an edge that is also a pair), put the own block
    # in its place; each block is stored whole, so rows 2i and 2i + 1 share one
    # column pattern (a grid-only block keeps its two zeros)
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
    if len(near):
        diff, dist, det = geom.obstacle_diff[near], geom.obstacle_dist[near], geom.detected[near]
        strength, wx, wy = ctrl.obstacle_shape(diff, dist, det)
        ho = -c.alpha * obstacle_hessian(diff, strength, wx, wy)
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


class SpectrumSolver:
    """Largest |lambda| and largest real part of A[k], step after step, with the
    previous step's eigenvectors as starting vectors."""

    def __init__(self, tol: float = 1e-8):
        self.tol = tol
        self._v_lm: np.ndarray | None = None
        self._v_lr: np.ndarray | None = None

    def get_state(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in (("v_lm", self._v_lm), ("v_lr", self._v_lr))
                if v is not None}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self._v_lm = state.get("v_lm")
        self._v_lr = state.get("v_lr")

    def _solve(self, A: sp.csr_matrix, which: str, symmetric: bool,
               v0: np.ndarray | None) -> tuple[complex, np.ndarray, int]:
        count = [0]

        def mv(x: np.ndarray) -> np.ndarray:
            count[0] += 1
            return A @ x

        n = A.shape[0]
        op = LinearOperator(A.shape, matvec=mv, dtype=float)
        if v0 is not None and (v0.shape != (n,) or not np.all(np.isfinite(v0))):
            v0 = None
        if v0 is not None:
            v0 = np.real(v0).astype(float)
            if not np.any(v0):
                v0 = None
        if v0 is None:
            # ARPACK's own start vector is random and its generator's state carries
            # over between calls: a fixed one keeps runs reproducible
            v0 = np.random.default_rng(0).standard_normal(n)
        kw = {"k": 1, "which": which, "tol": self.tol, "v0": v0, "ncv": min(n, 40),
              "maxiter": 20 * n}
        try:
            if symmetric:
                w, v = eigsh(op, **kw)
            else:
                w, v = eigs(op, **kw)
        except ArpackNoConvergence as e:  # keep the best estimate, never fail a run
            w, v = e.eigenvalues, e.eigenvectors
            if len(w) == 0:
                raise
        return complex(w[0]), v[:, 0], count[0]

    def __call__(self, lin: Linearisation) -> Spectrum:
        A = lin.A
        n = A.shape[0]
        if n <= 2:
            w = np.linalg.eigvals(A.toarray())
            return Spectrum(float(np.abs(w).max()), float(w.real.max()), lin.symmetric, 0)
        sym = lin.symmetric
        lam, v, it = self._solve(A, "LM", sym, self._v_lm)
        self._v_lm = v.real if sym else v
        rho = abs(lam)
        if sym and lam.real > 0:
            max_real = lam.real  # the largest |lambda| is positive: it is also the largest
        else:
            lam_r, v_r, it_r = self._solve(A, "LA" if sym else "LR", sym, self._v_lr)
            self._v_lr = v_r.real if sym else v_r
            max_real = lam_r.real
            it += it_r
        return Spectrum(float(rho), float(max_real), sym, it)


def dense_spectrum(A: sp.spmatrix) -> np.ndarray:
    """All eigenvalues of A (small grids only: for the tests)."""
    return np.linalg.eigvals(A.toarray())

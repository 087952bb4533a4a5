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


def _blocks(rows: list, cols: list, vals: list, i: np.ndarray, j: np.ndarray,
            h: np.ndarray) -> None:
    """Append the 2x2 blocks h (K, 2, 2) at block positions (i, j) (K,)."""
    for a in (0, 1):
        for b in (0, 1):
            rows.append(2 * i + a)
            cols.append(2 * j + b)
            vals.append(h[:, a, b])


def linearise(ctrl: Controller, p: np.ndarray, geom: Geometry | None = None) -> Linearisation:
    """A[k] at positions p (N, 2), from the laws' derivatives (see the module doc)."""
    if geom is None:
        _, geom = ctrl(p)
    c = ctrl.c
    n = len(p)
    rows: list = []
    cols: list = []
    vals: list = []
    # identity
    diag = np.arange(2 * n)
    rows.append(diag)
    cols.append(diag)
    vals.append(np.ones(2 * n))
    # formation: -eps (L_a kron I_2)
    src, dst, a = ctrl.src, ctrl.dst, geom.weights
    for comp in (0, 1):
        rows += [2 * src + comp, 2 * src + comp]
        cols += [2 * src + comp, 2 * dst + comp]
        vals += [-c.eps * a, c.eps * a]
    # target: -alpha 2 kg on the x entries
    rows.append(2 * np.arange(n))
    cols.append(2 * np.arange(n))
    vals.append(np.full(n, -c.alpha * target_hessian_xx(c.kg)))
    # robot-robot
    i, j = geom.pairs[:, 0], geom.pairs[:, 1]
    if len(i):
        dx, dy = pot.pair_deltas(p, i, j)
        h = -c.alpha * repulsion_hessian(dx, dy, c.kc, c.sigma_c)
        _blocks(rows, cols, vals, i, i, h)
        _blocks(rows, cols, vals, j, j, h)
        _blocks(rows, cols, vals, i, j, -h)
        _blocks(rows, cols, vals, j, i, -h)
    # obstacles
    near = np.nonzero(geom.detecting)[0]
    if len(near):
        diff, dist, det = geom.obstacle_diff[near], geom.obstacle_dist[near], geom.detected[near]
        strength, wx, wy = ctrl.obstacle_shape(diff, dist, det)
        h = -c.alpha * obstacle_hessian(diff, strength, wx, wy)
        _blocks(rows, cols, vals, near, near, h)
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(2 * n, 2 * n))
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

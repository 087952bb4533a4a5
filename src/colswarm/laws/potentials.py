"""Potentials and their gradients: target (14)-(15), robot-robot (16)-(17),
detection (18), obstacle (22)-(25) and the gradient rule (26).

Pure numpy, no engine.  Shapes used throughout:

    N   robots,  c  obstacles,  P  unordered robot pairs
    p   (N, 2)  positions
    po  (c, 2)  obstacle centres;  R, ko, sigma_o  (c,)

Readings of the garbled print (see docs/model.md):

* the Gaussian exponents of (16) and (22) are ``-|.|^2 / sigma`` (not sigma^2),
  so that (25) reduces to (22) when sigma_x = sigma_y = 0;
* theta of (23) is the angle between the heading e_x and the line of sight
  from the robot to the obstacle, ``arccos(e_x . (p_o - p_i) / |p_o - p_i|)``;
* the constants of (24) are ``cw = 1 / (1 - exp(-cs theta_s))`` and
  ``c0 = -cw exp(-cs theta_s)`` so that w(0) = 1 and w(theta_s) = 0
  ("continuous"); the printed ``c0 = -exp(-cs theta_s)`` ("printed") is kept
  selectable;
* sigma_y of (25) is ``ky R / (r |p_i - p_o|) - |theta_s - theta|``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .weights import DISTANCE_FLOOR

C0_MODES = ("continuous", "printed")


def sqnorm(v: np.ndarray) -> np.ndarray:
    """Squared norms over the last axis of length 2 (much faster than
    np.sum(v * v, axis=-1) for such a short axis).  (..., 2) -> (...)."""
    return v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]


# --------------------------------------------------------------------------- target
def target_potential(x: np.ndarray, xg: np.ndarray, kg: float) -> np.ndarray:
    """(14): Vg_i = kg (x_i - xg_i)^2.  x, xg (N,) -> (N,)."""
    return kg * (x - xg) ** 2


def target_gradient(p: np.ndarray, xg: np.ndarray, kg: float) -> np.ndarray:
    """grad Vg_i at p_i = (2 kg (x_i - xg_i), 0).  p (N, 2), xg (N,) -> (N, 2).
    ug_i = -alpha * this (15)."""
    g = np.zeros_like(p)
    g[:, 0] = 2.0 * kg * (p[:, 0] - xg)
    return g


# --------------------------------------------------------------------- robot-robot
def repulsion_cutoff(sigma_c: float, tol: float) -> float:
    """Distance beyond which a robot-robot Gaussian of (16) is below ``tol``:
    exp(-s^2 / sigma_c) < tol  <=>  s > sqrt(sigma_c ln(1/tol)).

    Pairs farther apart than this are left out of the sum (17).  With the
    default tol = 1e-12 and sigma_c = 0.1 the cutoff is 1.66; each left-out
    pair contributes less than 2 alpha kc s tol / sigma_c to u (about 1e-12).
    This is an implementation detail, not a change of the model, and the tests
    check the cut sum against the uncut one.
    """
    return math.sqrt(sigma_c * math.log(1.0 / tol))


def pair_deltas(p: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dx, dy) = p_i - p_j for the pairs (i, j), each (P,).  Gathers per
    coordinate with np.take: several times faster than gathering rows of p."""
    x = np.ascontiguousarray(p[:, 0])
    y = np.ascontiguousarray(p[:, 1])
    return np.take(x, i) - np.take(x, j), np.take(y, i) - np.take(y, j)


def repulsion_potential(
    p: np.ndarray, i: np.ndarray, j: np.ndarray, kc: float, sigma_c: float
) -> np.ndarray:
    """(16) evaluated at r = p_i: Vc_i = kc sum_{j in Nt_i} exp(-|p_i - p_j|^2 / sigma_c).

    ``i, j`` (P,) are the unordered pairs of Nt (each pair once).  -> (N,)
    """
    dx, dy = pair_deltas(p, i, j)
    g = kc * np.exp(-(dx * dx + dy * dy) / sigma_c)
    n = len(p)
    return np.bincount(i, g, minlength=n) + np.bincount(j, g, minlength=n)


def repulsion_gradient(
    p: np.ndarray, i: np.ndarray, j: np.ndarray, kc: float, sigma_c: float
) -> np.ndarray:
    """grad_r Vc_i(r) at r = p_i, summed over the pairs (i, j) given (each once):

        grad Vc_i = -(2 kc / sigma_c) sum_j exp(-|p_i - p_j|^2 / sigma_c) (p_i - p_j)

    uc_i = -alpha * this (17), which pushes i away from j.  -> (N, 2)
    """
    n = len(p)
    dx, dy = pair_deltas(p, i, j)
    g = (-2.0 * kc / sigma_c) * np.exp(-(dx * dx + dy * dy) / sigma_c)
    fx = g * dx
    fy = g * dy
    out = np.empty((n, 2))
    # bincount is much faster than np.add.at for scatter-adds.
    out[:, 0] = np.bincount(i, fx, minlength=n) - np.bincount(j, fx, minlength=n)
    out[:, 1] = np.bincount(i, fy, minlength=n) - np.bincount(j, fy, minlength=n)
    return out


# ------------------------------------------------------------------------ obstacles
def obstacle_offsets(p: np.ndarray, po: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """diff = p_i - p_o_l (N, c, 2) and its norm (N, c)."""
    dx = p[:, 0:1] - po[None, :, 0]
    dy = p[:, 1:2] - po[None, :, 1]
    diff = np.empty(dx.shape + (2,))
    diff[:, :, 0] = dx
    diff[:, :, 1] = dy
    return diff, np.sqrt(dx * dx + dy * dy)


def detection(dist: np.ndarray, r: float, R: np.ndarray, D: float) -> np.ndarray:
    """(18): ah_il = 1 if |p_i - p_o_l| - r - R_l <= D else 0.  (N, c) bool."""
    return dist - r - R[None, :] <= D


def relative_angle(diff: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(23), as read here: theta_il = arccos(e_x . (p_o_l - p_i) / |p_o_l - p_i|)
    in [0, pi].  A robot behind the obstacle, heading at it, has theta ~ 0; one
    beside it pi/2; one that has passed it ~ pi.  A robot exactly at the centre
    (no line of sight) gets theta = pi/2 (arccos of 0; the kernels agree).  diff (N, c, 2) = p_i - p_o, dist (N, c) -> (N, c)
    (or any leading shape: diff (..., 2), dist (...))."""
    cos = -diff[..., 0] / np.maximum(dist, DISTANCE_FLOOR)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def angle_weight_constants(cs: float, theta_s: float, c0_mode: str) -> tuple[float, float]:
    """(cw, c0) of (24).  "continuous" (this project's reading): c0 = -cw e^{-cs theta_s},
    so w(0) = 1, w(theta_s) = 0.  "printed": c0 = -e^{-cs theta_s} as in the print."""
    e = math.exp(-cs * theta_s)
    cw = 1.0 / (1.0 - e)
    if c0_mode == "continuous":
        return cw, -cw * e
    if c0_mode == "printed":
        return cw, -e
    raise ValueError(f"unknown c0 mode {c0_mode!r}; expected one of {C0_MODES}")


def angle_weight(theta: np.ndarray, cs: float, theta_s: float, c0_mode: str) -> np.ndarray:
    """(24): w(theta) = cw exp(-cs theta) + c0 for 0 <= theta < theta_s, else 0."""
    cw, c0 = angle_weight_constants(cs, theta_s, c0_mode)
    return np.where((theta >= 0.0) & (theta < theta_s), cw * np.exp(-cs * theta) + c0, 0.0)


def elliptic_widths(
    theta: np.ndarray,
    dist: np.ndarray,
    R: np.ndarray,
    r: float,
    kx: float,
    ky: float,
    theta_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """sigma_x, sigma_y of (25) (N, c), for 0 <= theta < theta_s, else 0:

        sigma_x = (kx R / r) |theta_s - theta|
        sigma_y = ky R / (r |p_i - p_o|) - |theta_s - theta|

    sigma_y can be negative; ``min_elliptic_width`` gives its lower bound over the
    states where the potential is active, which the scenario check keeps
    above zero.
    """
    active = (theta >= 0.0) & (theta < theta_s)
    gap = np.abs(theta_s - theta)
    sx = (kx / r) * R[None, :] * gap
    sy = (ky / r) * R[None, :] / np.maximum(dist, DISTANCE_FLOOR) - gap
    return np.where(active, sx, 0.0), np.where(active, sy, 0.0)


def obstacle_angle_weight(law: Any, theta: np.ndarray, c: Any) -> np.ndarray:
    """w (N, c) of (24) for the obstacle potential ``law`` (colswarm.laws.table:
    1 where it is not angle-weighted); ``c`` has cs, theta_s and c0 (the
    ``control`` table)."""
    if not law.angle_weighted:
        return np.ones_like(theta)
    return angle_weight(theta, c.cs, c.theta_s, c.c0)


def obstacle_shape(law: Any, diff: np.ndarray, dist: np.ndarray, detected: np.ndarray, *,
                   ko: np.ndarray, sigma_o: np.ndarray, R: np.ndarray, r: float, D: float,
                   c: Any, shaped: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(strength ko w ah, width_x, width_y), each (N, c), of the obstacle potential
    ``law`` (colswarm.laws.table.POTENTIALS) frozen at the robots' offsets
    ``diff`` (N, c, 2), distances ``dist`` (N, c) and detection ``detected``
    (N, c), as (26) freezes them.

    ``shaped``: the scene has segment or polygon cores, so ``dist`` is the signed
    distance r = |p - c(p)| (negative inside a core): the angle (23) and the
    widths (25) take |r|, the widths at most D + r + R (the bound of the scene
    check, min_elliptic_width).  ``c`` has cs, theta_s, c0, kx, ky; ``D`` is the
    detection range of (18) in force (min(D, rho) under "sensing")."""
    wdist = dist
    if shaped:
        dist = np.abs(dist)
        wdist = np.minimum(dist, D + r + R[None, :])
    strength = ko[None, :] * detected
    width_x = np.broadcast_to(sigma_o[None, :], dist.shape)
    width_y = width_x
    if law.angle_weighted:
        theta = relative_angle(diff, dist)
        strength = strength * angle_weight(theta, c.cs, c.theta_s, c.c0)
        if law.elliptic:
            sx, sy = elliptic_widths(theta, wdist, R, r, c.kx, c.ky, c.theta_s)
            width_x = width_x + sx
            width_y = width_y + sy
    return strength, width_x, width_y


def min_elliptic_width(
    sigma_o: float, R: float, r: float, ky: float, theta_s: float, D: float
) -> float:
    """Smallest sigma_o + sigma_y of (25) over the states where it matters: the
    potential acts only while the obstacle is detected (|p - p_o| <= D + r + R,
    (18)), and sigma_y is smallest at the far edge of that range with theta = 0:

        sigma_o + ky R / (r (D + r + R)) - theta_s

    At or below zero the Gaussian of (25) is undefined or flips sign."""
    return sigma_o + ky * R / (r * (D + r + R)) - theta_s


def obstacle_potential(
    diff: np.ndarray,
    strength: np.ndarray,
    width_x: np.ndarray,
    width_y: np.ndarray,
) -> np.ndarray:
    """(22)/(25) evaluated at r = p_i, per robot and obstacle (N, c):

        V_il = ko_l w_il ah_il exp(-[dx^2 / width_x + dy^2 / width_y])

    ``strength`` = ko w ah (N, c); ``width_x = sigma_o + sigma_x`` and
    ``width_y = sigma_o + sigma_y`` (N, c), both sigma_o for the circular (22).
    Sum over axis 1 for Vo_i.
    """
    dx = diff[:, :, 0]
    dy = diff[:, :, 1]
    wx, wy = _safe_widths(strength, width_x, width_y)
    return strength * np.exp(-(dx * dx / wx + dy * dy / wy))


def _safe_widths(
    strength: np.ndarray, width_x: np.ndarray, width_y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Widths where the term is inactive (strength 0) are irrelevant but may be
    <= 0 (sigma_y far outside the detection range); replace them by 1 so that
    no 0/0 appears.  Active widths are kept above 0 by the scenario check."""
    active = strength != 0.0
    return np.where(active, width_x, 1.0), np.where(active, width_y, 1.0)


def obstacle_gradient(
    diff: np.ndarray,
    strength: np.ndarray,
    width_x: np.ndarray,
    width_y: np.ndarray,
) -> np.ndarray:
    """(26): grad_r Vo_i(r) at r = p_i with the shape (w, ah, sigma_x, sigma_y)
    frozen at p_i:  sum_l V_il * (-2 dx / width_x, -2 dy / width_y).  -> (N, 2).
    uo_i = -alpha * this."""
    v = obstacle_potential(diff, strength, width_x, width_y)
    wx, wy = _safe_widths(strength, width_x, width_y)
    g = np.empty((diff.shape[0], 2))
    g[:, 0] = np.sum(-2.0 * v * diff[:, :, 0] / wx, axis=1)
    g[:, 1] = np.sum(-2.0 * v * diff[:, :, 1] / wy, axis=1)
    return g


def face_obstacle_gradient(diff: np.ndarray, dist: np.ndarray, face: np.ndarray,
                      strength: np.ndarray, width_x: np.ndarray, width_y: np.ndarray
                      ) -> np.ndarray:
    """(26) for segment and polygon cores (colswarm.scene.shapes): sum_l J_l^T
    grad_r V_il (N, 2) (obstacle_gradient
    with each obstacle's term projected by its J: n (n . t) with n = r / |r| beside
    a face, where r = |s| n; at r = 0 the term is 0 anyway).  The arithmetic of
    kernels.shapes._shaped_force."""
    v = obstacle_potential(diff, strength, width_x, width_y)
    wx, wy = _safe_widths(strength, width_x, width_y)
    tx = -2.0 * v * diff[..., 0] / wx
    ty = -2.0 * v * diff[..., 1] / wy
    tx, ty = face_projection(tx, ty, diff, dist, face)
    return np.stack([tx.sum(axis=1), ty.sum(axis=1)], axis=1)


def face_projection(tx: np.ndarray, ty: np.ndarray, diff: np.ndarray, dist: np.ndarray,
                    face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J^T t of gradients t = (tx, ty) in r: n (n . t) beside a face of a
    segment or polygon core (n = r / |r|, r = diff (..., 2), |r| = |dist|),
    t itself elsewhere and at r = 0 (where the built-in terms are 0 anyway)."""
    s = np.abs(dist)
    on = face & (s > 0.0)
    safe = np.where(on, s, 1.0)
    nx, ny = diff[..., 0] / safe, diff[..., 1] / safe
    dot = tx * nx + ty * ny
    return np.where(on, dot * nx, tx), np.where(on, dot * ny, ty)


def face_obstacle_hessian(diff: np.ndarray, normal: np.ndarray, strength: np.ndarray,
                     width_x: np.ndarray, width_y: np.ndarray) -> np.ndarray:
    """sum_l J_l^T H_r J_l (M, 2, 2): stability.obstacle_hessian per obstacle
    of a segment or polygon core, projected onto the face normal where J = n n^T."""
    g = obstacle_potential(diff, strength, width_x, width_y)
    wx, wy = _safe_widths(strength, width_x, width_y)
    dx, dy = diff[..., 0], diff[..., 1]
    h = np.empty(diff.shape[:2] + (2, 2))
    h[..., 0, 0] = g * (4.0 * dx * dx / wx**2 - 2.0 / wx)
    h[..., 1, 1] = g * (4.0 * dy * dy / wy**2 - 2.0 / wy)
    h[..., 0, 1] = h[..., 1, 0] = g * 4.0 * dx * dy / (wx * wy)
    face = (normal[..., 0] != 0.0) | (normal[..., 1] != 0.0)
    nn = normal[..., :, None] * normal[..., None, :]
    proj = nn @ h @ nn
    return np.where(face[..., None, None], proj, h).sum(axis=1)

"""The ``--field`` underlay of videos and the viewer: the obstacle potential in
force, computed by the controller's own numpy laws (colswarm.laws)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import Scenario
from ..laws import potentials as pot
from ..laws.user import pair_context
from ..scene import shapes


def obstacle_field(sc: Scenario, X: np.ndarray, Y: np.ndarray,
                   at: np.ndarray | None = None) -> np.ndarray:
    """The obstacle potential in force, sum_l Vo_l of (22) or (25) for the
    scenario's laws, at the points (X, Y): the strength ko w ah and the widths
    frozen as the controller freezes them (colswarm.laws.potentials.obstacle_shape,
    with the detection range in force, min(D, rho) under "sensing", and the
    clamp of the widths for segment and polygon cores), at a robot standing at
    each point (``at`` None: the potential a robot there is pushed by), or at
    the robot at ``at`` (2,) (the field that one robot sees everywhere).
    The obstacles stand at their reference points (x, y)."""
    c = sc.control
    law = sc.law_objects()[1]
    obstacles = sc.obstacles
    po = np.array([[o.x, o.y] for o in obstacles], dtype=float).reshape(-1, 2)
    R = np.array([o.radius for o in obstacles], dtype=float)
    cores = shapes.Cores.of(obstacles)
    points = np.stack([np.ravel(X), np.ravel(Y)], axis=-1).astype(float)

    def offsets(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if cores.shaped:  # r = p - c(p) and the signed distance (colswarm.scene.shapes)
            diff, dist, _ = shapes.core_offsets(p, po, cores)
            return diff, dist
        return pot.obstacle_offsets(p, po)

    diff, dist = offsets(points)
    frozen = (diff, dist) if at is None else offsets(np.asarray(at, dtype=float).reshape(1, 2))
    detected = pot.detection(frozen[1], sc.robot.radius, R, c.detection_range)
    if getattr(law, "user", False):
        return _user_field(sc, law, diff, frozen, detected).reshape(np.shape(X))
    strength, wx, wy = pot.obstacle_shape(
        law, *frozen, detected, ko=np.array([o.ko for o in obstacles], dtype=float),
        sigma_o=np.array([o.sigma_o for o in obstacles], dtype=float), R=R, r=sc.robot.radius,
        D=c.detection_range, c=c, shaped=cores.shaped)
    shape = (len(points), len(obstacles))
    strength, wx, wy = (np.broadcast_to(v, shape) for v in (strength, wx, wy))
    V = pot.obstacle_potential(diff, strength, wx, wy)
    return np.where(strength != 0.0, V, 0.0).sum(axis=1).reshape(np.shape(X))


def _user_field(sc: Scenario, law: Any, diff: np.ndarray, frozen: tuple[np.ndarray, np.ndarray],
                detected: np.ndarray) -> np.ndarray:
    """sum_l V_l of a user potential (colswarm.laws.user) at the points whose
    offsets are ``diff`` (P, c, 2), over the obstacles detected from where the
    shape is frozen (``frozen``: the points' own offsets, or one robot's)."""
    obstacles = sc.obstacles
    P, nobs = diff.shape[:2]
    fdiff, fdist = (np.broadcast_to(a, (P,) + a.shape[1:]) for a in frozen)
    rows, _, _, _, ctx = pair_context(
        fdiff, fdist, np.broadcast_to(detected, (P, nobs)),
        ko=np.array([o.ko for o in obstacles], dtype=float),
        sigma_o=np.array([o.sigma_o for o in obstacles], dtype=float),
        R=np.array([o.radius for o in obstacles], dtype=float), r=sc.robot.radius,
        D=sc.control.detection_range)
    if not len(rows):
        return np.zeros(P)
    cols = ctx["obstacle"]
    V = law.potential(diff[rows, cols, 0], diff[rows, cols, 1], ctx)
    return np.bincount(rows, V, minlength=P)

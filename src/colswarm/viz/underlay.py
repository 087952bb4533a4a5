"""The ``--field`` underlay of videos and the viewer: the obstacle potential in
force, computed by the controller's own numpy laws (colswarm.laws)."""

from __future__ import annotations

import numpy as np

from ..config import Scenario
from ..laws import potentials as pot
from ..laws.table import POTENTIALS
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
    laws, c = sc.laws(), sc.control
    law = POTENTIALS[laws.potential]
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
    strength, wx, wy = pot.obstacle_shape(
        law, *frozen, detected, ko=np.array([o.ko for o in obstacles], dtype=float),
        sigma_o=np.array([o.sigma_o for o in obstacles], dtype=float), R=R, r=sc.robot.radius,
        D=c.detection_range, c=c, shaped=cores.shaped)
    shape = (len(points), len(obstacles))
    strength, wx, wy = (np.broadcast_to(v, shape) for v in (strength, wx, wy))
    V = pot.obstacle_potential(diff, strength, wx, wy)
    return np.where(strength != 0.0, V, 0.0).sum(axis=1).reshape(np.shape(X))

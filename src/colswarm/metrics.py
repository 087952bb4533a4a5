"""Per-step figures of merit, one row of metrics.csv per state p[k].

    formation_error_mean/max  mean / max over the grid's edges of |p_i - p_j - d_j|
    min_robot_distance        min over robot pairs of |p_i - p_j| (centre to centre)
    min_obstacle_clearance    min over robots and obstacles of |p_i - p_o| - r - R
                              (negative: overlapping; nan without obstacles)
    contacts_robot_robot      robot-robot overlaps detected by the engine
    contacts_robot_obstacle   robot-obstacle overlaps detected by the engine
    Vg                        sum_i kg (x_i - xg_i)^2 of (14)
    head_x_mean               mean x of the head rank (a = 0), Fig. 10
    step_max                  max_i |p_i[k] - p_i[k-1]| (0 at k = 0)
    engine_correction_max     max_i |p_i[k] - p_i[k-1] - u_i[k-1]|: how far the engine
                              moved robots away from the integrator (8); 0 up to
                              rounding in detect mode
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .controller import Controller, Geometry
from .laws.potentials import sqnorm
from .world import Contacts

COLUMNS = (
    "step",
    "formation_error_mean",
    "formation_error_max",
    "min_robot_distance",
    "min_obstacle_clearance",
    "contacts_robot_robot",
    "contacts_robot_obstacle",
    "Vg",
    "head_x_mean",
    "step_max",
    "engine_correction_max",
)
INT_COLUMNS = frozenset({"step", "contacts_robot_robot", "contacts_robot_obstacle"})


def min_pair_distance(p: np.ndarray, geom: Geometry) -> float:
    """Smallest centre distance between two robots.  The controller's pair list
    holds every pair within its cutoff, so its minimum is exact whenever it is
    not empty; otherwise a nearest-neighbour query finds it."""
    if len(p) < 2:
        return float("nan")
    if len(geom.pair_dist):
        return float(geom.pair_dist.min())
    d, _ = cKDTree(p).query(p, k=2)
    return float(d[:, 1].min())


def step_metrics(
    k: int,
    p: np.ndarray,
    geom: Geometry,
    controller: Controller,
    contacts: Contacts,
    prev_p: np.ndarray | None,
    prev_u: np.ndarray | None,
) -> list[float]:
    """The row of metrics.csv for state p[k] (values in COLUMNS order)."""
    half = controller.grid.n_undirected
    if half:
        ferr = np.sqrt(sqnorm(geom.edge_rel - controller.offsets[:half]))
        fmean, fmax = float(ferr.mean()), float(ferr.max())
    else:
        fmean = fmax = 0.0
    if geom.obstacle_dist.size:
        clear = geom.obstacle_dist - controller.r - controller.R[None, :]
        cmin = float(clear.min())
    else:
        cmin = float("nan")
    head = p[: controller.grid.files, 0]
    if prev_p is None or prev_u is None:
        smax = corr = 0.0
    else:
        dp = p - prev_p
        smax = float(np.sqrt(np.max(sqnorm(dp))))
        dc = dp - prev_u
        corr = float(np.sqrt(np.max(sqnorm(dc))))
    n_rr, n_ro = contacts.counts
    return [
        k, fmean, fmax, min_pair_distance(p, geom), cmin, n_rr, n_ro,
        controller.target_potential(p), float(head.mean()), smax, corr,
    ]

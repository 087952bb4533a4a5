"""The per-step metrics (the row of metrics.csv, colswarm.metrics) in one
pass per array; the numpy reference is ``MetricsRecorder(plain=True)``."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .codes import (
    M_CLEARANCE,
    M_CORRECTION_MAX,
    M_CORRECTIONS,
    M_ERROR_MAX,
    M_ERROR_MEAN,
    M_EVER_NEAR,
    M_HEAD_X,
    M_NEAR,
    M_NEW_REVERSALS,
    M_OSCILLATION,
    M_STAGNATING,
    M_STEP_MAX,
    M_VG,
    M_X_MIN,
    METRIC_SLOTS,
)

__all__ = ["METRIC_SLOTS", "step_metrics"]


@njit(cache=True, nogil=True, error_model="numpy")
def step_metrics(x, y, edge_rel, off, dist, R, r, detected, detecting, diff, xg, kg, leaders,
                 has_prev, prev_p, prev_u, has_prev_dp, prev_dp, d, deadband, speed,
                 stall_steps, lat_sign, ever_near, stall, dp, out):
    """The row of colswarm.metrics for state p = (x, y), in one pass per array
    (the numpy reference is ``MetricsRecorder(plain=True)``).  Updates the
    trackers lat_sign, ever_near, stall in place, writes dp = p - prev_p when
    ``has_prev`` and the values named by METRIC_SLOTS into ``out``.  ``diff``
    (N, c, 2) is the geometry's p_i - c(p_i): a robot is behind an obstacle
    where its x is negative (x_i < x_o for a circle)."""
    n = len(x)
    c = len(R)
    h = len(edge_rel)
    # formation error over the links
    s = 0.0
    emax = 0.0
    for e in range(h):
        ex = edge_rel[e, 0] - off[e, 0]
        ey = edge_rel[e, 1] - off[e, 1]
        v = math.sqrt(ex * ex + ey * ey)
        s += v
        emax = max(emax, v)
    out[M_ERROR_MEAN] = s / h if h else 0.0
    out[M_ERROR_MAX] = emax
    # clearance
    cmin = np.inf
    for i in range(n):
        for ll in range(c):
            cmin = min(cmin, dist[i, ll] - r - R[ll])
    out[M_CLEARANCE] = cmin if c else np.nan
    # target potential, head, x_min, near
    vg = 0.0
    xmin = np.inf
    near_count = 0
    for i in range(n):
        t = x[i] - xg[i]
        vg += kg * (t * t)
        xmin = min(xmin, x[i])
        near_count += detecting[i]
    out[M_VG] = vg
    hs = 0.0  # the mean x of the formation's leaders (a grid's head rank)
    for i in leaders:
        hs += x[i]
    out[M_HEAD_X] = hs / len(leaders)
    out[M_X_MIN] = xmin
    out[M_NEAR] = near_count
    smax2 = 0.0
    cmax2 = 0.0
    ncorr = 0
    osc = 0.0
    flips = 0
    tol2 = (1e-9 * d) ** 2
    if has_prev:
        for i in range(n):
            dx = x[i] - prev_p[i, 0]
            dy = y[i] - prev_p[i, 1]
            dp[i, 0] = dx
            dp[i, 1] = dy
            smax2 = max(smax2, dx * dx + dy * dy)
            cx = dx - prev_u[i, 0]
            cy = dy - prev_u[i, 1]
            c2 = cx * cx + cy * cy
            cmax2 = max(cmax2, c2)
            ncorr += c2 > tol2
            near = detecting[i]
            if has_prev_dp and near:
                ox = dx - prev_dp[i, 0]
                oy = dy - prev_dp[i, 1]
                osc += math.sqrt(ox * ox + oy * oy)
            # lateral reversals while near an obstacle
            sign = 1 if dy > deadband * d else (-1 if dy < -deadband * d else 0)
            if near and sign != 0 and lat_sign[i] != 0 and sign != lat_sign[i]:
                flips += 1
            if sign != 0:
                lat_sign[i] = sign
            # stalls in front of an obstacle that the robot detects
            if c:
                behind = False
                if near:  # detecting[i] is any(detected[i]): no obstacle is detected otherwise
                    for ll in range(c):
                        if diff[i, ll, 0] < 0.0 and detected[i, ll]:
                            behind = True
                            break
                stall[i] = stall[i] + 1 if behind and dx < speed * d else 0
    out[M_STEP_MAX] = math.sqrt(smax2)
    out[M_CORRECTION_MAX] = math.sqrt(cmax2)
    out[M_CORRECTIONS] = ncorr
    out[M_OSCILLATION] = osc / near_count if (has_prev and has_prev_dp and near_count) else 0.0
    out[M_NEW_REVERSALS] = flips
    ever = 0
    stagnating = 0
    for i in range(n):
        ever_near[i] = ever_near[i] or detecting[i]
        ever += ever_near[i]
        stagnating += stall[i] >= stall_steps
    out[M_EVER_NEAR] = ever
    out[M_STAGNATING] = stagnating


@njit(cache=True, nogil=True, error_model="numpy")
def tally_contacts(dist, R, r, k, ever_edge, ever_centre, counts, deepest, deep_at):
    """Contact validation of state k (colswarm.metrics.ContactTally; the numpy
    reference is its ``plain`` mode): for each obstacle l (and in row c, any
    obstacle) count the robots whose edge is inside (dist[i, l] < r + R[l]:
    clearance < 0) and whose centre is inside (dist[i, l] < R[l]), in place:
    counts[l] += (edge robots, centre robots, 1 if any edge, 1 if any centre),
    ever_edge / ever_centre[i, l] set, and the deepest penetration
    r + R[l] - dist[i, l] > deepest[l] with its (step, robot) in deep_at[l]
    (the first one: the lowest step, then the lowest robot; row c over the
    robots' deepest obstacle each)."""
    n = dist.shape[0]
    c = len(R)
    edge_any = 0
    centre_any = 0
    for ll in range(c):
        ne = 0
        nc = 0
        for i in range(n):
            s = dist[i, ll]
            depth = r + R[ll] - s
            if depth > 0.0:
                ne += 1
                ever_edge[i, ll] = True
                if depth > deepest[ll]:
                    deepest[ll] = depth
                    deep_at[ll, 0] = k
                    deep_at[ll, 1] = i
                if s < R[ll]:
                    nc += 1
                    ever_centre[i, ll] = True
        counts[ll, 0] += ne
        counts[ll, 1] += nc
        if ne:
            counts[ll, 2] += 1
            edge_any = 1
        if nc:
            counts[ll, 3] += 1
            centre_any = 1
    if edge_any:  # robots inside any obstacle (a robot in two counts once)
        ne = 0
        nc = 0
        for i in range(n):
            e = False
            ce = False
            top = 0.0
            for ll in range(c):
                s = dist[i, ll]
                depth = r + R[ll] - s
                if depth > 0.0:
                    e = True
                    top = max(top, depth)
                    if s < R[ll]:
                        ce = True
            if e:
                ne += 1
                ever_edge[i, c] = True
                if top > deepest[c]:
                    deepest[c] = top
                    deep_at[c, 0] = k
                    deep_at[c, 1] = i
            if ce:
                nc += 1
                ever_centre[i, c] = True
        counts[c, 0] += ne
        counts[c, 1] += nc
        counts[c, 2] += 1
        counts[c, 3] += centre_any

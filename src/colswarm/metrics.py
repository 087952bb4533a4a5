"""Per-step figures of merit, one row of metrics.csv per state p[k].

    formation_error_mean/max  mean / max over the grid's edges of |p_i - p_j - d_j|
    min_robot_distance        min over robot pairs of |p_i - p_j| (centre to centre)
    min_obstacle_clearance    min over robots and obstacles of |p_i - p_o| - r - R
                              (segments, polygons: the signed distance to the core)
                              (negative: overlapping; nan without obstacles)
    contacts_robot_robot      robot-robot overlaps detected by the engine
    contacts_robot_obstacle   robot-obstacle overlaps detected by the engine
    Vg                        sum_i kg (x_i - xg_i)^2 of (14)
    head_x_mean               mean x of the leaders (a grid's head rank a = 0), Fig. 10
    step_max                  max_i |p_i[k] - p_i[k-1]| (0 at k = 0)
    engine_correction_max     max_i |p_i[k] - p_i[k-1] - u_i[k-1]|: how far the engine
                              moved robots away from the integrator (8); 0 up to
                              rounding in detect mode
    engine_corrections        robots moved more than 1e-9 d off the integrator
    x_min                     smallest x over the robots (the tail has passed an
                              obstacle line x0 once x_min > x0)
    near_obstacle             robots within the detection range D of an obstacle (18)
    oscillation_near          mean over those robots of |p_i[k] - 2 p_i[k-1] + p_i[k-2]|
                              (the second difference; 0 for straight uniform motion)
    lateral_reversals         reversals of the lateral direction sign(y_i[k] - y_i[k-1])
                              made while near an obstacle, counted since k = 0; steps
                              with |y_i[k] - y_i[k-1]| < REVERSAL_DEADBAND d are ignored
    ever_near                 robots that have been near an obstacle at least once
    stagnating                robots stalled in front of an obstacle for at least
                              STAGNATION_STEPS consecutive steps: near it, behind it
                              (the x of p_i - c(p_i) < 0, c(p_i) the nearest point of
                              its core: x_i < x_o for a circle) and moving forward by
                              less than STAGNATION_SPEED d per step
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from . import kernels
from .laws.potentials import sqnorm
from .scene.shapes import offsets_of
from .world import Contacts

if TYPE_CHECKING:  # the metrics read a Controller's arrays; the controller names their kernel
    from .controller import Controller, Geometry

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
    "engine_corrections",
    "x_min",
    "near_obstacle",
    "oscillation_near",
    "lateral_reversals",
    "ever_near",
    "stagnating",
)
INT_COLUMNS = frozenset({"step", "contacts_robot_robot", "contacts_robot_obstacle",
                         "engine_corrections", "near_obstacle", "lateral_reversals", "ever_near",
                         "stagnating"})

# Thresholds of the per-robot trackers, fixed before any result was seen:
#: a lateral step below 1 % of the spacing is no direction at all (numerical
#: noise, formation creep), so it neither starts nor ends a reversal.
REVERSAL_DEADBAND = 0.01
#: "stalled" is a forward step below 2 % of the spacing per step, against the
#: 0.1-0.4 d per step at which the swarm travels in the paper's experiments.
STAGNATION_SPEED = 0.02
#: 50 consecutive stalled steps (a few times the ~10 steps a robot needs to
#: slide around an obstacle of radius 2.5 at 0.3 d per step).
STAGNATION_STEPS = 50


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


class MetricsRecorder:
    """Computes the row of metrics.csv for each state p[k] in turn; keeps the
    per-robot state of the trackers (last lateral sign, ever near, stall
    counters)."""

    def __init__(self, controller: Controller, plain: bool = False):
        self.ctrl = controller
        # plain: the numpy code below, the reference of kernels.step_metrics
        self.plain = plain
        self._out = np.zeros(len(kernels.METRIC_SLOTS))
        self._none = np.zeros((0, 2))
        n = controller.graph.size
        self.d = controller.graph.spacing
        self.prev_p: np.ndarray | None = None
        self.prev_dp: np.ndarray | None = None
        self.lat_sign = np.zeros(n, dtype=np.int8)
        self.ever_near = np.zeros(n, dtype=bool)
        self.stall = np.zeros(n, dtype=np.int64)
        self.reversals = 0

    @staticmethod
    def kernel_call(controller: Controller) -> tuple[object, tuple]:
        """kernels.step_metrics with stand-in arguments of the types that
        __call__ passes (for Controller.kernel_calls)."""
        ctrl = controller
        nobs = len(ctrl.R)
        x, p = np.zeros(1), np.zeros((1, 2))
        detecting = np.zeros(1, dtype=bool)
        return kernels.step_metrics, (
            x, x, np.zeros((1, 2)), ctrl._off, np.zeros((1, nobs)), ctrl.R, ctrl.r,
            np.zeros((1, nobs), dtype=bool), detecting, np.zeros((1, nobs, 2)),
            ctrl.xg, ctrl.c.kg, ctrl.graph.leaders, True, p, p, True, p, ctrl.graph.spacing,
            REVERSAL_DEADBAND, STAGNATION_SPEED, STAGNATION_STEPS, np.zeros(1, dtype=np.int8),
            detecting, np.zeros(1, dtype=np.int64), p, np.zeros(len(kernels.METRIC_SLOTS)))

    def get_state(self) -> dict[str, np.ndarray]:
        out = {"lat_sign": self.lat_sign.copy(), "ever_near": self.ever_near.copy(),
               "stall": self.stall.copy(), "reversals": np.array(self.reversals)}
        if self.prev_p is not None:
            out["prev_p"] = self.prev_p.copy()
        if self.prev_dp is not None:
            out["prev_dp"] = self.prev_dp.copy()
        return out

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self.lat_sign = state["lat_sign"].astype(np.int8)
        self.ever_near = state["ever_near"].astype(bool)
        self.stall = state["stall"].astype(np.int64)
        self.reversals = int(state["reversals"])
        self.prev_p = state.get("prev_p")
        self.prev_dp = state.get("prev_dp")

    def __call__(self, k: int, p: np.ndarray, geom: Geometry, contacts: Contacts,
                 prev_u: np.ndarray | None) -> list[float]:
        if self.plain:
            return self._plain(k, p, geom, contacts, prev_u)
        ctrl, d = self.ctrl, self.d
        has_prev = self.prev_p is not None and prev_u is not None
        has_prev_dp = has_prev and self.prev_dp is not None
        dp = np.empty_like(p) if has_prev else None
        out = self._out
        kernels.step_metrics(
            np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), geom.edge_rel,
            ctrl._off, geom.obstacle_dist, ctrl.R, ctrl.r, geom.detected, geom.detecting,
            geom.obstacle_diff, ctrl.xg, ctrl.c.kg, ctrl.graph.leaders, has_prev,
            self.prev_p if has_prev else self._none, prev_u if has_prev else self._none,
            has_prev_dp, self.prev_dp if has_prev_dp else self._none, d, REVERSAL_DEADBAND,
            STAGNATION_SPEED, STAGNATION_STEPS, self.lat_sign, self.ever_near, self.stall,
            dp if has_prev else self._none, out)
        o = dict(zip(kernels.METRIC_SLOTS, out.tolist()))
        self.reversals += int(o["new_reversals"])
        n_rr, n_ro = contacts.counts
        self.prev_p, self.prev_dp = p, dp
        row = dict(o, step=k, min_robot_distance=min_pair_distance(p, geom),
                   contacts_robot_robot=n_rr, contacts_robot_obstacle=n_ro,
                   lateral_reversals=self.reversals)
        return [int(row[c]) if c in INT_COLUMNS else row[c] for c in COLUMNS]

    def _plain(self, k: int, p: np.ndarray, geom: Geometry, contacts: Contacts,
               prev_u: np.ndarray | None) -> list[float]:
        ctrl, d = self.ctrl, self.d
        half = ctrl.graph.n_undirected
        if half:
            ferr = np.sqrt(sqnorm(geom.edge_rel - ctrl.offsets[:half]))
            fmean, fmax = float(ferr.mean()), float(ferr.max())
        else:
            fmean = fmax = 0.0
        if geom.obstacle_dist.size:
            clear = geom.obstacle_dist - ctrl.r - ctrl.R[None, :]
            cmin = float(clear.min())
            near_obs = geom.detected
            near = geom.detecting
        else:
            cmin = float("nan")
            near = np.zeros(len(p), dtype=bool)
            near_obs = np.zeros((len(p), 0), dtype=bool)
        head = p[ctrl.graph.leaders, 0]  # a grid's head rank
        smax = corr = osc = 0.0
        n_corr = 0
        prev_p, prev_dp = self.prev_p, self.prev_dp
        dp = None
        if prev_p is not None and prev_u is not None:
            dp = p - prev_p
            smax = float(np.sqrt(np.max(sqnorm(dp))))
            c2 = sqnorm(dp - prev_u)
            corr = float(np.sqrt(np.max(c2)))
            n_corr = int(np.count_nonzero(c2 > (1e-9 * d) ** 2))
            if prev_dp is not None and near.any():
                osc = float(np.sqrt(sqnorm(dp[near] - prev_dp[near])).mean())
            # lateral reversals while near
            vy = dp[:, 1]
            sign = np.where(vy > REVERSAL_DEADBAND * d, 1, np.where(vy < -REVERSAL_DEADBAND * d,
                                                                    -1, 0)).astype(np.int8)
            flip = near & (sign != 0) & (self.lat_sign != 0) & (sign != self.lat_sign)
            self.reversals += int(np.count_nonzero(flip))
            self.lat_sign = np.where(sign != 0, sign, self.lat_sign).astype(np.int8)
            # stalls in front of an obstacle that the robot detects
            if near_obs.size:
                behind = (geom.obstacle_diff[:, :, 0] < 0.0) & near_obs
                stalled = behind.any(axis=1) & (dp[:, 0] < STAGNATION_SPEED * d)
                self.stall = np.where(stalled, self.stall + 1, 0)
        self.ever_near |= near
        n_rr, n_ro = contacts.counts
        self.prev_p, self.prev_dp = p, dp
        return [
            k, fmean, fmax, min_pair_distance(p, geom), cmin, n_rr, n_ro,
            ctrl.target_potential(p), float(head.mean()), smax, corr, n_corr,
            float(p[:, 0].min()), int(np.count_nonzero(near)), osc, self.reversals,
            int(np.count_nonzero(self.ever_near)),
            int(np.count_nonzero(self.stall >= STAGNATION_STEPS)),
        ]


def inside_obstacles(p: np.ndarray, obstacles: Sequence[Any],
                     centres: np.ndarray | None = None) -> np.ndarray:
    """Which robots have their centre inside an obstacle.

    Parameters
    ----------
    p : ndarray, shape (N, 2) or (frames, N, 2)
        Robot positions, in world units (d).
    obstacles : sequence of colswarm.config.ObstacleConfig
        The scenario's obstacles (centre ``x``, ``y`` and ``radius`` R).
    centres : ndarray, shape (c, 2) or (frames, c, 2), optional
        The centres to use instead of ``x``, ``y`` (moving obstacles: per frame).

    Returns
    -------
    ndarray of bool, shape ``p.shape[:-1]``
        True where ``|p_i - p_o| < R`` for some obstacle.

    Examples
    --------
    >>> from colswarm.config import ObstacleConfig
    >>> o = ObstacleConfig(x=0.0, y=0.0, radius=1.0, ko=1.0, sigma_o=1.0)
    >>> inside_obstacles(np.array([[0.5, 0.0], [1.5, 0.0]]), [o]).tolist()
    [True, False]
    """
    inside = np.zeros(p.shape[:-1], dtype=bool)
    for l, o in enumerate(obstacles):
        if centres is None:
            ox, oy = o.x, o.y
        else:
            c = np.asarray(centres)[..., l, :]
            ox, oy = (c[0], c[1]) if c.ndim == 1 else (c[:, None, 0], c[:, None, 1])
        if getattr(o, "shape", "circle") != "circle":  # within R of the core (colswarm.scene.shapes)
            inside |= _inside_core(p, o, ox, oy)
            continue
        inside |= (p[..., 0] - ox) ** 2 + (p[..., 1] - oy) ** 2 < o.radius ** 2
    return inside


def _inside_core(p: np.ndarray, o: Any, ox: Any, oy: Any) -> np.ndarray:
    """Robots p (N, 2) or (frames, N, 2) whose centre is within R of a segment's or
    polygon's core with the reference point (ox, oy): scalars, or (frames, 1)."""

    if p.ndim == 2:
        return offsets_of(o, p, (float(ox), float(oy)))[1] < o.radius
    rx, ry = np.broadcast_to(ox, (p.shape[0], 1)), np.broadcast_to(oy, (p.shape[0], 1))
    return np.stack([offsets_of(o, q, (float(rx[f, 0]), float(ry[f, 0])))[1] < o.radius
                     for f, q in enumerate(p)])


@dataclass(frozen=True)
class Penetration:
    """How far robots went into obstacles over a run (see ``penetration``).

    Attributes
    ----------
    depth : float
        The deepest overlap, ``-min_k min_obstacle_clearance`` (robot edge into
        the obstacle, in d); 0 if no robot ever overlapped one.
    depth_step : int
        The step k of that deepest overlap (-1 if none).
    centres_inside : int
        The most robot centres inside an obstacle at once, over the recorded frames.
    centres_step : int
        The step of the frame with that many (-1 if none).
    centres_inside_last : int
        Robot centres inside an obstacle at the last recorded frame.

    Examples
    --------
    >>> from colswarm.metrics import Penetration
    >>> p = Penetration(depth=0.25, depth_step=40, centres_inside=0, centres_step=-1,
    ...                 centres_inside_last=0)
    >>> p.depth > 0, Penetration(0.0, -1, 0, -1, 0).warning() is None
    (True, True)
    """

    depth: float
    depth_step: int
    centres_inside: int
    centres_step: int
    centres_inside_last: int

    def warning(self) -> str | None:
        """A one-line warning if any robot overlapped an obstacle, else None.

        Returns
        -------
        str or None
            "WARNING: robots went into obstacles: deepest penetration ..." with
            the depth (d), its step and the robot centres inside.

        Examples
        --------
        >>> from colswarm.metrics import Penetration
        >>> print(Penetration(0.25, 40, 3, 42, 0).warning())
        WARNING: robots went into obstacles: deepest penetration 0.25 (robot edge into the
        obstacle; minimum clearance -0.25) at step 40; 3 robot centres inside an obstacle at
        most (step 42, of the recorded frames), 0 at the last frame.
        """
        if self.depth <= 0:
            return None
        head = (f"WARNING: robots went into obstacles: deepest penetration {self.depth:.3g} "
                f"(robot edge into the obstacle; minimum clearance {-self.depth:.3g}) at step {self.depth_step}; ")
        if not self.centres_inside:
            return head + "no robot centre inside an obstacle in the recorded frames."
        return head + (f"{self.centres_inside} robot centres inside an obstacle at most (step "
                       f"{self.centres_step}, of the recorded frames), "
                       f"{self.centres_inside_last} at the last frame.")


def penetration(positions: np.ndarray, frame_steps: np.ndarray, steps: np.ndarray,
                clearance: np.ndarray, obstacles: Sequence[Any],
                centres: np.ndarray | None = None) -> Penetration:
    """How far robots went into obstacles.

    Parameters
    ----------
    positions : ndarray, shape (frames, N, 2)
        The recorded frames (world units, d).
    frame_steps : ndarray, shape (frames,)
        The step k of each frame.
    steps, clearance : ndarray, shape (K + 1,)
        The ``step`` and ``min_obstacle_clearance`` columns of metrics.csv
        (every step; nan without obstacles).
    obstacles : sequence of colswarm.config.ObstacleConfig
    centres : ndarray, shape (frames, c, 2), optional
        The obstacles' centres at each frame (moving obstacles).

    Returns
    -------
    Penetration

    Examples
    --------
    >>> from colswarm.config import ObstacleConfig
    >>> o = ObstacleConfig(x=0.0, y=0.0, radius=1.0, ko=1.0, sigma_o=1.0)
    >>> pos = np.array([[[3.0, 0.0]], [[0.5, 0.0]]])
    >>> pen = penetration(pos, np.array([0, 1]), np.array([0, 1]), np.array([1.9, -0.6]), [o])
    >>> pen.depth, pen.depth_step, pen.centres_inside, pen.centres_step
    (0.6, 1, 1, 1)
    """
    if not obstacles or len(clearance) == 0 or not np.isfinite(clearance).any():
        return Penetration(0.0, -1, 0, -1, 0)
    i = int(np.nanargmin(clearance))
    depth = max(0.0, -float(clearance[i]))
    counts = inside_obstacles(positions, obstacles, centres).sum(axis=1)
    j = int(np.argmax(counts))
    n = int(counts[j])
    return Penetration(depth, int(steps[i]) if depth > 0 else -1, n,
                       int(frame_steps[j]) if n else -1, int(counts[-1]))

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
    """Smallest centre distance between two robots.  The controller found it
    among the pairs within its cutoff (Geometry.min_pair_dist), exact whenever
    a pair is within it; otherwise a nearest-neighbour query finds it."""
    if len(p) < 2:
        return float("nan")
    if geom.min_pair_dist is not None:
        return float(geom.min_pair_dist)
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
        # contact validation over every state (ContactTally, contacts.csv)
        self.contacts = ContactTally(n, controller.scenario.obstacles, controller.r, plain)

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
        out.update({"contacts/" + k: v for k, v in self.contacts.get_state().items()})
        return out

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self.lat_sign = state["lat_sign"].astype(np.int8)
        self.ever_near = state["ever_near"].astype(bool)
        self.stall = state["stall"].astype(np.int64)
        self.reversals = int(state["reversals"])
        self.prev_p = state.get("prev_p")
        self.prev_dp = state.get("prev_dp")
        tally = {k[len("contacts/"):]: v for k, v in state.items() if k.startswith("contacts/")}
        if tally:  # (a checkpoint written before contact validation has none: the
            self.contacts.set_state(tally)  # tally then counts from the resumed step on)

    def __call__(self, k: int, p: np.ndarray, geom: Geometry, contacts: Contacts,
                 prev_u: np.ndarray | None) -> list[float]:
        self.contacts(k, geom.obstacle_dist, self.ctrl.R)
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


# ------------------------------------------------------------------ contact validation
#: the columns of contacts.csv, one row per obstacle and a last row "any"
CONTACT_COLUMNS = (
    "obstacle", "shape", "inside_edge_robot_steps", "inside_centre_robot_steps",
    "inside_edge_robots", "inside_centre_robots", "inside_edge_steps", "inside_centre_steps",
    "deepest_penetration", "deepest_step", "deepest_robot", "from_step", "states",
)


@dataclass(frozen=True)
class ContactRow:
    """Contact validation of one obstacle (or of all of them: ``obstacle = "any"``).

    A robot is "edge inside" an obstacle where its disc overlaps it (clearance
    ``dist - r - R < 0``, dist the distance of the robot's centre to the core,
    signed for polygons) and "centre inside" where its centre is within the
    obstacle (``dist < R``), at a state p[k].  Counted over every state
    k = from_step..from_step + states - 1, whatever the frame stride.

    Attributes
    ----------
    obstacle : str
        The obstacle's index in the scenario ("0", "1", ...), or "any".
    shape : str
        Its shape ("circle", "segment", ...; "" for "any").
    inside_edge_robot_steps, inside_centre_robot_steps : int
        Sums over the states of the robots edge (centre) inside.
    inside_edge_robots, inside_centre_robots : int
        Robots that were edge (centre) inside at least once.
    inside_edge_steps, inside_centre_steps : int
        States with at least one robot edge (centre) inside.
    deepest_penetration : float
        The largest ``r + R - dist`` (d): how far a robot's edge went in; 0 if none.
    deepest_step, deepest_robot : int
        Where it happened (the first state and robot of that depth); -1 if none.
    from_step, states : int
        The states counted (from_step > 0 only for a run resumed from a
        checkpoint written before contact validation existed).

    Examples
    --------
    >>> from colswarm.metrics import ContactRow
    >>> row = ContactRow("0", "circle", inside_edge_robot_steps=4, inside_edge_robots=2,
    ...                  deepest_penetration=0.2, deepest_step=7, deepest_robot=3, states=50)
    >>> row.inside_edge_robot_steps / row.states
    0.08
    """

    obstacle: str
    shape: str
    inside_edge_robot_steps: int = 0
    inside_centre_robot_steps: int = 0
    inside_edge_robots: int = 0
    inside_centre_robots: int = 0
    inside_edge_steps: int = 0
    inside_centre_steps: int = 0
    deepest_penetration: float = 0.0
    deepest_step: int = -1
    deepest_robot: int = -1
    from_step: int = 0
    states: int = 0


@dataclass(frozen=True)
class ContactReport:
    """Contact validation of a run: how much and how often robots were inside obstacles.

    Per obstacle and over all of them (``RunResult.contacts``, the run
    folder's contacts.csv).

    Attributes
    ----------
    rows : tuple of ContactRow
        One per obstacle, in the scenario's order.
    any : ContactRow
        Over all obstacles at once (a robot inside two obstacles counts once).

    Examples
    --------
    >>> from colswarm.metrics import ContactReport, ContactRow
    >>> rep = ContactReport((ContactRow("0", "circle", 5, 0, 2, 0, 3, 0, 0.25, 40, 7, 0, 100),),
    ...                     ContactRow("any", "", 5, 0, 2, 0, 3, 0, 0.25, 40, 7, 0, 100))
    >>> rep.any.inside_edge_robots, rep.rows[0].deepest_step
    (2, 40)
    """

    rows: tuple[ContactRow, ...]
    any: ContactRow

    def measures(self) -> dict[str, Any]:
        """The run's contact measures, over all obstacles.

        Returns
        -------
        dict
            {name: value} for the names of colswarm.measures.CONTACT_MEASURES:
            ints, and ``deepest_penetration`` a float (d).

        Examples
        --------
        >>> from colswarm.metrics import ContactReport, ContactRow
        >>> row = ContactRow("any", "", 5, 0, 2, 0, 3, 0, 0.25, 40, 7, 0, 100)
        >>> m = ContactReport((), row).measures()
        >>> m["inside_edge_robot_steps"], m["deepest_penetration"], m["inside_steps"]
        (5, 0.25, 3)
        """
        a = self.any
        return {"inside_edge_robot_steps": a.inside_edge_robot_steps,
                "inside_centre_robot_steps": a.inside_centre_robot_steps,
                "inside_edge_robots": a.inside_edge_robots,
                "inside_centre_robots": a.inside_centre_robots,
                "deepest_penetration": a.deepest_penetration,
                "inside_steps": a.inside_edge_steps}

    def deepest_obstacle(self) -> str | None:
        """The obstacle of the deepest penetration.

        Returns
        -------
        str or None
            Its index in the scenario ("0", "1", ...), None if no robot went in.

        Examples
        --------
        >>> from colswarm.metrics import ContactReport, ContactRow
        >>> rows = (ContactRow("0", "circle", 1, 0, 1, 0, 1, 0, 0.1, 3, 2, 0, 9),
        ...         ContactRow("1", "segment", 2, 0, 1, 0, 2, 0, 0.3, 5, 4, 0, 9))
        >>> ContactReport(rows, ContactRow("any", "", 3, 0, 2, 0, 3, 0, 0.3, 5, 4, 0, 9)
        ...               ).deepest_obstacle()
        '1'
        """
        a = self.any
        if a.deepest_penetration <= 0:
            return None
        deep = [r for r in self.rows if r.deepest_penetration == a.deepest_penetration]
        there = [r for r in deep if (r.deepest_step, r.deepest_robot) == (a.deepest_step,
                                                                           a.deepest_robot)]
        return (there or deep)[0].obstacle if (there or deep) else None

    def summary(self) -> str:
        """One line for the run's summary (``colswarm run`` prints it).

        Returns
        -------
        str
            The ``any`` row in words.

        Examples
        --------
        >>> from colswarm.metrics import ContactReport, ContactRow
        >>> row = ContactRow("0", "circle", 5, 0, 2, 0, 3, 0, 0.25, 40, 7, 0, 100)
        >>> print(ContactReport((row,), ContactRow("any", "", *list(vars(row).values())[2:])
        ...                     ).summary())  # doctest: +NORMALIZE_WHITESPACE
        contacts: 5 robot-steps with a robot's edge inside an obstacle (2 robots, in 3 of
        100 steps), deepest 0.25 d (robot 7, step 40, obstacle 0); 0 robot-steps with its
        centre inside
        """
        a = self.any
        since = f" (counted from step {a.from_step})" if a.from_step else ""
        if not self.rows:
            return "contacts: no obstacles"
        if not a.inside_edge_robot_steps:
            return f"contacts: no robot inside an obstacle in {a.states} steps{since}"
        return (f"contacts: {a.inside_edge_robot_steps} robot-steps with a robot's edge inside an "
                f"obstacle ({a.inside_edge_robots} robots, in {a.inside_edge_steps} of "
                f"{a.states} steps), deepest {a.deepest_penetration:.3g} d (robot "
                f"{a.deepest_robot}, step {a.deepest_step}, obstacle {self.deepest_obstacle()}); "
                f"{a.inside_centre_robot_steps} robot-steps with its centre inside"
                + (f" ({a.inside_centre_robots} robots)" if a.inside_centre_robots else "")
                + since)

    def csv(self) -> str:
        """The text of contacts.csv.

        Returns
        -------
        str
            A header of CONTACT_COLUMNS, one row per obstacle, then the row "any".

        Examples
        --------
        >>> from colswarm.metrics import ContactReport, ContactRow
        >>> print(ContactReport((), ContactRow("any", "", states=3)).csv().splitlines()[1])
        any,,0,0,0,0,0,0,0.0,-1,-1,0,3
        """
        lines = [",".join(CONTACT_COLUMNS)]
        for r in (*self.rows, self.any):
            vals = [getattr(r, c) for c in CONTACT_COLUMNS]
            lines.append(",".join(repr(v) if isinstance(v, float) else str(v) for v in vals))
        return "\n".join(lines) + "\n"

    @classmethod
    def from_columns(cls, cols: dict[str, list[str]]) -> ContactReport:
        """The report of contacts.csv's columns.

        Parameters
        ----------
        cols : dict of list of str
            {column of CONTACT_COLUMNS: its cells, as read}.

        Returns
        -------
        ContactReport

        Raises
        ------
        ValueError
            A cell that is not a number, or a last row that is not "any".

        Examples
        --------
        >>> from colswarm.metrics import CONTACT_COLUMNS, ContactReport, ContactRow
        >>> text = ContactReport((), ContactRow("any", "", states=9)).csv().splitlines()
        >>> cells = [line.split(",") for line in text[1:]]
        >>> rep = ContactReport.from_columns({c: [r[i] for r in cells]
        ...                                   for i, c in enumerate(CONTACT_COLUMNS)})
        >>> rep.any.inside_edge_robot_steps, rep.any.states
        (0, 9)
        """
        rows = []
        for j in range(len(cols["obstacle"])):
            kw: dict[str, Any] = {}
            for c in CONTACT_COLUMNS:
                v = cols[c][j]
                kw[c] = v if c in ("obstacle", "shape") else (
                    float(v) if c == "deepest_penetration" else int(v))
            rows.append(ContactRow(**kw))
        if not rows or rows[-1].obstacle != "any":
            raise ValueError("the last row must be obstacle 'any'")
        rep = cls(tuple(rows[:-1]), rows[-1])
        problem = rep.inconsistency()
        if problem:
            raise ValueError(problem)
        return rep

    def inconsistency(self, n_robots: int | None = None) -> str | None:
        """What no tally can give (a damaged or hand-edited contacts.csv), or None.

        Negative counts, more robots or steps than there were, an "any" row
        outside what its obstacles' rows allow, a depth without its step.

        Parameters
        ----------
        n_robots : int, optional
            The run's robots (bounds the robots and robot-steps).

        Returns
        -------
        str or None

        Examples
        --------
        >>> from colswarm.metrics import ContactReport, ContactRow
        >>> row = ContactRow("0", "circle", 5, 0, 2, 0, 3, 0, 0.25, 4, 7, 0, 9)
        >>> ContactReport((row,), ContactRow("any", "", 9, 0, 2, 0, 3, 0, 0.25, 4, 7, 0, 9)
        ...               ).inconsistency()
        'row any: 9 robot-steps inside, but its obstacles hold 5 at most together'
        """
        counts = ("inside_edge_robot_steps", "inside_centre_robot_steps", "inside_edge_robots",
                  "inside_centre_robots", "inside_edge_steps", "inside_centre_steps")
        for r in (*self.rows, self.any):
            where = f"row {r.obstacle}"
            if any(getattr(r, c) < 0 for c in counts) or r.states < 0 or r.from_step < 0:
                return f"{where}: a negative count"
            if (r.from_step, r.states) != (self.any.from_step, self.any.states):
                return f"{where}: other states counted than row any's"
            if r.inside_edge_steps > r.states or r.inside_centre_steps > r.inside_edge_steps:
                return f"{where}: more steps with a robot inside than the {r.states} counted"
            if r.inside_centre_robot_steps > r.inside_edge_robot_steps \
                    or r.inside_centre_robots > r.inside_edge_robots:
                return f"{where}: more robots with the centre inside than with the edge inside"
            if not (r.inside_edge_steps <= r.inside_edge_robot_steps
                    <= r.inside_edge_steps * max(n_robots or r.inside_edge_robot_steps, 1)) \
                    or r.inside_edge_robots > r.inside_edge_robot_steps \
                    or (r.inside_edge_robot_steps > 0) != (r.inside_edge_robots > 0):
                return f"{where}: robot-steps, robots and steps inside that do not agree"
            if n_robots is not None and r.inside_edge_robots > n_robots:
                return f"{where}: {r.inside_edge_robots} robots inside, of {n_robots}"
            deep = r.deepest_penetration
            if not deep >= 0 or (deep > 0) != (r.inside_edge_robot_steps > 0) or (
                    deep > 0 and not (r.from_step <= r.deepest_step < r.from_step + r.states
                                      and r.deepest_robot >= 0)):
                return f"{where}: a deepest penetration without its robot-steps, step or robot"
        a, rows = self.any, self.rows
        if rows:
            most = sum(r.inside_edge_robot_steps for r in rows)
            if not max(r.inside_edge_robot_steps for r in rows) <= a.inside_edge_robot_steps <= most:
                return (f"row any: {a.inside_edge_robot_steps} robot-steps inside, but its "
                        f"obstacles hold {most} at most together")
            if a.deepest_penetration != max(r.deepest_penetration for r in rows):
                return "row any: its deepest penetration is not its obstacles' deepest"
        elif a.inside_edge_robot_steps:
            return "row any: robots inside, but no obstacle"
        return None


class ContactTally:
    """Counts, state by state, the robots inside each obstacle (ContactRow's
    definitions) with kernels.tally_contacts, or in numpy (``plain``, its
    reference).  Its state travels in the run's checkpoint."""

    def __init__(self, n: int, obstacles: Sequence[Any], r: float, plain: bool = False):
        self.plain = plain
        self.r = float(r)
        self.shapes = tuple(getattr(o, "shape", "circle") for o in obstacles)
        c = len(self.shapes)
        self.ever_edge = np.zeros((n, c + 1), dtype=bool)
        self.ever_centre = np.zeros((n, c + 1), dtype=bool)
        self.counts = np.zeros((c + 1, 4), dtype=np.int64)
        self.deepest = np.zeros(c + 1)
        self.deep_at = np.full((c + 1, 2), -1, dtype=np.int64)
        self.from_step = 0
        self.states = 0

    @staticmethod
    def kernel_call(controller: Controller) -> tuple[object, tuple]:
        """kernels.tally_contacts with stand-in arguments (Controller.kernel_calls)."""
        c = len(controller.R)
        return kernels.tally_contacts, (
            np.zeros((1, c)), controller.R, controller.r, 0, np.zeros((1, c + 1), dtype=bool),
            np.zeros((1, c + 1), dtype=bool), np.zeros((c + 1, 4), dtype=np.int64),
            np.zeros(c + 1), np.zeros((c + 1, 2), dtype=np.int64))

    def __call__(self, k: int, dist: np.ndarray, R: np.ndarray) -> None:
        if not self.states:
            self.from_step = k
        self.states += 1
        if not len(R):
            return
        if self.plain:
            self._plain(k, dist, R)
            return
        kernels.tally_contacts(dist, R, self.r, k, self.ever_edge, self.ever_centre,
                               self.counts, self.deepest, self.deep_at)

    def _plain(self, k: int, dist: np.ndarray, R: np.ndarray) -> None:
        depth = self.r + R[None, :] - dist  # (N, c)
        edge = depth > 0.0
        centre = dist < R[None, :]
        edge = np.concatenate([edge, edge.any(axis=1, keepdims=True)], axis=1)
        centre = np.concatenate([centre, centre.any(axis=1, keepdims=True)], axis=1)
        self.ever_edge |= edge
        self.ever_centre |= centre
        ne, nc = edge.sum(axis=0), centre.sum(axis=0)
        self.counts += np.stack([ne, nc, ne > 0, nc > 0], axis=1)
        masked = np.where(edge[:, :-1], depth, 0.0)
        cols = list(range(len(R))) + [-1]
        for j, col in enumerate(cols):
            d = masked if col == -1 else masked[:, [col]]
            flat = d.max(axis=1) if col == -1 else d[:, 0]
            i = int(np.argmax(flat))  # the lowest robot of the largest depth
            if flat[i] > self.deepest[j]:
                self.deepest[j] = flat[i]
                self.deep_at[j] = (k, i)

    def get_state(self) -> dict[str, np.ndarray]:
        return {"ever_edge": self.ever_edge.copy(), "ever_centre": self.ever_centre.copy(),
                "counts": self.counts.copy(), "deepest": self.deepest.copy(),
                "deep_at": self.deep_at.copy(), "from_step": np.array(self.from_step),
                "states": np.array(self.states)}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """From get_state's arrays; ValueError naming one of the wrong shape."""
        want = {"ever_edge": self.ever_edge.shape, "ever_centre": self.ever_centre.shape,
                "counts": self.counts.shape, "deepest": self.deepest.shape,
                "deep_at": self.deep_at.shape, "from_step": (), "states": ()}
        for name, shape in want.items():
            if np.shape(state[name]) != shape:
                raise ValueError(f"contacts/{name} has shape {np.shape(state[name])}, not {shape}")
        self.ever_edge = np.asarray(state["ever_edge"], dtype=bool).copy()
        self.ever_centre = np.asarray(state["ever_centre"], dtype=bool).copy()
        self.counts = np.asarray(state["counts"], dtype=np.int64).copy()
        self.deepest = np.asarray(state["deepest"], dtype=np.float64).copy()
        self.deep_at = np.asarray(state["deep_at"], dtype=np.int64).copy()
        self.from_step = int(state["from_step"])
        self.states = int(state["states"])

    def report(self) -> ContactReport:
        """The ContactReport of the states counted so far."""
        ee, ec = self.ever_edge.sum(axis=0), self.ever_centre.sum(axis=0)
        names = [str(j) for j in range(len(self.shapes))] + ["any"]
        shapes = [*self.shapes, ""]
        rows = [ContactRow(names[j], shapes[j], int(self.counts[j, 0]), int(self.counts[j, 1]),
                           int(ee[j]), int(ec[j]), int(self.counts[j, 2]), int(self.counts[j, 3]),
                           float(self.deepest[j]), int(self.deep_at[j, 0]),
                           int(self.deep_at[j, 1]), self.from_step, self.states)
                for j in range(len(names))]
        return ContactReport(tuple(rows[:-1]), rows[-1])

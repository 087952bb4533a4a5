"""The control input (9): u = uf + ug + uc + uo, each term kept by name.

    uf_i = -eps sum_{j in N_i} a_ij (p_i - p_j - d_j)            (13)
    ug_i = -alpha grad Vg_i(p_i)                                  (15)
    uc_i = -alpha grad Vc_i(p_i)                                  (17)
    uo_i = -alpha grad_r Vo_i(r) at r = p_i, shape frozen at p_i  (26)

:class:`Controller` evaluates all of it for the whole swarm at once (numpy,
vectorised) and also returns the geometry it computed on the way
(:class:`Geometry`) so that the per-step metrics need not compute it again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .config import Scenario
from .laws import potentials as pot
from .laws.weights import edge_weights
from .patterns import Laws


#: Verlet skin, in units of the spacing d (see PairSearch).
VERLET_SKIN = 0.5


@dataclass(frozen=True)
class Control:
    """The four terms of (9), each (N, 2)."""

    uf: np.ndarray
    ug: np.ndarray
    uc: np.ndarray
    uo: np.ndarray

    TERMS = ("uf", "ug", "uc", "uo")

    @property
    def u(self) -> np.ndarray:
        return self.uf + self.ug + self.uc + self.uo


@dataclass(frozen=True)
class Geometry:
    """What the controller measured at p[k]."""

    edge_rel: np.ndarray  # (H, 2) p_i - p_j per undirected edge (src < dst)
    edge_dist: np.ndarray  # (H,)
    weights: np.ndarray  # (E,) a_ij per directed edge (Grid.edges order)
    pairs: np.ndarray  # (P, 2) robot pairs within the repulsion cutoff
    pair_dist: np.ndarray  # (P,)
    obstacle_diff: np.ndarray  # (N, c, 2) p_i - p_o
    obstacle_dist: np.ndarray  # (N, c)
    detected: np.ndarray  # (N, c) ah_il of (18)
    detecting: np.ndarray  # (N,) ah_i: robot i detects some obstacle


class PairSearch:
    """Robot pairs within ``cutoff``, exactly, with a Verlet list updated in part.

    The KD-tree search of all pairs (the costliest part of a step) is replaced
    by a candidate list of the pairs within ``cutoff + skin`` of each other at
    reference positions r_i, filtered by the current distance at every call.
    Positions are taken relative to the swarm's centroid (a common shift
    changes no distance).  Invariant: the list holds every pair with
    |r_i - r_j| <= cutoff + skin.  While every robot is within skin/2 of its
    reference, a pair left out is then farther apart than ``cutoff``, so the
    result equals a fresh search at every step.

    Robots that moved farther ("movers") get new references and their pairs
    are searched again: against the KD-tree of the last full search for the
    robots whose references are still that tree's, and against a small tree
    of the robots whose references moved since.  A full search runs when more
    than N/8 references have moved since the last one, or the list has grown
    with stale pairs.  The tests check the result against a fresh search at
    every step.
    """

    def __init__(self, cutoff: float, skin: float):
        self.cutoff = cutoff
        self.skin = skin
        self.full_searches = 0
        self.partial_updates = 0
        self._ref: np.ndarray | None = None  # (N, 2) references, centroid frame
        self._tree: cKDTree | None = None  # KD-tree of the references at the last full search
        self._changed = np.zeros(0, dtype=bool)
        e = np.empty(0, dtype=np.intp)
        self._cand = (e, e)
        self._full_size = 0

    @staticmethod
    def fresh(p: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """All pairs (i, j), i < j, with |p_i - p_j| <= radius, from a KD-tree."""
        if len(p) < 2:
            e = np.empty(0, dtype=np.intp)
            return e, e
        tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
        pairs = tree.query_pairs(radius, output_type="ndarray")
        return np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])

    def _full(self, s: np.ndarray) -> None:
        self._ref = s.copy()
        # the tree keeps its own copy: cKDTree does not copy contiguous input, and
        # _ref is updated in place by the partial updates
        self._tree_data = s.copy()
        self._tree = cKDTree(self._tree_data, balanced_tree=False, compact_nodes=False)
        pairs = self._tree.query_pairs(self.cutoff + self.skin, output_type="ndarray")
        self._cand = (np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1]))
        self._changed = np.zeros(len(s), dtype=bool)  # reference moved since the tree
        self._full_size = len(pairs)
        self.full_searches += 1

    def _update(self, p: np.ndarray) -> None:
        s = p - np.array([p[:, 0].mean(), p[:, 1].mean()])
        if self._ref is None or self._ref.shape != s.shape or len(s) < 2:
            self._full(s)
            return
        ref = self._ref
        moved = np.nonzero(pot.sqnorm(s - ref) > (0.5 * self.skin) ** 2)[0]
        if len(moved) == 0:
            return
        ci, cj = self._cand
        changed = self._changed.copy()
        changed[moved] = True
        n_changed = int(changed.sum())
        if (n_changed > len(s) // 8 or len(ci) > 2 * self._full_size + 1000
                or not np.isfinite(s).all()):
            self._full(s)
            return
        ref[moved] = s[moved]
        self._changed = changed
        reach = self.cutoff + self.skin
        mover = np.zeros(len(s), dtype=bool)
        mover[moved] = True
        keep = ~(mover[ci] | mover[cj])
        # pairs of the movers with robots whose reference is still the tree's ...
        tm = cKDTree(ref[moved], balanced_tree=False, compact_nodes=False)
        h1 = tm.sparse_distance_matrix(self._tree, reach, output_type="ndarray")
        a1, b1 = moved[h1["i"]], h1["j"].astype(np.intp)
        ok1 = ~changed[b1]
        # ... and with the robots whose reference has moved since (movers included)
        u = np.nonzero(changed)[0]
        tu = cKDTree(ref[u], balanced_tree=False, compact_nodes=False)
        h2 = tm.sparse_distance_matrix(tu, reach, output_type="ndarray")
        a2, b2 = moved[h2["i"]], u[h2["j"]]
        ok2 = (a2 != b2) & (~mover[b2] | (a2 < b2))  # mover pairs are found both ways
        a = np.concatenate([a1[ok1], a2[ok2]])
        b = np.concatenate([b1[ok1], b2[ok2]])
        self._cand = (np.concatenate([ci[keep], np.minimum(a, b)]),
                      np.concatenate([cj[keep], np.maximum(a, b)]))
        self.partial_updates += 1

    def get_state(self) -> dict[str, np.ndarray]:
        """Everything the next calls depend on (for checkpoints)."""
        if self._ref is None:
            return {}
        return {"ref": self._ref.copy(), "tree_data": self._tree_data.copy(),
                "cand_i": self._cand[0].copy(), "cand_j": self._cand[1].copy(),
                "changed": self._changed.copy(),
                "counters": np.array([self._full_size, self.full_searches, self.partial_updates])}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        if not state:
            return
        self._ref = state["ref"].copy()
        self._tree_data = state["tree_data"].copy()
        self._tree = cKDTree(self._tree_data, balanced_tree=False, compact_nodes=False)
        self._cand = (state["cand_i"].astype(np.intp), state["cand_j"].astype(np.intp))
        self._changed = state["changed"].astype(bool)
        self._full_size, self.full_searches, self.partial_updates = (
            int(v) for v in state["counters"])

    def __call__(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs (i, j), each (P,), with |p_i - p_j| <= cutoff, and their squared
        distances (P,)."""
        self._update(p)
        ci, cj = self._cand
        dx, dy = pot.pair_deltas(p, ci, cj)
        d2 = dx * dx + dy * dy
        keep = np.nonzero(d2 <= self.cutoff * self.cutoff)[0]
        return np.take(ci, keep), np.take(cj, keep), np.take(d2, keep)


class Controller:
    """u = uf + ug + uc + uo of (9) for the laws ``laws`` and the parameters of
    ``scenario``.  Call it on positions (N, 2); it returns (Control, Geometry)."""

    def __init__(self, scenario: Scenario, laws: Laws):
        scenario.check_model(laws.pattern)
        self.scenario = scenario
        self.laws = laws
        c = scenario.control
        self.c = c
        grid = scenario.grid
        self.grid = grid
        self.d = grid.spacing
        self.r = scenario.robot.radius
        self.src, self.dst = grid.edges
        self.offsets = grid.offsets
        # target x per robot: common xg, or xg - a d for rank a (Fig. 7)
        t = scenario.target
        if t.mode == "common":
            self.xg = np.full(grid.size, t.xg)
        else:
            self.xg = t.xg - grid.rank * grid.spacing
        obs = scenario.obstacles
        self.po = np.array([[o.x, o.y] for o in obs], dtype=float).reshape(-1, 2)
        self.R = np.array([o.radius for o in obs], dtype=float)
        self.ko = np.array([o.ko for o in obs], dtype=float)
        self.sigma_o = np.array([o.sigma_o for o in obs], dtype=float)
        # Nt_i of (16) is the robots within rho; beyond the Gaussian cutoff their
        # terms are below c.cutoff_tol and are skipped (see repulsion_cutoff).
        self.cutoff = min(c.rho, pot.repulsion_cutoff(c.sigma_c, c.cutoff_tol))
        self.search = PairSearch(self.cutoff, skin=VERLET_SKIN * grid.spacing)

    # ------------------------------------------------------------------ terms
    def obstacle_shape(
        self, diff: np.ndarray, dist: np.ndarray, detected: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(strength ko w ah, width_x, width_y), each (N, c), of the obstacle
        potential in force, frozen at the current positions."""
        c = self.c
        strength = self.ko[None, :] * detected
        width_x = np.broadcast_to(self.sigma_o[None, :], dist.shape)
        width_y = width_x
        if self.laws.potential in ("angle", "elliptic"):
            theta = pot.relative_angle(diff, dist)
            strength = strength * pot.angle_weight(theta, c.cs, c.theta_s, c.c0)
            if self.laws.potential == "elliptic":
                sx, sy = pot.elliptic_widths(theta, dist, self.R, self.r, c.kx, c.ky, c.theta_s)
                width_x = width_x + sx
                width_y = width_y + sy
        return strength, width_x, width_y

    def edge_vectors(self, p: np.ndarray) -> np.ndarray:
        """p_i - p_j (H, 2) for the grid's undirected edges (src < dst), in the order
        of ``Grid.edges``: back edges first, then right edges.  Plain slices of the
        (m, n, 2) grid, much faster than gathering by index."""
        g = p.reshape(self.grid.ranks, self.grid.files, 2)
        back = (g[:-1, :] - g[1:, :]).reshape(-1, 2)
        right = (g[:, :-1] - g[:, 1:]).reshape(-1, 2)
        return np.concatenate([back, right])

    def scatter_edges(self, v: np.ndarray) -> np.ndarray:
        """sum_{j in N_i} v_ij for every robot i (N, 2), for v (E, 2) given per
        directed edge in the order of ``Grid.edges``."""
        m, n = self.grid.ranks, self.grid.files
        nb, nr = (m - 1) * n, m * (n - 1)
        h = nb + nr
        out = np.zeros((m, n, 2))
        out[:-1, :] += v[:nb].reshape(m - 1, n, 2)
        out[:, :-1] += v[nb:h].reshape(m, n - 1, 2)
        out[1:, :] += v[h:h + nb].reshape(m - 1, n, 2)
        out[:, 1:] += v[h + nb:].reshape(m, n - 1, 2)
        return out.reshape(-1, 2)

    def __call__(self, p: np.ndarray) -> tuple[Control, Geometry]:
        c = self.c
        n = len(p)
        # obstacles: distances and detection (18)
        diff, dist = pot.obstacle_offsets(p, self.po)
        detected = pot.detection(dist, self.r, self.R, c.D)
        detecting = np.zeros(n, dtype=bool)  # ah_i: robot i detects some obstacle
        for col in detected.T:
            detecting |= col
        # formation (13), over directed edges: each undirected edge both ways
        half = self.edge_vectors(p)
        hdist = np.sqrt(pot.sqnorm(half))
        if self.laws.weight == "20":  # a_ij != a_ji: it depends on ah of the source i
            a = edge_weights("20", np.concatenate([hdist, hdist]), d=self.d, rho=c.rho,
                             sigma=c.sigma, detecting=np.take(detecting, self.src))
        else:  # symmetric: evaluate once per undirected edge
            ah = edge_weights(self.laws.weight, hdist, d=self.d, rho=c.rho, sigma=c.sigma,
                              detecting=detecting[:0])
            a = np.concatenate([ah, ah])
        h = len(half)
        e_fwd = a[:h, None] * (half - self.offsets[:h])  # i = src, j = dst
        e_bwd = a[h:, None] * (-half - self.offsets[h:])  # the reverse edges
        uf = -c.eps * self.scatter_edges(np.concatenate([e_fwd, e_bwd]))
        # target (15)
        ug = -c.alpha * pot.target_gradient(p, self.xg, c.kg)
        # robot-robot (17), over the pairs within the cutoff
        pi, pj, d2 = self.search(p)
        uc = -c.alpha * pot.repulsion_gradient(p, pi, pj, c.kc, c.sigma_c)
        # obstacles (26): only robots that detect an obstacle (ah = 1) feel one
        uo = np.zeros((n, 2))
        near = np.nonzero(detecting)[0]
        if len(near):
            sub = diff[near], dist[near], detected[near]
            strength, wx, wy = self.obstacle_shape(*sub)
            uo[near] = -c.alpha * pot.obstacle_gradient(sub[0], strength, wx, wy)
        geom = Geometry(half, hdist, a, np.stack([pi, pj], axis=1), np.sqrt(d2), diff, dist,
                        detected, detecting)
        return Control(uf, ug, uc, uo), geom

    # ------------------------------------------------------------ potentials
    def target_potential(self, p: np.ndarray) -> float:
        """Vg = sum_i Vg_i(p_i) of (14)."""
        return float(np.sum(pot.target_potential(p[:, 0], self.xg, self.c.kg)))

"""The control input (9): u = uf + ug + uc + uo, each term kept by name.

    uf_i = -eps sum_{j in N_i} a_ij (p_i - p_j - d_j)            (13)
    ug_i = -alpha grad Vg_i(p_i)                                  (15)
    uc_i = -alpha grad Vc_i(p_i)                                  (17)
    uo_i = -alpha grad_r Vo_i(r) at r = p_i, shape frozen at p_i  (26)

:class:`Controller` evaluates all of it for the whole swarm at once (compiled
kernels, or the plain numpy reference) and also returns the geometry it
computed on the way (:class:`Geometry`) so that the per-step metrics need not
compute it again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import kernels
from .config import Scenario
from .kernels import shapes as kshapes
from .laws import potentials as pot
from .laws.user import WEIGHT_CONTEXT, pair_context
from .laws.weights import gates_all_weights
from .metrics import ContactTally, MetricsRecorder
from .patterns import Laws
from .scene import shapes as shp
from .scene.formation import Grid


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
    """What the controller measured at p[k].

    ``pairs`` and ``pair_dist`` are found on first use (only the stability
    analysis and a caller's own code read them; the sums of (17) need no pair
    list), from the positions of the call alone: any time, in any thread."""

    edge_rel: np.ndarray  # (H, 2) p_i - p_j per link (Formation.links order)
    edge_dist: np.ndarray  # (H,)
    weights: np.ndarray  # (E,) a_ij per directed edge (Formation.edges order)
    _pairs: object  # (P, 2) robot pairs within the repulsion cutoff (i < j, lexicographic),
    _pair_dist: object  # (P,) their distances; or a function giving both
    obstacle_diff: np.ndarray  # (N, c, 2) p_i - p_o
    obstacle_dist: np.ndarray  # (N, c)
    detected: np.ndarray  # (N, c) ah_il of (18)
    detecting: np.ndarray  # (N,) ah_i: robot i detects some obstacle
    # segments/polygons (colswarm.scene.shapes): obstacle_diff is r = p_i - c(p_i), obstacle_dist
    # the signed distance to the core, and this (N, c) whether the robot is beside a
    # face of the core (J = n n^T, n = r / |r|; else J = I); None in a scene of circles
    obstacle_face: np.ndarray | None = None
    # the least distance between two robots within the cutoff (None: no pair within it)
    min_pair_dist: float | None = None

    def _settle(self) -> None:
        if callable(self._pairs):
            pairs, dist = self._pairs()
            object.__setattr__(self, "_pairs", pairs)
            object.__setattr__(self, "_pair_dist", dist)

    @property
    def pairs(self) -> np.ndarray:
        self._settle()
        return self._pairs  # type: ignore[return-value]

    @property
    def pair_dist(self) -> np.ndarray:
        self._settle()
        return self._pair_dist  # type: ignore[return-value]


def fresh_pairs(p: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i, j), i < j, with |p_i - p_j| <= radius, from a KD-tree."""
    if len(p) < 2:
        e = np.empty(0, dtype=np.intp)
        return e, e
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    return np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


def lex_pairs(x: np.ndarray, y: np.ndarray, cutoff: float, max_cells: int,
              known: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """The pairs within the cutoff at positions (x, y), i < j in lexicographic
    order (P, 2), and their distances (P,): kernels.pair_list, or
    :func:`cutoff_pairs` where the swarm is too spread out for its cells.
    ``known``: the number of pairs if known (room for them at once)."""
    cap = (known if known >= 0 else 8 * len(x)) + 64
    while True:
        pi = np.empty(cap, dtype=np.int64)
        pj = np.empty(cap, dtype=np.int64)
        d2 = np.empty(cap)
        count = kernels.pair_list(x, y, cutoff, max_cells, pi, pj, d2)
        if count < 0:
            pi, pj, d2 = cutoff_pairs(np.stack([x, y], axis=1), cutoff)
            count = len(pi)
            break
        if count < cap:
            break
        cap = count + 64
    return np.stack([pi[:count], pj[:count]], axis=1), np.sqrt(d2[:count])


def cutoff_pairs(p: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs (i, j), i < j, with dx^2 + dy^2 <= cutoff^2 (dx = x_i - x_j, as
    the laws compute it), in lexicographic order, and their squared distances.
    The KD-tree searches a hair wider than the cutoff so that its own rounding
    at the edge cannot drop a pair; the test that decides is the one above."""
    pi, pj = fresh_pairs(p, cutoff * (1.0 + 1e-9))
    dx, dy = pot.pair_deltas(p, pi, pj)
    d2 = dx * dx + dy * dy
    keep = np.nonzero(d2 <= cutoff * cutoff)[0]
    pi, pj, d2 = pi[keep], pj[keep], d2[keep]
    order = np.lexsort((pj, pi))
    return pi[order], pj[order], d2[order]


class Controller:
    """u = uf + ug + uc + uo of (9) for the laws ``laws`` and the parameters of
    ``scenario``.  Call it on positions (N, 2); it returns (Control, Geometry).

    By default the sums run in the compiled kernels of :mod:`colswarm.kernels`
    (one pass over the robots each, (17) summed in a cell sweep).  With
    ``plain=True`` they run in the numpy code of :mod:`colswarm.laws` with a
    fresh KD-tree search of the pairs: the reference the kernels are tested
    against (to 1e-12 per step, 1e-9 over whole runs)."""

    def __init__(self, scenario: Scenario, laws: Laws, plain: bool = False,
                 general: bool = False):
        # checked before anything is built or compiled (the kernels trust these)
        if not isinstance(scenario, Scenario):
            raise TypeError(f"Controller: scenario must be a Scenario, got {type(scenario).__name__}")
        if not isinstance(laws, Laws):
            raise TypeError("Controller: laws must be a Laws (Scenario.laws()), got "
                            f"{type(laws).__name__}")
        for name, flag in (("plain", plain), ("general", general)):
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"Controller: {name} must be True or False, got "
                                f"{type(flag).__name__} {flag!r}"[:200])
        plain, general = bool(plain), bool(general)
        scenario.check_model(laws.pattern)
        self.scenario = scenario
        self.laws = laws
        c = scenario.control
        self.c = c
        graph = scenario.graph
        self.graph = graph
        self.grid = graph  # the name of old (any formation, not only a grid)
        self.d = graph.spacing
        self.r = scenario.robot.radius
        self.src, self.dst = graph.edges
        self.offsets = graph.offsets
        # target x per robot: common xg, or xg minus the depth behind the
        # leaders (xg - a d for rank a of a grid, Fig. 7)
        t = scenario.target
        if t.mode == "common":
            self.xg = np.full(graph.size, t.xg)
        else:
            self.xg = t.xg - graph.depth
        # the formation kernels: the grid's specialised ones (its m x n
        # arithmetic), or the general graph kernels (links and CSR), which
        # give a grid the same numbers bit for bit (general=True: for the tests)
        # (by name: looked up in kernels at each call)
        if isinstance(graph, Grid) and not general:
            self._form_names = ("formation", "formation_rows")
            self._shape: tuple = (graph.ranks, graph.files)
        else:
            start, inc = graph.csr
            la = np.ascontiguousarray(graph.links[:, 0], dtype=np.int64)
            lb = np.ascontiguousarray(graph.links[:, 1], dtype=np.int64)
            self._form_names = ("graph_formation", "graph_formation_rows")
            self._shape = (la, lb, start, inc)
        obs = scenario.obstacles
        self.po = np.array([[o.x, o.y] for o in obs], dtype=float).reshape(-1, 2)
        self.R = np.array([o.radius for o in obs], dtype=float)
        self.ko = np.array([o.ko for o in obs], dtype=float)
        self.sigma_o = np.array([o.sigma_o for o in obs], dtype=float)
        # the cores of segment/polygon obstacles; a scene of circles runs the circle kernels
        self.cores = shp.Cores.of(obs)
        self.shaped = self.cores.shaped
        # moving obstacles: po is p_o + k v at the step k of the last move_obstacles(k)
        self.moving = scenario.moving
        self.obstacle_step = 0
        # Nt_i of (16) is the robots within rho; beyond the Gaussian cutoff their
        # terms are below c.cutoff_tol and are skipped (see repulsion_cutoff).
        self.cutoff = min(c.rho, pot.repulsion_cutoff(c.sigma_c, c.cutoff_tol))
        self.plain = plain
        self.partial_updates = 0  # calls of update() that did not fall back
        # x, y and the geometry of the last call (for update())
        self._last: tuple[np.ndarray, np.ndarray, Geometry] | None = None
        # the reading of rho (control.rho_reading): gate (19), (21) by rho too,
        # and detect obstacles within min(D, rho)
        self._gate = gates_all_weights(c.rho_reading)
        #: the laws in force: entries of colswarm.laws.table, or the user's own
        #: (colswarm.laws.user: evaluated in numpy, the kernels do the rest)
        self.weight, self.potential = scenario.law_objects(laws=laws)
        self.user_weight = bool(getattr(self.weight, "user", False))
        self.user_potential = bool(getattr(self.potential, "user", False))
        self.D = c.detection_range
        self._weight_code = (kernels.WEIGHT_GIVEN if self.user_weight else
                             kernels.weight_code(laws.weight, self._gate))
        # a user potential: the kernels find the offsets and the detection, its
        # term is replaced by the user's (the circular code's is not used)
        self._potential_code = kernels.POTENTIAL_CODES[
            "circular" if self.user_potential else laws.potential]
        # what a user weight law may ask for, read-only (colswarm.laws.user.WEIGHT_CONTEXT)
        self._edge_ends = tuple(_read_only(v) for v in (self.src, self.dst))
        self._cw, self._c0 = pot.angle_weight_constants(c.cs, c.theta_s, c.c0)
        self._off = np.ascontiguousarray(self.offsets[: graph.n_undirected])
        # the cell list's grid may have this many cells (a swarm spread wider
        # falls back to a KD-tree)
        self._work = kernels.PairWork(graph.size, max(8 * graph.size, 4096))
        #: an executor (the step loop's engine thread) that may take stripes of
        #: the robot-robot sweep while this thread takes the others; None: all here
        self.helper: Executor | None = None
        #: how many of the run's kernels had to be compiled (in neither memory nor
        #: numba's cache) when it was built: nonzero on a first run on a machine
        self.cold_kernels = 0
        if not plain:
            # the first run on a machine compiles the kernels (seconds): start
            # now, while the caller builds the pymunk world
            self.cold_kernels = kernels.compile_in_background(self.kernel_calls()).cold
        self._compiling = not plain  # until the first call has waited for it

    def move_obstacles(self, k: int) -> None:
        """Put the obstacles where they are at step k (p_o + k v) for the next
        evaluations; a no-op when none moves.  ``po`` becomes a new array (an
        evaluation in flight keeps the one it was given)."""
        if self.moving and k != self.obstacle_step:
            self.po = self.scenario.obstacle_positions([k])[0]
            self.obstacle_step = k

    def kernel_calls(self) -> list[tuple[object, tuple]]:
        """The kernels a run calls (the controller's, the step loop's, the
        metrics' and the world's contact filter), in the order of their first
        call, each with stand-in arguments of the types the run passes: small
        arrays of the same dtypes, the scalars themselves (the tests check
        that a run calls nothing else).  The incremental update's kernels
        come last, and only in resolve mode (detect mode never calls them)."""
        c, nobs = self.c, len(self.R)
        x = np.zeros(1)
        rows = np.zeros(1, dtype=np.int64)
        p = np.zeros((1, 2))
        v = np.zeros((1, 2))
        diff = np.zeros((1, nobs, 2))
        dist = np.zeros((1, nobs))
        detected = np.zeros((1, nobs), dtype=bool)
        detecting = np.zeros(1, dtype=bool)
        h = len(self._off)
        half, hdist, a = np.zeros((h, 2)), np.zeros(h), np.zeros(2 * h)
        ug = -c.alpha * pot.target_gradient(p, self.xg[:1], c.kg)
        xg = np.ascontiguousarray(self.xg[:1])
        obstacle = (self.po, self.R, self.ko, self.sigma_o, self.r, self.D, self._potential_code,
                    c.cs, c.theta_s, self._cw, self._c0, c.kx, c.ky, c.alpha)
        form = (*self._shape, self._off, self._weight_code, self.d, c.rho, c.sigma, detecting,
                c.eps, half, hdist, a, v)
        w = self._work
        shaped = (self.po, self.cores.verts, self.cores.edges, self.cores.start, *obstacle[1:])
        face = np.zeros((1, nobs), dtype=bool)
        first = ((kshapes.obstacles_shaped, (x, x, *shaped, diff, dist, face, detected,
                                             detecting, v)) if self.shaped else
                 (kernels.obstacles, (x, x, *obstacle, diff, dist, detected, detecting, v)))
        calls: list[tuple[object, tuple]] = [
            first,
            (getattr(kernels, self._form_names[0]), (x, x, *form)),
            (kernels.target, (x, xg, 2.0 * c.kg, -c.alpha, v)),
            (kernels.bin_cells, (x, x, self.cutoff, w.max_cells, w.cell, w.order, w.xs, w.ys,
                                 w.start, w.grid)),
            (kernels.sweep_stripe, (0, w.grid, self.cutoff, c.kc, c.sigma_c, w.xs, w.ys,
                                    w.start, w.accx, w.accy, w.hit, w.hit_d2, w.stripe_out)),
            (kernels.finish_sweep, (w.grid, c.alpha, w.order, w.start, w.accx, w.accy,
                                    w.stripe_out, v, w.total)),
            (kernels.combine, (v, ug, v, v, self.scenario.run.max_step, v)),
            ContactTally.kernel_call(self),
            MetricsRecorder.kernel_call(self),
            # World.contacts_from: body ids (uintp), the robots' index (intp)
            (kernels.contact_pairs, (np.zeros((1, 2), dtype=np.uintp),
                                     np.zeros(1, dtype=np.uintp), np.zeros(1, dtype=np.intp),
                                     self.graph.size, x, x, self.po, float(self.r), self.R)),
            (kernels.predict, (p, p, 1.0, 1.0, 1, p)),  # World.predict
            (kernels.same_and_finite, (p, p)),
            # Geometry.pairs: the stability analysis
            (kernels.pair_list, (x, x, self.cutoff, w.max_cells, rows, rows, x)),
        ]
        if self.shaped:  # World.contacts_from keeps the pairs that overlap the cores
            cores = (self.cores.verts, self.cores.edges, self.cores.start)
            calls.insert(-1, (kshapes.contacts_shaped, (np.zeros((1, 2), dtype=np.int64), x, x,
                                                        self.po, *cores, float(self.r), self.R)))
        if self.scenario.run.contacts == "resolve":
            calls += [
                (kernels.moved_rows, (x, x, p)),
                (kshapes.obstacles_shaped_rows, (rows, x, x, *shaped, diff, dist, face,
                                                 detected, detecting, v)) if self.shaped else
                (kernels.obstacles_rows, (rows, x, x, *obstacle, diff, dist, detected,
                                          detecting, v)),
                (getattr(kernels, self._form_names[1]), (rows, x, x, *form)),
            ]
        return calls

    # ------------------------------------------------------------------ terms
    def obstacle_shape(
        self, diff: np.ndarray, dist: np.ndarray, detected: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(strength ko w ah, width_x, width_y), each (N, c), of the obstacle
        potential in force, frozen at the current positions."""
        return pot.obstacle_shape(self.potential, diff, dist, detected, ko=self.ko,
                                  sigma_o=self.sigma_o, R=self.R, r=self.r, D=self.D, c=self.c,
                                  shaped=self.shaped)

    def edge_vectors(self, p: np.ndarray) -> np.ndarray:
        """p_i - p_j (H, 2) for the formation's links, in the order of
        ``Formation.links`` (Formation.edge_vectors: the grid's by slices)."""
        return self.graph.edge_vectors(p)

    def scatter_edges(self, v: np.ndarray) -> np.ndarray:
        """sum_{j in N_i} v_ij for every robot i (N, 2), for v (E, 2) given per
        directed edge in the order of ``Formation.edges``."""
        return self.graph.scatter_edges(v)

    def __call__(self, p: np.ndarray) -> tuple[Control, Geometry]:
        if self.plain:
            return self._plain(p)
        if self._compiling:  # the kernels: compiled, or loaded from the helper's cache
            kernels.wait_for_compilation()
            self._compiling = False
        c = self.c
        n, nobs = len(p), len(self.R)
        x = p[:, 0].copy()  # copies: kept for update()
        y = p[:, 1].copy()
        # obstacles: distances, detection (18) and (26)
        diff = np.empty((n, nobs, 2))
        dist = np.empty((n, nobs))
        detected = np.empty((n, nobs), dtype=bool)
        detecting = np.empty(n, dtype=bool)
        uo = np.empty((n, 2))
        face = None
        if self.shaped:
            face = np.empty((n, nobs), dtype=bool)
            kshapes.obstacles_shaped(x, y, self.po, self.cores.verts, self.cores.edges,
                                     self.cores.start, self.R, self.ko, self.sigma_o, self.r,
                                     self.D, self._potential_code, c.cs, c.theta_s, self._cw,
                                     self._c0, c.kx, c.ky, c.alpha, diff, dist, face, detected,
                                     detecting, uo)
        else:
            kernels.obstacles(x, y, self.po, self.R, self.ko, self.sigma_o, self.r, self.D,
                              self._potential_code, c.cs, c.theta_s, self._cw, self._c0, c.kx,
                              c.ky, c.alpha, diff, dist, detected, detecting, uo)
        if self.user_potential:
            uo = self.user_obstacle_term(diff, dist, detected, face)
        # formation (13)
        h = len(self._off)
        half = np.empty((h, 2))
        hdist = np.empty(h)
        if self.user_weight:  # its weights in numpy; the kernel keeps them (WEIGHT_GIVEN)
            rel = self.edge_vectors(p)
            a = self.user_weights(rel, np.sqrt(pot.sqnorm(rel)), detecting)
        else:
            a = np.empty(2 * h)
        uf = np.empty((n, 2))
        form = getattr(kernels, self._form_names[0])
        form(x, y, *self._shape, self._off, self._weight_code, self.d, c.rho, c.sigma, detecting,
             c.eps, half, hdist, a, uf)
        # target (15): -c.alpha * pot.target_gradient(p, self.xg, c.kg), compiled
        ug = np.empty((n, 2))
        kernels.target(x, self.xg, 2.0 * c.kg, -c.alpha, ug)
        # robot-robot (17), over the pairs within the cutoff
        uc = np.empty((n, 2))
        pairs, nearest = self._repulsion(x, y, uc)
        geom = Geometry(half, hdist, a, pairs, None, diff, dist, detected, detecting, face,
                        nearest)
        self._last = (x, y, geom)  # what update() starts from (x, y: fresh copies)
        return Control(uf, ug, uc, uo), geom

    def _repulsion(self, x: np.ndarray, y: np.ndarray, uc: np.ndarray
                   ) -> tuple[Callable[[], tuple[np.ndarray, np.ndarray]], float | None]:
        """uc of (17) at (x, y) in place (kernels.repulsion_sweep; a KD-tree's
        pairs where the swarm is too spread out for its cells); returns the
        pair list (a function that finds it, or the KD-tree's) and the least
        pair distance (None if no pair is within the cutoff)."""
        c, w = self.c, self._work
        if kernels.repulsion_sweep(x, y, self.cutoff, c.kc, c.sigma_c, c.alpha, uc, w,
                                   self.helper):
            count, least = int(w.total[0]), float(w.total[1])
            cutoff, cells = self.cutoff, w.max_cells

            def pair_list() -> tuple[np.ndarray, np.ndarray]:
                return lex_pairs(x, y, cutoff, cells, count)

            return pair_list, (math.sqrt(least) if count else None)
        pi, pj, d2 = cutoff_pairs(np.stack([x, y], axis=1), self.cutoff)
        first, second = np.empty((len(x), 2)), np.empty((len(x), 2))
        kernels.accumulate_repulsion(x, y, pi, pj, d2, c.kc, c.sigma_c, c.alpha, uc, first,
                                     second)
        nearest = math.sqrt(float(d2.min())) if len(d2) else None
        found = (np.stack([pi, pj], axis=1), np.sqrt(d2))
        return (lambda: found), nearest

    def update(self, p: np.ndarray, control: Control, geom: Geometry,
               in_place: bool = False) -> tuple[Control, Geometry]:
        """The controller at positions ``p`` that differ from those of this
        controller's last call, which returned (control, geom), only for a few
        robots (the engine held back those in contact): those robots' obstacle,
        formation and target terms and their neighbours' formation terms are
        computed again, the rest kept; the robot-robot term is summed afresh
        (its order of summation follows the cells of all positions).  The result
        equals ``self(p)`` bit for bit (the tests check it); it is ``self(p)``
        where this cannot be done (plain controller, another last call, too
        many robots moved).  ``in_place``: overwrite the arrays of (control,
        geom) instead of copying them (for a caller that drops them)."""
        last = self._last
        if self.plain or last is None or last[2] is not geom or len(last[0]) != len(p) or \
                self.user_weight or self.user_potential:  # a user law: evaluated afresh
            return self(p)
        px, py = last[0], last[1]
        rows = kernels.moved_rows(px, py, p)
        n = len(p)
        if len(rows) == 0 or len(rows) > n // 16:
            return self(p)
        c = self.c
        x = p[:, 0].copy()  # copies: kept for the pair list and the next update()
        y = p[:, 1].copy()

        def own(a: np.ndarray) -> np.ndarray:
            return a if in_place else a.copy()

        uc = own(control.uc)
        pairs, nearest = self._repulsion(x, y, uc)
        self.partial_updates += 1
        diff, dist_o, detected, detecting, uo = (own(geom.obstacle_diff), own(geom.obstacle_dist),
                                                 own(geom.detected), own(geom.detecting),
                                                 own(control.uo))
        face = None
        if self.shaped:
            assert geom.obstacle_face is not None
            face = own(geom.obstacle_face)
            kshapes.obstacles_shaped_rows(rows, x, y, self.po, self.cores.verts,
                                          self.cores.edges, self.cores.start, self.R, self.ko,
                                          self.sigma_o, self.r, self.D, self._potential_code,
                                          c.cs, c.theta_s, self._cw, self._c0, c.kx, c.ky,
                                          c.alpha, diff, dist_o, face, detected, detecting, uo)
        else:
            kernels.obstacles_rows(rows, x, y, self.po, self.R, self.ko, self.sigma_o, self.r,
                                   self.D, self._potential_code, c.cs, c.theta_s, self._cw,
                                   self._c0, c.kx, c.ky, c.alpha, diff, dist_o, detected,
                                   detecting, uo)
        half, hdist, a, uf = (own(geom.edge_rel), own(geom.edge_dist), own(geom.weights),
                              own(control.uf))
        form_rows = getattr(kernels, self._form_names[1])
        form_rows(rows, x, y, *self._shape, self._off, self._weight_code, self.d, c.rho, c.sigma,
                  detecting, c.eps, half, hdist, a, uf)
        ug = own(control.ug)  # per robot: only the moved ones change
        ug[rows] = -c.alpha * pot.target_gradient(p[rows], self.xg[rows], c.kg)
        new = Geometry(half, hdist, a, pairs, None, diff, dist_o, detected, detecting, face,
                       nearest)
        self._last = (x, y, new)
        return Control(uf, ug, uc, uo), new

    def _plain(self, p: np.ndarray) -> tuple[Control, Geometry]:
        """The reference: numpy code of colswarm.laws, pairs from a KD-tree."""
        c = self.c
        n = len(p)
        # obstacles: distances and detection (18)
        face = None
        if self.shaped:
            diff, dist, normal = shp.core_offsets(p, self.po, self.cores)
            face = shp.is_face(normal)
        else:
            diff, dist = pot.obstacle_offsets(p, self.po)
        detected = pot.detection(dist, self.r, self.R, self.D)
        detecting = np.zeros(n, dtype=bool)  # ah_i: robot i detects some obstacle
        for col in detected.T:
            detecting |= col
        # formation (13), over directed edges: each undirected edge both ways
        half = self.edge_vectors(p)
        hdist = np.sqrt(pot.sqnorm(half))
        if self.user_weight:
            a = self.user_weights(half, hdist, detecting)
        elif self.weight.needs_detection:  # a_ij != a_ji: it depends on ah of the source i
            a = self.weight(np.concatenate([hdist, hdist]), d=self.d, rho=c.rho,
                            sigma=c.sigma, detecting=np.take(detecting, self.src),
                            gate=self._gate)
        else:  # symmetric: evaluate once per undirected edge
            ah = self.weight(hdist, d=self.d, rho=c.rho, sigma=c.sigma,
                             detecting=detecting[:0], gate=self._gate)
            a = np.concatenate([ah, ah])
        h = len(half)
        e_fwd = a[:h, None] * (half - self.offsets[:h])  # i = src, j = dst
        e_bwd = a[h:, None] * (-half - self.offsets[h:])  # the reverse edges
        uf = -c.eps * self.scatter_edges(np.concatenate([e_fwd, e_bwd]))
        # target (15)
        ug = -c.alpha * pot.target_gradient(p, self.xg, c.kg)
        # robot-robot (17), over the pairs within the cutoff
        pi, pj, d2 = cutoff_pairs(p, self.cutoff)
        uc = -c.alpha * pot.repulsion_gradient(p, pi, pj, c.kc, c.sigma_c)
        # obstacles (26): only robots that detect an obstacle (ah = 1) feel one
        uo = np.zeros((n, 2))
        near = np.nonzero(detecting)[0]
        if self.user_potential:
            uo = self.user_obstacle_term(diff, dist, detected, face)
        elif len(near):
            sub = diff[near], dist[near], detected[near]
            strength, wx, wy = self.obstacle_shape(*sub)
            if face is None:
                uo[near] = -c.alpha * pot.obstacle_gradient(sub[0], strength, wx, wy)
            else:
                uo[near] = -c.alpha * pot.face_obstacle_gradient(sub[0], sub[1], face[near],
                                                                 strength, wx, wy)
        dist_pairs = np.sqrt(d2)
        geom = Geometry(half, hdist, a, np.stack([pi, pj], axis=1), dist_pairs, diff, dist,
                        detected, detecting, face,
                        float(dist_pairs.min()) if len(dist_pairs) else None)
        return Control(uf, ug, uc, uo), geom

    # ------------------------------------------------------------ user laws
    def user_weights(self, half: np.ndarray, hdist: np.ndarray, detecting: np.ndarray
                     ) -> np.ndarray:
        """a (E,) of the user's weight law (colswarm.laws.user) at the links'
        p_i - p_j ``half`` (H, 2) and lengths ``hdist`` (H,): called once on
        the directed edges (Formation.edges: the links, then the links reversed),
        with the context its signature names; gated by rho under the
        "all-weights" and "sensing" readings."""
        law, c = self.weight, self.c
        wants = set(law.names) | (set(WEIGHT_CONTEXT) if law.var_kw else set())
        dist = np.concatenate([hdist, hdist])
        ctx: dict[str, object] = {"d": self.d, "rho": c.rho, "sigma": c.sigma}
        if "detecting" in wants:
            ctx["detecting"] = np.take(detecting, self.src)
        if "src" in wants or "dst" in wants:
            ctx["src"], ctx["dst"] = self._edge_ends
        if "rel" in wants:
            ctx["rel"] = np.concatenate([half, -half])
        a = law.weights(dist, ctx)
        return np.where(dist <= c.rho, a, 0.0) if self._gate else a

    def _pair_context(self, diff: np.ndarray, dist: np.ndarray, detected: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """The (robot, obstacle) pairs a user potential is called on (those
        detected, (18)): rows, columns, dx, dy and the context of
        colswarm.laws.user.POTENTIAL_CONTEXT, the shape frozen as (26) freezes it."""
        return pair_context(diff, dist, detected, ko=self.ko, sigma_o=self.sigma_o, R=self.R,
                            r=self.r, D=self.D)

    def user_obstacle_term(self, diff: np.ndarray, dist: np.ndarray, detected: np.ndarray,
                           face: np.ndarray | None) -> np.ndarray:
        """uo (N, 2) of (26) for the user's potential: -alpha times the sum over
        the obstacles each robot detects of its gradient (projected onto the
        face normal beside a segment's or polygon's face, as for the built-in
        potentials)."""
        n = len(diff)
        uo = np.zeros((n, 2))
        rows, cols, dx, dy, ctx = self._pair_context(diff, dist, detected)
        if not len(rows):
            return uo
        _, gx, gy = self.potential.evaluate(dx, dy, ctx)
        if face is not None:  # J^T grad beside a face, as for the built-in potentials
            gx, gy = pot.face_projection(gx, gy, diff[rows, cols], ctx["dist"], face[rows, cols])
        uo[:, 0] = -self.c.alpha * np.bincount(rows, gx, minlength=n)
        uo[:, 1] = -self.c.alpha * np.bincount(rows, gy, minlength=n)
        return uo

    def user_obstacle_hessian(self, p: np.ndarray, geom: Geometry, near: np.ndarray
                              ) -> np.ndarray:
        """sum over the obstacles each robot of ``near`` detects of the Hessian
        in r of the user's potential (M, 2, 2) with the shape frozen (J^T H J
        beside a face, the face normals afresh at ``p`` as for the built-in
        potentials), for the stability analysis (colswarm.laws.user.UserPotential.hessian)."""
        ho = np.zeros((len(near), 2, 2))
        rows, cols, dx, dy, ctx = self._pair_context(geom.obstacle_diff, geom.obstacle_dist,
                                                     geom.detected)
        if not len(rows):
            return ho
        hxx, hxy, hyy = self.potential.hessian(dx, dy, ctx)
        pos = np.searchsorted(near, rows)
        if self.shaped:  # J = n n^T beside a face: J H J = (n^T H n) n n^T
            _, _, normal = shp.core_offsets(p[near], self.po, self.cores)
            nx, ny = normal[pos, cols, 0], normal[pos, cols, 1]
            on = (nx != 0.0) | (ny != 0.0)
            q = hxx * nx * nx + 2.0 * hxy * nx * ny + hyy * ny * ny
            hxx = np.where(on, q * nx * nx, hxx)
            hxy = np.where(on, q * nx * ny, hxy)
            hyy = np.where(on, q * ny * ny, hyy)
        m = len(near)
        ho[:, 0, 0] = np.bincount(pos, hxx, minlength=m)
        ho[:, 1, 1] = np.bincount(pos, hyy, minlength=m)
        ho[:, 0, 1] = ho[:, 1, 0] = np.bincount(pos, hxy, minlength=m)
        return ho

    # ------------------------------------------------------------ potentials
    def target_potential(self, p: np.ndarray) -> float:
        """Vg = sum_i Vg_i(p_i) of (14)."""
        return float(np.sum(pot.target_potential(p[:, 0], self.xg, self.c.kg)))

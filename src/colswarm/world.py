"""The pymunk world: robots as circles on dynamic bodies, obstacles as static
(or kinematic, when they move) circles, segments, rounded polygons or
polylines (one body, one Segment per piece; colswarm.scene.shapes),
stepping with a commanded velocity, and contact counting from the engine's
own collision detection.

* Robots are DYNAMIC bodies (KINEMATIC ones ignore collisions and would pass
  through obstacles) with infinite moment, no gravity, no damping.  Each step
  their velocity is set to u[k] / dt and the space is stepped by dt = 1, so
  with no contact p[k+1] = p[k] + u[k] exactly, the integrator (8).
* ``detect`` mode: robot shapes are sensors.  The engine still finds every
  overlap (its arbiters), but resolves none: the paper's ideal dynamics.
* ``resolve`` mode: solid shapes, no elasticity or friction, the step split
  into ``substeps`` engine steps.  Chipmunk integrates positions before it
  detects contacts, so a robot can sink into an obstacle by at most the
  distance it moves in one substep (|u| / substeps) plus the collision slop
  before the solver pushes it back; the tests check this bound.
* Velocities are written and positions read with ``pymunk.batch`` (one call
  each instead of a Python loop over 10,000 bodies).  ``set_space_bodies``
  does not check the buffer's length, so :meth:`World._write_velocities`
  sizes the buffer to every body record of the space and checks it.
* A checkpoint keeps what the engine carries from one step to the next besides
  the bodies' positions and velocities (:meth:`World.engine_state`: its contacts'
  impulses, their states, its bias velocities), and a resumed world gets it back
  (:meth:`World.restore_engine_state`): a resumed run steps on bit for bit where
  robots touch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
import pymunk
from pymunk import batch
from pymunk._chipmunk_cffi import ffi as _ffi
from pymunk._chipmunk_cffi import lib as _lib

from . import kernels
from .kernels import shapes as kshapes
from .laws.potentials import sqnorm
from .scene.shapes import Cores

ROBOT, OBSTACLE = 1, 2

#: Engine time step.  dt = 1 makes p + (u / dt) * dt == p + u exact in floats.
DT = 1.0

#: the pymunk shape of each obstacle kind (colswarm.scene.shapes.KINDS): a circle
#: of radius R, a wall (the segment, thickness R), a convex polygon rounded by R,
#: a polyline's pieces (a tuple of Segments of radius R on the one body: its
#: contacts are the obstacle's)
ENGINE_SHAPES: dict[str, Callable[[pymunk.Body, list[tuple[float, float]], float],
                                  pymunk.Shape | tuple[pymunk.Shape, ...]]] = {
    "circle": lambda body, pts, R: pymunk.Circle(body, R),
    "segment": lambda body, pts, R: pymunk.Segment(body, pts[0], pts[1], R),
    "polygon": lambda body, pts, R: pymunk.Poly(body, pts, radius=R),
    "polyline": lambda body, pts, R: tuple(pymunk.Segment(body, a, b, R)
                                           for a, b in pairwise(pts)),
}


@dataclass(frozen=True)
class Contacts:
    """Contacts at one state, as the engine detected them."""

    robot_robot: np.ndarray  # (K, 2) robot index pairs
    robot_obstacle: np.ndarray  # (M, 2) (robot index, obstacle index)

    @property
    def counts(self) -> tuple[int, int]:
        return len(self.robot_robot), len(self.robot_obstacle)


def _unique_rows(pairs: np.ndarray, base: int) -> np.ndarray:
    """Unique rows of a (K, 2) array of non-negative ints whose second column is
    < base, sorted (np.unique(axis=0) is much slower)."""
    key = np.unique(pairs[:, 0].astype(np.int64) * base + pairs[:, 1])
    return np.stack([key // base, key % base], axis=1).astype(np.intp)


class World:
    """A pymunk space holding the swarm and the obstacles."""

    def __init__(
        self,
        positions: np.ndarray,
        radius: float,
        obstacles: np.ndarray,
        obstacle_radii: np.ndarray,
        *,
        contacts: str = "detect",
        substeps: int = 1,
        cell: float | None = None,
        obstacle_motion: Callable[[int], np.ndarray] | None = None,
        moving: Sequence[int] = (),
        cores: Cores | None = None,
    ):
        if contacts not in ("detect", "resolve"):
            raise ValueError(f"contacts must be 'detect' or 'resolve', got {contacts!r}")
        self.mode = contacts
        self.substeps = substeps if contacts == "resolve" else 1
        self.n = len(positions)
        self.radius = float(radius)
        self.po = np.asarray(obstacles, dtype=float).reshape(-1, 2)
        self.R = np.asarray(obstacle_radii, dtype=float)
        # segment/polygon cores (colswarm.scene.shapes), relative to the bodies' positions;
        # None or no vertices: every obstacle is a circle
        self.cores = cores if cores is not None and cores.shaped else None
        self._no_radius = np.full(len(self.R), np.inf)  # lets every arbiter through
        # moving obstacles: KINEMATIC bodies at obstacle_motion(k) (k: the engine's
        # step), each step given the velocity that takes them to the next position
        self.po0 = self.po
        self.motion = obstacle_motion
        self.moving = np.asarray(moving if obstacle_motion is not None else (), dtype=np.intp)
        self.k = 0
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        if contacts == "resolve":
            # Chipmunk's default slop (0.1) is the robots' whole radius here.
            space.collision_slop = 1e-3 * self.radius
            space.iterations = 20
        # A spatial hash is ~4.5x faster than the default tree for 10k equal circles.
        # Chipmunk clears its whole table at every step: about 2 buckets per shape
        # measured fastest at 10,000 robots (10 per shape cost 0.6 ms more).
        dim = cell if cell is not None else 10.0 * self.radius
        space.use_spatial_hash(dim, max(1000, 2 * self.n))
        sensor = contacts == "detect"
        # all bodies first, then all shapes: the engine's structs then lie in
        # memory in robot order without shapes between them, which makes the
        # engine's step ~8 % faster at 40,000 robots (the
        # swarm no longer fits the cache)
        self.robot_bodies = []
        for x, y in positions:
            body = pymunk.Body(1.0, float("inf"))
            body.position = (float(x), float(y))
            self.robot_bodies.append(body)
        shapes = []
        for body in self.robot_bodies:
            shape = pymunk.Circle(body, self.radius)
            shape.sensor = sensor
            shape.elasticity = 0.0
            shape.friction = 0.0
            shape.collision_type = ROBOT
            shapes.append(shape)
        space.add(*self.robot_bodies)
        space.add(*shapes)
        self.obstacle_bodies = []
        self.obstacle_shapes: list[tuple[pymunk.Shape, ...]] = []  # a polyline's: its pieces
        for l, ((x, y), R) in enumerate(zip(self.po, self.R)):
            kind = pymunk.Body.KINEMATIC if l in self.moving else pymunk.Body.STATIC
            body = pymunk.Body(body_type=kind)
            body.position = (float(x), float(y))
            verts = self.cores.of_obstacle(l) if self.cores is not None else np.zeros((0, 2))
            pts = [(float(vx), float(vy)) for vx, vy in verts]
            core = self.cores.kind(l).name if self.cores is not None else "circle"
            made = ENGINE_SHAPES[core](body, pts, float(R))
            pieces = made if isinstance(made, tuple) else (made,)
            for body_shape in pieces:
                body_shape.elasticity = 0.0
                body_shape.friction = 0.0
                body_shape.collision_type = OBSTACLE
            space.add(body, *pieces)
            self.obstacle_bodies.append(body)
            self.obstacle_shapes.append(pieces)
        self.space = space
        self._read_buf = batch.Buffer()
        self._index_bodies()
        # what the next step() must do once to go on exactly (restore_engine_state,
        # engine_state): None in a plain run
        self._carry: _Carry | None = None

    # ---------------------------------------------------------------- layout
    def _index_bodies(self) -> None:
        """Map the engine's body records (in its native order) to robot and
        obstacle indices: robots 0..N-1, obstacle l as N + l, other bodies -1."""
        buf = batch.Buffer()
        batch.get_space_bodies(self.space, batch.BodyFields.BODY_ID, buf)
        rec_ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).copy()
        self.n_records = len(rec_ids)
        known = [b.id for b in self.robot_bodies] + [b.id for b in self.obstacle_bodies]
        ids = np.array(known, dtype=np.uintp)
        order = np.argsort(ids)
        self._sorted_ids = ids[order]
        self._sorted_index = order  # position in `known` = robot i or N + l
        rec_index = self._lookup(rec_ids)
        self.robot_record = np.full(self.n, -1, dtype=np.intp)
        is_robot = (rec_index >= 0) & (rec_index < self.n)
        self.robot_record[rec_index[is_robot]] = np.nonzero(is_robot)[0]
        if np.any(self.robot_record < 0):
            raise RuntimeError("pymunk.batch did not list every robot body")
        self._vel = np.zeros((self.n_records, 2))
        # the records of the moving (kinematic) obstacles, in the order of self.moving
        self._moving_records = np.empty(0, dtype=np.intp)
        if len(self.moving):
            where = {int(ix): r for r, ix in enumerate(rec_index) if ix >= self.n}
            self._moving_records = np.array([where[self.n + int(l)] for l in self.moving],
                                            dtype=np.intp)
        # robots usually come first, in order: then plain slices replace gathers
        self._robots_first = bool(np.array_equal(self.robot_record, np.arange(self.n)))

    def _lookup(self, body_ids: np.ndarray) -> np.ndarray:
        """Indices (robot i, or N + l for obstacle l, or -1) of engine body ids."""
        pos = np.searchsorted(self._sorted_ids, body_ids)
        pos = np.minimum(pos, len(self._sorted_ids) - 1)
        hit = self._sorted_ids[pos] == body_ids
        return np.where(hit, self._sorted_index[pos], -1)

    def _write_velocities(self, records: np.ndarray) -> None:
        """Write one velocity per body record.  ``set_space_bodies`` reads as many
        records as the space has bodies whatever the buffer's length, so a short
        buffer would silently write garbage: refuse it."""
        if records.shape != (self.n_records, 2) or records.dtype != np.float64:
            raise ValueError(
                f"velocity buffer must be float64 of shape ({self.n_records}, 2) "
                f"(one record per body in the space), got {records.dtype} {records.shape}"
            )
        buf = batch.Buffer()
        buf.set_float_buf(np.ascontiguousarray(records).data.cast("B"))
        batch.set_space_bodies(self.space, batch.BodyFields.VELOCITY, buf)

    # --------------------------------------------------------------- access
    def positions(self) -> np.ndarray:
        """(N, 2) robot positions, read from the engine in one batch call (into
        a buffer kept between calls, so that it need not grow again)."""
        buf = self._read_buf
        buf.clear()
        batch.get_space_bodies(self.space, batch.BodyFields.POSITION, buf)
        rec = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 2)
        if self._robots_first:
            return rec[: self.n].copy()
        return rec[self.robot_record]

    def step(self, u: np.ndarray) -> np.ndarray:
        """Command p[k+1] = p[k] + u[k] (velocity u / dt for one dt) and return
        the positions the engine reached."""
        if self._robots_first:
            np.divide(u, DT, out=self._vel[: self.n])
        else:
            self._vel[self.robot_record] = u / DT
        if len(self.moving):  # to where they are at the next step
            nxt = self.obstacles_at(self.k + 1)
            self._vel[self._moving_records] = (nxt[self.moving] - self.po[self.moving]) / DT
        self._write_velocities(self._vel)
        h = DT / self.substeps
        rest = self.substeps
        if self._carry is not None:  # once, after engine_state or restore_engine_state
            self._carried_substep(h)
            rest -= 1
        for _ in range(rest):
            self.space.step(h)
        self.k += 1
        if len(self.moving):
            self.set_step(self.k)
        return self.positions()

    def obstacles_at(self, k: int) -> np.ndarray:
        """The obstacles' centres (c, 2) at step k (p_o + k v, or along a path)."""
        if not len(self.moving) or self.motion is None:
            return self.po0
        return self.motion(k)

    def set_step(self, k: int) -> None:
        """Make k the engine's step: the moving obstacles' bodies are put exactly
        where they are at step k (the engine integrated them there up to rounding) and
        ``po`` (which the contact filter reads) becomes a new array."""
        self.k = k
        if len(self.moving):
            self.po = self.obstacles_at(k)
            for l in self.moving:
                self.obstacle_bodies[l].position = (float(self.po[l, 0]), float(self.po[l, 1]))

    def predict(self, p: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Where ``step(u)`` puts robots that meet no contact, bit for bit: Chipmunk
        adds v * h to the position once per substep (v = u / dt, no gravity,
        damping 1, no bias velocity without contacts).  Robots that the engine
        moved differently were held back by a contact.  (Compiled: the numpy
        ``v = u / DT; q = q + v * h`` per substep, bit for bit.)"""
        q = np.empty_like(p)
        kernels.predict(np.ascontiguousarray(p), np.ascontiguousarray(u), DT, DT / self.substeps,
                        self.substeps, q)
        return q

    def contacts(self, p: np.ndarray) -> Contacts:
        """The contacts at the current state, from the engine's arbiters.  The
        engine also keeps arbiters of pairs that separated up to a few steps
        earlier (collision persistence), so pairs are kept only where the
        circles overlap at the positions ``p`` (N, 2) of this state."""
        return self.contacts_from(self.arbiters(), p)

    def arbiters(self) -> np.ndarray:
        """(K, 2) body ids of the engine's arbiters now (read between steps)."""
        buf = batch.Buffer()
        batch.get_space_arbiters(
            self.space, batch.ArbiterFields.BODY_A_ID | batch.ArbiterFields.BODY_B_ID, buf
        )
        return np.frombuffer(buf.int_buf(), dtype=np.uintp).reshape(-1, 2).copy()

    def contacts_from(self, ids: np.ndarray, p: np.ndarray,
                      po: np.ndarray | None = None) -> Contacts:
        """:meth:`contacts` from arbiters read earlier with :meth:`arbiters` (no
        engine access: can run while the engine steps on; then pass the
        obstacles' centres ``po`` of that state, since they may have moved on)."""
        x = np.ascontiguousarray(p[:, 0])
        y = np.ascontiguousarray(p[:, 1])
        po = self.po if po is None else po
        if self.cores is None:
            rr, ro = kernels.contact_pairs(ids, self._sorted_ids, self._sorted_index, self.n, x, y,
                                           po, self.radius, self.R)
        else:  # every robot-obstacle arbiter, then those that overlap the core + R
            rr, ro = kernels.contact_pairs(ids, self._sorted_ids, self._sorted_index, self.n, x, y,
                                           po, self.radius, self._no_radius)
            cores = self.cores
            ro = kshapes.contacts_shaped(ro, x, y, po, cores.verts, cores.edges, cores.start,
                                         self.radius, self.R)
        return Contacts(rr.astype(np.intp, copy=False), ro.astype(np.intp, copy=False))

    def contacts_plain(self, p: np.ndarray) -> Contacts:
        """:meth:`contacts` in numpy (the reference of kernels.contact_pairs)."""
        ids = self.arbiters()
        if len(ids) == 0:
            empty = np.empty((0, 2), dtype=np.intp)
            return Contacts(empty, empty)
        idx = self._lookup(ids)
        a, b = idx[:, 0], idx[:, 1]
        rr = (a >= 0) & (a < self.n) & (b >= 0) & (b < self.n)
        # robot-obstacle, either way round
        ro1 = (a >= 0) & (a < self.n) & (b >= self.n)
        ro2 = (b >= 0) & (b < self.n) & (a >= self.n)
        pr = np.stack([a[rr], b[rr]], axis=1)
        ro = np.concatenate(
            [np.stack([a[ro1], b[ro1] - self.n], 1), np.stack([b[ro2], a[ro2] - self.n], 1)]
        )
        return self._overlapping(pr, ro, p)

    def _overlapping(self, rr: np.ndarray, ro: np.ndarray, p: np.ndarray) -> Contacts:
        """Candidate pairs (robot-robot (K, 2), robot-obstacle (M, 2)), made unique
        and kept where the circles overlap at ``p``: |centres| < sum of radii."""
        rr = np.sort(rr.reshape(-1, 2).astype(np.intp), axis=1)
        ro = ro.reshape(-1, 2).astype(np.intp)
        if len(rr):
            rr = _unique_rows(rr, self.n)
            dd = sqnorm(p[rr[:, 0]] - p[rr[:, 1]])
            rr = rr[dd < (2.0 * self.radius) ** 2]
        if len(ro):
            ro = _unique_rows(ro, max(len(self.po), 1))
            if self.cores is None:
                dd = sqnorm(p[ro[:, 0]] - self.po[ro[:, 1]])
                ro = ro[dd < (self.radius + self.R[ro[:, 1]]) ** 2]
            else:  # the signed distance to the core (colswarm.scene.shapes) < r + R
                s = np.array([self.cores.offset(l, p[i], self.po[l])[1][0]
                              for i, l in ro]).reshape(-1)
                ro = ro[s < self.radius + self.R[ro[:, 1]]]
        return Contacts(rr, ro)

    def query_contacts(self) -> Contacts:
        """Contacts at the current state from the engine's shape queries (no step
        needed): used for the initial state, before any arbiter exists."""
        p = self.positions()
        rr: list[tuple[int, int]] = []
        ro: list[tuple[int, int]] = []
        for i, body in enumerate(self.robot_bodies):
            for shape in body.shapes:
                for hit in self.space.shape_query(shape):
                    other = hit.shape.body
                    assert other is not None  # every shape in the space is on a body
                    j = int(self._lookup(np.array([other.id], dtype=np.uintp))[0])
                    if 0 <= j < self.n and j > i:
                        rr.append((i, j))
                    elif j >= self.n:
                        ro.append((i, j - self.n))
        return self._overlapping(np.array(rr), np.array(ro), p)

    # ---------------------------------------------------------- engine state
    # Between two steps the engine keeps more than positions and velocities, and
    # a world rebuilt from the positions alone (a resumed run) would step on
    # differently wherever contacts persist (resolve mode): its cached arbiters
    # (every pair that touched in the last ``collision_persistence`` engine
    # steps) with their contacts' accumulated impulses (the next step starts
    # from them: warm starting), their state (a pair that touched in the last
    # engine step goes on as "normal", one that touches again after a gap starts
    # as a "first collision", which skips the warm start), the space's time stamp
    # and last time step (the warm start scales the impulses by dt / last dt, 0
    # for a fresh space), and each body's bias velocity (the solver's push out
    # of an overlap, added to the velocity at the next position update only).
    # engine_state() reads all of it, restore_engine_state() puts it into a
    # fresh world.  Chipmunk's arbiters and contacts are plain structs in
    # pymunk's cffi interface (what pymunk's own pickling of a Space uses:
    # cpSpaceAddCachedArbiter puts an arbiter back; it also lists every arbiter
    # it is given as solved in the last engine step, which the next one resets to
    # "normal", so the first engine step after a restore gives each restored
    # arbiter that touches again the state the original's would have, in a
    # pre-solve callback).  A body's bias velocity is no such field, and is read
    # the one way the engine exposes it: a position update from the origin with
    # zero velocity moves the body by exactly its bias velocity, and clears it.
    # The body is put back, and its next position update adds the bias velocity
    # read (_carried_substep) with the engine's own arithmetic, so that the world
    # goes on as if never asked (bit for bit; only a coordinate of exactly -0.0
    # would come back as +0.0, as the engine's position setter writes 0 + x).

    def _shapes(self) -> list[pymunk.Shape]:
        """The shape of robot i at i, of obstacle l at N + l (a polyline's first
        piece), then the further pieces of the polylines in order (N + c + j):
        a scene without polylines numbers its shapes as before them."""
        first = [next(iter(b.shapes)) for b in self.robot_bodies]
        first += [pieces[0] for pieces in self.obstacle_shapes]
        return first + [q for pieces in self.obstacle_shapes for q in pieces[1:]]

    @property
    def extra_pieces(self) -> int:
        """The polylines' pieces beyond the first of each (shapes N + c ...)."""
        return sum(len(pieces) - 1 for pieces in self.obstacle_shapes)

    def _cached_arbiters(self) -> list:
        arbs: list = []
        _lib.cpSpaceEachCachedArbiter(self.space._space, _lib.ext_cpArbiterIteratorFunc,
                                      _ffi.new_handle(arbs))
        return arbs

    def engine_state(self) -> dict[str, np.ndarray]:
        """The engine's state between two steps beyond the bodies' positions and
        velocities, as arrays (for a checkpoint): the cached arbiters (their
        shapes as robot i / N + obstacle l, in order) with their contacts, the
        space's time stamp and last time step, the robots' bias velocities.  The
        world goes on exactly as if it had not been asked (see above);
        :meth:`restore_engine_state` puts the state into a fresh world at the
        same positions."""
        shapes = self._shapes()
        ptrs = np.array([int(_ffi.cast("uintptr_t", s._shape)) for s in shapes], dtype=np.uint64)
        by_ptr = np.argsort(ptrs)
        arbs = self._cached_arbiters()
        a = len(arbs)
        # the structs as numpy records (one copy each: the fields one by one through
        # cffi cost ~20 us an arbiter, seconds for a large swarm's checkpoint)
        rec = np.frombuffer(b"".join(_ffi.buffer(arb, _ARBITER.itemsize) for arb in arbs),
                            dtype=_ARBITER)
        counts = np.where(rec["contacts"] != 0, rec["count"], 0).astype(np.int64)
        size = _CONTACT.itemsize
        raw = [bytes(_ffi.buffer(arb.contacts, int(n) * size)) if n else b""
               for arb, n in zip(arbs, counts)]
        pairs = np.stack([rec["a"], rec["b"]], axis=1).astype(np.uint64).reshape(a, 2)
        process = rec["processCollision"] if _HAS_PROCESS else np.ones(a, dtype=np.uint8)
        ints = np.stack([counts, rec["state"], rec["stamp"], rec["swapped"], process],
                        axis=1).astype(np.int64).reshape(a, _N_ARB_INTS)
        floats = np.stack([rec[f] for f in ("e", "u", "surface_vrx", "surface_vry", "nx", "ny")],
                          axis=1).astype(np.float64).reshape(a, 6)
        pos = np.minimum(np.searchsorted(ptrs[by_ptr], pairs), len(ptrs) - 1)
        index = by_ptr[pos].reshape(a, 2)
        if a and not np.all(ptrs[index] == pairs):
            raise RuntimeError("engine_state: an arbiter of a shape that is not the world's")
        order = np.lexsort((index[:, 1], index[:, 0]))  # a canonical order (not the engine's)
        index, ints, floats = index[order], ints[order], floats[order]
        contacts = np.frombuffer(b"".join(raw[j] for j in order), dtype=_CONTACT)
        stamp = int(_lib.cpSpaceGetTimestamp(self.space._space))
        bias = self._read_bias(index, ints, stamp)
        robots = sorted(bias)
        return {
            "stamp": np.array(stamp, dtype=np.int64),
            "dt": np.array(float(_lib.cpSpaceGetCurrentTimeStep(self.space._space))),
            "arbiter_shapes": index.astype(np.int64),
            "arbiter_ints": ints,
            "arbiter_floats": floats,
            "contacts": np.stack([contacts[f] for f in _CONTACT_FLOATS], axis=1).reshape(-1, 11),
            "contact_hash": contacts["hash"].astype(np.uint64),
            "bias_robots": np.array(robots, dtype=np.int64),
            "bias": np.array([bias[i] for i in robots], dtype=np.float64).reshape(-1, 2),
        }

    def _read_bias(self, index: np.ndarray, ints: np.ndarray,
                   stamp: int) -> dict[int, tuple[float, float]]:
        """The bias velocity of each robot that the last engine step's solver may
        have pushed (those of the arbiters it solved: with contacts, stamped by
        that step; every other body's is 0), read, and carried to the next step
        (``_carry``: the read cleared it)."""
        carry = self._carry if self._carry is not None else _Carry()
        if self.mode == "resolve":
            live = (ints[:, 0] > 0) & (ints[:, 2] == stamp)
            robots = np.unique(index[live].reshape(-1))
            for i in robots[robots < self.n].tolist():
                if i not in carry.bias:  # read already (a second call before a step)
                    carry.bias[i] = _take_bias(self.robot_bodies[i])
        if carry.bias or carry.states:
            self._carry = carry
        return dict(carry.bias)

    def restore_engine_state(self, state: Mapping[str, np.ndarray]) -> None:
        """Put an :meth:`engine_state` into this world: a fresh one (never
        stepped), built at the positions of the state it was read from.  Its next
        step is then the step the original world would have taken.  ValueError
        (one line) for arrays that are not such a state for this world."""
        check_engine_state(state, self.n, len(self.obstacle_bodies), self.mode,
                           pieces=self.extra_pieces)
        if self._cached_arbiters() or self._carry is not None:
            raise ValueError("resume: engine state: the world has stepped already (restore it "
                             "into a fresh World at the state's positions)")
        shapes = self._shapes()
        pairs = np.asarray(state["arbiter_shapes"]).astype(np.int64)
        ints = np.asarray(state["arbiter_ints"]).astype(np.int64)
        floats = np.asarray(state["arbiter_floats"], dtype=np.float64)
        rec = np.zeros(len(state["contacts"]), dtype=_CONTACT)
        for f, name in enumerate(_CONTACT_FLOATS):
            rec[name] = np.asarray(state["contacts"], dtype=np.float64)[:, f]
        rec["hash"] = np.asarray(state["contact_hash"]).astype(np.uint64)
        space = self.space._space
        # The contacts go to one block of Chipmunk's heap that the arbiters point
        # into (Chipmunk never frees an arbiter's contacts; it reads them when the
        # pair touches again, for their impulses, then points the arbiter to its
        # own buffers).  cpSpaceAddCachedArbiter would copy each arbiter's contacts
        # into a contact buffer of its own (32 KiB each: a GiB for 30,000 arbiters);
        # given none, and the space's time stamp moved on past the collision
        # persistence before each call, it reuses one buffer for all.
        size = _ffi.sizeof("struct cpContact")
        total = len(rec)
        block = _lib.cpContactArrAlloc(max(total, 1))
        if total:
            _ffi.memmove(block, rec.tobytes(), total * size)
        persist = int(self.space.collision_persistence) + 1
        stamp0 = int(state["stamp"])
        carry = _Carry()
        at = 0
        for j in range(len(pairs)):
            sa, sb = shapes[int(pairs[j, 0])], shapes[int(pairs[j, 1])]
            n, st, stamp, swapped, pc = (int(v) for v in ints[j])
            arb = _lib.cpArbiterNew(sa._shape, sb._shape)
            arb.e, arb.u = float(floats[j, 0]), float(floats[j, 1])
            arb.surface_vr = (float(floats[j, 2]), float(floats[j, 3]))
            arb.n = (float(floats[j, 4]), float(floats[j, 5]))
            arb.count = 0
            arb.contacts = _lib.cpContactArrAlloc(1)  # freed by cpSpaceAddCachedArbiter
            _lib.cpSpaceSetTimestamp(space, (stamp0 - (len(pairs) - j) * persist) % 2 ** 32)
            _lib.cpSpaceAddCachedArbiter(space, arb)
            arb.count = n
            arb.contacts = block + at if n else _ffi.NULL
            at += n
            arb.swapped, arb.stamp, arb.state = swapped, stamp, st
            _set_process_collision(arb, pc)
            if self.mode == "resolve":
                carry.states[(min(sa, sb, key=id), max(sa, sb, key=id))] = st
        _lib.cpSpaceSetTimestamp(space, stamp0)
        _lib.cpSpaceSetCurrentTimeStep(space, float(state["dt"]))
        robots = np.asarray(state["bias_robots"]).astype(np.int64)
        bias = np.asarray(state["bias"], dtype=np.float64)
        carry.bias = {int(i): (float(x), float(y)) for i, (x, y) in zip(robots, bias)}
        if carry.bias or carry.states:
            self._carry = carry

    def _carried_substep(self, h: float) -> None:
        """The first engine substep after engine_state or restore_engine_state:
        the robots' bias velocities read are added at their position update, as
        the engine would have, and (resolve mode) each restored arbiter that
        touches again gets the state the original's would have (the engine
        reset every restored arbiter to "normal", since it cannot tell which of
        them touched in the last step)."""
        carry = self._carry
        assert carry is not None
        self._carry = None
        moved = []
        for i, vb in carry.bias.items():
            body = self.robot_bodies[i]
            body.position_func = _biased(vb)
            moved.append(body)
        fix = _state_fix(carry.states) if carry.states else None
        if fix is not None:
            for other in (ROBOT, OBSTACLE):
                self.space.on_collision(ROBOT, other, pre_solve=fix)
        try:
            self.space.step(h)
        finally:
            for body in moved:
                body.position_func = pymunk.Body.update_position
            if fix is not None:
                for other in (ROBOT, OBSTACLE):
                    self.space.on_collision(ROBOT, other, pre_solve=pymunk.empty_callback)


#: the integer fields of an arbiter in engine_state: contact count, state, time
#: stamp, swapped, process collision
_N_ARB_INTS = 5
_CONTACT_FLOATS = ("r1x", "r1y", "r2x", "r2y", "nMass", "tMass", "bounce", "jnAcc", "jtAcc",
                   "jBias", "bias")


def _record_dtype(struct: str, fields: Sequence[str]) -> np.dtype:
    """A Chipmunk struct as a numpy record of the named fields (offsets and types
    from pymunk's cffi declarations): cpVect v as vx, vy; a pointer as its
    address."""
    names, formats, offsets = [], [], []
    for fname, f in _ffi.typeof(struct).fields:
        if fname not in fields:
            continue
        kind, size = f.type.kind, _ffi.sizeof(f.type)
        if kind == "struct":  # cpVect
            for c in ("x", "y"):
                names.append(fname + c)
                formats.append("f8")
                offsets.append(f.offset + _ffi.offsetof("cpVect", c))
            continue
        if kind == "pointer" or f.type.cname in ("uintptr_t", "cpHashValue"):
            fmt = f"u{size}"
        elif f.type.cname in ("double", "cpFloat"):
            fmt = "f8"
        elif f.type.cname.startswith("unsigned") or f.type.cname in ("cpBool", "cpTimestamp"):
            fmt = f"u{size}"
        else:  # int, an enum
            fmt = f"i{size}"
        names.append(fname)
        formats.append(fmt)
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": _ffi.sizeof(struct)})


_HAS_PROCESS = any(f == "processCollision" for f, _ in _ffi.typeof("struct cpArbiter").fields)
_CONTACT = _record_dtype("struct cpContact", ("r1", "r2", "nMass", "tMass", "bounce", "jnAcc",
                                               "jtAcc", "jBias", "bias", "hash"))
_ARBITER = _record_dtype("struct cpArbiter", ("e", "u", "surface_vr", "a", "b", "count",
                                               "contacts", "n", "swapped", "stamp", "state",
                                               "processCollision"))
#: Chipmunk's arbiter states
_FIRST, _NORMAL, _IGNORE, _CACHED = (int(_lib.CP_ARBITER_STATE_FIRST_COLLISION),
                                     int(_lib.CP_ARBITER_STATE_NORMAL),
                                     int(_lib.CP_ARBITER_STATE_IGNORE),
                                     int(_lib.CP_ARBITER_STATE_CACHED))


def _set_process_collision(arb: object, value: int) -> None:
    if _HAS_PROCESS:
        arb.processCollision = value  # type: ignore[attr-defined]


@dataclass
class _Carry:
    """What the next step carries over (World._carried_substep): robot index ->
    bias velocity; restored arbiter (its two shapes) -> its state then."""

    bias: dict[int, tuple[float, float]] = field(default_factory=dict)
    states: dict[tuple[pymunk.Shape, pymunk.Shape], int] = field(default_factory=dict)


def _take_bias(body: pymunk.Body) -> tuple[float, float]:
    """A body's bias velocity, read by a position update from the origin with
    velocity -0 (-0 + v_bias == v_bias, also for a zero of either sign; the
    origin + v_bias * 1 is exact); the body's position and velocity are put back
    (the update clears the bias velocity: _biased adds it at the next one)."""
    b = body._body
    p, v = _lib.cpBodyGetPosition(b), _lib.cpBodyGetVelocity(b)
    p, v = (p.x, p.y), (v.x, v.y)
    _lib.cpBodySetPosition(b, (0.0, 0.0))
    _lib.cpBodySetVelocity(b, (-0.0, -0.0))
    _lib.cpBodyUpdatePosition(b, 1.0)
    q = _lib.cpBodyGetPosition(b)
    vb = (q.x, q.y)
    _lib.cpBodySetPosition(b, p)
    _lib.cpBodySetVelocity(b, v)
    return vb


def _biased(vb: tuple[float, float]) -> Callable[[pymunk.Body, float], None]:
    """A position update function that adds the bias velocity vb as the engine's
    own does: p + (v + v_bias) * dt (then its bias velocity is 0)."""

    def update(body: pymunk.Body, dt: float) -> None:
        b = body._body
        v = _lib.cpBodyGetVelocity(b)
        v = (v.x, v.y)
        _lib.cpBodySetVelocity(b, (v[0] + vb[0], v[1] + vb[1]))
        _lib.cpBodyUpdatePosition(b, dt)  # its own bias velocity is 0 here
        _lib.cpBodySetVelocity(b, v)

    return update


def _state_fix(states: dict[tuple[pymunk.Shape, pymunk.Shape], int]
               ) -> Callable[[pymunk.Arbiter, pymunk.Space, object], None]:
    """A pre-solve callback for the first step after a restore: a restored arbiter
    that touches again gets the state the original's would have had: "first
    collision" for one cached (it had not touched in the last engine step), else
    "normal" (restore_engine_state)."""

    def pre_solve(arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = arbiter.shapes
        st = states.get((min(a, b, key=id), max(a, b, key=id)))
        if st is not None and st != _IGNORE:
            arbiter._arbiter.state = _FIRST if st == _CACHED else _NORMAL

    return pre_solve


def check_engine_state(state: Mapping[str, np.ndarray], n_robots: int, n_obstacles: int,
                       mode: str, where: str = "resume", pieces: int = 0) -> None:
    """Check the arrays of a :meth:`World.engine_state` (the ``engine/`` part of a
    checkpoint, without the prefix) against a world of ``n_robots`` robots and
    ``n_obstacles`` obstacles in contact mode ``mode``: every array, its shape,
    dtype and range, before any reaches the engine (a damaged checkpoint must
    not crash it).  ValueError, one line starting with ``where`` and naming the
    checkpoint's key, otherwise.  ``pieces``: the polylines' pieces beyond the
    first of each (World.extra_pieces), shapes of their own."""
    n_shapes = n_robots + n_obstacles + pieces

    def bad(key: str, what: str) -> ValueError:
        return ValueError(f"{where}: engine/{key} {what} (not an engine state of this world: "
                          f"{n_robots} robots, {n_obstacles} obstacles)")

    missing = [k for k in ENGINE_KEYS if k not in state]
    if len(missing) == len(ENGINE_KEYS):
        raise ValueError(f"{where}: the state has no engine/ arrays (the engine's contacts, "
                         "impulses and bias velocities: World.engine_state), without which a "
                         f"'{mode}' run cannot go on exactly; run it again from the start")
    if missing:
        raise ValueError(f"{where}: no engine/{', engine/'.join(missing)} (an incomplete engine "
                         "state)")
    arr: dict[str, np.ndarray] = {}
    for k in ENGINE_KEYS:
        try:
            arr[k] = np.asarray(state[k])
        except Exception:  # noqa: BLE001 - whatever it is, it is not an array
            raise bad(k, "is not an array") from None
        whole = k in ("stamp", "arbiter_shapes", "arbiter_ints", "contact_hash", "bias_robots")
        if arr[k].dtype.kind not in ("iu" if whole else "iuf") and arr[k].size:
            raise bad(k, f"is {arr[k].dtype}, not {'integers' if whole else 'numbers'}")
    a = len(arr["arbiter_shapes"]) if arr["arbiter_shapes"].ndim else -1
    b = len(arr["bias_robots"]) if arr["bias_robots"].ndim == 1 else -1
    shapes = {"stamp": (), "dt": (), "arbiter_shapes": (a, 2), "arbiter_ints": (a, _N_ARB_INTS),
              "arbiter_floats": (a, 6), "bias_robots": (b,), "bias": (b, 2)}
    for k, shape in shapes.items():
        if arr[k].shape != shape or -1 in shape:
            raise bad(k, f"has shape {arr[k].shape}")
    if not 0 <= int(arr["stamp"]) < 2 ** 32:
        raise bad("stamp", "is not a 32-bit time stamp")
    if not (np.isfinite(arr["dt"]) and float(arr["dt"]) >= 0):
        raise bad("dt", "is not a time step >= 0")
    pairs = arr["arbiter_shapes"].astype(np.int64)
    if a and (arr["arbiter_shapes"].min() < 0 or arr["arbiter_shapes"].max() >= n_shapes
              or np.any(pairs[:, 0] == pairs[:, 1])):
        raise bad("arbiter_shapes", f"are not pairs of shapes 0..{n_shapes - 1} (robot i, "
                  "obstacle N + l)")
    if a and len(np.unique(np.sort(pairs, axis=1), axis=0)) != a:
        raise bad("arbiter_shapes", "hold a pair twice")
    ints = arr["arbiter_ints"]
    if a and (ints[:, 0].min() < 0 or ints[:, 0].max() > 2):  # CP_MAX_CONTACTS_PER_ARBITER
        raise bad("arbiter_ints", "have a contact count outside 0..2")
    if a and (not np.all(np.isin(ints[:, 1], (_FIRST, _NORMAL, _IGNORE, _CACHED)))
              or ints[:, 2].min() < 0 or ints[:, 2].max() >= 2 ** 32
              or not np.all(np.isin(ints[:, 3:], (0, 1)))):
        raise bad("arbiter_ints", "have a state, time stamp or flag out of range")
    c = int(ints[:, 0].sum()) if a else 0
    for k, shape in (("contacts", (c, len(_CONTACT_FLOATS))), ("contact_hash", (c,))):
        if arr[k].shape != shape:
            raise bad(k, f"has shape {arr[k].shape}, not {shape} (the arbiters' {c} contacts)")
    for k in ("arbiter_floats", "contacts", "bias"):
        if not np.all(np.isfinite(arr[k])):
            raise bad(k, "is not finite")
    robots = arr["bias_robots"]
    if b and (robots.min() < 0 or robots.max() >= n_robots or len(np.unique(robots)) != b):
        raise bad("bias_robots", f"are not distinct robots 0..{n_robots - 1}")
    if b and mode != "resolve":
        raise bad("bias", f"holds bias velocities, which only a 'resolve' world has (this one: "
                  f"{mode!r})")


#: the arrays of World.engine_state (a checkpoint keeps them as engine/<key>)
ENGINE_KEYS = ("stamp", "dt", "arbiter_shapes", "arbiter_ints", "arbiter_floats", "contacts",
               "contact_hash", "bias_robots", "bias")

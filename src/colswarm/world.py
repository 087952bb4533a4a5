"""The pymunk world: robots as circles on dynamic bodies, obstacles as static
(or kinematic, when they move) circles, segments or rounded polygons
(colswarm.shapes), stepping with a commanded velocity, and contact counting from the
engine's own collision detection.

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
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk import batch

from . import kernels
from .kernels import shapes as kshapes
from .laws.potentials import sqnorm
from .shapes import Cores, core_offset

ROBOT, OBSTACLE = 1, 2

#: Engine time step.  dt = 1 makes p + (u / dt) * dt == p + u exact in floats.
DT = 1.0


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
        # segment/polygon cores (colswarm.shapes), relative to the bodies' positions;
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
        for l, ((x, y), R) in enumerate(zip(self.po, self.R)):
            kind = pymunk.Body.KINEMATIC if l in self.moving else pymunk.Body.STATIC
            body = pymunk.Body(body_type=kind)
            body.position = (float(x), float(y))
            verts = self.cores.of_obstacle(l) if self.cores is not None else np.zeros((0, 2))
            pts = [(float(vx), float(vy)) for vx, vy in verts]
            body_shape: pymunk.Shape
            if len(pts) == 2:  # a wall: the segment, thickness R
                body_shape = pymunk.Segment(body, pts[0], pts[1], float(R))
            elif len(pts) >= 3:  # a convex polygon rounded by R
                body_shape = pymunk.Poly(body, pts, radius=float(R))
            else:
                body_shape = pymunk.Circle(body, float(R))
            body_shape.elasticity = 0.0
            body_shape.friction = 0.0
            body_shape.collision_type = OBSTACLE
            space.add(body, body_shape)
            self.obstacle_bodies.append(body)
        self.space = space
        self._read_buf = batch.Buffer()
        self._index_bodies()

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
        for _ in range(self.substeps):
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
            else:  # the signed distance to the core (colswarm.shapes) < r + R
                s = np.array([core_offset(p[i], self.po[l], self.cores.of_obstacle(l))[1][0]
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

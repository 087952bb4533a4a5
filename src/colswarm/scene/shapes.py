"""Obstacle shapes: every obstacle is a core and a radius R.

=========  ====================================================  ==============
shape      core                                                  pymunk shape
=========  ====================================================  ==============
circle     the point p_o = (x, y)                                Circle(R)
segment    the segment between its 2 ``vertices``                Segment(R)
polygon    the convex polygon of its >= 3 ``vertices``           Poly(radius=R)
polyline   the open chain of segments through its >= 2           Segment(R) per
           ``vertices``, in order                                piece, one body
=========  ====================================================  ==============

The ``vertices`` are relative to the obstacle's reference point (x, y), which
moves with ``velocity`` or along ``path``: the core moves rigidly.

The reading (docs/guide/scenarios.md, "Obstacle shapes"), which is the paper's for circles:
where the paper uses p_i - p_o, the laws use r(p) = p - c(p), c(p) the nearest
point of the core.  Detection (18), the potentials (22)-(25), the angle (23)
and the clearance take r and s = |r|.  On each region of the plane r is affine
in p with J = dr/dp = I (the point of a circle, an end point, a corner) or
J = n n^T (a face, n its unit normal): the gradient of (26) is J^T grad_r V,
the Hessian of A[k] J^T H_r J (the shape frozen, as for circles).

A polyline is ONE obstacle: c(p) is the nearest point of the whole chain, so
its potential is applied once (the nearest piece's), not once per piece as for
separate segments (which double it near a joint); beside a piece's face J =
n n^T, in a joint's or an end's region J = I.  A chain has no inside: its
distance is |r| (0 on the chain, as on a segment).

Inside a core (a polygon's interior, or exactly on a segment or polyline): r = depth n with
n the outward normal of the nearest edge and depth the distance to it (r = 0
on the boundary), J = n n^T; the *signed* distance -depth is what detection
(always detected) and the clearance (-depth - r - R: the penetration) use.  The
force there points outwards (it is the mirror of the outside force, not the
gradient of a potential; no point of the plane gives a nan).

This module is the numpy reference; colswarm.kernels.shapes compiles the same
formulas for the step loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence, Sized
from dataclasses import dataclass
from typing import Any

import numpy as np

#: corners of a polygon, points of a polyline at most (each robot visits every
#: edge or piece per step)
MAX_VERTICES = 64


@dataclass(frozen=True)
class ShapeKind:
    """A kind of obstacle core, declared once: its name in scenario files
    (``obstacles.N.shape``), what its core is, how many vertices it has (the
    flat Cores tables and the kernels tell the kinds apart by that count) and
    the pymunk shape that stands for it in the engine (colswarm.world)."""

    name: str
    core: str
    vertices: tuple[int, int]  # the least and the most vertices
    engine: str  # the pymunk shape (a polyline: one per piece, on one body)
    closed: bool = True  # False: an open chain (a segment, a polyline: the edge
    # table's last row of it is zeros, which is how the kernels tell it from a polygon)


#: the obstacle shapes by name
KINDS: dict[str, ShapeKind] = {k.name: k for k in (
    ShapeKind("circle", "the point p_o = (x, y)", (0, 0), "Circle"),
    ShapeKind("segment", "the segment between its 2 vertices", (2, 2), "Segment", closed=False),
    ShapeKind("polygon", "the convex polygon of its vertices", (3, MAX_VERTICES), "Poly"),
    ShapeKind("polyline", "the open chain of segments through its vertices",
              (2, MAX_VERTICES), "Segment", closed=False),
)}
SHAPES = tuple(KINDS)


def kind_of(vertices: Sized, closed: bool = True) -> ShapeKind:
    """The kind of a core from its vertices (none: a circle, 2: a segment,
    3 or more: a polygon; with ``closed=False`` 3 or more: a polyline, whose 2
    points are a segment): the one place that reads a kind from a count."""
    m = len(vertices)
    for kind in KINDS.values():
        if kind.vertices[0] <= m <= kind.vertices[1] and (m <= 2 or kind.closed == closed):
            return kind
    raise ValueError(f"no obstacle shape has {m} vertices")


def check_core(shape: str, vertices: Sequence[Sequence[float]]) -> tuple[str, str] | None:
    """None if ``vertices`` make a valid core for ``shape``, else (field, rule):
    the field ("vertices" or "vertices[j]") and a one-line rule."""
    v = [tuple(map(float, p)) for p in vertices]
    if shape == "circle":
        if v:
            return "vertices", ("a circle has no vertices (its core is the point (x, y)); "
                                "set shape = 'segment' or 'polygon'")
        return None
    if shape == "segment":
        if len(v) != 2:
            return "vertices", ("a segment needs exactly 2 end points [[x, y], [x, y]], got "
                                f"{len(v)}")
        if v[0] == v[1]:
            return "vertices", (f"the segment's end points are the same point ({v[0][0]:g}, "
                                f"{v[0][1]:g}): a segment of zero length")
        return None
    if shape == "polyline":
        if not 2 <= len(v) <= MAX_VERTICES:
            return "vertices", (f"a polyline needs 2 to {MAX_VERTICES} points [[x, y], ...], "
                                f"got {len(v)}")
        for j in range(1, len(v)):
            if v[j] == v[j - 1]:
                return f"vertices[{j}]", ("the same point as the one before it: a piece of "
                                          "zero length")
        return None
    if shape != "polygon":
        return "shape", f"must be one of {', '.join(SHAPES)}, got {shape!r}"
    m = len(v)
    if not 3 <= m <= MAX_VERTICES:
        return "vertices", f"a polygon needs 3 to {MAX_VERTICES} corners, got {m}"
    for j in range(m):
        if v[j] == v[(j + 1) % m]:
            return f"vertices[{(j + 1) % m}]", ("the same point as the corner before it: an edge "
                                                "of zero length")
    pts = np.array(v)
    area = _signed_area(pts)
    scale = float(np.abs(pts - pts.mean(axis=0)).max())
    if abs(area) <= 1e-12 * scale * scale:
        d = pts - pts[0]
        spread = float(np.abs(d[:, 0, None] * d[None, :, 1] - d[:, 1, None] * d[None, :, 0]).max())
        if spread <= 1e-12 * scale * scale:
            return "vertices", "the polygon has zero area (its corners are collinear)"
        return "vertices", ("the polygon is self-intersecting (its edges cross, the areas on "
                            "either side cancel); give the corners in order round the polygon")
    sign = 1.0 if area > 0 else -1.0
    turning = 0.0
    for j in range(m):
        a, b, c = pts[j - 1], pts[j], pts[(j + 1) % m]
        e1, e2 = b - a, c - b
        cross = float(e1[0] * e2[1] - e1[1] * e2[0])
        if sign * cross <= 1e-12 * float(np.hypot(*e1) * np.hypot(*e2)):
            what = "collinear with its neighbours" if abs(cross) <= 1e-12 * float(
                np.hypot(*e1) * np.hypot(*e2)) else "a reflex (inward) corner"
            return f"vertices[{j}]", (f"the polygon must be strictly convex, but corner {j} is "
                                      f"{what}")
        turning += math.atan2(cross, float(e1 @ e2))
    if abs(abs(turning) - 2.0 * math.pi) > 1e-6:
        return "vertices", ("the polygon is self-intersecting (its edges wind round "
                            f"{abs(turning) / (2 * math.pi):.0f} times); give the corners in order")
    return None


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def counter_clockwise(vertices: Any) -> np.ndarray:
    """The vertices (k, 2), a polygon's turned counter-clockwise (its outward
    normals are then (e_y, -e_x) of each edge e)."""
    pts = np.array(vertices, dtype=float).reshape(-1, 2)
    if len(pts) >= 3 and _signed_area(pts) < 0:
        pts = pts[::-1].copy()
    return pts


def core_vertices(o: Any) -> np.ndarray:
    """The core's vertices (k, 2) of obstacle o (config.ObstacleConfig) as the
    laws hold them: none for a circle, a segment's or polygon's turned
    counter-clockwise (:func:`counter_clockwise`), a polyline's in its order."""
    shape = getattr(o, "shape", "circle")
    if shape == "circle":
        return np.zeros((0, 2))
    if not KINDS[shape].closed:
        return np.array(o.vertices, dtype=float).reshape(-1, 2)
    return counter_clockwise(o.vertices)


def is_closed(o: Any) -> bool:
    """Whether obstacle o's core is closed (a circle, a polygon) or an open chain
    (a segment, a polyline)."""
    return KINDS[getattr(o, "shape", "circle")].closed


def extra_pieces(obstacles: Sequence[Any]) -> int:
    """The polylines' pieces beyond the first of each: the engine's shapes after
    the robots' and one per obstacle (World.extra_pieces; the ``pieces`` of
    world.check_engine_state)."""
    return sum(len(o.vertices) - 2 for o in obstacles
               if getattr(o, "shape", "circle") == "polyline")


@dataclass(frozen=True)
class Cores:
    """The cores of a scene's obstacles, flat: obstacle l has the vertices
    ``verts[start[l]:start[l + 1]]`` relative to its reference point (none: a
    circle; 2: a segment; >= 3: a polygon, counter-clockwise, or a polyline, in
    its order) and the edges ``edges[start[l]:start[l + 1]]`` (:func:`edge_table`).
    A polygon and a polyline of the same count differ in their edge table's last
    row: a polygon's closing edge (length > 0), an open chain's row of zeros (as
    a segment's): the kernels and :func:`core_offset` read the kind from it."""

    verts: np.ndarray  # (V, 2)
    start: np.ndarray  # (c + 1,) int64
    edges: np.ndarray  # (V, 3): (u_x, u_y, length) of the edge from each vertex to the next

    @classmethod
    def of(cls, obstacles: Sequence[Any]) -> Cores:
        parts = [core_vertices(o) for o in obstacles]
        start = np.zeros(len(parts) + 1, dtype=np.int64)
        start[1:] = np.cumsum([len(q) for q in parts])
        verts = np.concatenate(parts) if parts else np.zeros((0, 2))
        edges = (np.concatenate([edge_table(q, is_closed(o)) for q, o in zip(parts, obstacles)])
                 if parts else np.zeros((0, 3)))
        return cls(np.ascontiguousarray(verts.reshape(-1, 2), dtype=float), start,
                   np.ascontiguousarray(edges.reshape(-1, 3), dtype=float))

    @property
    def shaped(self) -> bool:
        """Whether some obstacle is not a circle (else the circle kernels run)."""
        return len(self.verts) > 0

    def of_obstacle(self, l: int) -> np.ndarray:
        return self.verts[self.start[l]:self.start[l + 1]]

    def edges_of(self, l: int) -> np.ndarray:
        return self.edges[self.start[l]:self.start[l + 1]]

    def kind(self, l: int) -> ShapeKind:
        """Obstacle l's kind, read from its tables as the kernels read it."""
        e = self.edges_of(l)
        return kind_of(e, closed=not (len(e) >= 2 and e[-1, 2] == 0.0))

    def offset(self, l: int, p: np.ndarray, ref: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`core_offset` of points p (M, 2) to obstacle l with its
        reference point at ``ref``."""
        return core_offset(p, np.asarray(ref, dtype=float), self.of_obstacle(l), self.edges_of(l))

    @property
    def reach(self) -> np.ndarray:
        """(c,) the farthest a core reaches from its reference point."""
        out = np.zeros(len(self.start) - 1)
        for l in range(len(out)):
            v = self.of_obstacle(l)
            if len(v):
                out[l] = float(np.hypot(v[:, 0], v[:, 1]).max())
        return out


def edge_table(verts: np.ndarray, closed: bool = True) -> np.ndarray:
    """(k, 3): (u_x, u_y, length) of the edge from each vertex to the next (a
    polygon: the last row its closing edge; an open chain -- a segment, or a
    polyline (``closed=False``) -- its k - 1 pieces, then a row of zeros; a
    circle: nothing)."""
    k = len(verts)
    out = np.zeros((k, 3))
    if k >= 2:
        e = (np.roll(verts, -1, axis=0) - verts)[: k if k > 2 and closed else k - 1]
        length = np.hypot(e[:, 0], e[:, 1])
        out[: len(e), 0] = e[:, 0] / length
        out[: len(e), 1] = e[:, 1] / length
        out[: len(e), 2] = length
    return out


# ------------------------------------------------------------------ geometry
def _segment(p: np.ndarray, a: np.ndarray, edge: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r (M, 2), s (M,) and the face normal n (M, 2) (0 in an end point's
    region, where J = I) of points p (M, 2) to the segment from a along the
    unit vector edge[:2] over the length edge[2] (kernels.shapes._segment)."""
    ux, uy, length = float(edge[0]), float(edge[1]), float(edge[2])
    w = p - a
    t = w[:, 0] * ux + w[:, 1] * uy
    h = w[:, 0] * uy - w[:, 1] * ux  # along n = (u_y, -u_x)
    sign = np.where(h < 0, -1.0, 1.0)
    normal = np.zeros_like(p)
    r = np.empty_like(p)
    lo = t <= 0
    hi = ~lo & (t >= length)
    face = ~lo & ~hi
    normal[face, 0] = sign[face] * uy
    normal[face, 1] = -sign[face] * ux
    r[face, 0] = h[face] * uy
    r[face, 1] = -h[face] * ux
    r[lo] = w[lo]
    r[hi, 0] = w[hi, 0] - length * ux
    r[hi, 1] = w[hi, 1] - length * uy
    s = np.where(face, np.abs(h), np.sqrt(r[:, 0] ** 2 + r[:, 1] ** 2))
    return r, s, normal


def _chain(p: np.ndarray, v: np.ndarray, edges: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r, s, n of points p (M, 2) to the open chain through v (k, 2) (in the
    world): those of its nearest piece, the first of equally near ones
    (kernels.shapes._chain)."""
    rs, ss, ns = zip(*(_segment(p, v[j], edges[j]) for j in range(len(v) - 1)))
    ss_all = np.stack(ss, axis=1)
    k = np.argmin(ss_all, axis=1)
    rows = np.arange(len(p))
    return np.stack(rs, axis=1)[rows, k], ss_all[rows, k], np.stack(ns, axis=1)[rows, k]


def core_offset(p: np.ndarray, ref: np.ndarray, verts: np.ndarray,
                edges: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points p (M, 2) and one obstacle (reference point ``ref``, vertices
    ``verts`` relative to it, ``edges`` its :func:`edge_table`, which tells a
    polyline from a polygon; default: a segment's or polygon's): r (M, 2), the
    signed distance s (M,) (negative inside a polygon) and the face normal n
    (M, 2) (zero where J = I)."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    m = len(verts)
    if m == 0:  # a circle
        r = p - ref
        return r, np.sqrt(r[:, 0] ** 2 + r[:, 1] ** 2), np.zeros_like(p)
    v = verts + ref
    edges = edge_table(verts) if edges is None else edges
    if m == 2:  # a segment
        return _segment(p, v[0], edges[0])
    if edges[m - 1, 2] == 0.0:  # a polyline: no inside
        return _chain(p, v, edges)
    # polygon (counter-clockwise): the signed distances to the edges' lines
    nrm = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward
    h = (p[:, None, 0] - ref[0] - verts[None, :, 0]) * nrm[None, :, 0] + \
        (p[:, None, 1] - ref[1] - verts[None, :, 1]) * nrm[None, :, 1]
    best = np.argmax(h, axis=1)
    hb = h[np.arange(len(p)), best]
    r = np.empty_like(p)
    s = np.empty(len(p))
    normal = np.zeros_like(p)
    inside = hb <= 0
    nb = nrm[best[inside]]
    r[inside] = -hb[inside, None] * nb
    s[inside] = hb[inside]
    normal[inside] = nb
    out = np.nonzero(~inside)[0]
    if len(out):
        q = p[out]
        rs, ss, ns = zip(*(_segment(q, v[j], edges[j]) for j in range(m)))
        ss_all = np.stack(ss, axis=1)
        k = np.argmin(ss_all, axis=1)
        rows = np.arange(len(out))
        r[out] = np.stack(rs, axis=1)[rows, k]
        s[out] = ss_all[rows, k]
        normal[out] = np.stack(ns, axis=1)[rows, k]
    return r, s, normal


def core_offsets(p: np.ndarray, po: np.ndarray, cores: Cores
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """diff = r (N, c, 2), the signed distance (N, c) and the face normals
    (N, c, 2) of every robot to every obstacle (po (c, 2) the reference points)."""
    n, c = len(p), len(po)
    diff = np.empty((n, c, 2))
    dist = np.empty((n, c))
    normal = np.zeros((n, c, 2))
    for l in range(c):
        sl = slice(cores.start[l], cores.start[l + 1])
        diff[:, l], dist[:, l], normal[:, l] = core_offset(p, po[l], cores.verts[sl],
                                                           cores.edges[sl])
    return diff, dist, normal


def is_face(normal: np.ndarray) -> np.ndarray:
    """(...,) whether J = n n^T (a face) for the normals (..., 2) of core_offset."""
    return (normal[..., 0] != 0.0) | (normal[..., 1] != 0.0)


def outline(ref: np.ndarray, verts: np.ndarray, R: float, per_turn: int = 48,
            closed: bool = True) -> np.ndarray:
    """The boundary of core + disc R as a closed polyline (K, 2) (for drawing):
    a circle, a stadium (segment), a rounded polygon or (``closed=False``, 3 or
    more vertices in their order) a polyline's wall, :func:`chain_outline`."""
    ref = np.asarray(ref, dtype=float)
    if len(verts) == 0:
        a = np.linspace(0.0, 2 * math.pi, per_turn + 1)
        return ref + R * np.stack([np.cos(a), np.sin(a)], axis=1)
    if not closed and len(verts) >= 3:
        return chain_outline(np.asarray(verts, dtype=float) + ref, R, per_turn)
    loop = counter_clockwise(verts) + ref  # a segment: there and back
    m = len(loop)
    pts = []
    for j in range(m):
        e_in = loop[j] - loop[j - 1]
        e_out = loop[(j + 1) % m] - loop[j]
        a0 = math.atan2(-e_in[0], e_in[1])  # the outward normal (e_y, -e_x)
        a1 = math.atan2(-e_out[0], e_out[1])
        span = math.pi if m == 2 else (a1 - a0) % (2 * math.pi)
        steps = max(2, int(span / (2 * math.pi) * per_turn) + 2)
        for t in np.linspace(0.0, span, steps):
            pts.append(loop[j] + R * np.array([math.cos(a0 + t), math.sin(a0 + t)]))
    pts.append(pts[0])
    return np.array(pts)


def _raw_chain_offset(v: np.ndarray, R: float, per_turn: int) -> np.ndarray:
    """The raw offset curve (K, 2) of the open chain v (k, 2) by R, as a closed
    loop without its repeated first point: the chain there and back, each piece
    offset to the right of the travel (counter-clockwise round the wall), a
    round cap at each end, an arc round each joint on its outer side and, on
    its inner side, the chord from v + R n_in to v + R n_out, whose small loop
    :func:`chain_outline` cuts off at the crossing of the two offsets."""
    loop = np.concatenate([v, v[-2:0:-1]])
    n = len(loop)
    m = len(v)
    pts: list[np.ndarray] = []
    for j in range(n):
        e_in = loop[j] - loop[j - 1]
        e_out = loop[(j + 1) % n] - loop[j]
        n_in = np.array([e_in[1], -e_in[0]]) / math.hypot(*e_in)
        n_out = np.array([e_out[1], -e_out[0]]) / math.hypot(*e_out)
        cross = float(e_in[0] * e_out[1] - e_in[1] * e_out[0])
        dot = float(e_in @ e_out)
        if j in (0, m - 1) or (cross == 0.0 and dot < 0.0):  # an end (or a reversal): a cap
            span = math.pi
        elif cross > 0.0:  # a left turn: the right side is the outer one
            span = (math.atan2(n_out[1], n_out[0]) - math.atan2(n_in[1], n_in[0])) % (2 * math.pi)
        elif cross < 0.0:
            pts += [loop[j] + R * n_in, loop[j] + R * n_out]
            continue
        else:  # straight on
            pts.append(loop[j] + R * n_in)
            continue
        a0 = math.atan2(n_in[1], n_in[0])
        steps = max(2, int(span / (2 * math.pi) * per_turn) + 2)
        for t in np.linspace(0.0, span, steps):
            pts.append(loop[j] + R * np.array([math.cos(a0 + t), math.sin(a0 + t)]))
        pts[-1] = loop[j] + R * n_out  # the arc's ends exactly on the pieces' offsets
        pts[-steps] = loop[j] + R * n_in
    out = np.array(pts)
    keep = np.any(out != np.roll(out, 1, axis=0), axis=1)  # no edge of zero length
    return out[keep]


def _winding(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(S,) winding numbers of the closed polygon poly (K, 2) round points q (S, 2)."""
    a = poly[None, :, :]
    b = np.roll(poly, -1, axis=0)[None, :, :]
    qx, qy = q[:, None, 0], q[:, None, 1]
    left = (b[..., 0] - a[..., 0]) * (qy - a[..., 1]) - (qx - a[..., 0]) * (b[..., 1] - a[..., 1])
    up = (a[..., 1] <= qy) & (b[..., 1] > qy) & (left > 0)
    down = (a[..., 1] > qy) & (b[..., 1] <= qy) & (left < 0)
    return up.sum(axis=1) - down.sum(axis=1)


def chain_outline(v: np.ndarray, R: float, per_turn: int = 48) -> np.ndarray:
    """The outline (K, 2), closed (its first point repeated), counter-clockwise,
    of an open chain v (k, 2) (in the world) grown by R: the offset curve of the
    polyline -- round caps at its two ends, a round join on the outer side of
    each bend, the crossing of the two pieces' offsets on the inner side (no
    circles at the joints).  The raw offset (:func:`_raw_chain_offset`) is cut
    at its self-crossings and the parts between winding number 0 and non-0 kept
    (the boundary of the union of the pieces' stadiums); where that leaves more
    than one loop (a chain that encloses a hole), the outer one."""
    raw = _raw_chain_offset(v, R, per_turn)
    k = len(raw)
    a, d = raw, np.roll(raw, -1, axis=0) - raw
    # the crossings of every pair of edges i < j (not neighbours)
    ci = d[:, None, 0] * d[None, :, 1] - d[:, None, 1] * d[None, :, 0]
    w = a[None, :, :] - a[:, None, :]  # a_j - a_i
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * d[None, :, 1] - w[..., 1] * d[None, :, 0]) / ci
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / ci
    idx = np.arange(k)
    pair = (idx[:, None] < idx[None, :]) & (np.abs(idx[:, None] - idx[None, :]) != 1) & \
        ~((idx[:, None] == 0) & (idx[None, :] == k - 1))
    hit = pair & (ci != 0) & (t > 0) & (t < 1) & (u > 0) & (u < 1)
    cuts: list[list[tuple[float, tuple[float, float]]]] = [[] for _ in range(k)]
    for i, j in zip(*np.nonzero(hit)):
        x = a[i] + t[i, j] * d[i]
        xt = (float(x[0]), float(x[1]))
        cuts[i].append((float(t[i, j]), xt))
        cuts[j].append((float(u[i, j]), xt))
    starts, ends = [], []
    for i in range(k):
        pts = [(float(a[i, 0]), float(a[i, 1]))] + [x for _, x in sorted(cuts[i])] + \
            [(float(raw[(i + 1) % k, 0]), float(raw[(i + 1) % k, 1]))]
        starts += pts[:-1]
        ends += pts[1:]
    p0, p1 = np.array(starts), np.array(ends)
    e = p1 - p0
    length = np.hypot(e[:, 0], e[:, 1])
    good = length > 0
    p0, p1, e, length = p0[good], p1[good], e[good], length[good]
    mid = 0.5 * (p0 + p1)
    nl = np.stack([-e[:, 1], e[:, 0]], axis=1) / length[:, None]  # to the left
    delta = (1e-6 * np.minimum(length, R))[:, None]
    wl = _winding(raw, mid + delta * nl) != 0
    wr = _winding(raw, mid - delta * nl) != 0
    keep = wl & ~wr  # the wall on the left (counter-clockwise), outside on the right
    nxt: dict[tuple[float, float], int] = {}
    for kept in np.nonzero(keep)[0].tolist():
        nxt.setdefault((float(p0[kept, 0]), float(p0[kept, 1])), kept)
    loops, used = [], set()
    for q0 in nxt.values():
        if q0 in used:
            continue
        seq: list[np.ndarray] = []
        q = q0
        while q not in used:
            used.add(q)
            seq.append(p0[q])
            q = nxt.get((float(p1[q, 0]), float(p1[q, 1])), -1)
            if q < 0:  # not closed: a degenerate chain (pieces on top of each other)
                seq = []
                break
        if len(seq) >= 3:
            loops.append(np.array(seq))
    if not loops:
        return np.concatenate([raw, raw[:1]])
    best = max(loops, key=lambda lp: _signed_area(lp))
    # every point on the wall's boundary, at distance R from the chain: the
    # crossing of two pieces' offsets is there already; where an arc's chord
    # crosses another, the point moves (by at most the chord's sagitta) onto the
    # crossing of the circles, by projections onto the nearest piece's
    best = _onto_boundary(best, v, R)
    return np.concatenate([best, best[:1]])


def _onto_boundary(pts: np.ndarray, v: np.ndarray, R: float) -> np.ndarray:
    """Points (K, 2) near the boundary of chain v + R moved onto it: each off it
    (beyond 1e-13 R) by Newton's steps on its distance to the nearest piece, and
    where the next nearest is as near (the crossing of two pieces' boundaries)
    on both distances at once (a 2 x 2 system)."""
    edges = edge_table(v - v[0], closed=False)
    pts = pts.copy()
    rows = np.arange(len(pts))
    for _ in range(60):
        per = [_segment(pts, v[j], edges[j]) for j in range(len(v) - 1)]
        S = np.stack([q[1] for q in per], axis=1)
        rr = np.stack([q[0] for q in per], axis=1)
        order = np.argsort(S, axis=1, kind="stable")
        s1, s2 = S[rows, order[:, 0]], S[rows, order[:, 1]]
        off = np.abs(s1 - R) > 1e-13 * R
        if not off.any():
            break
        g1 = rr[rows, order[:, 0]] / np.maximum(s1, 1e-300)[:, None]
        g2 = rr[rows, order[:, 1]] / np.maximum(s2, 1e-300)[:, None]
        det = g1[:, 0] * g2[:, 1] - g1[:, 1] * g2[:, 0]
        both = off & (s2 - R < 2.0 * np.abs(R - s1) + 1e-12 * R) & (np.abs(det) > 1e-6)
        one = off & ~both
        pts[one] += (R - s1[one])[:, None] * g1[one]
        b1, b2, dt = R - s1[both], R - s2[both], det[both]
        pts[both, 0] += (b1 * g2[both, 1] - b2 * g1[both, 1]) / dt
        pts[both, 1] += (g1[both, 0] * b2 - g2[both, 0] * b1) / dt
    return pts


def outline_of(o: Any, ref: Sequence[float] | None = None, per_turn: int = 48) -> np.ndarray:
    """The drawn boundary (K, 2) of obstacle o (config.ObstacleConfig), core + R,
    with its reference point at ``ref`` (default (x, y)): the one place the
    figures ask for an obstacle's outline, whatever its kind (a polyline: one
    wall, :func:`chain_outline`)."""
    x, y = (o.x, o.y) if ref is None else (float(ref[0]), float(ref[1]))
    verts = np.asarray(o.vertices, dtype=float) if getattr(o, "shape", "circle") != "circle" \
        else np.zeros((0, 2))
    return outline(np.array([x, y]), verts, o.radius, per_turn, closed=is_closed(o))


def core_extent(o: Any, ref: Sequence[float] | None = None) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of an obstacle's core (config.ObstacleConfig; a
    circle's: its centre) with its reference point at ``ref`` (default (x, y))."""
    x, y = (o.x, o.y) if ref is None else (float(ref[0]), float(ref[1]))
    v = np.array(getattr(o, "vertices", ()) or [(0.0, 0.0)], dtype=float).reshape(-1, 2)
    return (x + float(v[:, 0].min()), x + float(v[:, 0].max()),
            y + float(v[:, 1].min()), y + float(v[:, 1].max()))


def extent(o: Any, ref: Sequence[float] | None = None) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of an obstacle, its core grown by R."""
    x0, x1, y0, y1 = core_extent(o, ref)
    return x0 - o.radius, x1 + o.radius, y0 - o.radius, y1 + o.radius


def offsets_of(o: Any, points: np.ndarray, ref: Sequence[float] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """core_offset of points (M, 2) to obstacle o (config.ObstacleConfig) with
    its reference point at ``ref`` (default (x, y))."""
    x, y = (o.x, o.y) if ref is None else (float(ref[0]), float(ref[1]))
    verts = core_vertices(o)
    return core_offset(points, np.array([x, y]), verts, edge_table(verts, is_closed(o)))

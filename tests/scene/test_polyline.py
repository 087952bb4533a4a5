"""Polyline walls (obstacles.N.shape = "polyline", colswarm.scene.shapes): one
obstacle along an open chain of segments.  The schema's one-line errors, the
distance against an independent brute force, the compiled kernels against the
numpy reference near faces, joints (both sides, convex and reflex), beyond the
ends and on the chain, the potential applied once near a joint (hand-computed,
and half of what two separate segments give), the gradient and the stability
Hessian against finite differences, the engine (one body, one Segment a piece,
contacts naming the obstacle, its state round trip), and the drawn outline: one
simple loop at distance R of the chain, no circles at the joints."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import ObstacleConfig, Scenario, ScenarioError
from colswarm.controller import Controller
from colswarm.scene import shapes as shp
from colswarm.simulate import Simulation
from colswarm.stability import linearise
from colswarm.world import World
from tests.helpers import small_scenario

from .test_shapes import crowd, frozen_parts, potential_at

# an S of four pieces: a convex and a reflex joint seen from either side, a sharp
# bend at the third joint (the last piece doubles back at about 27 degrees)
CHAIN = [[0.0, 0.0], [1.0, 3.0], [3.0, 3.5], [2.0, 5.0], [4.0, 0.5]]
POLYLINE = {"x": 6.0, "y": -2.0, "radius": 0.3, "ko": 450.0, "sigma_o": 1.5,
            "shape": "polyline", "vertices": CHAIN}


def config(table: dict) -> ObstacleConfig:
    return ObstacleConfig(**{k: (tuple(map(tuple, v)) if k == "vertices" else v)
                             for k, v in table.items()})


def brute_chain_distance(p, table):
    """Distance (M,) of points p (M, 2) to the open chain of a polyline table and
    the nearest point (M, 2), written independently of colswarm.scene.shapes:
    the minimum over the pieces of the clipped projection."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    v = np.array(table["vertices"], dtype=float) + [table["x"], table["y"]]
    best = np.full(len(p), np.inf)
    near = np.zeros_like(p)
    for a, b in pairwise(v):
        e = b - a
        t = np.clip(((p - a) @ e) / (e @ e), 0.0, 1.0)
        c = a + t[:, None] * e
        d = np.hypot(*(p - c).T)
        closer = d < best
        best = np.where(closer, d, best)
        near[closer] = c[closer]
    return best, near


# points relative to (x, y) = (6, -2): beside each piece on both sides, in the
# joints' regions (outer side: J = I) and inside the bends (reflex side: a face),
# beyond both ends, on the chain, exactly on a joint
NEAR = {
    "face 0, left": (0.2, 1.7), "face 0, right": (0.9, 1.2),
    "joint 1, outer": (0.7, 3.5), "joint 1, inner": (1.3, 2.6),
    "face 1, above": (2.0, 3.7), "joint 2, outer": (3.4, 3.6), "joint 2, inner": (2.6, 3.3),
    "joint 3, outer": (1.8, 5.3), "joint 3, inner": (2.4, 4.2), "between the arms": (3.0, 2.5),
    "beyond the start": (-0.4, -0.3), "beyond the end": (4.2, 0.1),
    "on piece 0": (0.5, 1.5), "on joint 2": (3.0, 3.5), "on the start": (0.0, 0.0),
}


def scene(pattern="a", obstacles=None, **sections):
    sections.setdefault("formation", {"ranks": 1, "files": 1})
    return small_scenario(control={"pattern": pattern, "D": 20.0},
                          obstacles=obstacles or [POLYLINE], **sections)


def points(names=None):
    ref = np.array([POLYLINE["x"], POLYLINE["y"]])
    return np.array([NEAR[k] for k in (names or NEAR)], dtype=float) + ref


# ------------------------------------------------------------------ schema
BAD = [
    ({"vertices": [[0, 0]]}, r"obstacles\.0\.vertices: a polyline needs 2 to 64 points"),
    ({"vertices": None}, r"obstacles\.0\.vertices: a polyline needs 2 to 64 points .*got 0"),
    ({"vertices": [[float(j), float(j % 2)] for j in range(65)]},
     r"obstacles\.0\.vertices: a polyline needs 2 to 64 points \[\[x, y\], \.\.\.\], got 65"),
    ({"vertices": [[0, 0], [1, 0], [1, 0], [2, 1]]},
     r"obstacles\.0\.vertices\[2\]: the same point as the one before it"),
    ({"vertices": [[0, 0], [0, 0]]}, r"obstacles\.0\.vertices\[1\]: the same point"),
    ({"vertices": [[0, 0], [1, float("nan")], [2, 0]]},
     r"obstacles\.0\.vertices\[1\]\[1\]: must be a finite"),
]


@pytest.mark.parametrize("extra,rule", BAD)
def test_bad_polylines_are_refused_naming_the_field_and_the_rule(extra, rule):
    table = {k: v for k, v in {**POLYLINE, **extra}.items() if v is not None}
    with pytest.raises(ScenarioError, match=rule):
        small_scenario(obstacles=[table])


def test_a_polyline_is_one_obstacle_and_round_trips(tmp_path, capsys):
    """A polyline of 2 to 64 points (reflex corners, a return, collinear points
    allowed) is one obstacle; it survives to_dict; the CLI refuses a bad one
    with one line and exit 2."""
    for verts in (CHAIN, [[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],
                  [[float(j), float(j % 2)] for j in range(64)]):
        sc = small_scenario(obstacles=[{**POLYLINE, "vertices": verts}])
        assert len(sc.obstacles) == 1 and sc.obstacles[0].shape == "polyline"
        assert Scenario.from_dict(sc.to_dict()) == sc
    f = tmp_path / "bad.toml"
    f.write_text('[[obstacles]]\nx = 0.0\ny = 0.0\nradius = 0.1\nko = 1.0\nsigma_o = 1.0\n'
                 'shape = "polyline"\nvertices = [[0, 0], [2, 0], [2, 0]]\n')
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml: obstacles.0.vertices[2]: the same point" in err[0]
    assert not out.exists()


def test_the_engine_cell_check_takes_each_piece_of_a_polyline():
    """pymunk hashes each piece's Segment by its own bounding box: a long
    diagonal wall of 1000 d pieces passes where one piece of it all would cover
    more than 10^6 engine cells (and says which piece)."""
    wall = {**POLYLINE, "x": 10.0, "y": 10.0, "vertices": [[0.0, 0.0], [3000.0, 3000.0]]}
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.vertices: the piece to "
                                            r"vertices\[1\]'s bounding box covers 4\.0\de\+06"):
        small_scenario(obstacles=[wall])
    split = [[1000.0 * j, 1000.0 * j] for j in range(4)]
    assert len(small_scenario(obstacles=[{**wall, "vertices": split}]).obstacles) == 1
    with pytest.raises(ScenarioError, match=r"the segment's bounding box covers"):
        small_scenario(obstacles=[{**wall, "shape": "segment"}])


# ---------------------------------------------------------------- geometry
def test_distance_is_to_the_nearest_point_of_the_whole_chain():
    """r = p - c(p), c(p) the nearest point of the chain (brute force), s = |r|
    (no inside: 0 on the chain), the normal a unit vector beside a face and 0 in
    a joint's or end's region; the kind read from the tables is 'polyline'."""
    rng = np.random.default_rng(0)
    o = config(POLYLINE)
    p = np.concatenate([rng.uniform([5, -3], [11, 4], (4000, 2)), points()])
    r, s, n = shp.offsets_of(o, p)
    best, near = brute_chain_distance(p, POLYLINE)
    np.testing.assert_allclose(s, best, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p - r, near, rtol=0, atol=1e-12)
    assert np.all(s >= 0) and s[-3:].max() < 1e-12
    nn = np.hypot(*n.T)
    assert np.all((nn == 0) | (np.abs(nn - 1) < 1e-12))
    assert (nn == 0).sum() > 50 and (nn > 0).sum() > 1000
    # between the arms (where a polygon of these points would have its inside) the
    # distance is to the chain, positive
    assert s[len(p) - len(NEAR) + list(NEAR).index("between the arms")] > 0.1
    cores = shp.Cores.of([o])
    assert cores.kind(0).name == "polyline" and shp.kind_of(CHAIN, closed=False).name == "polyline"
    assert shp.kind_of(CHAIN).name == "polygon"  # the count alone: a polygon
    np.testing.assert_array_equal(cores.edges[-1], 0.0)  # the open chain's last row


@pytest.mark.parametrize("pattern", list("ace"))
def test_kernel_equals_numpy_reference_near_faces_joints_and_ends(pattern):
    """The compiled kernel (a polyline beside a segment, a polygon and a circle:
    the general loop) equals the numpy reference to 1e-12 at every named point
    and a cloud round the chain: r, the distance, the face flag, uo."""
    seg = {"x": 3.0, "y": 4.0, "radius": 0.2, "ko": 300.0, "sigma_o": 2.5, "shape": "segment",
           "vertices": [[0.0, 0.0], [2.0, 1.0]]}
    poly = {"x": 12.0, "y": 0.0, "radius": 0.2, "ko": 300.0, "sigma_o": 2.5, "shape": "polygon",
            "vertices": [[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]]}
    circle = {"x": 4.0, "y": -4.0, "radius": 0.5, "ko": 300.0, "sigma_o": 1.5}
    rng = np.random.default_rng(2)
    for p in (points(), rng.uniform([5, -3], [11, 4], (200, 2))):
        sc = small_scenario(control={"pattern": pattern}, obstacles=[POLYLINE, seg, poly, circle],
                            formation={"ranks": 1, "files": len(p)})
        ck, cp = Controller(sc, sc.laws()), Controller(sc, sc.laws(), plain=True)
        a, ga = ck(p)
        b, gb = cp(p)
        np.testing.assert_allclose(ga.obstacle_diff, gb.obstacle_diff, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ga.obstacle_dist, gb.obstacle_dist, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ga.obstacle_face, gb.obstacle_face)
        for t in a.TERMS:
            np.testing.assert_allclose(getattr(a, t), getattr(b, t), rtol=0, atol=1e-12)
        best, _ = brute_chain_distance(p, POLYLINE)
        np.testing.assert_allclose(ga.obstacle_dist[:, 0], best, rtol=0, atol=1e-12)
    sc = small_scenario(control={"pattern": pattern}, obstacles=[POLYLINE],
                        formation={"ranks": 1, "files": len(NEAR)})
    _, g = Controller(sc, sc.laws())(points())
    face = dict(zip(NEAR, g.obstacle_face[:, 0]))
    assert face["face 0, left"] and face["face 0, right"] and face["joint 1, inner"]
    assert not face["joint 1, outer"] and not face["joint 2, outer"]
    assert not face["beyond the start"] and not face["beyond the end"]


# ------------------------------------------------- the potential, once
L_WALL = {"x": 0.0, "y": 0.0, "radius": 0.2, "ko": 100.0, "sigma_o": 2.0, "shape": "polyline",
          "vertices": [[-4.0, 0.0], [0.0, 0.0], [0.0, 4.0]]}


@pytest.mark.parametrize("where,p,r,face", [
    ("outside the corner (the joint's region)", (0.5, -0.5), (0.5, -0.5), False),
    ("inside the bend, nearer the first piece", (-0.6, 0.3), (0.0, 0.3), True),
    ("inside the bend, nearer the second piece", (-0.3, 0.7), (-0.3, 0.0), True),
])
def test_near_a_joint_the_potential_is_applied_once(where, p, r, face):
    """Pattern (a): uo = -alpha grad V with V = ko exp(-|r|^2 / sigma_o) of the
    nearest piece only, by hand: 2 alpha ko exp(-|r|^2 / sigma_o) r / sigma_o
    (J = I at the joint, n n^T beside a face: r is along n there).  Two separate
    segments on the same chain give twice that at the joint (each its term)."""
    sc = scene("a", [L_WALL])
    c = sc.control
    control, geom = Controller(sc, sc.laws())(np.array([p]))
    rr = np.array(r)
    expect = 2.0 * c.alpha * 100.0 * math.exp(-(rr @ rr) / 2.0) * rr / 2.0
    np.testing.assert_allclose(geom.obstacle_diff[0, 0], rr, rtol=0, atol=1e-15)
    assert bool(geom.obstacle_face[0, 0]) == face
    np.testing.assert_allclose(control.uo[0], expect, rtol=1e-12)
    segs = [{**L_WALL, "shape": "segment", "vertices": L_WALL["vertices"][j:j + 2]}
            for j in (0, 1)]
    two = Controller(scene("a", segs), scene("a", segs).laws())(np.array([p]))[0].uo[0]
    if not face:  # both segments' end points are the nearest point: twice the term
        np.testing.assert_allclose(two, 2.0 * expect, rtol=1e-12)
    else:  # the other piece adds its own term
        assert np.abs(two - expect).max() > 1e-3 * np.abs(expect).max()


# ----------------------------------------------------- gradient, Hessian
FD = ["face 0, left", "joint 1, outer", "joint 1, inner", "face 1, above", "joint 2, outer",
      "joint 3, inner", "beyond the end"]


@pytest.mark.parametrize("pattern", list("ace"))
def test_gradient_and_hessian_equal_finite_differences(pattern):
    """uo (the kernel) = -alpha times the central differences of V(r(p)) with
    the shape frozen, and the stability A[k] = I - alpha (Hg + Ho) with Ho their
    second differences, at points beside faces, in joints' regions on both
    sides and beyond an end (as for segments, tests/scene/test_shapes.py)."""
    sc = scene(pattern)
    ctrl = Controller(sc, sc.laws())
    alpha, kg = sc.control.alpha, sc.control.kg
    felt = 0
    for p0 in points(FD):
        p = p0[None]
        control, _ = ctrl(p)
        frozen = frozen_parts(ctrl, p)

        def grad(q, h=1e-6, frozen=frozen):
            return np.array([(potential_at(ctrl, q + h * e, frozen)
                              - potential_at(ctrl, q - h * e, frozen)) / (2 * h)
                             for e in np.eye(2)])

        fd = grad(p0)
        np.testing.assert_allclose(control.uo[0], -alpha * fd, rtol=1e-6,
                                   atol=1e-9 * max(np.abs(fd).max(), 1e-12), err_msg=str(p0))
        h = 1e-5
        H = np.stack([(grad(p0 + h * e, h) - grad(p0 - h * e, h)) / (2 * h) for e in np.eye(2)],
                     axis=1)
        A = linearise(ctrl, p).A.toarray()
        expect = np.eye(2) - alpha * (H + np.diag([2 * kg, 0.0]))
        np.testing.assert_allclose(A, expect, rtol=0, atol=2e-4 * alpha * np.abs(H).max() + 1e-12,
                                   err_msg=str(p0))
        felt += alpha * np.abs(H).max() > 1e-4
    assert felt >= (len(FD) if pattern == "a" else 2)


# ----------------------------------------------------------------- engine
WALL = {"x": 5.3, "y": 0.0, "radius": 0.1, "ko": 5.0, "sigma_o": 1.0, "shape": "polyline",
        "vertices": [[0.0, -0.9], [0.3, -0.2], [0.0, 0.3], [0.4, 0.9]]}


def test_the_engine_puts_one_segment_per_piece_on_one_body():
    import pymunk

    sc = small_scenario(obstacles=[POLYLINE, {"x": 20.0, "y": 0.0, "radius": 1.0, "ko": 1.0,
                                              "sigma_o": 1.5}])
    ctrl = Controller(sc, sc.laws())
    w = World(ctrl.grid.reference, 0.1, ctrl.po, ctrl.R, cores=ctrl.cores)
    assert len(w.obstacle_bodies) == 2 and w.extra_pieces == len(CHAIN) - 2
    assert shp.extra_pieces(sc.obstacles) == len(CHAIN) - 2
    pieces = w.obstacle_shapes[0]
    assert all(isinstance(q, pymunk.Segment) and q.radius == 0.3 for q in pieces)
    assert [(tuple(q.a), tuple(q.b)) for q in pieces] == [
        (tuple(a), tuple(b)) for a, b in pairwise(CHAIN)]
    assert set(w.obstacle_bodies[0].shapes) == set(pieces)
    assert len(w._shapes()) == 36 + 2 + len(CHAIN) - 2


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_engine_contacts_on_a_polyline_equal_brute_force(mode):
    """A crowd pushed against a zig-zag wall: the contacts per step are the
    brute-force count of robots within r + R of the chain, one per robot however
    many pieces it touches (the obstacle's index, 0), and the clearance is the
    brute-force one."""
    _, r = crowd(mode, WALL)
    assert r.status == "complete", r.message
    counts = np.array([int(np.sum(brute_chain_distance(p, WALL)[0] < 0.1 + 0.1))
                       for p in r.positions])
    np.testing.assert_array_equal(r.column("contacts_robot_obstacle"), counts)
    assert counts.max() > 3
    clear = np.array([(brute_chain_distance(p, WALL)[0] - 0.2).min() for p in r.positions])
    np.testing.assert_allclose(r.column("min_obstacle_clearance"), clear, rtol=0, atol=1e-12)


def test_contacts_at_a_joint_name_the_obstacle_once():
    """Robots on a joint, touching both pieces' Segments: one pair (i, 0) each,
    the same from the compiled filter and the numpy one."""
    p = np.array([[5.3 + 0.3 + 0.05, -0.2], [5.3 + 0.3 - 0.1, -0.15], [2.0, 0.0]])
    sc = small_scenario(obstacles=[WALL], control={"pattern": "a"})
    ctrl = Controller(sc, sc.laws())
    w = World(p, 0.1, ctrl.po, ctrl.R, cores=ctrl.cores)
    q = w.step(np.zeros_like(p))
    a, b = w.contacts(q), w.contacts_plain(q)
    assert [tuple(map(int, x)) for x in a.robot_obstacle] == [(0, 0), (1, 0)]
    np.testing.assert_array_equal(a.robot_obstacle, b.robot_obstacle)
    assert w.arbiters().shape[0] >= 3  # the engine saw more arbiters than pairs


def test_engine_state_of_a_polyline_round_trips():
    """A resolve-mode world pressed on a polyline: its engine state (arbiters on
    every piece) restored into a fresh world steps on bit for bit."""
    from tests.test_resume_contacts import drive, world_of

    sc, _ = crowd("resolve", WALL, steps=1)
    p0 = Simulation(sc).p0
    ref, ctrl = world_of(sc, p0)
    whole = drive(ref, ctrl, 0, 60)
    a, ctrl = world_of(sc, p0)
    drive(a, ctrl, 0, 40)
    state = a.engine_state()
    assert state["arbiter_shapes"].max() >= 36 + 1  # a contact on a further piece
    b, ctrl_b = world_of(sc, a.positions())
    b.set_step(40)
    b.restore_engine_state(state)
    assert drive(b, ctrl_b, 40, 60) == whole[40:]


# ---------------------------------------------------------------- drawing
def simple(loop):
    """Whether the closed polyline loop (K + 1, 2) (first point repeated) has no
    two edges that cross or touch other than neighbours at their shared point."""
    a = loop[:-1]
    d = np.roll(a, -1, axis=0) - a
    k = len(a)
    for i in range(k):
        for j in range(i + 1, k):
            if j == i + 1 or (i == 0 and j == k - 1):
                continue
            den = d[i, 0] * d[j, 1] - d[i, 1] * d[j, 0]
            w = a[j] - a[i]
            if den == 0:
                continue
            t = (w[0] * d[j, 1] - w[1] * d[j, 0]) / den
            u = (w[0] * d[i, 1] - w[1] * d[i, 0]) / den
            if 0 <= t <= 1 and 0 <= u <= 1:
                return False
    return True


SHARP = {"x": 1.0, "y": 2.0, "radius": 0.5, "ko": 1.0, "sigma_o": 1.0, "shape": "polyline",
         "vertices": [[0.0, 0.0], [10.0, 0.0], [2.0, 1.5]]}  # a bend of about 169 degrees


@pytest.mark.parametrize("table", [SHARP, POLYLINE, L_WALL], ids=["sharp", "S", "L"])
def test_outline_is_one_simple_loop_at_distance_R_without_joint_circles(table):
    """shapes.outline_of of a polyline: one closed loop, counter-clockwise,
    every point at distance R of the chain (brute force, 1e-9), not crossing
    itself (inside a sharp bend the two offsets meet at their crossing: no
    circle round the joint), reaching the wall's extent on every side; the
    figures' patch is that loop."""
    from matplotlib.patches import Polygon

    from colswarm.viz.plots import _obstacle_patch

    o = config(table)
    loop = shp.outline_of(o)
    assert np.array_equal(loop[0], loop[-1])
    best, _ = brute_chain_distance(loop, table)
    np.testing.assert_allclose(best, o.radius, rtol=0, atol=1e-9)
    assert simple(loop)
    x, y = loop[:-1].T
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    ex = shp.extent(o)
    for got, want in zip((x.min(), x.max(), y.min(), y.max()), ex):
        assert got == pytest.approx(want, abs=0.01 * o.radius)
    # the crossing inside the sharp bend is a point of the loop, at R from both pieces
    if table is SHARP:
        v = np.array(table["vertices"]) + [1.0, 2.0]
        u1, u2 = (v[1] - v[0]) / 10.0, (v[2] - v[1]) / np.hypot(8.0, 1.5)
        inner = v[1] + 0.5 * (-u1 + u2) / abs(u1[0] * u2[1] - u1[1] * u2[0])
        assert np.min(np.hypot(*(loop - inner).T)) < 1e-9
    patch = _obstacle_patch(o, (o.x, o.y), facecolor="none")
    assert isinstance(patch, Polygon)
    np.testing.assert_allclose(patch.get_xy(), loop)


def test_frames_draw_the_wall_not_its_hull():
    """The video's obstacle mask (shapes.extent, shapes.offsets_of): pixels on
    the chain and within R are the obstacle's gray, a pixel inside the bend's
    hull (where a polygon of the same points would be) is not."""
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from colswarm.viz.render import FrameRenderer, VideoOptions

    wall = {"x": 20.0, "y": 10.0, "radius": 2.0, "ko": 1.0, "sigma_o": 1.0, "shape": "polyline",
            "vertices": [[0.0, 0.0], [100.0, 0.0], [20.0, 60.0]]}
    sc = Scenario.from_dict({"formation": {"ranks": 1, "files": 1, "head_x": 5.0,
                                           "center_y": 85.0},
                             "control": {"pattern": "a"}, "obstacles": [wall]})
    fr = FrameRenderer(sc, "x", VideoOptions(trails=False), (0.0, 160.0, 0.0, 90.0))
    fr.draw(0, np.array([[5.0, 85.0]]))
    img = fr.rgb()

    def at(x, y):
        return img[int(8 * (90 - y)), int(8 * x)].tolist()

    gray = at(70.0, 10.0)
    assert gray != [255, 255, 255] and gray[0] == gray[1] == gray[2]
    assert at(70.0, 11.5) == gray and at(70.0, 12.6) == [255, 255, 255]
    assert at(80.0, 30.0) == [255, 255, 255]  # inside the hull, 8 d from the chain
    assert at(40.0, 70.0) == gray  # the bend's far end


def _u_and_wall_scene(vertices, x, steps=50, contacts="resolve"):
    from colswarm.config import Scenario

    return Scenario.from_dict({
        "name": "poly", "formation": {"ranks": 3, "files": 3, "head_x": 0.0, "center_y": 0.0},
        "target": {"xg": 60.0},
        "obstacles": [{"shape": "polyline", "x": x, "y": 0.0, "radius": 0.3, "ko": 5.0,
                       "sigma_o": 1.5, "vertices": vertices}],
        "run": {"steps": steps, "contacts": contacts}}, "poly")


def test_a_wall_round_the_start_is_not_taken_for_a_polygon_in_resolve_mode():
    """A U of three pieces round the formation: no robot overlaps the chain (the
    nearest is 3 - 0.3 - r away), though all are inside the polygon of its points."""
    from colswarm import Simulation

    sc = _u_and_wall_scene([[-4.0, -4.0], [4.0, -4.0], [4.0, 4.0], [-4.0, 4.0]], -1.0, steps=2)
    r = Simulation(sc).run(progress=False)  # ScenarioError on a polygon's inside
    assert r.status == "complete"


def test_a_resolve_run_touching_a_later_piece_resumes_bit_for_bit(tmp_path):
    """Robots pressed on the second piece of a wall at the cut (the engine's
    arbiters name that piece): the resumed run equals the straight one."""
    from colswarm.records import run_into

    sc = _u_and_wall_scene([[0.0, -10.0], [0.0, -3.0], [0.0, 10.0]], 2.0, steps=50)
    straight = run_into(tmp_path / "straight", sc)
    assert straight.result.metrics["contacts_robot_obstacle"][40] > 0
    part = run_into(tmp_path / "cut", sc, until=40)
    assert part.status == "running" and int(part.state["k"]) == 40
    rest = run_into(tmp_path / "cut", sc)
    assert (rest.status, rest.resumed_from) == ("complete", 40)
    for name in ("trajectory.npz", "metrics.csv", "contacts.csv"):
        assert (tmp_path / "cut" / name).read_bytes() == \
            (tmp_path / "straight" / name).read_bytes(), name

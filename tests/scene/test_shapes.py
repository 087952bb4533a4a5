"""Obstacle shapes (colswarm.scene.shapes): segments and convex polygons with a radius R.
The geometry against an independent brute force, the laws' gradient and the
stability Hessian against finite differences, the compiled kernels against the
numpy reference, the engine's contact counts against a brute-force count in
both contact modes, the resolve-mode penetration bound, moving cores and the
one-line errors of bad input."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import Scenario, ScenarioError
from colswarm.controller import Controller
from colswarm.scene import shapes as shp
from colswarm.simulate import Simulation
from colswarm.stability import linearise
from colswarm.world import World
from tests.helpers import small_scenario

SEGMENT = {"x": 6.0, "y": 0.0, "radius": 0.3, "ko": 450.0, "sigma_o": 1.5, "shape": "segment",
           "vertices": [[0.0, 1.0], [1.0, 4.0]]}
# clockwise on purpose (the code turns it counter-clockwise)
POLYGON = {"x": 8.0, "y": -2.0, "radius": 0.2, "ko": 450.0, "sigma_o": 1.5, "shape": "polygon",
           "vertices": [[0.0, 0.0], [0.0, 1.0], [2.0, 1.5], [2.0, 0.0]]}
CIRCLE = {"x": 6.0, "y": -3.4, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5}


def shaped(**sections):
    sections.setdefault("obstacles", [SEGMENT, POLYGON, CIRCLE])
    return small_scenario(**sections)


# ------------------------------------------------------------ brute force
def brute_distance(p, o):
    """Signed distance of points p (M, 2) to the core of obstacle table o, written
    independently of colswarm.scene.shapes: the minimum over edges of the clipped
    projection, negative (minus the distance to the boundary) inside a polygon."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    ref = np.array([o["x"], o["y"]])
    v = np.array(o.get("vertices", []), dtype=float).reshape(-1, 2) + ref
    if len(v) == 0:
        return np.hypot(*(p - ref).T)
    edges = [(v[0], v[1])] if len(v) == 2 else [(v[j], v[(j + 1) % len(v)]) for j in range(len(v))]
    best = np.full(len(p), np.inf)
    cross = []
    for a, b in edges:
        e = b - a
        t = np.clip(((p - a) @ e) / (e @ e), 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(p - (a + t[:, None] * e)).T))
        cross.append(e[0] * (p[:, 1] - a[1]) - e[1] * (p[:, 0] - a[0]))
    if len(v) >= 3:
        c = np.stack(cross)
        inside = np.all(c >= 0, axis=0) | np.all(c <= 0, axis=0)
        best = np.where(inside, -best, best)
    return best


def brute_counts(p, obstacles, r):
    d = np.hypot(*(p[:, None] - p[None, :]).transpose(2, 0, 1))
    iu = np.triu_indices(len(p), 1)
    rr = int(np.sum(d[iu] < 2 * r))
    ro = sum(int(np.sum(brute_distance(p, o) < r + o["radius"])) for o in obstacles)
    return rr, ro


def test_core_distance_matches_brute_force_on_both_sides():
    rng = np.random.default_rng(0)
    for o in (SEGMENT, POLYGON, CIRCLE):
        p = rng.uniform([o["x"] - 3, o["y"] - 3], [o["x"] + 4, o["y"] + 6], (4000, 2))
        verts = shp.counter_clockwise(o.get("vertices", [])) if o.get("vertices") else np.zeros((0, 2))
        r, s, n = shp.core_offset(p, np.array([o["x"], o["y"]]), verts)
        np.testing.assert_allclose(s, brute_distance(p, o), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.hypot(*r.T), np.abs(s), rtol=0, atol=1e-12)
        outside = s > 0
        # c(p) = p - r is on the core (distance 0) outside it
        np.testing.assert_allclose(brute_distance(p[outside] - r[outside], o), 0.0, atol=1e-9)
        # the normal is a unit vector (face) or zero (J = I), never anything else
        nn = np.hypot(*n.T)
        assert np.all((nn == 0) | (np.abs(nn - 1) < 1e-12))
        if o is POLYGON:
            assert (s < 0).sum() > 50 and (nn == 0).sum() > 50 and ((nn > 0) & outside).sum() > 50
            # inside, r points outwards: stepping along r leaves the polygon
            ins = np.nonzero(s < -0.01)[0]
            step = p[ins] + 2.0 * r[ins] / np.hypot(*r[ins].T)[:, None] * (-s[ins, None] + 1e-3)
            assert np.all(brute_distance(step, o) > 0)


# -------------------------------------------------------- kernels = numpy
@pytest.mark.parametrize("pattern", list("abcde"))
def test_kernel_equals_numpy_reference_everywhere(pattern):
    """Robots all over the scene, inside the polygon and exactly on the segment
    included: the compiled controller equals the numpy reference, nothing is nan."""
    sc = shaped(control={"pattern": pattern})
    ck, cp = Controller(sc, sc.laws()), Controller(sc, sc.laws(), plain=True)
    rng = np.random.default_rng(1)
    p = rng.uniform([3, -5], [11, 5], (36, 2))
    p[0] = [9.0, -1.5]  # inside the polygon
    p[1] = [6.5, 2.5]  # on the segment
    p[2] = [8.0, -2.0]  # on a corner
    a, ga = ck(p)
    b, gb = cp(p)
    for t in a.TERMS:
        np.testing.assert_allclose(getattr(a, t), getattr(b, t), rtol=0, atol=1e-12)
        assert np.isfinite(getattr(a, t)).all()
    np.testing.assert_allclose(ga.obstacle_dist, gb.obstacle_dist, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ga.obstacle_face, gb.obstacle_face)
    assert ga.obstacle_face.any() and not ga.obstacle_face.all()
    assert ga.obstacle_dist[0, 1] < 0 and ga.obstacle_dist[1, 0] == 0.0
    assert ga.detected[0, 1] and ga.detected[1, 0]  # inside a core: always detected
    if pattern == "a":  # inside, a robot is pushed out through the polygon's nearest face
        alone = shaped(control={"pattern": "a"}, obstacles=[POLYGON])
        uo = Controller(alone, alone.laws())(p)[0].uo
        assert uo[0, 1] < 0 and abs(uo[0, 0]) < 1e-12 * abs(uo[0, 1])  # the bottom, y = -2


WALLS = [dict(SEGMENT), dict(SEGMENT, x=9.0, y=-4.0, vertices=[[0.0, 0.0], [-2.0, 0.5]]),
         dict(SEGMENT, x=4.0, y=-1.0, vertices=[[0.0, 0.0], [0.0, 3.0]])]


@pytest.mark.parametrize("pattern", list("ae"))
def test_all_segment_scene_kernel_equals_numpy_reference(pattern):
    """A scene of walls only runs the kernels' segment loop (no general core):
    it equals the numpy reference, and the rows kernel on a subset equals the
    full pass on those rows."""
    from colswarm.kernels import shapes as kshapes

    sc = shaped(control={"pattern": pattern}, obstacles=WALLS)
    ck, cp = Controller(sc, sc.laws()), Controller(sc, sc.laws(), plain=True)
    rng = np.random.default_rng(3)
    p = rng.uniform([2, -6], [11, 6], (36, 2))  # the 6 x 6 grid
    p[0] = [6.5, 2.5]  # on the first wall
    p[1] = [4.0, -1.0]  # on an end point of the third
    a, ga = ck(p)
    b, gb = cp(p)
    for t in a.TERMS:
        np.testing.assert_allclose(getattr(a, t), getattr(b, t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ga.obstacle_diff, gb.obstacle_diff, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ga.obstacle_dist, gb.obstacle_dist, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ga.obstacle_face, gb.obstacle_face)
    np.testing.assert_array_equal(ga.detected, gb.detected)
    assert ga.detected.any() and not ga.detected.all() and ga.obstacle_face.any()
    # the rows kernel: scrambled rows of a copy, recomputed, give the full pass's
    rows = np.array([0, 5, 17, 35], dtype=np.int64)
    out = [a.uo.copy(), ga.obstacle_diff.copy(), ga.obstacle_dist.copy(),
           ga.obstacle_face.copy(), ga.detected.copy(), ga.detecting.copy()]
    uo, diff, dist, face, det, detg = out
    for arr in (uo, diff, dist):
        arr[rows] = 7.0
    face[rows] = ~face[rows]
    det[rows] = ~det[rows]
    detg[rows] = ~detg[rows]
    c = sc.control
    kshapes.obstacles_shaped_rows(rows, p[:, 0].copy(), p[:, 1].copy(), ck.po, ck.cores.verts,
                                  ck.cores.edges, ck.cores.start, ck.R, ck.ko, ck.sigma_o, ck.r,
                                  ck.D, ck._potential_code, c.cs, c.theta_s, ck._cw, ck._c0, c.kx,
                                  c.ky, c.alpha, diff, dist, face, det, detg, uo)
    np.testing.assert_array_equal(uo, a.uo)
    np.testing.assert_array_equal(diff, ga.obstacle_diff)
    np.testing.assert_array_equal(dist, ga.obstacle_dist)
    np.testing.assert_array_equal(face, ga.obstacle_face)
    np.testing.assert_array_equal(det, ga.detected)
    np.testing.assert_array_equal(detg, ga.detecting)


def frozen_parts(ctrl, p):
    """The shape of each obstacle's potential (strength, widths) frozen at p."""
    _, geom = ctrl(p[None] if p.ndim == 1 else p)
    return ctrl.obstacle_shape(geom.obstacle_diff, geom.obstacle_dist, geom.detected)


def potential_at(ctrl, q, frozen):
    """sum_l V_l(r_l(q)) with the frozen parts (numpy, from the brute-force-tested
    r of colswarm.scene.shapes)."""
    strength, wx, wy = frozen
    diff, _, _ = shp.core_offsets(q[None], ctrl.po, ctrl.cores)
    safe_x = np.where(strength != 0, wx, 1.0)
    safe_y = np.where(strength != 0, wy, 1.0)
    return float(np.sum(strength * np.exp(-(diff[..., 0] ** 2 / safe_x
                                            + diff[..., 1] ** 2 / safe_y))))


# points near each shape: a face on each side, an end point/corner region, both
# (the angle-weighted potentials act only on points that have the core ahead, theta < theta_s:
# the first two of each list)
FD_POINTS = {
    "segment": [(5.2, 2.6), (5.5, 0.8), (7.4, 2.2), (6.0, 0.3), (7.5, 4.6), (6.9, 4.6)],
    "polygon": [(7.5, -1.5), (7.6, -0.8), (7.6, -2.4), (9.0, -2.6), (9.0, 0.1), (10.6, -2.5),
                (10.4, 0.0)],
    "circle": [(4.8, -3.0), (5.0, -4.0), (6.0, -1.9)],
}


@pytest.mark.parametrize("pattern", list("ace"))  # circular, angle-weighted, elliptic
@pytest.mark.parametrize("shape", list(FD_POINTS))
def test_gradient_equals_finite_differences(pattern, shape):
    """uo of (26) (the compiled kernel) = -alpha times the central difference of
    the summed potential V(r(p)) with the shape frozen at p, for a point in each
    region (faces on both sides, end points, corners)."""
    obstacle = {"segment": SEGMENT, "polygon": POLYGON, "circle": CIRCLE}[shape]
    sc = shaped(control={"pattern": pattern, "D": 20.0}, obstacles=[obstacle],
                formation={"ranks": 1, "files": 1})
    ctrl = Controller(sc, sc.laws())
    h = 1e-6
    for pt in FD_POINTS[shape]:
        p = np.array([pt], dtype=float)
        control, _ = ctrl(p)
        frozen = frozen_parts(ctrl, p)
        fd = np.array([(potential_at(ctrl, p[0] + h * e, frozen)
                        - potential_at(ctrl, p[0] - h * e, frozen)) / (2 * h)
                       for e in np.eye(2)])
        # the point feels the obstacle (all of them with the circular potential)
        if pattern == "a" or pt in FD_POINTS[shape][:2]:
            assert np.abs(fd).max() > 1e-3, pt
        np.testing.assert_allclose(control.uo[0], -sc.control.alpha * fd, rtol=1e-6,
                                   atol=1e-9 * np.abs(fd).max(), err_msg=str(pt))


@pytest.mark.parametrize("pattern", list("ace"))
@pytest.mark.parametrize("shape", list(FD_POINTS))
def test_stability_hessian_equals_finite_differences(pattern, shape):
    """A[k] of a lone robot is I - alpha (Hg + Ho): its Ho block, J^T H_r J, equals
    the central differences of the robot's gradient (shape frozen)."""
    obstacle = {"segment": SEGMENT, "polygon": POLYGON, "circle": CIRCLE}[shape]
    sc = shaped(control={"pattern": pattern, "D": 20.0}, obstacles=[obstacle],
                formation={"ranks": 1, "files": 1})
    ctrl = Controller(sc, sc.laws())
    alpha, kg = sc.control.alpha, sc.control.kg
    h = 1e-5
    for pt in FD_POINTS[shape]:
        p = np.array([pt], dtype=float)
        A = linearise(ctrl, p).A.toarray()
        frozen = frozen_parts(ctrl, p)

        def grad(q, frozen=frozen):
            return np.array([(potential_at(ctrl, q + h * e, frozen)
                              - potential_at(ctrl, q - h * e, frozen)) / (2 * h)
                             for e in np.eye(2)])

        H = np.stack([(grad(p[0] + h * e) - grad(p[0] - h * e)) / (2 * h) for e in np.eye(2)],
                     axis=1)
        expect = np.eye(2) - alpha * (H + np.diag([2 * kg, 0.0]))
        np.testing.assert_allclose(A, expect, rtol=0, atol=2e-4 * alpha * np.abs(H).max() + 1e-12,
                                   err_msg=str(pt))
        if pattern == "a" or pt in FD_POINTS[shape][:2]:
            assert alpha * np.abs(H).max() > 1e-4, pt  # the obstacle's block is not negligible


def test_circle_only_scene_runs_the_circle_kernels():
    """A scene of circles keeps today's kernels (no normals, no shaped kernel)."""
    sc = small_scenario()
    ctrl = Controller(sc, sc.laws())
    assert not ctrl.shaped and ctrl(ctrl.grid.reference)[1].obstacle_face is None
    names = {getattr(f, "__name__", "") for f, _ in ctrl.kernel_calls()}
    assert "obstacles" in names and "obstacles_shaped" not in names
    assert "shape" not in sc.to_dict()["obstacles"][0]
    assert "vertices" not in sc.to_dict()["obstacles"][0]


# ---------------------------------------------------------------- engine
def crowd(mode, obstacle, steps=80, **run):
    """A crowded swarm (spacing 0.15 < 2 r) pushed through/against one shape."""
    sc = small_scenario(
        formation={"spacing": 0.15, "jitter": 0.03, "seed": 5, "head_x": 4.5},
        control={"pattern": "a", "kc": 0.5},
        obstacles=[obstacle],
        run={"steps": steps, "record_every": 1, "contacts": mode, **run},
    )
    return sc, Simulation(sc).run()


WALL = {"x": 5.3, "y": 0.0, "radius": 0.1, "ko": 5.0, "sigma_o": 1.0, "shape": "segment",
        "vertices": [[0.0, -0.6], [0.2, 0.9]]}
BLOCK = {"x": 5.4, "y": 0.1, "radius": 0.05, "ko": 5.0, "sigma_o": 1.0, "shape": "polygon",
         "vertices": [[0.0, -0.5], [0.6, -0.3], [0.5, 0.6], [0.0, 0.4]]}


@pytest.mark.parametrize("mode", ["detect", "resolve"])
@pytest.mark.parametrize("obstacle", [WALL, BLOCK], ids=["segment", "polygon"])
def test_engine_contact_counts_equal_brute_force(mode, obstacle):
    _, r = crowd(mode, obstacle)
    assert r.status == "complete", r.message
    counts = np.array([brute_counts(p, [obstacle], 0.1) for p in r.positions])
    np.testing.assert_array_equal(r.column("contacts_robot_robot"), counts[:, 0])
    np.testing.assert_array_equal(r.column("contacts_robot_obstacle"), counts[:, 1])
    assert counts[:, 1].max() > 3  # there were contacts to count
    clear = np.array([(brute_distance(p, obstacle) - 0.1 - obstacle["radius"]).min()
                      for p in r.positions])
    np.testing.assert_allclose(r.column("min_obstacle_clearance"), clear, rtol=0, atol=1e-12)


SLOP = 1e-3 * 0.1  # README "The world": collision slop 1e-3 r


@pytest.mark.parametrize("substeps", [2, 4])
@pytest.mark.parametrize("obstacle", [WALL, BLOCK], ids=["segment", "polygon"])
def test_resolve_never_sinks_deeper_than_one_substep(obstacle, substeps):
    """The swarm driven into a wall/polygon with ko = 0 (only the engine holds it):
    after every step the overlap is at most one substep of the largest commanded
    |u| plus the slop, and the swarm stays in front."""
    # long enough that the swarm (y within +-0.4) cannot slide round its ends
    obstacle = {**obstacle, "ko": 0.0, "vertices": [[x, 5 * y] for x, y in obstacle["vertices"]]}
    sc, r = crowd("resolve", obstacle, steps=100, substeps=substeps)
    assert r.status == "complete", r.message
    ctrl = Controller(sc, sc.laws())
    P = r.positions
    u_max = np.array([np.hypot(*ctrl(p)[0].u.T).max() for p in P])
    depth = -np.array([(brute_distance(p, obstacle) - 0.1 - obstacle["radius"]).min() for p in P])
    assert np.all(depth[1:] <= u_max[:-1] / substeps + SLOP), (depth[1:] / (u_max[:-1] / substeps
                                                                              + SLOP)).max()
    assert r.column("contacts_robot_obstacle").max() >= 3  # it was pushed against the shape
    assert r.column("engine_correction_max").max() > 0.01
    assert P[-1, :, 0].max() < obstacle["x"]  # nobody got through


def test_moving_shapes_move_rigidly_in_the_laws_and_the_engine():
    """A polygon with a velocity and a wall along a path: the controller's r and
    the engine's bodies follow the moved cores (contacts = brute force at the
    moved position)."""
    poly = {**BLOCK, "velocity": [-0.02, 0.01]}
    wall = {**WALL, "x": 5.0, "y": 1.0, "path": [[5.0, -1.0]], "speed": 0.03,
            "path_end": "reverse"}
    sc = small_scenario(formation={"spacing": 0.15, "jitter": 0.03, "seed": 5, "head_x": 4.5},
                        control={"pattern": "a", "kc": 0.5}, obstacles=[poly, wall],
                        run={"steps": 60, "record_every": 1, "contacts": "detect"})
    r = Simulation(sc).run()
    centres = sc.obstacle_positions(r.frame_steps)
    moved = []
    for k, p in enumerate(r.positions):
        tables = [{**o, "x": float(c[0]), "y": float(c[1])} for o, c in zip((poly, wall), centres[k])]
        moved.append(brute_counts(p, tables, 0.1)[1])
    np.testing.assert_array_equal(r.column("contacts_robot_obstacle"), moved)
    assert max(moved) > 0
    ctrl = Controller(sc, sc.laws(), plain=True)
    ctrl.move_obstacles(40)
    _, geom = ctrl(r.positions[40])
    tables = [{**o, "x": float(c[0]), "y": float(c[1])} for o, c in zip((poly, wall), centres[40])]
    for l, t in enumerate(tables):
        np.testing.assert_allclose(geom.obstacle_dist[:, l], brute_distance(r.positions[40], t),
                                   atol=1e-12)


def test_world_builds_pymunk_segment_and_rounded_poly():
    import pymunk

    sc = shaped()
    ctrl = Controller(sc, sc.laws())
    w = World(ctrl.grid.reference, 0.1, ctrl.po, ctrl.R, cores=ctrl.cores)
    kinds = [type(next(iter(b.shapes))) for b in w.obstacle_bodies]
    assert kinds == [pymunk.Segment, pymunk.Poly, pymunk.Circle]
    seg, poly = (next(iter(b.shapes)) for b in w.obstacle_bodies[:2])
    assert seg.radius == 0.3 and tuple(seg.a) == (0.0, 1.0) and tuple(seg.b) == (1.0, 4.0)
    assert poly.radius == 0.2 and len(poly.get_vertices()) == 4


# ------------------------------------------------------------ bad input
BAD = [
    ({"shape": "polygon", "vertices": [[0, 0], [1, 0]]}, r"obstacles\.0\.vertices: a polygon needs 3"),
    ({"shape": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]}, r"obstacles\.0\.vertices: .*zero area"),
    ({"shape": "polygon", "vertices": [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]},
     r"obstacles\.0\.vertices\[2\]: the polygon must be strictly convex.*reflex"),
    ({"shape": "polygon", "vertices": [[0, 0], [1, 0], [2, 0], [1, 1]]},
     r"obstacles\.0\.vertices\[1\]: .*collinear"),
    ({"shape": "polygon", "vertices": [[0, 0], [2, 2], [2, 0], [0, 2]]},  # a bow tie: area 0
     r"obstacles\.0\.vertices: the polygon is self-intersecting"),
    ({"shape": "polygon", "vertices": [[0, 0], [4, 1], [1, -2], [2, 3], [3, -2]]},
     r"obstacles\.0\.vertices: the polygon is self-intersecting"),
    ({"shape": "polygon", "vertices": [[0, 0], [1, 0], [1, 0], [0, 1]]},
     r"obstacles\.0\.vertices\[2\]: the same point"),
    ({"shape": "segment", "vertices": [[1, 2], [1, 2]]}, r"obstacles\.0\.vertices: .*zero length"),
    ({"shape": "segment", "vertices": [[1, 2]]}, r"obstacles\.0\.vertices: a segment needs exactly 2"),
    ({"shape": "segment", "vertices": [[0, 0], [1, float("nan")]]},
     r"obstacles\.0\.vertices\[1\]\[1\]: must be a finite"),
    ({"shape": "segment", "vertices": [[0, 0], [float("inf"), 1]]},
     r"obstacles\.0\.vertices\[1\]\[0\]: must be a finite"),
    ({"shape": "circle", "vertices": [[0, 0], [1, 1]]}, r"obstacles\.0\.vertices: a circle has no"),
    ({"shape": "square"}, r"obstacles\.0\.shape: must be one of"),
    ({"shape": "segment"}, r"obstacles\.0\.vertices: a segment needs exactly 2 end points"),
]


@pytest.mark.parametrize("extra,rule", BAD)
def test_bad_shapes_are_refused_naming_the_field(extra, rule):
    with pytest.raises(ScenarioError, match=rule):
        small_scenario(obstacles=[{**CIRCLE, **extra}])


def test_resolve_mode_refuses_robots_starting_inside_a_shape(tmp_path):
    over = {**WALL, "sigma_o": 2.0, "x": 0.0, "y": 0.0, "vertices": [[-2.0, -0.5], [0.5, 2.0]]}
    sc = small_scenario(obstacles=[over], run={"contacts": "resolve"})
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.vertices: with run\.contacts = "
                                            r"'resolve' no robot may start overlapping"):
        Simulation(sc)
    Simulation(small_scenario(obstacles=[over]))  # detect mode: allowed (paper's dynamics)
    f = tmp_path / "bad.toml"
    f.write_text('[formation]\nranks = 6\nfiles = 6\nhead_x = 0.0\ncenter_y = 0.0\n'
                 '[run]\nsteps = 5\ncontacts = "resolve"\n'
                 '[[obstacles]]\nx = 0.0\ny = 0.0\nradius = 0.1\nko = 1.0\nsigma_o = 2.0\n'
                 'shape = "segment"\nvertices = [[-2.0, -0.5], [0.5, 2.0]]\n')
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_refuses_a_non_convex_polygon_with_exit_2(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[[obstacles]]\nx = 0.0\ny = 0.0\nradius = 0.1\nko = 1.0\nsigma_o = 1.0\n'
                 'shape = "polygon"\nvertices = [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]\n')
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "obstacles.0.vertices[2]" in err[0] and "convex" in err[0]
    assert not out.exists()


def test_shape_round_trips_through_to_dict():
    sc = shaped()
    again = Scenario.from_dict(sc.to_dict())
    assert again == sc
    assert sc.to_dict()["obstacles"][0]["shape"] == "segment"


def independent_convex(pts):
    """Whether pts (in the order given) are the corners of a strictly convex
    polygon, by scipy's convex hull: every point a hull vertex, in hull order
    (either way round)."""
    from scipy.spatial import ConvexHull, QhullError

    m = len(pts)
    if m < 3 or len({tuple(p) for p in pts}) < m:
        return False
    try:
        hull = ConvexHull(np.array(pts, dtype=float))
    except QhullError:  # all collinear
        return False
    order = list(hull.vertices)  # counter-clockwise
    if len(order) != m:
        return False
    k = order.index(0)
    ccw = order[k:] + order[:k]
    cw = [ccw[0]] + ccw[1:][::-1]
    return list(range(m)) in (ccw, cw)


def test_polygon_check_agrees_with_an_independent_convexity_test():
    """Random corner lists on a small integer grid (so that repeated, collinear,
    reflex and crossing corners are common): check_core accepts exactly those
    that scipy's convex hull says are a strictly convex polygon in order."""
    rng = np.random.default_rng(7)
    accepted = 0
    for _ in range(1500):
        m = int(rng.integers(3, 7))
        pts = [tuple(map(int, q)) for q in rng.integers(0, 4, (m, 2))]
        ok = shp.check_core("polygon", pts) is None
        assert ok == independent_convex(pts), pts
        accepted += ok
    assert 50 < accepted < 1450  # both outcomes were tried


def test_frames_draw_walls_and_polygons_where_they_are():
    """A wall from (40, 20) to (120, 70), thickness 2, and a triangle (100, 10),
    (140, 10), (120, 40) rounded by 1, at 8 px per d: pixels on the cores and
    within R are the obstacle gray, pixels just beyond R are not; a robot on the
    wall is drawn as inside (blue)."""
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from colswarm.viz.render import INSIDE, FrameRenderer, VideoOptions

    sc = Scenario.from_dict({
        "formation": {"ranks": 1, "files": 2, "head_x": 5.0, "center_y": 80.0},
        "control": {"pattern": "a"},
        "obstacles": [
            {"x": 40.0, "y": 20.0, "radius": 2.0, "ko": 1.0, "sigma_o": 1.0, "shape": "segment",
             "vertices": [[0.0, 0.0], [80.0, 50.0]]},
            {"x": 100.0, "y": 10.0, "radius": 1.0, "ko": 1.0, "sigma_o": 1.0, "shape": "polygon",
             "vertices": [[0.0, 0.0], [40.0, 0.0], [20.0, 30.0]]}],
    })
    fr = FrameRenderer(sc, "x", VideoOptions(trails=False), (0.0, 160.0, 0.0, 90.0))
    fr.draw(0, np.array([[5.0, 80.0], [80.0, 45.0]]))  # the second robot on the wall
    img = fr.rgb()
    gray = img[8 * (90 - 40) + 4, 8 * 120].tolist()  # the triangle's inside
    assert gray != [255, 255, 255] and gray[0] == gray[1] == gray[2]

    def at(x, y):
        return img[int(8 * (90 - y)), int(8 * x)].tolist()

    n = np.array([-50.0, 80.0]) / np.hypot(50.0, 80.0)  # the wall's normal
    for t in (0.1, 0.3, 0.7, 0.9):
        q = np.array([40.0, 20.0]) + t * np.array([80.0, 50.0])
        for off in (0.0, 1.5, -1.5):
            assert at(*(q + off * n)) == gray, (t, off)
        for off in (2.5, -2.5):
            assert at(*(q + off * n)) == [255, 255, 255], (t, off)
    assert at(120.0, 40.5) == gray and at(120.0, 41.6) == [255, 255, 255]  # the apex + R
    assert at(99.5, 10.0) == gray and at(98.5, 9.0) == [255, 255, 255]  # a rounded corner
    assert at(80.0, 45.0) == list(INSIDE)


def test_a_shape_cannot_be_changed_mid_run():
    sim = Simulation(shaped(run={"steps": 5}))
    sim.step()
    for key, value in (("obstacles.0.vertices", [[0.0, 0.0], [2.0, 2.0]]),
                       ("obstacles.2.shape", "segment")):
        with pytest.raises(ScenarioError, match=rf"set: {key}: fixed once the world is built"):
            sim.set(key, value)
    sim.set("obstacles.0.ko", 10.0)  # the gains may change
    assert sim.controller.ko[0] == 10.0


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_contact_kernel_equals_numpy_filter_for_shapes(mode):
    """kernels.shapes.contacts_shaped (the loop's path) gives exactly the pairs of
    the numpy filter World.contacts_plain, and both the brute-force pairs, on a
    crowd shaken against a wall and a polygon."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), -1).reshape(-1, 2)
    p = 0.18 * g + 0.02 * rng.standard_normal(g.shape)
    wall = {**WALL, "x": 1.0, "y": 0.2, "vertices": [[0.0, 0.0], [0.3, 1.5]]}
    block = {**BLOCK, "x": 0.6, "y": 1.3, "vertices": [[0.0, 0.0], [0.5, 0.1], [0.4, 0.5]]}
    sc = small_scenario(obstacles=[wall, block], control={"pattern": "a"})
    ctrl = Controller(sc, sc.laws())
    w = World(p, 0.1, ctrl.po, ctrl.R, contacts=mode, substeps=2, cores=ctrl.cores)
    seen = 0
    for _ in range(40):
        q = w.step(rng.normal(0.0, 0.05, p.shape))
        a, b = w.contacts(q), w.contacts_plain(q)
        np.testing.assert_array_equal(a.robot_obstacle, b.robot_obstacle)
        brute = sorted((i, l) for l, o in enumerate((wall, block))
                       for i in np.nonzero(brute_distance(q, o) < 0.1 + o["radius"])[0])
        assert [tuple(map(int, r)) for r in a.robot_obstacle] == brute
        seen += len(a.robot_obstacle)
    assert seen > 10


@pytest.mark.parametrize("pattern", list("ace"))
def test_deep_inside_a_big_polygon_the_force_is_finite_and_points_out(pattern):
    """Robots 20 and 35 d inside a 100 x 100 square, the left face nearest and
    ahead (theta = 0), with sigma_o at the edge of the scenario check (1.03:
    sigma_o + sigma_y > 0 for |r| <= D + r + R only): the elliptic widths stay
    > 0 (they take |r| at most D + r + R), uo is finite and points out through
    the left face, and the kernel equals the reference; a robot 1 d inside the
    right face (theta = pi) is pushed out only by the circular potential."""
    big = {"x": 0.0, "y": 0.0, "radius": 0.5, "ko": 450.0, "sigma_o": 1.03, "shape": "polygon",
           "vertices": [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]}
    sc = small_scenario(control={"pattern": pattern}, obstacles=[big],
                        formation={"ranks": 1, "files": 3})
    p = np.array([[20.0, 50.0], [35.0, 50.0], [99.0, 50.0]])
    ctrl = Controller(sc, sc.laws())
    a, ga = ctrl(p)
    b, _ = Controller(sc, sc.laws(), plain=True)(p)
    np.testing.assert_allclose(a.uo, b.uo, rtol=0, atol=1e-12)
    assert np.isfinite(a.uo).all()
    np.testing.assert_array_equal(ga.obstacle_dist[:, 0], [-20.0, -35.0, -1.0])
    np.testing.assert_array_equal(ga.obstacle_diff[:, 0], [[-20.0, 0.0], [-35.0, 0.0],
                                                           [1.0, 0.0]])
    assert ga.detected.all()
    strength, wx, wy = ctrl.obstacle_shape(ga.obstacle_diff, ga.obstacle_dist, ga.detected)
    on = strength != 0
    assert np.all(wx[on] > 0) and np.all(wy[on] > 0)
    assert np.all(a.uo[:, 1] == 0.0) and np.all(a.uo[:2, 0] <= 0.0)  # out to the left
    if sc.laws().potential == "circular":
        assert a.uo[2, 0] > 1e-3  # near the right face: out to the right
    else:
        assert on[:2].all() and not on[2].any()  # the angle weight: ahead only


def test_field_of_a_wall_uses_the_distance_to_the_wall():
    """render.obstacle_field (--field) for a horizontal wall, pattern (a):
    V = ko exp(-s^2 / sigma_o) with s the distance to the segment: the same at
    every x along the wall, and about the end points as about a circle's centre."""
    from colswarm.viz.render import obstacle_field

    wall = {"x": 0.0, "y": 0.0, "radius": 0.5, "ko": 100.0, "sigma_o": 4.0, "shape": "segment",
            "vertices": [[-10.0, 0.0], [10.0, 0.0]]}
    sc = small_scenario(control={"pattern": "a", "D": 50.0}, obstacles=[wall])
    X = np.array([[-8.0, -3.0, 0.0, 5.0, 9.0, 13.0, -10.0]])
    Y = np.array([[2.0, 2.0, -2.0, 2.0, -2.0, 0.0, 3.0]])
    V = obstacle_field(sc, X, Y)
    s = np.array([2.0, 2.0, 2.0, 2.0, 2.0, 3.0, 3.0])  # to the face; to the end points
    np.testing.assert_allclose(V[0], 100.0 * np.exp(-s ** 2 / 4.0), rtol=1e-12)


def test_figures_outline_walls_and_polygons_at_distance_R_from_their_cores():
    """plots draw a segment or polygon as the outline of core + R: every point of
    the patch's boundary is at distance R of the core (brute force), and the
    outline goes all the way round (it reaches every side)."""
    from matplotlib.patches import Circle, Polygon

    from colswarm.config import ObstacleConfig
    from colswarm.viz.plots import _obstacle_patch

    for table in (SEGMENT, POLYGON, CIRCLE):
        o = ObstacleConfig(**{k: (tuple(map(tuple, v)) if k == "vertices" else v)
                              for k, v in table.items()})
        patch = _obstacle_patch(o, (o.x, o.y), facecolor="none")
        if o.shape == "circle":
            assert isinstance(patch, Circle) and patch.radius == o.radius
            continue
        assert isinstance(patch, Polygon)
        xy = patch.get_xy()
        np.testing.assert_allclose(brute_distance(xy, table), o.radius, atol=1e-9)
        ex = shp.extent(o)
        assert xy[:, 0].min() == pytest.approx(ex[0], abs=0.01 * o.radius)
        assert xy[:, 0].max() == pytest.approx(ex[1], abs=0.01 * o.radius)
        assert xy[:, 1].min() == pytest.approx(ex[2], abs=0.01 * o.radius)
        assert xy[:, 1].max() == pytest.approx(ex[3], abs=0.01 * o.radius)


def test_forest_keeps_its_gap_to_walls_and_polygons():
    """A [[forest]] placed beside a wall that crosses its region: no circle comes
    nearer the wall (or the polygon) than min_gap, edge to edge."""
    wall = {**WALL, "sigma_o": 2.0, "x": 0.0, "y": 0.0, "vertices": [[10.0, -30.0], [40.0, 30.0]]}
    poly = {**POLYGON, "x": 30.0, "y": -20.0}
    sc = Scenario.from_dict({
        "control": {"pattern": "a"},
        "obstacles": [wall, poly],
        "forest": [{"count": 30, "radius": [0.5, 1.5], "region": [0.0, 50.0, -30.0, 30.0],
                    "min_gap": 2.0, "seed": 4, "ko": 1.0, "sigma_o": 2.0}],
    })
    trees = sc.obstacles[2:]
    assert len(trees) == 30
    for table in (wall, poly):
        for t in trees:
            edge = brute_distance(np.array([[t.x, t.y]]), table)[0] - table["radius"] - t.radius
            assert edge >= 2.0 - 1e-9

"""Formations as graphs (colswarm.formation, kernels.graph): the grid's runs
unchanged, the general kernels against the grid's and the numpy reference,
the built-in shapes and formation files, A[k] on any graph."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from colswarm import kernels
from colswarm.cli import main
from colswarm.config import Scenario, ScenarioError
from colswarm.controller import Controller
from colswarm.formation import Grid, hex_lattice, line, wedge
from colswarm.simulate import initial_positions

from .conftest import small_scenario

GOLDEN = Path(__file__).resolve().parent / "data" / "grid_golden"


def _make_module():
    spec = importlib.util.spec_from_file_location("grid_golden_make", GOLDEN / "make.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("case", ["trajectory_e", "trajectory_c_resolve", "stability_e",
                                  "convergence_e"])
def test_grid_runs_match_the_base_commit(case, tmp_path):
    """Reduced paper runs (10 x 10, 60 steps) give byte for byte the files the
    base commit d46dd8e wrote (tests/data/grid_golden/make.py): metrics.csv,
    stability.csv, trajectory.npz.  Fails for any change of a grid number:
    another order of the edges or the sums, another head rank, rank target,
    weight of (20), incremental update (the resolve case)."""
    make = _make_module()
    golden = json.loads((GOLDEN / "golden.json").read_text())[case]
    got = make.run_case(case, tmp_path / case, cli=main)
    assert set(got) == set(golden)
    for key in golden:
        assert got[key] == golden[key], f"{case}: {key} differs from the base commit's"


# ------------------------------------------------------------ the kernels
def jittered(sc, seed=0, scale=0.08):
    rng = np.random.default_rng(seed)
    return initial_positions(sc) + scale * rng.standard_normal((sc.n_robots, 2))


def shape_scenario(shape: str, **formation) -> Scenario:
    """small_scenario (Table 1, an obstacle just ahead) with another shape."""
    form = {"shape": shape, **formation}
    if shape != "grid":
        form.setdefault("ranks", 6)
    return small_scenario(formation=form)


@pytest.mark.parametrize("pattern", list("abcde"))
@pytest.mark.parametrize("m, n", [(5, 7), (1, 6), (6, 1)])
def test_general_kernel_on_a_grid_is_the_grid_kernel_bit_for_bit(pattern, m, n):
    """kernels.graph_formation with the grid's links and CSR (back, right,
    front, left) gives kernels.laws.formation's uf, edge vectors, lengths and
    weights bit for bit, and so do the controllers (full call and the
    incremental update).  Fails if the CSR order differs from the grid sums'
    (an unstable sort), a reverse edge's sign or its weight's source ((20)
    depends on ah of the source robot) is wrong."""
    sc = small_scenario(formation={"ranks": m, "files": n, "spacing": 0.9},
                        control={"pattern": pattern, "D": 5.5})
    grid = sc.graph
    assert isinstance(grid, Grid)
    start, inc = grid.csr
    src, dst = grid.edges
    for i in range(grid.size):  # the CSR is back, right, front, left
        names = {j: k for k, j in grid.neighbours(i).items()}
        assert [names[dst[e]] for e in inc[start[i]:start[i + 1]]] == \
            [k for k in "BRFL" if k in names.values()]
    p = jittered(sc, 3, 0.2)
    ref = Controller(sc, sc.laws())
    gen = Controller(sc, sc.laws(), general=True)
    assert gen._form_kernel is kernels.graph_formation and ref._form_kernel is kernels.formation
    u1, g1 = ref(p)
    u2, g2 = gen(p)
    assert g1.detecting.any() and (m == 1 or not g1.detecting.all())  # ah varies
    for t in u1.TERMS:
        np.testing.assert_array_equal(getattr(u1, t), getattr(u2, t))
    for a, b in ((g1.edge_rel, g2.edge_rel), (g1.edge_dist, g2.edge_dist),
                 (g1.weights, g2.weights)):
        np.testing.assert_array_equal(a, b)
    if pattern == "c" and m > 1:  # (20): some edge differs in its two directions
        h = grid.n_undirected
        assert np.any(g1.weights[:h] != g1.weights[h:])
    # the incremental update: two robots moved
    q = p.copy()
    q[[0, grid.size - 1]] += [0.05, -0.03]
    if grid.size >= 32:
        v1, h1 = ref.update(q, u1, g1)
        v2, h2 = gen.update(q, u2, g2)
        assert gen.partial_updates == 1
        for t in u1.TERMS:
            np.testing.assert_array_equal(getattr(v1, t), getattr(v2, t))
        np.testing.assert_array_equal(h1.weights, h2.weights)


def distance_pairs(q, d):
    """The pairs (i < j) of reference positions exactly (to 1e-9) d apart."""
    out = set()
    for i in range(len(q)):
        for j in range(i + 1, len(q)):
            if abs(math.dist(q[i], q[j]) - d) < 1e-9 * d:
                out.add((i, j))
    return out


@pytest.mark.parametrize("graph", [
    wedge(5, 45.0, 1.0, 0.0, 0.0), wedge(4, 70.0, 0.8, 3.0, -2.0),
    hex_lattice(4, 5, 1.0, 0.0, 0.0), hex_lattice(3, 1, 2.0, 0.0, 0.0),
    line(6, 0.0, 1.0, 0.0, 0.0), line(5, 30.0, 1.5, 1.0, 1.0)], ids=repr)
def test_shapes_link_exactly_the_neighbours_d_apart(graph):
    """Every built-in shape links each pair of robots one spacing apart, and
    no other (for these sizes and angles the neighbours are exactly those):
    a hex row shifted the wrong way, a wedge arm linked to the wrong robot or
    a line's missing link fails."""
    links = {tuple(sorted(map(int, e))) for e in graph.links}
    assert len(links) == graph.n_undirected
    assert links == distance_pairs(graph.reference, graph.spacing)


def test_uf_of_a_wedge_and_a_hex_against_a_loop_over_the_neighbours():
    """uf of (13) with the weights (7) (every edge within rho: a_ij = 1) on
    a wedge and a hex lattice, against -eps sum_j (p_i - p_j - (q_i - q_j))
    over the neighbours d apart (found from the reference positions, not
    from the formation's links)."""
    for sc in (shape_scenario("wedge", ranks=5), shape_scenario("hex", ranks=4, files=4)):
        sc = sc.with_overrides({"control.pattern": "a", "control.kc": 0.0, "control.kg": 0.0,
                                "obstacles.0.ko": 0.0})
        q = sc.graph.reference
        p = jittered(sc, 1, 0.1)
        uf = np.zeros_like(p)
        for i, j in distance_pairs(q, sc.formation.spacing):
            uf[i] -= sc.control.eps * (p[i] - p[j] - (q[i] - q[j]))
            uf[j] -= sc.control.eps * (p[j] - p[i] - (q[j] - q[i]))
        for plain in (False, True):
            u, _ = Controller(sc, sc.laws(), plain=plain)(p)
            np.testing.assert_allclose(u.uf, uf, rtol=0, atol=1e-14)


@pytest.mark.parametrize("shape, extra", [("wedge", {"ranks": 20}), ("hex", {"ranks": 5, "files": 6}),
                                          ("line", {"count": 40, "angle": 20.0})])
@pytest.mark.parametrize("pattern", list("ace"))
def test_graph_kernels_equal_the_reference_and_their_update(shape, extra, pattern):
    """On non-grid shapes the compiled controller equals the numpy reference
    (to 1e-12), and its incremental update equals a full call bit for bit."""
    sc = shape_scenario(shape, **extra).with_overrides({"control.pattern": pattern})
    p = jittered(sc, 2, 0.1)
    ctrl = Controller(sc, sc.laws())
    u, g = ctrl(p)
    ur, gr = Controller(sc, sc.laws(), plain=True)(p)
    np.testing.assert_allclose(u.u, ur.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.weights, gr.weights, rtol=0, atol=1e-12)
    q = p.copy()
    q[[1]] += [0.04, 0.02]
    v, h = ctrl.update(q, u, g)
    assert ctrl.partial_updates == 1
    w, k = Controller(sc, sc.laws())(q)
    for t in u.TERMS:
        np.testing.assert_array_equal(getattr(v, t), getattr(w, t))
    np.testing.assert_array_equal(h.weights, k.weights)
    np.testing.assert_array_equal(h.edge_rel, k.edge_rel)

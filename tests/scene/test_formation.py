"""Formations as graphs (colswarm.scene.formation, kernels.graph): the grid's runs
unchanged, the general kernels against the grid's and the numpy reference,
the built-in shapes and formation files, A[k] on any graph; and the review's
findings (issue #17, at the end): a formation file that changed under a run
(resume, read-back), formation files that gave tracebacks, relative paths, the
value of a shape field at its default in sweeps and plots."""

from __future__ import annotations

import importlib.util
import itertools
import json
import math

import numpy as np
import pytest

from colswarm import kernels
from colswarm.cli import main
from colswarm.config import Scenario, ScenarioError
from colswarm.controller import Controller
from colswarm.records import load_run
from colswarm.scene.formation import Grid, hex_lattice, line, wedge
from colswarm.simulate import Simulation, initial_positions
from tests.helpers import ROOT, SMALL_SCENE, small_scenario

GOLDEN = ROOT / "tests" / "data" / "grid_golden"


def _make_module():
    spec = importlib.util.spec_from_file_location("grid_golden_make", GOLDEN / "make.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


#: what a golden comparison allows, per file: the result of an iterative solver
#: (ARPACK's spectral radius, with BLAS dot products whose summation order the
#: CPU's kernel picks) differs between CPUs in its last bits; so does
#: engine_correction_max, the engine's own round-off (~1e-14 d), through the C
#: library's math (glibc picks FMA versions on CPUs that have FMA).  Every other
#: number is the same bit for bit on every x86-64 CPU (the positions, every other
#: metric): test_golden_claims_hold_on_an_old_cpu checks that claim.
STABILITY_RTOL = 1e-12
ROUNDOFF_ATOL = {"engine_correction_max": 1e-12}  # in d


def _rows(text: str) -> tuple[list[str], list[list[str]]]:
    lines = text.splitlines()
    return lines[0].split(","), [line.split(",") for line in lines[1:]]


def golden_differences(case: str, got: dict[str, str], golden: dict[str, str]) -> list[str]:
    """What differs between a case's outputs and its golden ones beyond the
    tolerances above (empty: the same): trajectory.npz and positions by their
    sha256, metrics.csv cell by cell exactly except the round-off columns,
    stability.csv exactly in its integer columns and to STABILITY_RTOL in the
    spectral radius and the largest real part."""
    out = [f"{case}: files {sorted(got)} != {sorted(golden)}"] if set(got) != set(golden) else []
    for key in sorted(set(got) & set(golden)):
        if not key.endswith(".csv"):
            if got[key] != golden[key]:
                out.append(f"{case}: {key} differs from the base commit's (bitwise)")
            continue
        head_g, rows_g = _rows(golden[key])
        head, rows = _rows(got[key])
        if head != head_g or len(rows) != len(rows_g):
            out.append(f"{case}: {key}: columns or row count differ")
            continue
        for row, row_g in zip(rows, rows_g):
            for name, a, b in zip(head, row, row_g):
                if a == b:
                    continue
                x, y = float(a), float(b)
                if key == "stability.csv" and name in ("spectral_radius", "max_real"):
                    ok = abs(x - y) <= STABILITY_RTOL * abs(y)
                else:
                    ok = abs(x - y) <= ROUNDOFF_ATOL.get(name, -1.0)
                if not ok:
                    out.append(f"{case}: {key} step {row[0]} {name}: {a} != golden {b}")
    return out


@pytest.mark.parametrize("case", ["trajectory_e", "trajectory_c_resolve", "stability_e",
                                  "convergence_e"])
def test_grid_runs_match_the_base_commit(case, tmp_path):
    """Reduced paper runs (10 x 10, 60 steps) give the files the base commit
    d46dd8e wrote (tests/data/grid_golden/make.py): trajectory.npz and
    metrics.csv byte for byte (but the engine's round-off column), stability.csv
    to 1e-12 relative (golden_differences).  Fails for any change of a grid
    number: another order of the edges or the sums, another head rank, rank
    target, weight of (20), incremental update (the resolve case)."""
    make = _make_module()
    golden = json.loads((GOLDEN / "golden.json").read_text())[case]
    got = make.run_case(case, tmp_path / case, cli=main)
    assert golden_differences(case, got, golden) == []


def test_golden_differences_tolerates_only_what_it_says():
    """The comparison is not looser than stated: a last-bit change of a
    position hash, of any metric but the round-off one, or of a spectral radius
    beyond 1e-12 relative is a difference; 2 ulp of a radius and 1e-15 d of the
    engine's round-off are not."""
    golden = json.loads((GOLDEN / "golden.json").read_text())["stability_e"]
    assert golden_differences("c", dict(golden), golden) == []

    def edit(key, row, col, value):
        head, rows = _rows(golden[key])
        rows[row][head.index(col)] = value
        return {**golden, key: "\n".join([",".join(head)] + [",".join(r) for r in rows])}

    _head, rows = _rows(golden["stability.csv"])
    rho = float(rows[1][1])
    assert golden_differences("c", edit("stability.csv", 1, "spectral_radius",
                                        repr(rho * (1 + 4.4e-16))), golden) == []
    assert golden_differences("c", edit("stability.csv", 1, "spectral_radius",
                                        repr(rho * (1 + 1e-10))), golden) != []
    assert golden_differences("c", edit("stability.csv", 1, "iterations", "99"), golden) != []
    mhead, mrows = _rows(golden["metrics.csv"])
    corr = float(mrows[5][mhead.index("engine_correction_max")])
    assert golden_differences("c", edit("metrics.csv", 5, "engine_correction_max",
                                        repr(corr + 1e-15)), golden) == []
    vg = float(mrows[5][mhead.index("Vg")])
    assert golden_differences("c", edit("metrics.csv", 5, "Vg", repr(float(np.nextafter(vg, 0)))),
                              golden) != []
    assert golden_differences("c", {**golden, "positions": "0" * 64}, golden) != []


#: another x86-64 CPU, as far as one machine can play it: numba compiles for the
#: baseline x86-64 (no AVX, no FMA), numpy's SIMD loops fall back to its baseline,
#: OpenBLAS takes its Prescott kernels, glibc its math without AVX and FMA
OLD_CPU = {
    "NUMBA_CPU_NAME": "x86-64",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4,X86_V3,AVX512_ICL,AVX512_SPR",
    "OPENBLAS_CORETYPE": "Prescott",
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX,-AVX2,-FMA,-FMA4,-AVX512F,-AVX512DQ,-AVX512VL,"
                      "-AVX512BW,-AVX512CD",
}


@pytest.mark.slow
def test_golden_claims_hold_on_an_old_cpu(tmp_path):
    """The claim of golden_differences, tested: with the kernels compiled for
    the baseline x86-64 and numpy, OpenBLAS and glibc on their plain code paths
    (OLD_CPU, in a subprocess with its own numba cache), the four golden cases
    still give the golden positions and metrics bit for bit (but the round-off
    column) and the radii to 1e-12.  Fails if a result that the README says is
    bitwise on every CPU depends on the CPU's instruction set (e.g. kernels
    compiled with fastmath or FMA contraction, a sum in numpy's SIMD order)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, **OLD_CPU, "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
           "COLSWARM_COMPILE_PROCESS": "0"}
    code = (
        "import json, sys; from pathlib import Path; "
        "sys.path.insert(0, sys.argv[1]); "
        "from tests.scene.test_formation import _make_module, GOLDEN; make = _make_module(); "
        "from colswarm.cli import main; "
        "print(json.dumps({c: make.run_case(c, Path(sys.argv[2]) / c, cli=main) "
        "for c in make.CASES}))")
    root = ROOT
    out = subprocess.run([sys.executable, "-c", code, str(root), str(tmp_path / "runs")],
                         env=env, capture_output=True, text=True, timeout=900, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    golden = json.loads((GOLDEN / "golden.json").read_text())
    assert set(got) == set(golden)
    for case in golden:
        assert golden_differences(case, got[case], golden[case]) == []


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
    _, dst = grid.edges
    for i in range(grid.size):  # the CSR is back, right, front, left
        names = {j: k for k, j in grid.neighbours(i).items()}
        assert [names[dst[e]] for e in inc[start[i]:start[i + 1]]] == \
            [k for k in "BRFL" if k in names.values()]
    p = jittered(sc, 3, 0.2)
    ref = Controller(sc, sc.laws())
    gen = Controller(sc, sc.laws(), general=True)
    assert gen._form_names[0] == "graph_formation" and ref._form_names[0] == "formation"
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


# ------------------------------------------------------------ A[k]
@pytest.mark.parametrize("shape, extra", [("wedge", {"ranks": 4, "spacing": 0.5}),
                                          ("hex", {"ranks": 3, "files": 3, "spacing": 0.5})])
def test_stability_a_of_a_wedge_and_a_hex_is_the_jacobian_of_the_step(shape, extra):
    """Pattern (a) with every edge within rho and every robot detecting the
    obstacle: A[k] of a wedge and a hex lattice is the finite-difference
    Jacobian of p -> p + u(p) (as tests/test_stability.py checks for grids):
    fails if stability's assembly used grid arithmetic instead of the edges."""
    from colswarm.stability import linearise
    from tests.test_stability import fd_jacobian

    sc = shape_scenario(shape, **extra).with_overrides(
        {"control.pattern": "a", "control.D": 100.0, "control.kc": 5.0})
    ctrl = Controller(sc, sc.laws())
    p = jittered(sc, 1) + [4.0, 0.0]
    _, geom = ctrl(p)
    d = np.sqrt(np.sum((p[:, None] - p[None]) ** 2, -1))
    assert np.all(np.abs(d[np.triu_indices(len(p), 1)] - ctrl.cutoff) > 1e-3)
    lin = linearise(ctrl, p, geom)
    J = np.eye(p.size) + fd_jacobian(lambda q: ctrl(q)[0].u, p)
    np.testing.assert_allclose(lin.A.toarray(), J, rtol=0, atol=2e-7)


@pytest.mark.parametrize("count, eps", [(7, 0.3), (12, 0.45)])
def test_consensus_spectrum_of_a_line_is_the_path_graphs(count, eps):
    """No obstacle, repulsion or target, weights (7): A = I - eps L kron I_2
    with L the path graph's Laplacian, eigenvalues 4 sin^2(k pi / 2 N)."""
    from colswarm.stability import dense_spectrum, linearise

    sc = small_scenario(formation={"shape": "line", "count": count, "angle": 35.0},
                        obstacles=[], control={"pattern": "a", "eps": eps, "kc": 0.0, "kg": 0.0})
    ctrl = Controller(sc, sc.laws())
    lin = linearise(ctrl, jittered(sc, 0, 0.05))
    lam = 4 * np.sin(np.arange(count) * math.pi / (2 * count)) ** 2
    expected = np.sort(np.repeat(1 - eps * lam, 2))
    np.testing.assert_allclose(np.sort(dense_spectrum(lin.A).real), expected, atol=1e-12)


# ------------------------------------------------- leaders, target, metrics
def test_leaders_depth_and_the_rank_target_of_each_shape():
    """The leaders are the front robots (a grid's rank 0, a wedge's apex, a hex
    lattice's first row, all of a line abreast); per_rank targets are xg
    minus the depth behind them (a grid's xg - a d; a hex row a: a sqrt(3)/2 d)."""
    g = small_scenario(formation={"ranks": 4, "files": 3}).graph
    assert g.leaders.tolist() == [0, 1, 2] and g.rank.tolist() == np.repeat(range(4), 3).tolist()
    w = shape_scenario("wedge", ranks=4).graph
    assert w.leaders.tolist() == [0] and w.rank.tolist() == [0, 1, 1, 2, 2, 3, 3]
    ab = shape_scenario("line", count=5, angle=90.0).graph
    assert ab.leaders.tolist() == [0, 1, 2, 3, 4]
    sc = shape_scenario("hex", ranks=3, files=4, spacing=2.0).with_overrides(
        {"target.mode": "per_rank", "target.xg": 50.0})
    assert sc.graph.leaders.tolist() == [0, 1, 2, 3]
    xg = Controller(sc, sc.laws()).xg
    row = np.arange(12) // 4
    np.testing.assert_allclose(xg, 50.0 - row * math.sqrt(3) / 2 * 2.0, rtol=0, atol=1e-12)


def test_head_x_mean_is_the_mean_x_of_the_leaders(tmp_path):
    """metrics.csv's head_x_mean of a wedge run is its apex's x at every step
    (the compiled and the numpy metrics); a grid's is its head rank's."""
    from colswarm.simulate import Simulation
    from tests.helpers import result_metrics

    for sc, lead in ((shape_scenario("wedge", ranks=5), [0]),
                     (small_scenario(formation={"ranks": 3, "files": 4}), [0, 1, 2, 3])):
        r = Simulation(sc).run(steps=8, record_every=1)
        head = result_metrics(r)["head_x_mean"]
        np.testing.assert_allclose(head, r.positions[:, lead, 0].mean(axis=1), rtol=0,
                                   atol=1e-12)


# ------------------------------------------------------------ formation files
FILE_SCENARIO = """
name = "from-file"
[formation]
shape = "file"
path = "{path}"
head_x = 0.0
center_y = 0.0
""" + SMALL_SCENE + """
[run]
steps = 5
"""


def write_csv(path, offsets, edges):
    rows = ["# a formation: robot offsets, then edges"]
    rows += [f"robot,{float(x)!r},{float(y)!r}" for x, y in offsets]
    rows += [f"edge,{i},{j}" for i, j in edges]
    path.write_text("\n".join(rows) + "\n")


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_a_formation_file_gives_the_same_run_as_the_built_in_shape(tmp_path, suffix):
    """A wedge written to a CSV or NPZ (offsets from head_x, center_y; edges)
    and read back as shape 'file' (path relative to the scenario file) is the
    same formation and gives the same control bit for bit."""
    from colswarm.config import load_scenario

    built = shape_scenario("wedge", ranks=5)
    g = built.graph
    off = g.reference - [built.formation.head_x, built.formation.center_y]
    f = tmp_path / "forms" / f"v{suffix}"
    f.parent.mkdir()
    if suffix == ".csv":
        write_csv(f, off, g.links)
    else:
        np.savez(f, offsets=off, edges=g.links)
    (tmp_path / "s.toml").write_text(FILE_SCENARIO.format(path=f"forms/v{suffix}"))
    sc = load_scenario(tmp_path / "s.toml")
    assert sc.formation.path == str((tmp_path / "forms" / f"v{suffix}").resolve())
    np.testing.assert_array_equal(sc.graph.reference, g.reference)
    np.testing.assert_array_equal(sc.graph.links, g.links)
    assert sc.n_robots == 9 and sc.graph.leaders.tolist() == [0]
    p = jittered(built, 4)
    u1, _ = Controller(built, built.laws())(p)
    u2, _ = Controller(sc, sc.laws())(p)
    np.testing.assert_array_equal(u1.u, u2.u)
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "run"), "--quiet"]) == 0


SQUARE = [(0.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (-1.0, -1.0)]


@pytest.mark.parametrize("content, needles", [
    ((SQUARE, [(0, 1), (1, 7)]), ["formation.path", "edge 1 (1, 7)", "does not exist", "0 .. 3"]),
    ((SQUARE + [(0.0, -1.0)], [(0, 1), (1, 2), (2, 3), (3, 4)]),
     ["formation.path", "robots 1 and 4", "same offset", "duplicate"]),
    ((SQUARE, []), ["formation.path", "no edges"]),
    ((SQUARE, [(0, 1), (2, 3)]), ["formation.path", "not connected", "robot 2"]),
    ((SQUARE, [(0, 1), (1, 0), (1, 2), (2, 3)]), ["formation.path", "0 and 1", "twice"]),
    ((SQUARE, [(0, 1), (1, 1), (1, 2), (2, 3)]), ["formation.path", "to itself"]),
    ("robot,0,0\nrobot,1,x\n", ["formation.path", "line 2", "two numbers"]),
    ("robot,0,0\nnode,1,0\n", ["formation.path", "line 2", "expected 'robot,x,y' or 'edge,i,j'"]),
    ("robot,0,nan\n", ["formation.path", "finite"]),
    (b"\x89PNG\r\n\x1a\n\x00", ["formation.path", "not a text (UTF-8) file"]),
    (None, ["formation.path", "no such formation file"]),
    ("npz-missing", ["formation.path", "missing edges"]),
    ("npz-float-edges", ["formation.path", "'edges' must be an (H, 2) array of integers"]),
    ("npz-damaged", ["formation.path", "not a readable NPZ file"]),
])
def test_bad_formation_files_are_one_line_errors(tmp_path, capsys, content, needles):
    """Dangling edge indices, duplicate robots, no edges, a disconnected
    graph, repeated edges, self-loops, unparsable or unreadable files: exit
    2, one line naming formation.path and the rule, nothing written."""
    suffix = ".npz" if isinstance(content, str) and content.startswith("npz") else ".csv"
    f = tmp_path / f"form{suffix}"
    if isinstance(content, tuple):
        write_csv(f, *content)
    elif content == "npz-missing":
        np.savez(f, offsets=np.array(SQUARE))
    elif content == "npz-float-edges":
        np.savez(f, offsets=np.array(SQUARE), edges=np.array([[0.0, 1.0]]))
    elif content == "npz-damaged":
        f.write_bytes(b"PK\x03\x04 not really a zip")
    elif isinstance(content, bytes):
        f.write_bytes(content)
    elif content is not None:
        f.write_text(content)
    (tmp_path / "s.toml").write_text(FILE_SCENARIO.format(path=f.name))
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    assert not out.exists()


@pytest.mark.parametrize("formation, needles", [
    ({"count": 5}, ["formation.count", "only for shape 'line'", "'grid'"]),
    ({"shape": "wedge", "ranks": 4, "files": 4, "path": "x.csv"}, ["formation.path", "'file'"]),
    ({"shape": "wedge", "ranks": 4, "half_angle": 3.0}, ["formation.half_angle", "overlap"]),
    ({"shape": "line", "count": 3, "spacing": 0.15}, ["formation.spacing", "overlap"]),
    ({"shape": "file"}, ["formation.path", "needs the path"]),
    ({"shape": "star"}, ["formation.shape", "one of 'grid'"]),
    ({"shape": "line", "count": 2_000_000}, ["formation", "count must be <= 1000000"]),
    ({"shape": "hex", "ranks": 3, "files": 3, "head_x": -9.9e6, "spacing": 1e5},
     ["formation.head_x", "+-1e+07"]),
])
def test_bad_shape_fields_are_one_line_errors(formation, needles):
    with pytest.raises(ScenarioError) as e:
        small_scenario(formation=formation)
    msg = str(e.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg


def test_shape_fields_leave_old_manifests_alone():
    """The shape fields are omitted from to_dict at their defaults (a grid
    scenario's manifest and content key stay as they were) and kept otherwise."""
    grid = small_scenario()
    assert set(grid.to_dict()["formation"]) == {"ranks", "files", "spacing", "head_x", "center_y",
                                                "jitter", "seed"}
    w = shape_scenario("wedge", ranks=4, half_angle=60.0)
    assert w.to_dict()["formation"]["shape"] == "wedge"
    assert Scenario.from_dict(w.to_dict()).graph.reference.tolist() == w.graph.reference.tolist()


def test_reproduce_refuses_a_non_grid_paper_scenario(tmp_path):
    from colswarm.experiments import reproduce

    for name in reproduce.SCENARIOS:
        text = (ROOT / "scenarios" / f"{name}.toml").read_text()
        if name == "stability":
            text = text.replace("[formation]\n", '[formation]\nshape = "hex"\n', 1)
        (tmp_path / f"{name}.toml").write_text(text)
    with pytest.raises(ScenarioError, match="stability.toml: formation.shape: .*grids.*'hex'"):
        reproduce.scenarios(tmp_path, "small")


@pytest.mark.parametrize("contacts", ["detect", "resolve"])
def test_background_compilation_covers_the_graph_kernels(monkeypatch, contacts):
    """Controller.kernel_calls of a non-grid formation names the graph kernels
    with the signatures a run calls them with (else they would compile in the
    run's first step), and the run calls no grid kernel."""
    from colswarm.simulate import Simulation

    sc = small_scenario(formation={"shape": "hex", "ranks": 8, "files": 8}, run={"steps": 30},
                        obstacles=[{"x": 1.0, "y": 0.4, "radius": 1.0, "ko": 1.0,
                                    "sigma_o": 1.5}])
    sim = Simulation(sc, contacts=contacts)
    warm = {k.py_func.__name__: kernels.signature(a) for k, a in sim.controller.kernel_calls()}
    assert "graph_formation" in warm and "formation" not in warm
    seen: list[tuple[str, tuple]] = []
    for name in ("formation", "formation_rows", "graph_formation", "graph_formation_rows"):
        real = getattr(kernels, name)

        def spy(*args, _real=real, _name=name):
            seen.append((_name, kernels.signature(args)))
            return _real(*args)

        monkeypatch.setattr(kernels, name, spy)
    assert sim.run().status == "complete"
    names = {name for name, _ in seen}
    assert names == ({"graph_formation", "graph_formation_rows"} if contacts == "resolve"
                     else {"graph_formation"})
    for name, sig in seen:
        assert sig == warm[name], name


def test_viewer_inspects_a_robot_of_any_graph():
    """The viewer's inspector on a wedge: the robot's hops from the apex (its
    rank), no file, and the weights a_ij of its edges by neighbour."""
    from colswarm.viz.viewer import inspect

    sc = shape_scenario("wedge", ranks=4)
    ctrl = Controller(sc, sc.laws("c"))
    p = jittered(sc, 5)
    control, geom = ctrl(p)
    ins = inspect(ctrl, control, geom, 3, p)  # the left arm's second robot
    assert (ins.rank, ins.file) == (2, -1)
    assert set(ins.edges) == {"1", "5"}
    src, dst = sc.graph.edges
    for name, w in ins.edges.items():
        e = np.nonzero((src == 3) & (dst == int(name)))[0][0]
        assert w == geom.weights[e]


def test_the_content_key_of_a_file_formation_follows_the_files_content(tmp_path):
    """Two runs of the same scenario whose formation file changed in between
    have different content keys (a sweep must not reuse the old run); an
    unchanged file gives the same key."""
    from colswarm.config import load_scenario
    from colswarm.records import run_key

    f = tmp_path / "f.csv"
    write_csv(f, SQUARE, [(0, 1), (0, 2), (1, 3), (2, 3)])
    (tmp_path / "s.toml").write_text(FILE_SCENARIO.format(path="f.csv"))
    k1 = run_key(load_scenario(tmp_path / "s.toml"))
    assert run_key(load_scenario(tmp_path / "s.toml")) == k1
    write_csv(f, [(0.0, 0.0), (0.0, -1.5), (-1.0, 0.0), (-1.0, -1.0)], [(0, 1), (0, 2), (1, 3), (2, 3)])
    assert run_key(load_scenario(tmp_path / "s.toml")) != k1


# ===================================== the review's findings (issue #17)
SQUARE_EDGES = [(0, 1), (0, 2), (1, 3), (2, 3)]
MOVED = [(0.0, 0.0), (0.0, -1.5), (-1.0, 0.0), (-1.0, -1.0)]


def file_scenario(tmp_path, offsets=SQUARE, edges=SQUARE_EDGES, name="f.csv", steps=5):
    f = tmp_path / name
    write_csv(f, offsets, edges)
    s = tmp_path / "s.toml"
    s.write_text(FILE_SCENARIO.format(path=name).replace("steps = 5", f"steps = {steps}"))
    return s, f


def one_error_line(capsys):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


# ------------------------------------------------- 1: resume after a change
def test_resume_refuses_a_formation_file_changed_since_the_run_started(tmp_path, monkeypatch,
                                                                      capsys):
    """A run of a formation file stopped after its first checkpoints, the
    file changed, then --resume: refused (exit 2, one line naming
    formation.path), the folder left as it was (no hybrid 'complete' run made
    half of the old file, half of the new).  Unchanged, the resume runs."""
    s, f = file_scenario(tmp_path, steps=30)
    out = tmp_path / "run"
    run = Simulation.run

    def cut(self, *a, **kw):
        calls = itertools.count()
        kw["stop"] = lambda: next(calls) >= 12
        return run(self, *a, **kw)

    monkeypatch.setattr(Simulation, "run", cut)
    main(["run", str(s), "--out", str(out), "--checkpoint-every", "4", "--quiet"])
    monkeypatch.setattr(Simulation, "run", run)
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "interrupted" and (out / "checkpoint.npz").is_file()
    capsys.readouterr()
    write_csv(f, MOVED, SQUARE_EDGES)
    assert main(["run", "--resume", str(out), "--quiet"]) == 2
    err = one_error_line(capsys)
    assert "formation.path" in err and "changed since the run started" in err, err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    write_csv(f, SQUARE, SQUARE_EDGES)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert load_run(out).status == "complete"


# --------------------------------------------- 2: reading back a file's run
def test_a_finished_run_reads_back_the_formation_it_used(tmp_path):
    """A 4-robot run of a formation file; then the file is rewritten with 3
    or 6 robots, or deleted: load_run (plot, render, view) gives the run's own
    4-robot graph (kept in the folder's formation.npz), the scenario still
    naming the path, and the same content key as the run's manifest."""
    from colswarm.records import result_key
    from colswarm.viz.viewer import ReplaySource

    s, f = file_scenario(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(s), "--out", str(out), "--quiet"]) == 0
    key = json.loads((out / "manifest.json").read_text())["run_key"]
    ref = load_run(out).scenario.graph.reference.copy()
    for rows in ([(0.0, 0.0), (0.0, -1.0), (-1.0, 0.0)],
                 SQUARE + [(-2.0, 0.0), (-2.0, -1.0)]):
        write_csv(f, rows, [(i, i + 1) for i in range(len(rows) - 1)])
        back = load_run(out)
        assert back.scenario.n_robots == 4 and back.scenario.formation.path == str(f.resolve())
        np.testing.assert_array_equal(back.scenario.graph.reference, ref)
        assert result_key(back) == key
        assert ReplaySource(out).scenario.n_robots == 4
    f.unlink()
    assert load_run(out).scenario.graph.links.tolist() == [list(e) for e in SQUARE_EDGES]
    assert main(["plot", str(out), "--out", str(tmp_path / "png")]) == 0


def test_an_older_run_folder_refuses_a_changed_formation_file(tmp_path, capsys):
    """A run folder without formation.npz (as written before it was kept):
    a file changed to another graph or another number of robots is refused,
    one line, not drawn with wrong counts (render's IndexError)."""
    from colswarm.records import RunFolderError

    s, f = file_scenario(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(s), "--out", str(out), "--quiet"]) == 0
    (out / "formation.npz").unlink()
    assert load_run(out).scenario.n_robots == 4
    write_csv(f, MOVED, SQUARE_EDGES)
    with pytest.raises(RunFolderError, match="not the formation file the run used"):
        load_run(out)
    man = json.loads((out / "manifest.json").read_text())
    del man["formation_graph"]  # older still: only the count can be checked
    (out / "manifest.json").write_text(json.dumps(man))
    write_csv(f, SQUARE + [(-2.0, 0.0), (-2.0, -1.0)], SQUARE_EDGES + [(2, 4), (4, 5)])
    with pytest.raises(RunFolderError, match="6 robots but the run's trajectory.npz 4"):
        load_run(out)
    capsys.readouterr()
    assert main(["render", str(out), "-o", str(tmp_path / "a.png")]) == 2
    assert "6 robots" in one_error_line(capsys)


# ------------------------------------- 3, 4, 5, 9: formation files' messages
def _npz(f, offsets, edges):
    np.savez(f, offsets=np.asarray(offsets, dtype=float), edges=np.asarray(edges))


@pytest.mark.parametrize("make, needles", [
    # 3: the NPZ reader checks finiteness as the CSV reader does
    (lambda f: _npz(f.with_suffix(".npz"), [(0.0, 0.0), (np.nan, 1.0)], [(0, 1)]),
     ["formation.path", "robot 1 must be finite"]),
    (lambda f: _npz(f.with_suffix(".npz"), [(0.0, 0.0), (np.inf, 1.0)], [(0, 1)]),
     ["formation.path", "robot 1 must be finite"]),
    # 3: a far offset of a file names its path, not head_x
    (lambda f: write_csv(f, [(0.0, 0.0), (-2e7, 0.0)], [(0, 1)]),
     ["formation.path", "+-1e+07"]),
    # 4: an edge index beyond int64
    (lambda f: f.write_text(f"robot,0,0\nrobot,0,-1\nedge,0,{2**63}\n"),
     ["formation.path", "line 3", "does not exist"]),
    (lambda f: _npz(f.with_suffix(".npz"), [(0.0, 0.0), (0.0, -1.0)],
                    np.array([[0, 2**63 + 5]], dtype=np.uint64)),
     ["formation.path", "does not exist"]),
    # 5: a .npy array named .npz; 9: not a zip at all (not numpy's allow_pickle hint)
    (lambda f: np.save(f.with_suffix(".npz.npy"), np.zeros((2, 2))) or
     f.with_suffix(".npz.npy").rename(f.with_suffix(".npz")),
     ["formation.path", "not an NPZ (zip) archive", ".npy"]),
    (lambda f: f.with_suffix(".npz").write_text("robot,0,0\n"),
     ["formation.path", "not an NPZ (zip) archive"]),
    # 9: not a regular file
    (lambda f: f.with_suffix(".npz").symlink_to("/dev/zero"),
     ["formation.path", "not a regular file"]),
])
def test_formation_files_that_gave_tracebacks_are_one_line_errors(tmp_path, capsys, make,
                                                                  needles):
    f = tmp_path / "form.csv"
    make(f)
    name = "form.npz" if f.with_suffix(".npz").exists() or f.with_suffix(".npz").is_symlink() \
        else "form.csv"
    (tmp_path / "s.toml").write_text(FILE_SCENARIO.format(path=name))
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet"]) == 2
    err = one_error_line(capsys)
    for n in needles:
        assert n in err, err
    assert "allow_pickle" not in err
    assert not out.exists()


def test_a_fifo_and_a_huge_file_are_refused_before_reading(tmp_path, monkeypatch):
    """A FIFO (which would block the read for ever) and a file above the size
    limit are refused from their stat, not read."""
    import os

    from colswarm.scene import formation

    os.mkfifo(tmp_path / "f.csv")
    with pytest.raises(formation.FormationError, match="not a regular file"):
        formation.read_formation_file(tmp_path / "f.csv")
    write_csv(tmp_path / "g.csv", SQUARE, SQUARE_EDGES)
    monkeypatch.setattr(formation, "MAX_FILE_BYTES", 20)
    with pytest.raises(formation.FormationError, match="more than a formation file may hold"):
        formation.read_formation_file(tmp_path / "g.csv")


def test_a_csv_with_a_byte_order_mark_is_read(tmp_path):
    """A UTF-8 CSV saved by a spreadsheet starts with a BOM: the same formation."""
    from colswarm.scene.formation import read_formation_file

    write_csv(tmp_path / "a.csv", SQUARE, SQUARE_EDGES)
    (tmp_path / "b.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "a.csv").read_bytes())
    for got, want in zip(read_formation_file(tmp_path / "b.csv"),
                         read_formation_file(tmp_path / "a.csv")):
        np.testing.assert_array_equal(got, want)


# -------------------------------------------------- 6: relative paths
def test_a_relative_formation_path_resolves_from_the_file_that_set_it(tmp_path, monkeypatch):
    """scenario file: its folder; --set / with_overrides: the current folder;
    from_dict(data, source): source's folder (or base); a sweep case: the
    sweep file's folder.  Always held (and recorded) absolute, so that plot,
    render and load_run work from any folder."""
    from colswarm.config import Scenario
    from colswarm.experiments.sweep import load_sweep

    (tmp_path / "forms").mkdir()
    (tmp_path / "elsewhere").mkdir()
    s, f = file_scenario(tmp_path / "forms", name="f.csv")
    want = str(f.resolve())
    monkeypatch.chdir(tmp_path / "elsewhere")
    data = {"formation": {"shape": "file", "path": "f.csv", "head_x": 0.0, "center_y": 0.0},
            "target": {"xg": 60.0}}
    assert Scenario.from_dict(data, str(s)).formation.path == want
    assert Scenario.from_dict(data, base=tmp_path / "forms").formation.path == want
    grid = Scenario.from_dict({"target": {"xg": 60.0}, "formation": {"head_x": 0.0,
                                                                     "center_y": 0.0}})
    monkeypatch.chdir(tmp_path / "forms")
    sc = grid.with_overrides({"formation.shape": "file", "formation.path": "f.csv"})
    assert sc.formation.path == want
    out = tmp_path / "run"
    assert main(["run", "s.toml", "--set", 'formation.path="./f.csv"', "--out", str(out),
                 "--quiet"]) == 0
    assert json.loads((out / "manifest.json").read_text())["scenario"]["formation"]["path"] \
        == want
    sweep = tmp_path / "forms" / "sw.toml"
    sweep.write_text('base = "s.toml"\n[axes]\n"formation.path" = ["f.csv", "g.csv"]\n')
    write_csv(tmp_path / "forms" / "g.csv", MOVED, SQUARE_EDGES)
    monkeypatch.chdir(tmp_path / "elsewhere")
    cases = load_sweep(sweep).cases
    assert [c.scenario["formation"]["path"] for c in cases] == [want, str(
        (tmp_path / "forms" / "g.csv").resolve())]
    monkeypatch.chdir(tmp_path)
    assert load_run(out).scenario.formation.path == want


# ------------------------------------- 7: shape fields at their defaults
def test_sweeps_show_the_value_a_case_used_at_a_fields_default(tmp_path):
    """A sweep over formation.half_angle [30, 45, 60] of a wedge and one over
    formation.shape [wedge, grid]: results.csv / summary.md take the value of
    each case (45, grid), not a blank (to_dict leaves defaults out)."""
    from colswarm.experiments.sweep import _dotted, load_sweep

    base = tmp_path / "w.toml"
    base.write_text('[formation]\nshape = "wedge"\nranks = 4\nhead_x = 0.0\ncenter_y = 0.0\n'
                    '[target]\nxg = 60.0\n[run]\nsteps = 3\n')
    (tmp_path / "a.toml").write_text('base = "w.toml"\npatterns = ["e"]\n'
                                     '[axes]\n"formation.half_angle" = [30.0, 45.0, 60.0]\n')
    sw = load_sweep(tmp_path / "a.toml")
    assert [_dotted(c.scenario, "formation.half_angle") for c in sw.cases] == [30.0, 45.0, 60.0]
    (tmp_path / "b.toml").write_text('base = "w.toml"\npatterns = ["e"]\n'
                                     '[axes]\n"formation.shape" = ["wedge", "grid"]\n')
    sw = load_sweep(tmp_path / "b.toml")
    assert [_dotted(c.scenario, "formation.shape") for c in sw.cases] == ["wedge", "grid"]
    assert _dotted(sw.cases[0].scenario, "noise.seed") == 0          # an optional section
    assert _dotted(sw.cases[0].scenario, "obstacles.3.ko") == ""     # no such obstacle


def test_plot_labels_give_the_value_a_run_used_and_skip_fields_its_shape_ignores():
    """plot --overlay of wedges at 30 and 45 degrees: 'half_angle = 45', not
    None; a wedge against a grid: the shape, without the grid's files for the
    wedge."""
    from colswarm.viz.plots import run_labels

    runs = [Simulation(shape_scenario("wedge", ranks=4, half_angle=h)).run(steps=2)
            for h in (30.0, 45.0)]
    labels = run_labels(runs)
    assert labels[1].endswith("formation.half_angle = 45"), labels
    grid = Simulation(shape_scenario("grid", ranks=3, files=3)).run(steps=2)
    labels = run_labels([grid, runs[0]])
    assert "formation.shape = grid" in labels[0] and "formation.shape = wedge" in labels[1]
    assert "files" not in labels[1] and "half_angle" not in labels[0], labels


# ---------------------------------------- 10, 11, 12: fields and degenerate shapes
WEDGE_FILE = ('[formation]\nshape = "wedge"\nranks = 4\nhead_x = 0.0\ncenter_y = 0.0\n{extra}'
              '[target]\nxg = 60.0\n[run]\nsteps = 3\n')


@pytest.mark.parametrize("how", ["file", "set-default", "set-other"])
def test_a_field_the_shape_ignores_is_refused_when_given(tmp_path, capsys, how):
    """formation.files given for a wedge (in the file at its default, or by
    --set) is refused, one line naming it; it was ignored, yet changed the
    content key."""
    s = tmp_path / "w.toml"
    s.write_text(WEDGE_FILE.format(extra="files = 100\n" if how == "file" else ""))
    extra = [] if how == "file" else ["--set", "formation.files=" +
                                      ("100" if how == "set-default" else "3")]
    out = tmp_path / "run"
    assert main(["run", str(s), "--out", str(out), "--quiet", *extra]) == 2
    err = one_error_line(capsys)
    assert "formation.files: only for shape 'grid' or 'hex', but shape is 'wedge'" in err, err
    assert not out.exists()


def test_a_sweep_case_that_is_not_a_scenario_is_named(tmp_path):
    """A base wedge with half_angle = 30 swept over formation.shape [wedge,
    grid]: the error names the grid case (the whole sweep is refused)."""
    from colswarm.config import ScenarioError
    from colswarm.experiments.sweep import load_sweep

    (tmp_path / "w.toml").write_text(WEDGE_FILE.format(extra="half_angle = 30.0\n"))
    (tmp_path / "sw.toml").write_text('base = "w.toml"\npatterns = ["e"]\n'
                                      '[axes]\n"formation.shape" = ["wedge", "grid"]\n')
    with pytest.raises(ScenarioError, match=r"case e__formation.shape=_grid_: "
                                            r"formation.half_angle: only for shape 'wedge'"):
        load_sweep(tmp_path / "sw.toml")


@pytest.mark.parametrize("field, value", [("half_angle", "pi/3"), ("angle", "PI / 4")])
def test_degree_fields_refuse_expressions_of_pi(field, value):
    """half_angle and angle are degrees: "pi/3" (1.047 degrees) is refused,
    saying degrees; a plain expression of degrees still works."""
    from colswarm.config import ScenarioError
    from tests.helpers import small_scenario

    shape, extra = ("wedge", {"ranks": 4}) if field == "half_angle" else ("line", {"count": 4})
    sc = small_scenario(formation={"shape": shape, **extra})
    with pytest.raises(ScenarioError, match=rf"formation.{field}: must be a finite number of "
                                            r"degrees .*pi is for radians"):
        sc.with_overrides({f"formation.{field}": value})
    assert getattr(sc.with_overrides({f"formation.{field}": "120/2"}).formation, field) == 60.0


@pytest.mark.parametrize("formation, needles", [
    ({"shape": "line", "count": 1}, ["formation.count", ">= 2"]),
    ({"shape": "wedge", "ranks": 1}, ["formation.ranks", "has no edge"]),
    ({"shape": "hex", "ranks": 1, "files": 1}, ["formation.files", "has no edge"]),
    ({"shape": "line", "count": 2_000_000}, ["formation.count: count must be <= 1000000"]),
    ({"shape": "wedge", "ranks": 600_000}, ["formation.ranks: 2 ranks - 1 must be <= 1000000"]),
])
def test_degenerate_and_huge_shapes_name_their_field(formation, needles):
    """One robot without an edge (as a formation file of one robot is
    refused), and too many robots: the field, not 'formation:'."""
    from colswarm.config import Scenario, ScenarioError

    data = {"formation": {"head_x": 0.0, "center_y": 0.0, **formation}, "target": {"xg": 60.0}}
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict(data)
    for n in needles:
        assert n in str(e.value), str(e.value)


def test_a_run_too_big_for_memory_is_refused_before_the_world_is_built(tmp_path, monkeypatch,
                                                                        capsys):
    """The memory check needs only the scenario: it comes before Simulation
    (which took 105-113 s to build 1e6 robots before the refusal)."""
    from colswarm import simulate

    monkeypatch.setattr(simulate, "available_memory", lambda: 1000)

    def no_world(*a, **kw):
        raise AssertionError("the world was built before the memory check")

    monkeypatch.setattr(simulate.Simulation, "__init__", no_world)
    s = tmp_path / "w.toml"
    s.write_text(WEDGE_FILE.format(extra=""))
    assert main(["run", str(s), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    assert "run.steps: the run would keep about" in one_error_line(capsys)


# ------------------------------------------------- 8: plots of two shapes
@pytest.mark.integration  # figures of two whole runs
def test_plots_of_two_shapes_keep_their_axes_and_say_leaders(tmp_path):
    """A hex against a wedge: long labels wrapped (no 'constrained_layout
    not applied' warning, axes not squashed), Fig. 10 about the leaders
    rather than a grid's head rank / rank 0; a grid keeps the paper's words."""
    import warnings

    from colswarm.viz.plots import figures

    runs = [Simulation(shape_scenario("hex", ranks=3, files=3, jitter=0.01)).run(steps=3),
            Simulation(shape_scenario("wedge", ranks=30, half_angle=50.0)).run(steps=4)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figs = figures(runs)
        for name, fig in figs.items():
            fig.savefig(tmp_path / f"{name}.png", dpi=60)
    fig10 = figs["fig10_head_x"]
    assert fig10._suptitle.get_text() == "Position of the leaders"
    assert {ax.get_ylabel() for ax in fig10.axes} == {"x of the leaders [d]"}
    grid = Simulation(shape_scenario("grid", ranks=3, files=3)).run(steps=2)
    fig10 = figures([grid])["fig10_head_x"]
    assert fig10._suptitle.get_text() == "Position of the head rank"
    assert fig10.axes[0].get_ylabel() == "x of rank 0 [d]"

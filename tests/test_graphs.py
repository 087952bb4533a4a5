"""Formations as graphs (colswarm.scene.formation, kernels.graph): the grid's runs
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
from colswarm.scene.formation import Grid, hex_lattice, line, wedge
from colswarm.simulate import initial_positions
from tests.helpers import SMALL_SCENE, small_scenario

GOLDEN = Path(__file__).resolve().parent / "data" / "grid_golden"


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
        "from tests.test_graphs import _make_module, GOLDEN; make = _make_module(); "
        "from colswarm.cli import main; "
        "print(json.dumps({c: make.run_case(c, Path(sys.argv[2]) / c, cli=main) "
        "for c in make.CASES}))")
    root = Path(__file__).resolve().parents[1]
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

    from .test_stability import fd_jacobian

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
        text = (Path(__file__).resolve().parents[1] / "scenarios" / f"{name}.toml").read_text()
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

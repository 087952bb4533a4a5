"""Your own laws (colswarm.laws.user): a weight law or an obstacle potential in
a file of one's own, named as control.weight / control.potential =
"file.py:function".

The reference for every equivalence here is the built-in law of the same
equation (its compiled kernel), never the user code under test."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from colswarm import Simulation, load_scenario
from colswarm.config import Scenario, ScenarioError
from colswarm.controller import Controller
from colswarm.laws import user
from colswarm.records import law_hashes, run_key
from colswarm.stability import linearise

ROOT = Path(__file__).resolve().parents[2]
OWN = ROOT / "scenarios" / "own_laws.py"

#: the paper's (20) written as a user law (it asks for ``detecting``)
PAPER_20 = '''
import numpy as np

def paper_20(dist, *, d, rho, sigma, detecting):
    ratio = d / np.maximum(dist, 1e-12)
    a = np.where(dist <= rho, ratio, 0.0)
    return np.where(detecting & (ratio < sigma), 0.0, a)
'''

#: (22) returning V alone (its gradient by central differences), and its Hessian
V_ONLY = '''
import numpy as np

def gauss(dx, dy, *, ko, sigma_o, ah):
    return ko * ah * np.exp(-(dx * dx + dy * dy) / sigma_o)

def gauss_hessian(dx, dy, *, ko, sigma_o, ah):
    g = ko * ah * np.exp(-(dx * dx + dy * dy) / sigma_o)
    return (g * (4 * dx * dx / sigma_o**2 - 2 / sigma_o), g * 4 * dx * dy / sigma_o**2,
            g * (4 * dy * dy / sigma_o**2 - 2 / sigma_o))
'''


def scene(steps: int = 160, **over: object) -> Scenario:
    """The stability scene, small, run until the swarm is well into the obstacle."""
    sc = load_scenario(ROOT / "scenarios" / "stability.toml").resized(8, 8)
    return sc.with_overrides({"run.steps": steps, "control.pattern": "d",
                              "control.potential": "circular", **over})


def own(name: str) -> str:
    return f"{OWN}:{name}"


def write(tmp_path: Path, text: str, name: str = "mylaws.py") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def run(sc: Scenario, **kw: object):
    with Simulation(sc) as sim:
        return sim.run(**kw)


# ------------------------------------------------------------ the equivalences
@pytest.mark.parametrize("contacts", ["detect", "resolve"])
def test_the_papers_21_and_22_as_user_laws_give_the_builtin_run(contacts):
    """(21) and (22) written as user functions: the built-in trajectories to
    1e-12 and the built-in spectral radius to 1e-8 (the Hessian of the user
    potential by finite differences of its gradient)."""
    base = scene(**{"run.contacts": contacts})
    mine = base.with_overrides({"control.weight": own("paper_21"),
                                "control.potential": own("paper_22")})
    r0 = run(base, stability_every=5)
    r1 = run(mine, stability_every=5)
    assert r0.status == r1.status == "complete"
    # the swarm met the obstacle: some robot felt it
    assert r0.column("near_obstacle").max() > 0
    np.testing.assert_allclose(r1.positions, r0.positions, rtol=0, atol=1e-12)
    rho0, rho1 = r0.stability[:, 1], r1.stability[:, 1]
    np.testing.assert_allclose(rho1, rho0, rtol=0, atol=1e-8)
    assert np.max(rho0) > 1.0 + 1e-6  # the obstacle's Hessian decides some steps


def test_the_papers_20_as_a_user_law_gets_detecting_per_directed_edge(tmp_path):
    """(20) depends on whether robot i of each directed edge detects an obstacle;
    as a user law asking for ``detecting`` it gives pattern (c)'s run (a_ij !=
    a_ji: the non-symmetric analysis)."""
    path = write(tmp_path, PAPER_20)
    base = scene(**{"control.pattern": "c", "control.sigma": 1.02})  # disconnects near d
    mine = base.with_overrides({"control.weight": f"{path}:paper_20"})
    r0, r1 = run(base, stability_every=10), run(mine, stability_every=10)
    np.testing.assert_allclose(r1.positions, r0.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r1.stability[:, 1], r0.stability[:, 1], rtol=0, atol=1e-8)
    assert not r0.stability[:, 3].all()  # some step was non-symmetric: detection mattered


def test_a_user_law_on_a_general_graph_and_on_polygon_cores():
    """The general graph kernels (a wedge) and segment/polygon cores (the face
    projection of the gradient and of the Hessian) with the user (21), (22)."""
    sc = load_scenario(ROOT / "scenarios" / "polygons.toml")
    sc = sc.resized(6, 6).with_overrides({"run.steps": 150, "control.pattern": "d",
                                          "control.potential": "circular"})
    mine = sc.with_overrides({"control.weight": own("paper_21"),
                              "control.potential": own("paper_22")})
    r0, r1 = run(sc, stability_every=10), run(mine, stability_every=10)
    assert r0.column("near_obstacle").max() > 0
    np.testing.assert_allclose(r1.positions, r0.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r1.stability[:, 1], r0.stability[:, 1], rtol=0, atol=1e-8)
    wedge = load_scenario(ROOT / "scenarios" / "wedge.toml").with_overrides(
        {"run.steps": 40, "control.pattern": "d", "control.potential": "circular"})
    w1 = wedge.with_overrides({"control.weight": own("paper_21")})
    np.testing.assert_allclose(run(w1).positions, run(wedge).positions, rtol=0, atol=1e-12)


def test_the_plain_controller_agrees_with_the_compiled_one_on_user_laws():
    sc = scene().with_overrides({"control.weight": own("smooth"),
                                 "control.potential": own("cauchy"), "control.params": {"tail": 1.5}})
    rng = np.random.default_rng(1)
    p = sc.graph.reference + np.array([35.0, 0.0]) + rng.normal(0, 0.05, (sc.n_robots, 2))
    fast, plain = Controller(sc, sc.laws()), Controller(sc, sc.laws(), plain=True)
    (cf, gf), (cp, gp) = fast(p), plain(p)
    assert gf.detecting.any()
    for t in ("uf", "ug", "uc", "uo"):
        np.testing.assert_allclose(getattr(cf, t), getattr(cp, t), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(gf.weights, gp.weights)


def test_a_potential_returning_v_alone_and_an_explicit_hessian(tmp_path):
    """V alone: the gradient by central differences (documented accuracy:
    about 1e-9 relative here); the Hessian from the optional Hessian function
    gives the built-in analysis to 1e-8, and finite differences of V to 1e-6."""
    path = write(tmp_path, V_ONLY)
    base = scene(steps=120)
    mine = base.with_overrides({"control.weight": "21", "control.potential": f"{path}:gauss"})
    p = base.graph.reference + np.array([36.0, 0.3])
    c0, g0 = Controller(base, base.laws())(p)
    c1, g1 = Controller(mine, mine.laws())(p)
    assert np.abs(c0.uo).max() > 1e-3
    np.testing.assert_allclose(c1.uo, c0.uo, rtol=0, atol=1e-8 * np.abs(c0.uo).max())
    exact = mine.with_overrides({"control.potential_hessian": f"{path}:gauss_hessian"})
    ctrl0, ctrl1, ctrl2 = (Controller(s, s.laws()) for s in (base, exact, mine))
    A0 = linearise(ctrl0, p, g0).A
    A1 = linearise(ctrl1, p, ctrl1(p)[1]).A
    A2 = linearise(ctrl2, p, g1).A
    assert abs(A0 - A1).max() < 1e-10
    assert 1e-12 < abs(A0 - A2).max() < 1e-6  # differences: close, not exact


def test_a_numba_compiled_law_runs_as_it_is(tmp_path):
    pytest.importorskip("numba")
    path = write(tmp_path, """
        import numba
        import numpy as np

        @numba.njit(cache=False)
        def fast_21(dist, *, d):
            out = np.empty_like(dist)
            for e in range(len(dist)):
                out[e] = np.exp(-abs(dist[e] - d))
            return out
    """)
    base = scene(steps=40)
    mine = base.with_overrides({"control.weight": f"{path}:fast_21"})
    np.testing.assert_allclose(run(mine).positions, run(base).positions, rtol=0, atol=1e-12)


# ------------------------------------------------------------ what a law receives
def test_a_law_receives_only_what_its_signature_names_and_its_params(tmp_path):
    path = write(tmp_path, """
        import numpy as np
        SEEN = []

        def w(dist, *, d, src, dst, rel, gain):
            SEEN.append({"n": len(dist), "d": d, "src": src, "dst": dst, "rel": rel, "gain": gain})
            return np.full(len(dist), gain)

        def anything(dist, **kw):
            SEEN.append(sorted(kw))
            return np.ones(len(dist))
    """)
    sc = scene(steps=1).with_overrides({"control.weight": f"{path}:w",
                                        "control.params": {"gain": 0.5}})
    ctrl = Controller(sc, sc.laws())
    p = sc.graph.reference.copy()
    _, geom = ctrl(p)
    mod = next(m for (f, _), m in user._modules.items() if f == str(path))
    seen = mod.SEEN[-1]
    src, dst = sc.graph.edges
    assert seen["n"] == len(src) == 2 * len(sc.graph.links) and seen["d"] == sc.graph.spacing
    np.testing.assert_array_equal(seen["src"], src)
    np.testing.assert_array_equal(seen["rel"], p[src] - p[dst])
    assert seen["gain"] == 0.5 and np.all(geom.weights == 0.5)
    with pytest.raises(ValueError):  # read-only: a law cannot change the graph
        seen["src"][0] = 3
    sc2 = scene(steps=1).with_overrides({"control.weight": f"{path}:anything"})
    Controller(sc2, sc2.laws())(p)
    assert mod.SEEN[-1] == sorted(user.WEIGHT_CONTEXT)


def test_the_potential_is_called_on_the_detected_pairs_only(tmp_path):
    path = write(tmp_path, """
        import numpy as np
        SEEN = []

        def v(dx, dy, *, robot, obstacle, ah, theta, dist, r, D, R):
            SEEN.append(dict(robot=robot, obstacle=obstacle, ah=ah, theta=theta, dist=dist,
                             r=r, D=D, R=R, dx=dx, dy=dy))
            return np.zeros(len(dx)), np.zeros(len(dx)), np.zeros(len(dx))
    """)
    sc = scene(steps=1).with_overrides({"control.potential": f"{path}:v"})
    ctrl = Controller(sc, sc.laws())
    p = sc.graph.reference + np.array([33.0, 0.0])
    c, geom = ctrl(p)
    mod = next(m for (f, _), m in user._modules.items() if f == str(path))
    seen = mod.SEEN[-1]
    rows, cols = np.nonzero(geom.detected)
    assert 0 < len(rows) < sc.n_robots
    np.testing.assert_array_equal(seen["robot"], rows)
    np.testing.assert_array_equal(seen["obstacle"], cols)
    np.testing.assert_array_equal(seen["dx"], p[rows, 0] - sc.obstacles[0].x)
    np.testing.assert_allclose(seen["dist"], np.hypot(seen["dx"], seen["dy"]), rtol=1e-15)
    assert np.all(seen["ah"] == 1.0) and seen["D"] == sc.control.D and seen["r"] == 0.1
    assert np.all((seen["theta"] >= 0) & (seen["theta"] <= np.pi))
    assert not c.uo.any()


# ------------------------------------------------------------ bad laws
@pytest.mark.parametrize("text, ref, message", [
    ("", "nope.py:w", "no such file"),
    ("def w(:\n", "mylaws.py:w", "importing .* failed: SyntaxError"),
    ("import nonesuch_module_xyz\n", "mylaws.py:w", "ModuleNotFoundError"),
    ("def other(dist, *, d):\n    return dist\n", "mylaws.py:w", "defines no 'w' .*other"),
    ("w = 3\n", "mylaws.py:w", "is a int, not a function"),
    ("def w(*, d):\n    return d\n", "mylaws.py:w", "must take dist first"),
    ("def w(dist, *, gain):\n    return dist\n", "mylaws.py:w", "'gain' is neither"),
    ("def w(dist, d, /):\n    return dist\n", "mylaws.py:w", "positional-only"),
])
def test_a_law_that_cannot_be_had_is_one_line_before_the_run(tmp_path, text, ref, message):
    write(tmp_path, text)
    (tmp_path / "s.toml").write_text(f'[control]\nweight = "{ref}"\n')
    sc = load_scenario(tmp_path / "s.toml")  # the reference is read, not imported, here
    with pytest.raises(ScenarioError, match=message) as e:
        Simulation(sc)
    assert "\n" not in str(e.value) and ref.split(":")[0] in str(e.value)


@pytest.mark.parametrize("body, message", [
    ("return np.ones(3)", r"returned shape \(3,\) for the weights, expected \(\d+,\)"),
    ("return dist.astype(str)", "returned dtype <U32"),
    ("return (dist + 1j)", "returned dtype complex128"),
    ("return float(d)", "returned float for the weights"),
    ("out = np.ones_like(dist); out[4] = np.inf; return out", "1 non-finite value .*index 4"),
    ("return 1 / 0", "raised ZeroDivisionError: division by zero"),
])
def test_a_law_that_fails_at_the_start_is_one_line_before_the_run(tmp_path, body, message):
    """A return that cannot be used, or an exception, at the start positions:
    the Simulation evaluates the user's laws there once when it is built, so
    it is a ScenarioError before the run (nothing recorded, nothing written)."""
    path = write(tmp_path, f"import numpy as np\n\ndef w(dist, *, d):\n    {body}\n")
    sc = scene(steps=20).with_overrides({"control.weight": f"{path}:w"})
    with pytest.raises(ScenarioError) as e:
        Simulation(sc)
    text = str(e.value)
    assert "\n" not in text and text.startswith(f"{path}:w: ")
    assert text.endswith("(at the start positions, before the run)")
    assert __import__("re").search(message, text), text


def test_the_cli_says_a_failing_law_in_one_line_and_writes_nothing(tmp_path, capsys):
    from colswarm.cli import main

    write(tmp_path, "import numpy as np\n\ndef w(dist, *, d):\n    return np.ones(3)\n")
    (tmp_path / "s.toml").write_text('[formation]\nranks = 3\nfiles = 3\n[control]\n'
                                     'weight = "mylaws.py:w"\n')
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "returned shape (3,) for the weights" in err, err
    assert not out.exists()
    # --debug adds the law's own traceback (here: an exception it raised)
    write(tmp_path, "def w(dist, *, d):\n    return dist + 1 // 0\n")
    assert main(["--debug", "run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines()[0].endswith("(at the start positions, before the run)")
    assert "Traceback" in err and 'mylaws.py", line 2, in w' in err and not out.exists()


def test_a_law_failing_mid_run_keeps_the_records_and_says_the_step(tmp_path):
    path = write(tmp_path, """
        import numpy as np
        CALLS = [0]

        def w(dist, *, d):
            CALLS[0] += 1
            if CALLS[0] > 13:  # the first call: the check at the start positions
                raise RuntimeError("tired")
            return np.exp(-np.abs(dist - d))
    """)
    sc = scene(steps=40).with_overrides({"control.weight": f"{path}:w"})
    r = run(sc)
    assert r.status == "failed" and r.message.endswith("raised RuntimeError: tired (at step 12)")
    assert r.steps_done == 11  # states 0 .. 11 recorded
    assert f'File "{path}"' in r.detail and r.detail.rstrip().endswith("RuntimeError: tired")
    assert "colswarm" not in r.detail  # the law's own frames only


def test_params_are_checked(tmp_path):
    path = write(tmp_path, "def w(dist, *, gain):\n    return dist * gain\n")
    ok = scene().with_overrides({"control.weight": f"{path}:w", "control.params": {"gain": 2}})
    assert ok.control.params == {"gain": 2.0}
    for params, message in (({"gain": float("nan")}, "control.params.gain: must be a finite"),
                            ({"gain": True}, "control.params.gain: must be a finite number"),
                            ({"gain": "x"}, "control.params.gain: must be a finite number"),
                            ({"d": 1.0}, "control.params.d: the laws receive 'd' already"),
                            ({"class": 1.0}, "not a name")):
        with pytest.raises(ScenarioError, match=message):
            scene().with_overrides({"control.weight": f"{path}:w", "control.params": params})
    extra = ok.with_overrides({"control.params.typo": 1.0})
    with pytest.raises(ScenarioError, match="control.params.typo: no law in force takes it"):
        extra.check_model()
    with pytest.raises(ScenarioError, match="control.potential_hessian: only for your own"):
        scene().with_overrides({"control.potential_hessian": f"{path}:w"})


def test_sweep_and_tune_fields_reach_the_params(tmp_path):
    """control.params.NAME as a dotted field (what sweep axes and tune
    parameters set) changes the run."""
    sc = scene(steps=140).with_overrides({"control.potential": own("cauchy"),
                                         "control.params": {"tail": 1.0}})
    sc2 = sc.with_overrides({"control.params.tail": 2.0})
    assert sc2.control.params == {"tail": 2.0} and sc.control.params == {"tail": 1.0}
    assert run_key(sc) != run_key(sc2)
    assert not np.array_equal(run(sc).positions, run(sc2).positions)


# ------------------------------------------------------------ reproducibility
def test_the_content_key_and_the_manifest_see_a_changed_law_file(tmp_path):
    path = write(tmp_path, "import numpy as np\n\ndef w(dist, *, d):\n    return np.exp(-abs(dist - d))\n")
    sc = scene().with_overrides({"control.weight": f"{path}:w"})
    key, hashes = run_key(sc), law_hashes(sc)
    assert hashes["weight"]["file_sha256"] and run_key(sc) == key  # stable while unchanged
    path.write_text(path.read_text() + "\n# a comment\n")  # the file, not the function
    assert run_key(sc) != key and law_hashes(sc)["weight"]["source_sha256"] == \
        hashes["weight"]["source_sha256"]
    rec = sc.user_laws()["weight"]
    assert rec["file"] == str(path) and rec["source"].startswith("def w(dist, *, d):")
    assert law_hashes(scene()) == {}


def test_the_cli_refuses_to_resume_or_reuse_across_a_changed_law(tmp_path):
    from colswarm.cli import main

    path = write(tmp_path, "import numpy as np\n\ndef w(dist, *, d):\n    return np.exp(-abs(dist - d))\n")
    (tmp_path / "s.toml").write_text(textwrap.dedent("""
        [formation]
        ranks = 4
        files = 4
        [control]
        pattern = "d"
        weight = "mylaws.py:w"
        [run]
        steps = 30
    """))
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet",
                 "--checkpoint-every", "10"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["laws"]["user"]["weight"]["file"] == str(path)
    assert man["laws"]["user"]["weight"]["file_sha256"] == law_hashes(
        load_scenario(tmp_path / "s.toml"))["weight"]["file_sha256"]
    from colswarm.records import reusable

    assert reusable(out, run_key(load_scenario(tmp_path / "s.toml")))[0]
    path.write_text(path.read_text().replace("abs(dist - d)", "abs(dist - d) * 2"))
    assert not reusable(out, run_key(load_scenario(tmp_path / "s.toml")))[0]


def test_the_compare_plan_runs_the_papers_laws_beside_the_scenes_own(tmp_path):
    from colswarm.experiments.compare import plan

    cmp = plan([ROOT / "scenarios" / "own_laws.toml"], ["a", "e", "own"])
    by = {c.pattern: Scenario.from_dict(c.scenario) for c in cmp.cases}
    assert by["a"].laws().weight == "7" and by["a"].control.params is None
    assert by["e"].laws().potential == "elliptic"
    assert by["own"].laws().user and by["own"].control.params == {"tail": 1.0}
    assert by["own"].laws().weight == own("smooth")


def test_tune_writes_a_best_scenario_with_params_that_reads_back():
    from colswarm.experiments.tune import scenario_toml

    sc = load_scenario(ROOT / "scenarios" / "own_laws.toml").with_overrides(
        {"control.params.tail": 2.5})
    text = scenario_toml(sc, "best")
    back = Scenario.from_dict(__import__("tomllib").loads(text))
    assert back.control.params == {"tail": 2.5} and back.laws() == sc.laws()
    assert run_key(back) == run_key(sc)


def test_the_user_law_bench_runs_every_variant():
    from colswarm.bench import USER_LAW_VARIANTS, bench_user_laws

    rows = bench_user_laws(None, 16, 2, "detect", rounds=1)
    assert [r["label"] for r in rows] == [label for label, _ in USER_LAW_VARIANTS]
    assert rows[0]["ratio"] == 1.0 and all(r["steps_per_s"] > 0 for r in rows)


# ------------------------------------------------------------ the tools show it
def test_the_video_line_the_underlay_and_the_inspector_show_a_user_law():
    from colswarm.viz.render import FrameRenderer, VideoOptions
    from colswarm.viz.underlay import obstacle_field
    from colswarm.viz.viewer import inspect

    mine = load_scenario(ROOT / "scenarios" / "own_laws.toml").resized(6, 6)
    text = FrameRenderer(mine, "x", VideoOptions(size=(320, 240)),
                         (0.0, 60.0, -20.0, 20.0)).parameters_text()
    assert "weights own_laws.py:smooth" in text and "potential own_laws.py:cauchy" in text
    assert "tail = 1" in text and "theta_s" not in text
    # the underlay of the user (22) is the built-in circular one's (pattern (d) laws)
    data = mine.with_overrides({"control.weight": "21", "control.potential": "circular"}).to_dict()
    del data["control"]["params"]
    base = Scenario.from_dict(data)
    paper = base.with_overrides({"control.potential": own("paper_22")})
    xs, ys = np.meshgrid(np.linspace(125, 155, 31), np.linspace(175, 205, 31))
    V0, V1 = obstacle_field(base, xs, ys), obstacle_field(paper, xs, ys)
    assert V0.max() > 100
    np.testing.assert_allclose(V1, V0, rtol=1e-13, atol=1e-12)
    at = np.array([132.0, 191.0])
    np.testing.assert_allclose(obstacle_field(paper, xs, ys, at), obstacle_field(base, xs, ys, at),
                               rtol=1e-13, atol=1e-12)
    # the inspector: V and the gradient the law gives, at a robot that detects the obstacle
    ctrl = Controller(mine, mine.laws())
    p = mine.graph.reference + np.array([36.0, 0.0])
    control, geom = ctrl(p)
    i = int(np.nonzero(geom.detecting)[0][0])
    ins = inspect(ctrl, control, geom, i, p)
    o = ins.obstacles[0]
    dx, dy = p[i] - (mine.obstacles[0].x, mine.obstacles[0].y)
    fn = ctrl.potential.function
    V, gx, gy = fn(np.array([dx]), np.array([dy]), ko=6000.0, sigma_o=2.75, ah=1.0, tail=1.0)
    assert o["ah"] == 1.0 and o["V"] == pytest.approx(V[0], rel=1e-15)
    assert (o["dV/dx"], o["dV/dy"]) == pytest.approx((gx[0], gy[0]), rel=1e-15)
    np.testing.assert_allclose(ins.terms["uo"], -mine.control.alpha * np.array([gx[0], gy[0]]),
                               rtol=1e-15)


def test_simulation_set_changes_a_user_laws_param_between_steps():
    sc = scene(steps=140).with_overrides({"control.potential": own("cauchy"),
                                          "control.params": {"tail": 1.0}})
    with Simulation(sc) as sim:
        list(sim.steps(100))
        sim.set("control.params.tail", 3.0)
        list(sim.steps(40))
        r = sim.result()
    assert r.changes == [{"step": 100, "key": "control.params.tail", "value": 3.0}]
    assert not np.array_equal(r.positions[-1], run(sc).positions[-1])


def test_resume_refuses_a_changed_law_file(tmp_path, monkeypatch, capsys):
    """A run stopped after its first checkpoints, its law file changed, then
    --resume: refused in one line naming control.weight, the folder left as it
    was; the file restored, the resume runs to the end."""
    import itertools

    from colswarm import load_run
    from colswarm.cli import main

    text = "import numpy as np\n\ndef w(dist, *, d):\n    return np.exp(-abs(dist - d))\n"
    path = write(tmp_path, text)
    (tmp_path / "s.toml").write_text('[formation]\nranks = 4\nfiles = 4\n[control]\n'
                                     'weight = "mylaws.py:w"\n[run]\nsteps = 30\n')
    out = tmp_path / "run"
    real = Simulation.run

    def cut(self, *a, **kw):
        calls = itertools.count()
        kw["stop"] = lambda: next(calls) >= 12
        return real(self, *a, **kw)

    monkeypatch.setattr(Simulation, "run", cut)
    main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--checkpoint-every", "4",
          "--quiet"])
    monkeypatch.setattr(Simulation, "run", real)
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    capsys.readouterr()
    path.write_text(text.replace("abs(dist - d)", "2 * abs(dist - d)"))
    assert main(["run", "--resume", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "control.weight: your law changed" in err, err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    path.write_text(text)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert load_run(out).status == "complete"


def test_a_sweep_file_varies_a_param_of_a_user_law(tmp_path):
    from colswarm.experiments.sweep import load_sweep

    (tmp_path / "sweep.toml").write_text(textwrap.dedent(f"""
        name = "tails"
        base = "{ROOT / 'scenarios' / 'own_laws.toml'}"
        [overrides]
        "formation.ranks" = 4
        "formation.files" = 4
        [axes]
        "control.params.tail" = [0.5, 2.0]
    """))
    sweep = load_sweep(tmp_path / "sweep.toml")
    tails = sorted(Scenario.from_dict(c.scenario).control.params["tail"] for c in sweep.cases)
    assert tails == [0.5, 2.0]
    assert len({run_key(Scenario.from_dict(c.scenario)) for c in sweep.cases}) == 2


def test_only_the_named_file_is_imported(tmp_path):
    """The law file's folder is not put on sys.path: a sibling module it
    imports is not found (nothing is imported from a path the scenario does
    not name), and importing it changes no sys.path."""
    import sys

    write(tmp_path, "VALUE = 1\n", "helper_mod_xyz.py")
    path = write(tmp_path, "import helper_mod_xyz\n\ndef w(dist, *, d):\n    return dist\n")
    before = list(sys.path)
    with pytest.raises(user.LawError, match="ModuleNotFoundError: No module named "
                                            "'helper_mod_xyz'"):
        user.load_weight(f"{path}:w")
    assert sys.path == before and "helper_mod_xyz" not in sys.modules


# ------------------------------------------------------------ found by review
def test_a_law_may_return_a_read_only_or_strided_array(tmp_path):
    """A read-only view crashed the compiled formation kernel (numba refused to
    write into it); the weights are now always a C-contiguous copy."""
    path = write(tmp_path, """
        import numpy as np

        def ro(dist, *, d):
            return np.broadcast_to(np.exp(-1.0), dist.shape)

        def strided(dist, *, d):
            return np.repeat(np.exp(-np.abs(dist - d)), 2)[::2]
    """)
    base = scene(steps=20)
    for name in ("ro", "strided"):
        r = run(base.with_overrides({"control.weight": f"{path}:{name}"}))
        assert r.status == "complete", r.message
    np.testing.assert_allclose(run(base.with_overrides({"control.weight": f"{path}:strided"}))
                               .positions, run(base).positions, rtol=0, atol=1e-12)


def test_a_law_cannot_change_what_it_is_given(tmp_path):
    path = write(tmp_path, """
        def w(dist, *, d):
            dist -= d
            return dist
    """)
    with pytest.raises(ScenarioError, match="w: raised ValueError: output array is read-only"):
        Simulation(scene(steps=5).with_overrides({"control.weight": f"{path}:w"}))


def test_a_v_only_potential_written_in_the_frozen_dist_is_refused(tmp_path):
    """dist (like theta) is frozen at p[k]: a V written in it has a zero gradient
    by differences, so it would push no robot; it is an error, not a silent 0."""
    path = write(tmp_path, """
        import numpy as np

        def v(dx, dy, *, ko, sigma_o, dist):
            return ko * np.exp(-dist * dist / sigma_o)
    """)
    r = run(scene(steps=160).with_overrides({"control.potential": f"{path}:v"}))
    assert r.status == "failed" and "does not change with dx, dy" in r.message, r.message


def test_the_hessian_on_a_face_matches_the_builtin_one_at_zero_distance():
    """A robot exactly on a segment's core (r = 0): the built-in Hessian is
    projected on the face normal there too; the user one was not."""
    sc = load_scenario(ROOT / "scenarios" / "polygons.toml").resized(3, 3).with_overrides(
        {"control.pattern": "d", "control.potential": "circular"})
    wall = {"x": 110.0, "y": 190.0, "radius": 0.5, "ko": 100.0, "sigma_o": 1.5,
            "shape": "segment", "vertices": [[-5.0, 0.0], [5.0, 0.0]]}
    data = sc.to_dict()
    data["obstacles"] = [wall]
    data.pop("forest", None)
    base = Scenario.from_dict(data)
    mine = base.with_overrides({"control.potential": own("paper_22")})
    p = base.graph.reference - base.graph.reference[4] + np.array([110.0, 190.0])  # robot 4 on it
    c0, c1 = Controller(base, base.laws()), Controller(mine, mine.laws())
    g0, g1 = c0(p)[1], c1(p)[1]
    assert g0.detecting[4] and g0.obstacle_face[4, 0] and g0.obstacle_dist[4, 0] == 0.0
    A0, A1 = linearise(c0, p, g0).A.toarray(), linearise(c1, p, g1).A.toarray()
    np.testing.assert_allclose(A1, A0, rtol=0, atol=1e-9)


def test_plot_labels_name_the_user_laws_not_their_paths():
    from colswarm.viz.plots import run_labels

    base = scene(steps=2)
    mine = base.with_overrides({"control.potential": own("cauchy"),
                                "control.params": {"tail": 2.0}})
    labels = run_labels([run(base), run(mine)])
    assert labels[0] == "(d) proposed 1 (custom)"
    assert labels[1].replace("\n", " ") == "own: own_laws.py:cauchy, params.tail = 2"


# ------------------------------------------------------------ found by an outsider
def test_the_hessian_file_is_recorded_and_keyed_apart(tmp_path):
    """control.potential_hessian in a file of its own: a change of that file
    changes the content key (it was left out: a stale analysis was reused)."""
    write(tmp_path, V_ONLY, "pot.py")
    hess = write(tmp_path, V_ONLY.replace("def gauss(", "def _unused(") + "SCALE = 1.0\n",
                 "hess.py")
    sc = scene().with_overrides({"control.potential": f"{tmp_path / 'pot.py'}:gauss",
                                 "control.potential_hessian": f"{hess}:gauss_hessian"})
    rec = sc.user_laws()
    assert set(rec) == {"potential", "potential_hessian"}
    assert rec["potential_hessian"]["file"] == str(hess)
    key = run_key(sc)
    hess.write_text(hess.read_text().replace("SCALE = 1.0", "SCALE = 2.0"))
    assert run_key(sc) != key


def test_a_hessian_gets_its_own_keywords_and_errors_name_it(tmp_path):
    path = write(tmp_path, V_ONLY + textwrap.dedent("""
        def narrow_hessian(dx, dy, *, ko):
            return (0 * dx + ko, 0 * dx, 0 * dx + ko)

        def bad_hessian(dx, dy, *, ko):
            return (dx, dx)
    """))
    base = scene()
    p = base.graph.reference + np.array([36.0, 0.3])
    for name, ok in (("narrow_hessian", True), ("bad_hessian", False)):
        sc = base.with_overrides({"control.potential": f"{path}:gauss",
                                  "control.potential_hessian": f"{path}:{name}"})
        ctrl = Controller(sc, sc.laws())
        _, geom = ctrl(p)
        if ok:
            linearise(ctrl, p, geom)
        else:
            with pytest.raises(user.LawError, match=f"{path}:bad_hessian: returned a tuple of 2, "
                                                        r"expected \(V_xx, V_xy, V_yy\)"):
                linearise(ctrl, p, geom)


def test_sys_exit_in_a_law_is_a_law_error(tmp_path):
    path = write(tmp_path, "import sys\n\ndef w(dist, *, d):\n    sys.exit(3)\n")
    with pytest.raises(ScenarioError, match="w: raised SystemExit: 3"):
        Simulation(scene().with_overrides({"control.weight": f"{path}:w"}))


def test_a_potential_may_return_a_list_of_three_and_params_take_expressions(tmp_path):
    path = write(tmp_path, """
        import numpy as np

        def pot(dx, dy, *, ko, sigma_o, ah, gain):
            V = gain * ko * ah * np.exp(-(dx * dx + dy * dy) / sigma_o)
            return [V, -2.0 * dx / sigma_o * V, -2.0 * dy / sigma_o * V]
    """)
    sc = scene().with_overrides({"control.potential": f"{path}:pot",
                                 "control.params": {"gain": "pi/pi"}})
    assert sc.control.params == {"gain": 1.0}
    p = sc.graph.reference + np.array([36.0, 0.3])
    base = scene()
    np.testing.assert_allclose(Controller(sc, sc.laws())(p)[0].uo,
                               Controller(base, base.laws())(p)[0].uo, rtol=1e-13, atol=1e-15)
    with pytest.raises(ScenarioError, match="control.params.gain: must be a finite number or an "
                                            "expression"):
        scene().with_overrides({"control.potential": f"{path}:pot",
                                "control.params": {"gain": "two"}})


def test_the_api_says_which_keyword_is_missing():
    weight = load_scenario(ROOT / "scenarios" / "own_laws.toml").law_objects()[0]
    with pytest.raises(user.LawError, match="smooth: no value for 'd' in the context given"):
        weight.weights(np.ones(3), {})


def test_sweep_tune_and_compare_check_user_laws_before_anything_runs(tmp_path):
    from colswarm.experiments.compare import plan
    from colswarm.experiments.sweep import load_sweep

    (tmp_path / "missing.toml").write_text('[control]\nweight = "nope.py:w"\n')
    with pytest.raises(ScenarioError, match="missing.toml: .*nope.py:w: no such file"):
        plan([tmp_path / "missing.toml"], ["e", "own"])
    (tmp_path / "sweep.toml").write_text(textwrap.dedent(f"""
        name = "typo"
        base = "{ROOT / 'scenarios' / 'own_laws.toml'}"
        [axes]
        "control.params.tial" = [0.5, 2.0]
    """))
    with pytest.raises(ScenarioError, match="control.params.tial: no law in force takes it"):
        load_sweep(tmp_path / "sweep.toml")
    from colswarm.experiments.tune import load_study

    (tmp_path / "study.toml").write_text(textwrap.dedent(f"""
        name = "typo"
        base = "{ROOT / 'scenarios' / 'own_laws.toml'}"
        trials = 2
        [params]
        "control.params.tial" = {{low = 0.5, high = 3.0}}
        [[objectives]]
        name = "clearance"
        metric = "min_obstacle_clearance"
        direction = "maximize"
    """))
    with pytest.raises(ScenarioError, match="control.params.tial: no law in force takes it"):
        load_study(tmp_path / "study.toml")


def test_compare_says_why_a_case_failed(tmp_path):
    from colswarm.experiments.compare import _CasesTable, plan

    cmp = plan([ROOT / "scenarios" / "own_laws.toml"], ["own"])
    case = cmp.cases[0]
    rows = {case.id: {"status": "failed", "message": "own_laws.py:smooth: raised X (at step 9)"}}
    table = _CasesTable(tmp_path, cmp).per_case(rows, {case.twin: {"status": "complete"}})
    assert table[case.id]["status"] == "failed: own_laws.py:smooth: raised X (at step 9)"


def test_the_field_scale_of_a_user_potential_is_its_own_peak(tmp_path):
    """The --field colour scale tops at the largest ko for the paper's
    potentials; a user potential's peak need not be ko (here ko / 1000)."""
    from colswarm.viz.render import FrameRenderer, VideoOptions

    path = write(tmp_path, """
        import numpy as np

        def small(dx, dy, *, ko, sigma_o):
            V = 1e-3 * ko * np.exp(-(dx * dx + dy * dy) / sigma_o)
            return V, -2 * dx / sigma_o * V, -2 * dy / sigma_o * V
    """)
    base = scene()
    window = (120.0, 160.0, 170.0, 210.0)
    opt = VideoOptions(size=(320, 240), field=True)
    assert FrameRenderer(base, "x", opt, window).field_top() == 6000.0
    mine = base.with_overrides({"control.potential": f"{path}:small"})
    top = FrameRenderer(mine, "x", opt, window).field_top()
    assert 5.0 < top <= 6.0  # the peak of 6 exp(-|r|^2 / 2.75) on the frame's grid


def test_the_parameter_line_shows_a_params_value_not_a_control_field_of_its_name(tmp_path):
    """A user param named like a control field (kg): the line showed control.kg."""
    from colswarm.viz.render import FrameRenderer, VideoOptions

    path = write(tmp_path, "def w(dist, *, d, kg):\n    return dist * 0 + kg\n")
    sc = scene().with_overrides({"control.weight": f"{path}:w", "control.params": {"kg": 7.5}})
    text = FrameRenderer(sc, "x", VideoOptions(size=(320, 240)),
                         (0.0, 60.0, -20.0, 20.0)).parameters_text()
    assert "weights mylaws.py:w,  kg = 7.5" in text, text

"""[noise]: sensing noise (every law but the target term at the robots' position
estimates), actuation noise (on the applied step), seeded per step; zero noise
changes nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import Scenario, ScenarioError
from colswarm.controller import Controller
from colswarm.metrics import COLUMNS, INT_COLUMNS
from colswarm.simulate import Simulation, actuation_error, initial_positions, sensing_error
from tests.helpers import ROOT, small_scenario

from .test_resume import TOML, cut_and_resume, same_folders

NOISY = {"sensing": 0.05, "actuation": 0.01, "seed": 5}


def test_default_noise_is_left_out_of_the_scenario_dict_and_set_puts_it_in():
    sc = small_scenario()
    assert "noise" not in sc.to_dict()
    noisy = sc.with_overrides({"noise.sensing": 0.1, "noise.seed": 2})
    assert noisy.to_dict()["noise"] == {"sensing": 0.1, "actuation": 0.0, "seed": 2}
    assert Scenario.from_dict(noisy.to_dict()) == noisy
    assert noisy.with_overrides({"noise.sensing": 0.0, "noise.seed": 0}) == sc


@pytest.mark.parametrize("key, value, rule", [
    ("sensing", -0.1, ">= 0"), ("actuation", float("inf"), "finite"),
    ("actuation", float("nan"), "finite"), ("seed", -1, ">= 0"), ("seed", 1.5, "integer"),
    ("sensing", "lots", "expression"), ("bogus", 1.0, "unknown key"),
])
def test_bad_noise_is_one_line_naming_the_field(key, value, rule):
    with pytest.raises(ScenarioError) as e:
        small_scenario(noise={key: value})
    msg = str(e.value)
    assert f"noise.{key}" in msg and rule in msg and "\n" not in msg


def test_cli_bad_noise_exits_2(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(TOML.format(m=4, pattern="e", steps=3, every=0) + "[noise]\nsensing = -1.0\n")
    assert main(["run", str(path), "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "noise.sensing" in err and len(err.splitlines()) == 1


def test_the_generators_are_per_seed_and_step():
    sc = small_scenario(noise=NOISY).noise
    a = sensing_error(sc, 3, 10)
    np.testing.assert_array_equal(a, sensing_error(sc, 3, 10))
    assert not np.array_equal(a, sensing_error(sc, 4, 10))
    assert not np.array_equal(a, actuation_error(sc, 3, 10) * 5)  # another stream
    other = small_scenario(noise={**NOISY, "seed": 6}).noise
    assert not np.array_equal(a, sensing_error(other, 3, 10))
    assert a.std() == pytest.approx(0.05, rel=0.6)


def test_sensing_noise_enters_every_law_but_the_target_term():
    sc = small_scenario(noise={"sensing": 0.3, "seed": 1})
    sim = Simulation(sc)
    p0 = initial_positions(sc)
    nu = sensing_error(sc.noise, 0, sc.n_robots)
    assert np.abs(nu).max() > 0.1
    st = sim.state
    ctrl = Controller(sc, sc.laws(), plain=True)
    at_estimates, _ = ctrl(p0 + nu)
    true, _ = ctrl(p0)
    for term in ("uf", "uc", "uo"):
        np.testing.assert_allclose(getattr(st, term), getattr(at_estimates, term), rtol=1e-12,
                                   atol=1e-15, err_msg=term)
    assert not np.allclose(st.uf, true.uf)
    np.testing.assert_array_equal(st.ug, true.ug)
    # the metrics are those of the true positions (the noise-free run's row 0)
    clean = Simulation(small_scenario()).state.metrics
    assert st.metrics == clean


def test_actuation_noise_is_added_to_the_applied_step():
    sc = small_scenario(noise={"actuation": 0.02, "seed": 9})
    sim = Simulation(sc)
    p0, u0 = sim.state.positions.copy(), sim.state.u.copy()
    p1 = sim.step().positions
    want = p0 + u0 + actuation_error(sc.noise, 0, sc.n_robots)
    np.testing.assert_allclose(p1, want, rtol=0, atol=1e-12)
    assert np.abs(p1 - (p0 + u0)).max() > 0.01


def test_noise_changes_the_run_and_the_seed_decides_it():
    clean = Simulation(small_scenario()).run(steps=20)
    a = Simulation(small_scenario(noise=NOISY)).run(steps=20)
    b = Simulation(small_scenario(noise=NOISY)).run(steps=20)
    c = Simulation(small_scenario(noise={**NOISY, "seed": 6})).run(steps=20)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.metrics, b.metrics)
    assert not np.array_equal(a.positions, clean.positions)
    assert not np.array_equal(a.positions, c.positions)
    zero = Simulation(small_scenario(noise={"seed": 3})).run(steps=20)
    np.testing.assert_array_equal(zero.positions, clean.positions)
    np.testing.assert_array_equal(zero.metrics, clean.metrics)


@pytest.mark.parametrize("pattern", ["a", "e"])
def test_noisy_kernel_runs_follow_the_plain_numpy_runs(pattern):
    from colswarm.config import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml").resized(20, 20)
    sc = sc.with_overrides({"noise.sensing": 0.05, "noise.actuation": 0.005, "noise.seed": 4})
    a = Simulation(sc, pattern=pattern).run(steps=80, record_every=1)
    b = Simulation(sc, pattern=pattern, plain=True).run(steps=80, record_every=1)
    assert a.status == b.status == "complete"
    assert a.metrics[:, COLUMNS.index("ever_near")].max() > 0  # the swarm reached the obstacles
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    for col, name in enumerate(COLUMNS):
        if name in INT_COLUMNS:
            np.testing.assert_array_equal(a.metrics[:, col], b.metrics[:, col], err_msg=name)
        else:
            np.testing.assert_allclose(a.metrics[:, col], b.metrics[:, col], rtol=1e-9,
                                       atol=1e-12, err_msg=name)


def test_resolve_mode_with_noise_follows_the_plain_run():
    sc = small_scenario(noise=NOISY, run={"contacts": "resolve"})
    a = Simulation(sc).run(steps=40)
    b = Simulation(sc, plain=True).run(steps=40)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)


def test_stability_linearises_the_noise_free_map():
    from colswarm.stability import dense_spectrum, linearise

    sc = small_scenario(noise={"sensing": 0.2, "actuation": 0.01, "seed": 2})
    r = Simulation(sc).run(steps=10, record_every=5, stability_every=5)
    ctrl = Controller(sc, sc.laws(), plain=True)
    for k, p in zip(r.frame_steps, r.positions):
        row = r.stability[list(r.stability["step"]).index(k)]
        lam = dense_spectrum(linearise(ctrl, p).A)
        assert row[1] == pytest.approx(np.abs(lam).max(), rel=1e-6)


def test_noisy_resume_equals_uninterrupted(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(TOML.format(m=6, pattern="e", steps=60, every=0)
                    + "[noise]\nsensing = 0.05\nactuation = 0.01\nseed = 8\n")
    ref = tmp_path / "ref"
    assert main(["run", str(path), "--quiet", "--out", str(ref), "--stability", "--every", "4"]) == 0
    assert json.loads((ref / "manifest.json").read_text())["scenario"]["noise"] == {
        "sensing": 0.05, "actuation": 0.01, "seed": 8}
    same_folders(ref, cut_and_resume(path, tmp_path / "cut", 23))

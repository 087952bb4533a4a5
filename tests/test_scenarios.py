"""Every scenario file loads, holds the paper's parameters, and runs a few
steps at a reduced size (like VMAS's smoke test over every scenario)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from colswarm.config import load_scenario
from colswarm.metrics import COLUMNS
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation
from tests.helpers import ROOT, SCENARIOS


def scenario_files():
    """Every .toml in scenarios/ that is a scenario (a sweep file names a
    ``base``), told apart by content, not by name."""
    import tomllib

    out = []
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        if "base" not in tomllib.loads(path.read_text()):
            out.append(path)
    return out


def guide_scenario_table():
    """The file names in the scenario tables ("| `name.toml` | ...") at the top
    of the user guide's page docs/guide/scenarios.md (before its first section)."""
    page = (ROOT / "docs" / "guide" / "scenarios.md").read_text()
    section = page.split("# Scenario files", 1)[1].split("\n## ")[0]
    return {m.group(1) for m in re.finditer(r"^\| `([^`]+\.toml)` \|", section,
                                                re.MULTILINE)}


def test_every_scenario_file_has_its_gallery_picture():
    """docs/gallery.md shows one picture per scenario file, media/gallery/<name>.png
    (made by docs/make_gallery.py), and no picture of a scene that is gone."""
    names = {p.stem for p in scenario_files()}
    page = (ROOT / "docs" / "gallery.md").read_text()
    shown = set(re.findall(r"\]\(\.\./media/gallery/([A-Za-z0-9_]+)\.png\)", page))
    assert shown == names
    pictures = {p.stem for p in (ROOT / "media" / "gallery").glob("*.png")}
    assert pictures == names
    for name in names:
        data = (ROOT / "media" / "gallery" / f"{name}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 60_000, name


def test_every_scenario_file_is_documented_loads_and_runs_reduced():
    """Every scenario file in scenarios/ is listed in the tables of
    docs/guide/scenarios.md (and they list no other), the paper's three experiments among them; each
    loads, and runs at 6 x 6 for 10 steps to a complete run with finite
    positions, a metrics row per step and the last frame at step 10.  Every
    sweep file's base is one of them."""
    import tomllib

    files = scenario_files()
    names = {p.name for p in files}
    assert names == guide_scenario_table()
    assert {"trajectory.toml", "stability.toml", "convergence.toml"} <= names
    assert {p.name for p in SCENARIOS} == names  # the smoke tests below run them all
    for path in files:
        sc = load_scenario(path).resized(6, 6)
        r = Simulation(sc).run(steps=10)
        assert r.status == "complete", (path.name, r.message)
        assert r.steps_done == 10 and len(r.metrics) == 11 and r.frame_steps[-1] == 10
        assert sc.n_robots == 36 or sc.formation.shape != "grid"  # a wedge of 6 rows: 11
        assert r.positions.shape[1:] == (sc.n_robots, 2) and np.isfinite(r.positions).all()
        clearance = r.column("min_obstacle_clearance")  # nan without obstacles (metrics.py)
        assert np.isfinite(clearance).all() if sc.obstacles else np.isnan(clearance).all()
        others = [c for c in range(r.metrics.shape[1]) if c != COLUMNS.index("min_obstacle_clearance")]
        assert np.isfinite(r.metrics[:, others]).all(), path.name
        assert not np.array_equal(r.positions[0], r.positions[-1])  # the swarm moved
    for path in (ROOT / "scenarios").glob("*.toml"):
        base = tomllib.loads(path.read_text()).get("base")
        assert base is None or base in names, (path.name, base)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_scenario_runs_reduced(path, pattern):
    sc = load_scenario(path).resized(6, 5)
    r = Simulation(sc, pattern=pattern).run(steps=5)
    assert r.status == "complete", r.message
    assert r.positions.shape[1:] == (sc.n_robots, 2) and np.isfinite(r.positions).all()
    assert sc.n_robots == 30 or sc.formation.shape != "grid"


def test_table1_parameters():
    tr = load_scenario(SCENARIOS[[p.stem for p in SCENARIOS].index("trajectory")])
    assert tr.n_robots == 10000 and len(tr.obstacles) == 3
    assert [(o.x, o.y, o.radius, o.ko, o.sigma_o) for o in tr.obstacles] == [
        (105, 179, 0.75, 450, 1.5), (115, 220, 1.25, 2000, 1.5), (140, 190, 2.5, 6000, 2.75)]
    c = tr.control
    assert (c.sigma, c.rho, c.D, c.kg, c.kc, c.kx, c.ky, c.cs) == (0.8, 50, 10, 0.05, 5, 0.05,
                                                                   0.05, 1.5)
    st = load_scenario(SCENARIOS[[p.stem for p in SCENARIOS].index("stability")])
    assert st.n_robots == 2500 and [(o.x, o.y, o.radius, o.ko) for o in st.obstacles] == [
        (140, 190, 2.5, 6000)]
    cv = load_scenario(SCENARIOS[[p.stem for p in SCENARIOS].index("convergence")])
    assert cv.target.mode == "per_rank" and not cv.obstacles


#: the fields the calibration (scenarios/calibrate_table2.toml) fits
CALIBRATED = ("eps", "alpha", "sigma_c", "theta_s", "rho_reading")


def test_calibrated_params_are_one_file_of_the_fitted_values():
    """scenarios/calibrated/params.toml is the one place of the fitted values
    (no copied scenario files beside it): exactly the fields the calibration
    fits, not all at the defaults, each stated in media/CALIBRATION.md; applied
    to each scenario of the report it runs reduced for every pattern."""
    import tomllib

    from colswarm.experiments.reproduce import SCENARIOS, apply_params, load_params

    folder = ROOT / "scenarios" / "calibrated"
    assert sorted(p.name for p in folder.iterdir()) == ["params.toml"]
    fit = tomllib.loads((folder / "params.toml").read_text())["control"]
    assert set(fit) == set(CALIBRATED)
    doc = (ROOT / "media" / "CALIBRATION.md").read_text()
    for k, v in fit.items():
        assert (f"`control.{k}` = {v!r}" if isinstance(v, str)
                else f"`control.{k}` = {v:.6g}") in doc, (k, v)
    over = load_params(folder / "params.toml")
    for name in SCENARIOS:
        base = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        assert {k: getattr(base.control, k) for k in CALIBRATED} != fit, name
        sc = apply_params(base, over, "params.toml")
        assert {k: getattr(sc.control, k) for k in CALIBRATED} == fit
        for pattern in PATTERNS:
            r = Simulation(sc.resized(6, 5), pattern=pattern).run(steps=5)
            assert r.status == "complete", (name, pattern, r.message)

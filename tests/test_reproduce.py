"""The claim metrics on synthetic trajectories with known answers, and the
reproduce command at small scale."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.controller import Controller
from colswarm.metrics import COLUMNS, STAGNATION_STEPS, MetricsRecorder
from colswarm.reproduce import oscillation_index, small
from colswarm.world import Contacts

from .conftest import ROOT, small_scenario

PLAIN = pytest.mark.parametrize("plain", [False, True], ids=["kernels", "plain"])
NONE = Contacts(np.empty((0, 2), dtype=np.intp), np.empty((0, 2), dtype=np.intp))


def feed(sc, states, plain=False):
    """Rows of metrics.csv for a given sequence of states (N, 2)."""
    ctrl = Controller(sc, sc.laws(), plain=plain)
    rec = MetricsRecorder(ctrl, plain=plain)
    rows, prev = [], None
    for k, p in enumerate(states):
        _, geom = ctrl(p)
        u = None if prev is None else p - prev  # the engine followed u exactly
        rows.append(dict(zip(COLUMNS, rec(k, p, geom, NONE, u))))
        prev = p
    return rows


def grid_sc(**obstacle):
    obs = [dict({"x": 10.0, "y": 0.0, "radius": 1.0, "ko": 1.0, "sigma_o": 2.0}, **obstacle)]
    return small_scenario(formation={"ranks": 3, "files": 3, "head_x": 0.0, "center_y": 0.0},
                          obstacles=obs, control={"D": 50.0})


@PLAIN
def test_straight_line_has_zero_oscillation(plain):
    sc = grid_sc()
    q = sc.grid.reference
    rows = feed(sc, [q + [0.3 * k, 0.0] for k in range(30)], plain)
    assert all(r["near_obstacle"] == 9 for r in rows)
    assert all(r["oscillation_near"] == pytest.approx(0.0, abs=1e-12) for r in rows)
    assert rows[-1]["lateral_reversals"] == 0
    # a perfect grid: zero formation error
    assert all(r["formation_error_max"] == pytest.approx(0.0, abs=1e-12) for r in rows)


@PLAIN
def test_zig_zag_has_the_computed_values(plain):
    """Lateral steps +a, -a, +a, ... while moving forward: the second difference
    is |(-a) - (+a)| = 2a at every step from k = 2, and every step from k = 2 is
    a reversal."""
    sc = grid_sc()
    q = sc.grid.reference
    a = 0.1
    ys = np.concatenate([[0.0], np.cumsum([a if k % 2 == 0 else -a for k in range(20)])])
    rows = feed(sc, [q + [0.3 * k, y] for k, y in enumerate(ys)], plain)
    for r in rows[2:]:
        assert r["oscillation_near"] == pytest.approx(2 * a, rel=1e-12)
    assert rows[-1]["lateral_reversals"] == 9 * 19  # 9 robots, reversals at k = 2..20
    assert oscillation_index(np.array([1, 2, 1, 2, 1, 2, 1.0])) == pytest.approx(6.0)
    assert oscillation_index(np.array([1, 1.5, 2, 1.5, 1.0])) == pytest.approx(2.0)


@PLAIN
def test_grid_stopped_in_front_of_a_wall_stagnates(plain):
    sc = grid_sc(x=3.0, radius=1.0)
    q = sc.grid.reference
    states = [q + [min(0.3 * k, 1.0), 0.0] for k in range(STAGNATION_STEPS + 10)]
    rows = feed(sc, states, plain)
    # moving for 4 steps, then stalled: stagnating once 50 stalled steps have passed
    assert rows[STAGNATION_STEPS]["stagnating"] == 0
    assert rows[-1]["stagnating"] == 9
    # the same grid moving on does not stagnate
    rows = feed(sc, [q + [0.3 * k, 0.0] for k in range(STAGNATION_STEPS + 10)], plain)
    assert max(r["stagnating"] for r in rows) == 0


def test_small_scale_places_obstacles_proportionally():
    from colswarm.config import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml")
    s = small(sc)
    assert s.n_robots == 400
    assert [o.x for o in s.obstacles] == [o.x for o in sc.obstacles]
    assert [o.y for o in s.obstacles] == pytest.approx([199.5 + 0.2 * (o.y - 199.5)
                                                        for o in sc.obstacles])


def test_reproduce_small_writes_every_section(tmp_path, capsys):
    from colswarm.cli import main

    out = tmp_path / "rep"
    assert main(["reproduce", "--scale", "small", "--out", str(out), "--quiet",
                 "--scenarios", str(ROOT / "scenarios")]) == 0
    text = (out / "REPORT.md").read_text()
    for section in ("## Summary", "## 1. Convergence", "## 2. Oscillation",
                    "## 3. Formation recovery", "## 4. Stability", "## 5. Safety",
                    "## Figures and videos"):
        assert section in text
    summary = text.split("## Summary")[1].split("## 1.")[0]
    verdicts = {line.split("|")[1].strip(): line.split("|")[2].strip()
                for line in summary.splitlines() if line.startswith("| ") and "claim" not in line}
    assert len(verdicts) == 9
    # Fig. 7 in the paper's setting is the target term alone (the robots start in
    # formation): Vg[end] / Vg[0] = (1 - 2 alpha kg)^(2 K) = 0.999^5000 for every
    # pattern at K = 2500 steps, below 1 %: the verdict must be "holds", and the
    # report's ratios must be that number
    assert verdicts["Fig. 7: all patterns converge to the target"] == "holds"
    fig7 = text.split("## 1.")[1].split("**Verdict (paper's setting)")[0]
    ratios = [float(line.split("|")[5]) for line in fig7.splitlines()
              if line.startswith("| (")]
    assert ratios == pytest.approx([0.999 ** 5000] * 5, rel=2e-3)
    # a first run into a fresh folder ran everything and reused nothing
    assert "reused 0; of Table 2 it ran 30 cells and reused 0" in text
    assert (out / "table2" / "table2.md").is_file()
    assert len(list((out / "videos").glob("*.mp4"))) == 5
    assert (out / "figures" / "stability" / "fig11_spectral_radius.png").is_file()
    assert "Wrote" in capsys.readouterr().out

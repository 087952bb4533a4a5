"""Values a user types: "pi/3"-style expressions in scenario and sweep files
(a whitelisted ast grammar, never eval), and ranges that say whether they
include their stop, with linspace-exact values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import ScenarioError, load_scenario
from colswarm.experiments.sweep import _values, load_sweep
from colswarm.expr import ExprError, number
from tests.helpers import ROOT


@pytest.mark.parametrize("text, value", [
    ("pi/3", math.pi / 3), ("2*pi/3", 2 * math.pi / 3), ("-pi/6", -math.pi / 6),
    ("(1 + 2) * 0.5", 1.5), ("pi - pi/4", math.pi - math.pi / 4), ("  3 ", 3.0),
    ("1e-3", 1e-3), ("+pi", math.pi), ("2*(pi/3)", 2 * (math.pi / 3)),
])
def test_expressions_are_what_python_computes(text, value):
    got = number(text)
    assert type(got) is float and got == value  # exact, not approx


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "pi**2", "x", "1/0", "", "1e999", "(", "True",
    "pi.real", "abs(-1)", "[1]", "'1'", "1j", "9" * 300, "2 ** 10", "1 // 2", "1 % 2",
    "lambda: 1", "(" * 150 + "1" + ")" * 150,
])
def test_everything_else_is_refused(text):
    with pytest.raises(ExprError):
        number(text)


def test_scenario_field_takes_an_expression(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[control]\ntheta_s = "2*pi/3"\n[[obstacles]]\nx = "10/4"\ny = 0\n'
                 'radius = 1\nko = "1e3"\nsigma_o = 1.5\n')
    sc = load_scenario(p)
    assert sc.control.theta_s == 2 * math.pi / 3
    assert sc.obstacles[0].x == 2.5 and sc.obstacles[0].ko == 1000.0
    # and through --set-style overrides, with the field's range still checked
    assert sc.with_overrides({"control.theta_s": "pi/3"}).control.theta_s == math.pi / 3
    with pytest.raises(ScenarioError, match=r"control.theta_s: must be .* <= 3.14159"):
        sc.with_overrides({"control.theta_s": "2*pi"})
    # an int field is not a float field: no expression there
    with pytest.raises(ScenarioError, match="run.steps: must be an integer"):
        sc.with_overrides({"run.steps": "2*3"})


def test_malformed_expression_is_one_line_exit_2(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text('[control]\ntheta_s = "pi/3 +"\n')
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "control.theta_s" in err and "'pi/3 +' does not parse" in err
    assert not (tmp_path / "out").exists()


def test_ranges_take_expressions_and_end_exactly_on_stop():
    w = "w"
    v = _values("k", {"start": "pi/6", "stop": "pi/2", "step": "pi/6"}, w)
    assert v == [math.pi / 6, math.pi / 3, math.pi / 2]  # exactly: not arange's drift
    assert _values("k", {"start": 0, "stop": "pi", "num": 4}, w) == [
        float(x) for x in np.linspace(0, math.pi, 4)]
    assert _values("k", {"start": 0, "stop": "pi", "num": 4}, w)[1] == math.pi / 3
    # 0.1 steps: the stop is 1.0 itself, not 0.9999999999999999
    assert _values("k", {"start": 0.0, "stop": 1.0, "step": 0.1}, w)[-1] == 1.0


def test_ranges_say_whether_they_include_stop():
    w = "w"
    assert _values("k", {"start": 0, "stop": 9, "step": 3}, w) == [0, 3, 6, 9]
    assert _values("k", {"start": 0, "stop": 9, "step": 3, "endpoint": False}, w) == [0, 3, 6]
    assert _values("k", {"start": 0, "stop": 10, "step": 3, "endpoint": False}, w) == [0, 3, 6, 9]
    assert _values("k", {"start": 0, "stop": 10, "step": 3}, w) == [0, 3, 6, 9]
    assert _values("k", {"start": 0, "stop": "pi", "num": 3, "endpoint": False}, w) == [
        0.0, math.pi / 3, 2 * math.pi / 3]
    v = _values("k", {"start": "pi/6", "stop": "pi/2", "step": "pi/6", "endpoint": False}, w)
    assert v == [math.pi / 6, math.pi / 3]
    for spec, msg in [({"start": 0, "stop": 1, "num": 2, "endpoint": 1}, "endpoint: must be"),
                      ({"start": "pi/", "stop": 1, "num": 2}, r"axes.k.start: .*does not parse"),
                      ({"start": 0, "stop": 0, "step": 1, "endpoint": False}, "leaves no value")]:
        with pytest.raises(ScenarioError, match=msg):
            _values("k", spec, w)


def test_sweep_file_with_expressions(tmp_path):
    (tmp_path / "s.toml").write_text(
        f'base = "{ROOT / "scenarios" / "trajectory.toml"}"\n[overrides]\n"run.steps" = 2\n'
        '[axes]\n"control.theta_s" = {start = "pi/6", stop = "pi/3", num = 2}\n'
        '"control.cs" = ["3/2", 2.0]\n')
    s = load_sweep(tmp_path / "s.toml")
    got = sorted({(c.scenario["control"]["theta_s"], c.scenario["control"]["cs"]) for c in s.cases})
    assert got == [(math.pi / 6, 1.5), (math.pi / 6, 2.0), (math.pi / 3, 1.5), (math.pi / 3, 2.0)]

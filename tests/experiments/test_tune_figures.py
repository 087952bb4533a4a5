"""`colswarm tune`'s figures: drawn on matplotlib Figures of their own (no
pyplot), so that writing them leaves the caller's backend, rcParams and open
figures alone (write_figures used to call matplotlib.use("Agg") and Optuna's
pyplot helpers); each fits a page (at most 7.2 x 9 in) with no text leaving
the canvas or overlapping another (tests/viz/fit.py), no colour bar over a
panel (slice.png's covered the ko panel), and a legend entry per kind of
point or curve.  The trials are made here (optuna.trial.create_trial), not run."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.experiments.tune import STATUS, load_study, tune_figures, write_figures
from tests.helpers import ROOT
from tests.viz.fit import problems

STUDY = f"""
name = "figs"
base = "{ROOT / 'scenarios' / 'stability.toml'}"
patterns = ["a"]
steps = 40
seeds = 2
[overrides]
"formation.ranks" = 3
"formation.files" = 3
"noise.actuation" = 0.01
[params]
"control.kg" = {{low = 0.001, high = 1.0, log = true}}
"control.rho_reading" = {{choices = ["paper-7-20", "all-weights", "sensing"]}}
[[objectives]]
metric = "min_obstacle_clearance"
direction = "maximize"
[[constraints]]
metric = "min_robot_distance"
ge = 0.5
[pruner]
kind = "median"
stages = [10, 20]
"""


# three objectives (pareto.png: a panel per pair), no pruner
THREE = STUDY.split("[pruner]")[0] + """
[[objectives]]
metric = "formation_error_mean_end"
[[objectives]]
name = "progress"
metric = "head_x_end"
direction = "maximize"
"""


def _trials(study, n: int, seed: int = 0):
    """An in-memory Optuna study of ``n`` made-up trials of ``study``: values,
    constraint violations, a std over seeds, intermediate values; every 7th
    pruned."""
    import optuna
    from optuna.trial import TrialState, create_trial

    rng = np.random.default_rng(seed)
    quiet = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        o = optuna.create_study(directions=study.directions)
    finally:
        optuna.logging.set_verbosity(quiet)
    dist = {p.name: p.distribution() for p in study.params}
    for k in range(n):
        params = {}
        for p in study.params:
            if p.kind == "choice":
                params[p.name] = p.choices[int(rng.integers(len(p.choices)))]
            elif p.log:
                params[p.name] = float(np.exp(rng.uniform(np.log(p.low), np.log(p.high))))
            else:
                params[p.name] = float(rng.uniform(p.low, p.high))
        vals = [float(abs(rng.normal(1.0, 0.5))) for _ in study.objectives]
        pruned = k % 7 == 3
        ua = {STATUS: "pruned" if pruned else "complete",
              "constraints": [float(rng.normal(0.0, 1.0)) for _ in study.constraints],
              "spread": {"objectives": [[0.1 * v, 2] for v in vals],
                         "constraints": [[0.1, 2]] * len(study.constraints)}}
        o.add_trial(create_trial(
            state=TrialState.PRUNED if pruned else TrialState.COMPLETE,
            values=None if pruned else vals, params=params, distributions=dist, user_attrs=ua,
            intermediate_values={10: vals[0] * 0.5, 20: vals[0] * 0.8}))
    return o


def _legend_labels(fig) -> list[str]:
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes)]
    return [t.get_text() for leg in legends if leg is not None for t in leg.get_texts()]


def _check(fig, name: str) -> None:
    assert problems(fig) == [], name
    # no colour bar or other axes beside the panels: every axes has a label
    assert all(ax.get_xlabel() for ax in fig.axes if ax.get_visible()), name
    labels = _legend_labels(fig)
    assert labels and all(not lab.startswith("_") for lab in labels), name
    # a legend entry for each kind of point or curve drawn
    drawn = {line.get_label() for ax in fig.axes for line in ax.get_lines()
             if not line.get_label().startswith("_") and np.isfinite(
                 np.asarray(line.get_ydata(), dtype=float)).any()}
    assert drawn <= set(labels) | {lab.split(" (")[0] for lab in labels}, (name, drawn, labels)


def test_write_figures_leaves_the_callers_matplotlib_alone(tmp_path):
    """Catches matplotlib.use("Agg") (the old write_figures), pyplot figures left
    open or Optuna's ggplot style leaking into rcParams; and a figure that does
    not fit, has a colour bar or an unlabelled curve."""
    import matplotlib
    import matplotlib.pyplot as plt

    path = tmp_path / "s.toml"  # (one parameter, no pruner: two figures, for speed)
    path.write_text(STUDY.replace('"control.rho_reading" = {choices = ["paper-7-20", '
                                  '"all-weights", "sensing"]}\n', "").split("[pruner]")[0])
    study = load_study(path)
    ostudy = _trials(study, 6)
    old = matplotlib.get_backend()
    try:
        matplotlib.use("svg")  # the caller's (a notebook's would be inline)
        mine = plt.figure()
        rc = dict(matplotlib.rcParams)
        written, notes = write_figures(study, ostudy, tmp_path)
        assert matplotlib.get_backend() == "svg"
        assert dict(matplotlib.rcParams) == rc
        assert plt.get_fignums() == [mine.number]
    finally:
        plt.close("all")
        matplotlib.use(old)
    assert sorted(written) == ["figures/history.png", "figures/slice.png"], notes
    assert any("importances.png not drawn" in n for n in notes)
    for name in written:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figures_fit_a_column_and_show_each_kind_of_point():
    """At a column's width (3.5 in) the narrow slice panels, the rotated choice
    labels and the log axis of kg fit; the history's error bars say they are
    the std over the seeds."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.toml"
        path.write_text(STUDY)
        study = load_study(path)
    figs, _ = tune_figures(study, _trials(study, 12), width=3.5)
    _check(figs["slice.png"], "slice.png")
    _check(figs["history.png"], "history.png")
    assert any("std over 2 seeds" in lab for lab in _legend_labels(figs["history.png"]))
    w, h = figs["slice.png"].get_size_inches()
    assert w == 3.5 and h <= 9.0


@pytest.mark.integration
@pytest.mark.parametrize("width", [3.5, 5.0, 7.16])
@pytest.mark.parametrize("source", ["tune_gains", "calibrate_table2", "figs", "three"])
def test_every_figure_fits_at_three_widths(tmp_path, width, source):
    """Every figure of the worked example (2 objectives, 7 parameters, a
    constraint), the calibration study (a target loss, choices), a pruned
    study with seeds and one of three objectives fits a page with no text out of the canvas or over
    another, at a column's, a middle and a page's width."""
    if source in ("figs", "three"):
        path = tmp_path / "s.toml"
        path.write_text(STUDY if source == "figs" else THREE)
    else:
        path = ROOT / "scenarios" / f"{source}.toml"
    study = load_study(path)
    figs, notes = tune_figures(study, _trials(study, 30), width=width)
    expect = {"slice.png", "importances.png"}
    expect |= ({"pareto.png", *(f"history_{o.name}.png" for o in study.objectives)}
               if len(study.objectives) > 1 else {"history.png"})
    assert expect <= set(figs), (sorted(figs), notes)
    for name, fig in figs.items():
        _check(fig, name)


def test_importances_rank_the_parameter_the_objective_follows(tmp_path):
    """An objective that is kg alone (the rho reading drawn at random): kg is
    the important one, from the completed trials only (a penalised trial, here
    with an extreme value, is left out)."""
    import optuna
    from optuna.trial import create_trial

    from colswarm.experiments.tune import _importances, _scored

    path = tmp_path / "s.toml"
    path.write_text(STUDY)
    study = load_study(path)
    rng = np.random.default_rng(1)
    quiet = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        o = optuna.create_study(directions=study.directions)
    finally:
        optuna.logging.set_verbosity(quiet)
    dist = {p.name: p.distribution() for p in study.params}
    for k in range(41):
        kg = float(np.exp(rng.uniform(np.log(0.001), 0.0)))
        reading = ["paper-7-20", "all-weights", "sensing"][int(rng.integers(3))]
        o.add_trial(create_trial(values=[1e9 if k == 40 else kg], distributions=dist,
                                 params={"control.kg": kg, "control.rho_reading": reading},
                                 user_attrs={STATUS: "failed" if k == 40 else "complete"}))
    scored = _scored(study, o)
    assert len(scored) == 40
    imp, method = _importances(study, scored)
    assert method == "PED-ANOVA" and max(imp, key=imp.get) == "control.kg"
    assert imp["control.kg"] > 2 * imp["control.rho_reading"]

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

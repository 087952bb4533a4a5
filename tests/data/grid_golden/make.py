"""Make the golden outputs of tests/scene/test_formation.py::test_grid_runs_match_the_base_commit.

They were made ONCE by the base commit d46dd8e (the code before formations
became graphs), from a pristine checkout of it:

    PYTHONPATH=/path/to/checkout-of-d46dd8e/src python tests/data/grid_golden/make.py

Each case is a reduced paper scenario (10 x 10 robots, 60 steps) run by the
CLI; kept are metrics.csv, stability.csv (where written) and the sha256 of
trajectory.npz and of its positions array (golden.json).  The test runs the
same cases with the current code and compares them: trajectory.npz and
metrics.csv byte for byte (but engine_correction_max, the engine's own round-off),
stability.csv to 1e-12 relative (an iterative eigensolver and BLAS dot products
differ in their last bits between CPUs; tests/scene/test_formation.py::golden_differences
states it, and a slow test checks the claim on a simulated older CPU).  Do not regenerate them with the
current code (that would make the test compare the code with itself).
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
SIDE = 10
STEPS = 60
#: name -> (scenario, extra CLI arguments); obstacles' y scaled to the 10 files
#: as colswarm.experiments.reproduce.small does (centre + 10/files (y - centre))
CASES: dict[str, tuple[str, list[str]]] = {
    "trajectory_e": ("trajectory", ["--pattern", "e"]),
    "trajectory_c_resolve": ("trajectory", ["--pattern", "c", "--contacts", "resolve"]),
    "stability_e": ("stability", ["--pattern", "e", "--stability", "--every", "20"]),
    "convergence_e": ("convergence", ["--pattern", "e"]),
}


def cli_args(case: str, out: Path) -> list[str]:
    """The arguments of the CLI call of a case (after ``colswarm``), writing
    its run folder to ``out``."""
    import tomllib

    name, extra = CASES[case]
    path = ROOT / "scenarios" / f"{name}.toml"
    data = tomllib.loads(path.read_text())
    f = data["formation"]
    sets = [f"formation.ranks={SIDE}", f"formation.files={SIDE}", f"run.steps={STEPS}"]
    scale = SIDE / f["files"]
    for i, o in enumerate(data.get("obstacles", [])):
        y = f["center_y"] + scale * (o["y"] - f["center_y"])
        sets.append(f"obstacles.{i}.y={y!r}")
    args = ["run", str(path), "--out", str(out), "--quiet", "--no-checkpoint", *extra]
    for s in sets:
        args += ["--set", s]
    return args


def run_case(case: str, out: Path, cli: Callable[[list[str]], Any] | None = None
             ) -> dict[str, str]:
    """Run one case into ``out`` (by ``cli(args)``, else a subprocess); its
    metrics.csv, stability.csv and hashes."""
    if cli is None:
        subprocess.run([sys.executable, "-m", "colswarm.cli", *cli_args(case, out)], check=True,
                       env=dict(os.environ))
    else:
        assert cli(cli_args(case, out)) in (0, None)
    got = {"metrics.csv": (out / "metrics.csv").read_text()}
    if (out / "stability.csv").exists():
        got["stability.csv"] = (out / "stability.csv").read_text()
    got["trajectory.npz"] = hashlib.sha256((out / "trajectory.npz").read_bytes()).hexdigest()
    with np.load(out / "trajectory.npz") as z:
        got["positions"] = hashlib.sha256(np.ascontiguousarray(z["positions"]).tobytes()).hexdigest()
    return got


def main() -> None:
    golden: dict[str, dict[str, str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for case in CASES:
            golden[case] = run_case(case, Path(tmp) / case)
    (HERE / "golden.json").write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()

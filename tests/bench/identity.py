"""The identity check: do two versions of colswarm write the same run files?

    python tests/bench/identity.py --src /path/to/old/src --src /path/to/new/src [--out DIR]

Runs the same cases with each source tree (``PYTHONPATH=SRC python -m
colswarm.cli run ...``, one subprocess per case, in the order given) and
compares their trajectory.npz, metrics.csv and stability.csv byte for byte.
The cases: the paper's four scenarios reduced to 10 x 10 robots (trajectory
(a), (c), (e), the last also in resolve mode; stability (b), (e) with the
analysis every 5th step; convergence (a), its perturbed start (e)) and the
scene library at its own size, shortened (corridor in both contact modes,
polygons with the analysis and in resolve mode, crossing, forest, wedge, the
noisy trajectory).  Prints one line per case and file and exits 1 if any
differs.  Both trees run on this machine in one session, so even the
iterative solver's output (stability.csv) must be the same bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SIDE = 10


def _reduced(name: str, steps: int) -> list[str]:
    """--set arguments for a SIDE x SIDE version of a paper scenario (the
    obstacles' y scaled to the files, as colswarm.experiments.reproduce.small does)."""
    data = tomllib.loads((ROOT / "scenarios" / f"{name}.toml").read_text())
    f = data["formation"]
    scale = SIDE / f["files"]
    sets = [f"formation.ranks={SIDE}", f"formation.files={SIDE}", f"run.steps={steps}"]
    for i, o in enumerate(data.get("obstacles", [])):
        sets.append(f"obstacles.{i}.y={f['center_y'] + scale * (o['y'] - f['center_y'])!r}")
    return sets


#: name -> (scenario, --set values, extra arguments)
CASES: dict[str, tuple[str, list[str], list[str]]] = {
    "trajectory_a": ("trajectory", _reduced("trajectory", 200), ["--pattern", "a"]),
    "trajectory_c": ("trajectory", _reduced("trajectory", 200), ["--pattern", "c"]),
    "trajectory_e": ("trajectory", _reduced("trajectory", 200), ["--pattern", "e"]),
    "trajectory_e_resolve": ("trajectory", _reduced("trajectory", 200),
                             ["--pattern", "e", "--contacts", "resolve"]),
    "stability_b": ("stability", _reduced("stability", 120),
                    ["--pattern", "b", "--stability", "--every", "5"]),
    "stability_e": ("stability", _reduced("stability", 120),
                    ["--pattern", "e", "--stability", "--every", "5"]),
    "convergence_a": ("convergence", _reduced("convergence", 300), ["--pattern", "a"]),
    "perturbed_e": ("convergence_perturbed", _reduced("convergence_perturbed", 300),
                    ["--pattern", "e"]),
    "corridor_detect": ("corridor", ["run.steps=150"], []),
    "corridor_resolve": ("corridor", ["run.steps=150"], ["--contacts", "resolve"]),
    "polygons_stability": ("polygons", ["run.steps=300"], ["--stability", "--every", "10"]),
    "polygons_resolve": ("polygons", ["run.steps=300"], ["--contacts", "resolve"]),
    "crossing": ("crossing", ["run.steps=300"], []),
    "forest": ("forest", ["run.steps=300"], []),
    "wedge": ("wedge", ["run.steps=300"], []),
    "trajectory_noisy": ("trajectory_noisy", ["run.steps=60"], []),
}
FILES = ("trajectory.npz", "metrics.csv", "stability.csv")


def run_all(src: Path, out: Path) -> dict[str, dict[str, str]]:
    env = {**os.environ, "PYTHONPATH": str(src)}
    hashes: dict[str, dict[str, str]] = {}
    for case, (name, sets, extra) in CASES.items():
        folder = out / case
        args = [sys.executable, "-m", "colswarm.cli", "run", str(ROOT / "scenarios" / f"{name}.toml"),
                "--out", str(folder), "--quiet", "--no-checkpoint", *extra]
        for s in sets:
            args += ["--set", s]
        subprocess.run(args, env=env, check=True)
        hashes[case] = {f: hashlib.sha256((folder / f).read_bytes()).hexdigest()
                        for f in FILES if (folder / f).exists()}
    return hashes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--src", action="append", type=Path, required=True,
                    help="a source tree (its src/ folder); give two")
    ap.add_argument("--out", type=Path, default=None, help="where the runs go (a temp folder)")
    a = ap.parse_args()
    if len(a.src) != 2:
        ap.error("give --src twice: the old tree and the new")
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or Path(tmp)
        got = [run_all(src.resolve(), out / f"tree{i}") for i, src in enumerate(a.src)]
    bad = 0
    for case in CASES:
        for f in sorted(set(got[0][case]) | set(got[1][case])):
            same = got[0][case].get(f) == got[1][case].get(f)
            bad += not same
            print(f"{case:22s} {f:15s} {'identical' if same else 'DIFFERS'}")
    n = sum(len(v) for v in got[0].values())
    print(f"{n - bad} of {n} files identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""Make the pictures of the documentation's gallery (docs/gallery.md).

One still frame per scenario file of ``scenarios/`` (sweep and study files,
which name a ``base``, are left out), drawn by colswarm's own renderer: each
scene is run, at a reduced size where it is large, to the step shown, the run
folder is written to a temporary folder, and ``colswarm render RUN -o
FILE.png`` draws its last frame with the trails of the steps before.  Only the
PNGs are kept, in ``media/gallery/<scenario>.png``.

Run it from the repository root with the project's environment::

    .venv/bin/python docs/make_gallery.py            # every scene
    .venv/bin/python docs/make_gallery.py forest     # only scenarios/forest.toml

It uses only colswarm's top-level names (``load_scenario``, ``Simulation``,
``write_run``) and its command line, so it does not depend on where the
modules inside the package live.  The whole gallery takes about a minute on
two cores.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

from colswarm import Simulation, load_scenario, write_run

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
OUT = ROOT / "media" / "gallery"
SIZE = "512x288"  # the frame in pixels (multiples of 16): about 10-40 KB a PNG
RECORD_EVERY = 5  # the trails' resolution, in steps
LARGEST = 50  # a grid larger than LARGEST x LARGEST is shown at LARGEST x LARGEST

# the step each scene is shown at (where its swarm meets what the scene is
# about); a scene not named here is shown at min(its steps, DEFAULT_STEP)
DEFAULT_STEP = 600
STEP = {
    "convergence": 1500,           # no obstacles: the column on its way to the target
    "convergence_perturbed": 1500,
    "corridor": 900,               # inside the channel
    "crossing": 250,               # the obstacle in the column's middle (step ~230)
    "own_laws": 300,               # as stability.toml: the large obstacle inside the column
    "stability": 300,              # the large obstacle inside the column
    "trajectory": 400,             # the obstacles inside the (reduced) column
    "trajectory_noisy": 400,
}


def scenario_files() -> list[Path]:
    """The scenario files of scenarios/ (a sweep or study file names a base)."""
    return [p for p in sorted(SCENARIOS.glob("*.toml"))
            if "base" not in tomllib.loads(p.read_text())]


def colswarm_command() -> list[str]:
    """The ``colswarm`` command of the running environment."""
    exe = Path(sys.executable).with_name("colswarm")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "colswarm.cli"]


def make(path: Path, work: Path) -> tuple[Path, str]:
    """Run one scene to its step and render that frame; return the PNG and a
    line saying what it shows."""
    sc = load_scenario(path)
    name = path.stem
    size = ""
    if sc.formation.shape == "grid" and max(sc.formation.ranks, sc.formation.files) > LARGEST:
        m, n = min(sc.formation.ranks, LARGEST), min(sc.formation.files, LARGEST)
        size = f" (reduced from {sc.formation.ranks} x {sc.formation.files})"
        sc = sc.resized(m, n)
    steps = min(sc.run.steps, STEP.get(name, DEFAULT_STEP))
    result = Simulation(sc).run(steps=steps, record_every=RECORD_EVERY)
    run = write_run(result, work / name)
    frame = work / f"{name}.png"  # rendered in the temporary folder (with its outputs ledger)
    subprocess.run(colswarm_command() + ["render", str(run), "-o", str(frame),
                                         "--video-size", SIZE, "--quiet"], check=True)
    OUT.mkdir(parents=True, exist_ok=True)
    png = OUT / f"{name}.png"
    shutil.copyfile(frame, png)
    return png, (f"{name}: {sc.n_robots} robots{size}, step {result.steps_done}, "
                 f"{result.status}, {png.stat().st_size / 1024:.1f} KB")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="scenario names (default: every scene)")
    args = parser.parse_args(argv)
    files = scenario_files()
    if args.names:
        known = {p.stem: p for p in files}
        unknown = [n for n in args.names if n not in known]
        if unknown:
            parser.error(f"no scenario file scenarios/{unknown[0]}.toml "
                         f"(scenes: {', '.join(sorted(known))})")
        files = [known[n] for n in args.names]
    work = Path(tempfile.mkdtemp(prefix="colswarm-gallery-"))
    try:
        for path in files:
            started = time.perf_counter()
            _, line = make(path, work)
            print(f"{line}, {time.perf_counter() - started:.1f} s", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

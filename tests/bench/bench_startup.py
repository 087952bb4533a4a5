"""Time to first result: how long a fresh `colswarm run` takes before its first
step, and where the seconds go.

    python tests/bench/bench_startup.py [--scenario scenarios/trajectory.toml]
        [--repeat 2] [--src SRC] [--cli]

Each measurement runs in a fresh subprocess:

* cold -- an empty NUMBA_CACHE_DIR (what the first run after a fresh install
  or clone sees: every kernel compiled);
* warm -- the same cache folder again (every kernel loaded from the cache).

The subprocess does what `colswarm run` does up to its first step: imports
the package (``colswarm.cli``, ``colswarm.simulate``), builds the Simulation
(controller and pymunk world), then runs one step (``Simulation.run(1)``:
the controller at p[0], its metrics, the engine step, the controller at
p[1]).  It reports, from the parent's spawn: the interpreter's start, the
imports, the controller and the world, the first step, and per kernel the
seconds numba spent compiling it (its own time, without the kernels it
compiles on the way; ``numba:compile`` events, so a cache load counts as no
compilation).  With ``--cli`` it also times the real command line,
``colswarm run SCENARIO --steps 1 --out TMP --quiet``, end to end (writing
the run folder included).

Not a test (no timed assertions anywhere in the suite): a measuring script.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import json, sys, threading, time
marks = {"python": time.time()}
from numba.core import event

compiles = []  # [name, thread, start, end, child seconds]
stacks = {}

class Recorder(event.Listener):
    def on_start(self, ev):
        d = ev.data["dispatcher"]
        name = d.py_func.__module__.replace("colswarm.", "") + "." + d.py_func.__name__
        stacks.setdefault(threading.get_ident(), []).append([name, time.time(), 0.0])

    def on_end(self, ev):
        stack = stacks[threading.get_ident()]
        name, t0, inner = stack.pop()
        dt = time.time() - t0
        if stack:
            stack[-1][2] += dt
        compiles.append([name, threading.current_thread().name, t0, dt - inner])

event.register("numba:compile", Recorder())
import colswarm.cli  # noqa: F401  (what `colswarm run` imports)
import colswarm.simulate as simulate
from colswarm.config import load_scenario
marks["imports"] = time.time()

built = {}
class TimedWorld(simulate.World):
    def __init__(self, *a, **k):
        built["controller"] = time.time()
        super().__init__(*a, **k)
        built["world"] = time.time()

simulate.World = TimedWorld
sc = load_scenario(sys.argv[1])
marks["scenario"] = time.time()
sim = simulate.Simulation(sc)
marks["controller"] = built["controller"]
marks["world"] = built["world"]
marks["simulation"] = time.time()
result = sim.run(steps=1)
marks["first_step"] = time.time()
assert result.status == "complete", result.message
from colswarm.kernels import background
how = {}
for t in background._threads:
    for name, way in getattr(t, "report", {}).items():
        how[name.replace("colswarm.", "")] = way
print(json.dumps({"marks": marks, "compiles": compiles, "how": how}))
"""


def measure(scenario: str, cache: str, src: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=src, SDL_VIDEODRIVER="dummy",
               MPLBACKEND="Agg")
    t0 = time.time()
    out = subprocess.run([sys.executable, "-c", CHILD, scenario], env=env, check=True,
                         capture_output=True, text=True, cwd=ROOT)
    t_end = time.time()
    data = json.loads(out.stdout.strip().splitlines()[-1])
    m = {k: v - t0 for k, v in data["marks"].items()}
    stages = {
        "interpreter": m["python"],
        "imports": m["imports"] - m["python"],
        "scenario": m["scenario"] - m["imports"],
        "controller": m["controller"] - m["scenario"],
        "world": m["world"] - m["controller"],
        "rest of Simulation()": m["simulation"] - m["world"],
        "first step": m["first_step"] - m["simulation"],
    }
    per_kernel: dict[str, float] = {}
    in_main = 0.0
    for name, thread, _start, own in data["compiles"]:
        per_kernel[name] = per_kernel.get(name, 0.0) + own
        if thread == "MainThread":
            in_main += own
    return {"to_first_step": m["first_step"], "stages": stages, "kernels": per_kernel,
            "how": data.get("how", {}),
            "compile_total": sum(per_kernel.values()), "compile_in_main_thread": in_main,
            "process": t_end - t0}


def measure_cli(scenario: str, cache: str, src: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=src, SDL_VIDEODRIVER="dummy",
               MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.time()
        subprocess.run([sys.executable, "-m", "colswarm.cli", "run", scenario, "--steps", "1",
                        "--out", f"{out}/run", "--quiet"], env=env, check=True, cwd=ROOT,
                       capture_output=True)
        return time.time() - t0


def show(label: str, runs: list[dict]) -> None:
    med = statistics.median(r["to_first_step"] for r in runs)
    each = ", ".join(f"{r['to_first_step']:.2f}" for r in runs)
    print(f"{label}: process start -> first step done {med:.2f} s (median of {len(runs)}: {each})")
    for stage in runs[0]["stages"]:
        v = statistics.median(r["stages"][stage] for r in runs)
        print(f"    {stage:22s} {v:6.2f} s")
    names = sorted({k for r in runs for k in r["kernels"]})
    if names:
        total = statistics.median(r["compile_total"] for r in runs)
        main = statistics.median(r["compile_in_main_thread"] for r in runs)
        print(f"    numba compilation      {total:6.2f} s in all ({main:.2f} s in the main "
              f"thread), per kernel:")
        rows = [(statistics.median(r["kernels"].get(k, 0.0) for r in runs), k) for k in names]
        for v, k in sorted(rows, reverse=True):
            print(f"        {k:34s} {v:6.2f} s")
    how = runs[0].get("how", {})
    if how:
        ways: dict[str, list[str]] = {}
        for name, way in sorted(how.items()):
            ways.setdefault(way, []).append(name.rsplit(".", 1)[-1])
        print("    the run's kernels (first run): " + "; ".join(
            f"{way}: {', '.join(names)}" for way, names in sorted(ways.items())))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/trajectory.toml")
    ap.add_argument("--repeat", type=int, default=2, help="cold and warm runs each")
    ap.add_argument("--src", default=str(ROOT / "src"), help="PYTHONPATH of the package")
    ap.add_argument("--cli", action="store_true", help="also time `colswarm run --steps 1`")
    ap.add_argument("--json", type=Path, help="write the raw measurements here")
    args = ap.parse_args()
    cold, warm, cli_cold, cli_warm = [], [], [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            cold.append(measure(args.scenario, cache, args.src))
            warm.append(measure(args.scenario, cache, args.src))
        if args.cli:
            with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
                cli_cold.append(measure_cli(args.scenario, cache, args.src))
                cli_warm.append(measure_cli(args.scenario, cache, args.src))
    print(f"{args.scenario}, PYTHONPATH={args.src}")
    show("cold cache", cold)
    show("warm cache", warm)
    if args.cli:
        print(f"colswarm run --steps 1, whole process: cold {statistics.median(cli_cold):.2f} s, "
              f"warm {statistics.median(cli_warm):.2f} s")
    if args.json:
        args.json.write_text(json.dumps({"cold": cold, "warm": warm, "cli_cold": cli_cold,
                                         "cli_warm": cli_warm}, indent=1))


if __name__ == "__main__":
    main()

"""Whole `colswarm run` processes: time per step at several swarm sizes.

    python tests/bench/bench_runs.py [--sizes 10000,40000,99856] [--repeats 3]
                                     [--reference] [--record-every K]

What `colswarm bench` cannot see (the progress bar, recording, manifest and
checkpoint writing, process start, building the world) is in these numbers:
each size runs the trajectory scenario resized to a square grid as a real
`colswarm run` subprocess twice, for SHORT and for LONG steps, and the time
per step is the difference of the two wall times over LONG - SHORT steps
(the least of ``--repeats`` tries each: these machines are shared and noisy),
so start-up and compilation cancel out.  Recording is thinned to every 1000th
step unless ``--record-every`` is given (the scenario's own is every 2nd).
``--reference`` also times the plain numpy reference of the controller and
metrics (``Simulation(plain=True)``, in-process) at the same sizes.
``--own-recording`` also runs each size with the scenario's own recording
(every 2nd step) and times the same steps in-process as `colswarm bench`
does (``Simulation.run``'s own per-step clock, mean over steps SHORT..LONG,
no recording), and prints both as ratios to the thinned run: a per-step cost
of real runs that the bench does not see shows up as ratios above 1.  Peak
memory is the LONG run's maximum resident set (from the kernel's accounting
of the waited-for child).
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "trajectory.toml"
SHORT, LONG = 50, 350


def run_once(side: int, steps: int, record_every: int, out: Path) -> tuple[float, float]:
    """Wall seconds of one `colswarm run` process, and its peak RSS in MB."""
    cmd = [sys.executable, "-m", "colswarm", "run", str(SCENARIO), "--quiet", "--no-checkpoint",
           "--set", f"formation.ranks={side}", "--set", f"formation.files={side}",
           "--steps", str(steps), "--record-every", str(record_every), "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"colswarm run failed ({proc.returncode}): {proc.stderr.strip()}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return wall, max(peak, before) / 1024


def per_step(side: int, repeats: int, record_every: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        short = min(run_once(side, SHORT, record_every, Path(tmp) / "s")[0]
                    for _ in range(repeats))
        longs = [run_once(side, LONG, record_every, Path(tmp) / "l") for _ in range(repeats)]
    long_ = min(w for w, _ in longs)
    ms = 1e3 * (long_ - short) / (LONG - SHORT)
    return {"n": side * side, "ms_per_step": ms, "steps_per_s": 1e3 / ms,
            "peak_mb": max(m for _, m in longs), "short_s": short, "long_s": long_}


def reference_per_step(side: int, steps: int = 60) -> float:
    """ms per step of the plain numpy reference (median over steps, in-process)."""
    import numpy as np

    from colswarm.config import load_scenario
    from colswarm.simulate import Simulation

    sc = load_scenario(SCENARIO).resized(side, side).with_overrides(
        {"run.steps": steps, "run.record_every": steps})
    r = Simulation(sc, plain=True).run()
    return 1e3 * float(np.median(r.step_wall[10:-1]))


def bench_per_step(side: int) -> float:
    """ms per step as `colswarm bench` measures it (the run's own per-step clock,
    recording off), mean over the same steps SHORT..LONG as the process runs."""
    import numpy as np

    from colswarm.config import load_scenario
    from colswarm.simulate import Simulation

    sc = load_scenario(SCENARIO).resized(side, side).with_overrides(
        {"run.steps": LONG, "run.record_every": LONG})
    r = Simulation(sc).run()
    return 1e3 * float(np.mean(r.step_wall[SHORT:LONG]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="10000,40000,99856")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--record-every", type=int, default=1000)
    ap.add_argument("--reference", action="store_true")
    ap.add_argument("--own-recording", action="store_true")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"whole `colswarm run` processes, trajectory scenario: ({LONG} - {SHORT} steps), least "
          f"of {args.repeats}; recording every {args.record_every} steps; host {os.uname().nodename}")
    print(f"{'N':>8} {'steps/s':>9} {'ms/step':>9} {'x N0':>7} {'peak_MB':>8}"
          + ("  reference ms/step (speed-up)" if args.reference else "")
          + ("  every-2nd-step/thinned  bench/thinned" if args.own_recording else ""))
    base = None
    for n in sizes:
        side = math.isqrt(n)
        if side * side != n:
            raise SystemExit(f"--sizes: {n} is not a square number")
        r = per_step(side, args.repeats, args.record_every)
        base = base or r["ms_per_step"]
        line = (f"{r['n']:>8d} {r['steps_per_s']:>9.1f} {r['ms_per_step']:>9.2f} "
                f"{r['ms_per_step'] / base:>7.2f} {r['peak_mb']:>8.0f}")
        if args.reference:
            ref = reference_per_step(side)
            line += f"  {ref:.2f} ({ref / r['ms_per_step']:.2f}x)"
        if args.own_recording:
            own = per_step(side, args.repeats, 2)["ms_per_step"]
            bench = min(bench_per_step(side) for _ in range(args.repeats))
            line += f"  {own / r['ms_per_step']:.3f}  {bench / r['ms_per_step']:.3f}"
        print(line, flush=True)


if __name__ == "__main__":
    main()

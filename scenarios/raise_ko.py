"""Raise an obstacle's gain ko while the swarm passes it, and compare that
obstacle's clearance with a run that keeps it.

    python scenarios/raise_ko.py [--small] [--factor 4] [--out DIR]

Uses only colswarm's public API (Simulation.step / set / result); the changed
run's manifest records the change and its step.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from colswarm import Simulation, load_scenario

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="a 20 x 20 grid, 250 steps")
    ap.add_argument("--factor", type=float, default=4.0,
                    help="the gain is multiplied by this (default 4)")
    ap.add_argument("--out", type=Path, default=Path("runs/scripts"))
    args = ap.parse_args()
    sc = load_scenario(HERE / "trajectory.toml")
    steps = 1500
    if args.small:
        sc, steps = sc.resized(20, 20), 250
    base, raised = Simulation(sc, pattern="d"), Simulation(sc, pattern="d")
    r = sc.robot.radius

    def gaps(p: np.ndarray) -> list[float]:  # each obstacle's clearance to the swarm
        return [float(np.hypot(*(p - (o.x, o.y)).T).min()) - o.radius - r for o in sc.obstacles]

    # the obstacle in the swarm's path: the first ahead within the files' width
    f = sc.formation
    half = (f.files - 1) * f.spacing / 2
    ahead = [i for i, o in enumerate(sc.obstacles) if abs(o.y - f.center_y) <= half + o.radius]
    target = min(ahead, key=lambda i: sc.obstacles[i].x)
    ko = args.factor * sc.obstacles[target].ko
    label = f"ko -> {ko:g}"
    clear: dict[str, list[float]] = {"unchanged": [], label: []}
    done = False
    for _ in range(steps):
        a, b = base.step(), raised.step()
        if not done and gaps(b.positions)[target] <= sc.control.D:  # detected (18)
            raised.set(f"obstacles.{target}.ko", ko)
            done = True
        if done:
            clear["unchanged"].append(gaps(a.positions)[target])
            clear[label].append(gaps(b.positions)[target])
    changes = raised.result().changes
    base.close()
    raised.close()
    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, c in clear.items():
        ax.plot(range(steps - len(c) + 1, steps + 1), c, label=name)
    ax.set_xlabel("step k")
    ax.set_ylabel(f"clearance of obstacle {target}")
    ax.legend()
    out = args.out / "raise_ko.png"
    fig.savefig(out, dpi=100, bbox_inches="tight")
    print(f"changes {changes}; smallest clearance unchanged {min(clear['unchanged']):.4g}, "
          f"raised {min(clear[label]):.4g}; {out}")


if __name__ == "__main__":
    main()

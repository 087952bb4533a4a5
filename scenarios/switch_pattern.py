"""Switch from pattern (a) to (e) when the head reaches the first obstacle, and
plot the formation error of both branches: the one that keeps (a) and the one
that switches.

    python scenarios/switch_pattern.py [--small] [--out DIR]

Uses only colswarm's public API: two Simulations of the same scenario stepped
side by side (identical, bit for bit, until the switch).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from colswarm import Simulation, load_scenario

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="a 20 x 20 grid, 250 steps")
    ap.add_argument("--out", type=Path, default=Path("runs/scripts"))
    args = ap.parse_args()
    sc = load_scenario(HERE / "trajectory.toml")
    steps = 1500
    if args.small:
        sc, steps = sc.resized(20, 20), 250
    keep, switch = Simulation(sc, pattern="a"), Simulation(sc, pattern="a")
    switched_at = None
    err = {"(a) throughout": [], "(a), then (e)": []}
    for _ in range(steps):
        a, b = keep.step(), switch.step()
        if switched_at is None and b.metrics["near_obstacle"] > 0:
            switch.set("control.pattern", "e")  # from this step on
            switched_at = b.k
        err["(a) throughout"].append(a.metrics["formation_error_mean"])
        err["(a), then (e)"].append(b.metrics["formation_error_mean"])
    keep.close()
    switch.close()
    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, e in err.items():
        ax.plot(range(1, steps + 1), e, label=label)
    if switched_at is not None:
        ax.axvline(switched_at, color="gray", ls=":", label=f"switch at step {switched_at}")
    ax.set_xlabel("step k")
    ax.set_ylabel("mean formation error")
    ax.legend()
    out = args.out / "switch_pattern.png"
    fig.savefig(out, dpi=100, bbox_inches="tight")
    print(f"switched at step {switched_at}; final mean formation error "
          f"(a) {err['(a) throughout'][-1]:.4g}, (a)->(e) {err['(a), then (e)'][-1]:.4g}; {out}")


if __name__ == "__main__":
    main()

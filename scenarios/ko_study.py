"""A small parameter study: the largest obstacle gain ko against the worst
formation error and the smallest clearance, for patterns (a) and (e), as a
figure.

    python scenarios/ko_study.py [--small] [--out DIR]

Uses only colswarm's public API (Scenario.with_overrides, Simulation.run).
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
    ap.add_argument("--small", action="store_true", help="a 20 x 20 grid, 200 steps, 3 gains")
    ap.add_argument("--out", type=Path, default=Path("runs/scripts"))
    args = ap.parse_args()
    sc = load_scenario(HERE / "stability.toml")
    gains, steps = [1000.0, 1500.0, 2000.0, 4000.0, 6000.0], None
    if args.small:
        sc, gains, steps = sc.resized(20, 20), [1000.0, 3000.0, 6000.0], 200
    rows = []
    for pattern in ("a", "e"):
        for ko in gains:
            case = sc.with_overrides({"obstacles.0.ko": ko})
            r = Simulation(case, pattern=pattern).run(steps=steps)
            rows.append((pattern, ko, float(r.column("formation_error_max").max()),
                         float(r.column("min_obstacle_clearance").min()), r.status))
    args.out.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    for pattern in ("a", "e"):
        sel = [r for r in rows if r[0] == pattern]
        ax1.plot([r[1] for r in sel], [r[2] for r in sel], "o-", label=f"({pattern})")
        ax2.plot([r[1] for r in sel], [r[3] for r in sel], "o-", label=f"({pattern})")
    ax1.set_xlabel("ko")
    ax1.set_ylabel("largest formation error")
    ax2.set_xlabel("ko")
    ax2.set_ylabel("smallest obstacle clearance")
    ax1.legend()
    out = args.out / "ko_study.png"
    fig.savefig(out, dpi=100, bbox_inches="tight")
    for p, ko, fe, cl, status in rows:
        print(f"({p}) ko {ko:g}: largest formation error {fe:.4g}, smallest clearance {cl:.4g} "
              f"[{status}]")
    print(out)


if __name__ == "__main__":
    main()

"""The paper's figures from run folders (matplotlib, Agg backend): one PNG each,
comparing any number of runs (e.g. the five patterns).

    fig7_vg.png                   Vg over steps (Fig. 7)
    fig8_trajectories.png         trajectories, the whole scene (Fig. 8), a panel per run
    fig9_trajectories_zoom.png    trajectories around the obstacles (Fig. 9)
    fig10_head_x.png              x of the head rank's robots over steps (Fig. 10)
    fig11_spectral_radius.png     spectral radius of A[k] over steps, overall and enlarged
                                  (Fig. 11; runs made with --stability)
    formation_error.png           formation error (mean and max over edges) over steps
    clearance.png                 minimum obstacle clearance and robot distance over steps
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .config import Scenario
from .records import load_run

#: Trajectory panels draw at most this many robots' paths (every k-th robot).
MAX_PATHS = 2500


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(run: dict[str, Any]) -> str:
    man = run["manifest"]
    extra = "" if man["contacts"] == "detect" else f", {man['contacts']}"
    return f"{man['pattern_label']}{extra}"


def _obstacles(ax: Any, sc: Scenario) -> None:
    from matplotlib.patches import Circle

    for o in sc.obstacles:
        ax.add_patch(Circle((o.x, o.y), o.radius, color="0.55", zorder=3))


def _trajectories(ax: Any, run: dict[str, Any], sc: Scenario, window: Any = None) -> None:
    from matplotlib.collections import LineCollection

    pos = run["positions"]
    n = pos.shape[1]
    every = max(1, int(np.ceil(n / MAX_PATHS)))
    paths = np.transpose(pos[:, ::every, :], (1, 0, 2))
    ax.add_collection(LineCollection(list(paths), colors="k", linewidths=0.15, rasterized=True))
    _obstacles(ax, sc)
    ax.set_aspect("equal")
    if window is None:
        x = pos[..., 0]
        y = pos[..., 1]
        window = (np.percentile(x, 0.1), np.percentile(x, 99.9),
                  np.percentile(y, 0.1), np.percentile(y, 99.9))
    ax.set_xlim(window[0], window[1])
    ax.set_ylim(window[2], window[3])
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(_label(run) + (f" (every {every}th robot)" if every > 1 else ""), fontsize=9)


def _obstacle_window(sc: Scenario) -> tuple[float, float, float, float] | None:
    if not sc.obstacles:
        return None
    xs = [o.x for o in sc.obstacles]
    ys = [o.y for o in sc.obstacles]
    R = max(o.radius for o in sc.obstacles)
    pad = 6 * R
    return min(xs) - pad, max(xs) + 2 * pad, min(ys) - pad, max(ys) + pad


def _series(plt: Any, runs: list[dict[str, Any]], columns: list[tuple[str, str]], ylabel: str,
            title: str, path: Path, log: bool = False) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for run in runs:
        m = run["metrics"]
        for col, style in columns:
            lab = _label(run) + ("" if len(columns) == 1 else f" {col}")
            ax.plot(m["step"], m[col], style, lw=1, label=lab)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("step k")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_runs(run_dirs: list[Path], out: Path) -> list[Path]:
    """Write the figures for the runs into ``out``; return the paths written."""
    plt = _plt()
    runs = [load_run(d) for d in run_dirs]
    scs = [Scenario.from_dict(r["manifest"]["scenario"]) for r in runs]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    written.append(_series(plt, runs, [("Vg", "-")], "Vg = sum_i kg (x_i - xg_i)^2",
                           "Fig. 7: convergence to the target", out / "fig7_vg.png", log=True))
    n = len(runs)
    for name, zoom in (("fig8_trajectories.png", False), ("fig9_trajectories_zoom.png", True)):
        fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n + 0.6), squeeze=False)
        for ax, run, sc in zip(axes[:, 0], runs, scs):
            _trajectories(ax, run, sc, _obstacle_window(sc) if zoom else None)
        fig.suptitle("Fig. 9: trajectories near the obstacles" if zoom else
                     "Fig. 8: trajectories (overall)")
        fig.tight_layout()
        fig.savefig(out / name, dpi=130)
        plt.close(fig)
        written.append(out / name)
    # Fig. 10: x of every robot of the head rank over the recorded frames
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.2 * n + 0.6), squeeze=False, sharex=True)
    for ax, run, sc in zip(axes[:, 0], runs, scs):
        head = run["positions"][:, : sc.formation.files, 0]
        ax.plot(run["steps"], head, "k-", lw=0.3)
        ax.axhline(sc.target.xg, color="r", lw=0.8, ls="--", label=f"xg = {sc.target.xg:g}")
        ax.set_ylabel("x of head rank")
        ax.set_title(_label(run), fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    axes[-1, 0].set_xlabel("step k")
    fig.suptitle("Fig. 10: x of the robots of the head rank")
    fig.tight_layout()
    fig.savefig(out / "fig10_head_x.png", dpi=120)
    plt.close(fig)
    written.append(out / "fig10_head_x.png")
    with_stab = [r for r in runs if "stability" in r]
    if with_stab:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        for ax, zoom in zip(axes, (False, True)):
            for run in with_stab:
                st = run["stability"]
                ax.plot(st["step"], st["spectral_radius"], lw=0.8, label=_label(run))
            ax.axhline(1.0, color="k", lw=0.6, ls="--")
            ax.set_xlabel("step k")
            ax.set_ylabel("max |eigenvalue| of A[k]")
            if zoom:
                ax.set_ylim(0.95, 2.0)
                ax.set_title("(b) enlarged")
            else:
                ax.set_yscale("log")
                ax.set_title("(a) overall")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle("Fig. 11: largest eigenvalue (spectral radius) of the linearised step")
        fig.tight_layout()
        fig.savefig(out / "fig11_spectral_radius.png", dpi=120)
        plt.close(fig)
        written.append(out / "fig11_spectral_radius.png")
    written.append(_series(plt, runs, [("formation_error_mean", "-"), ("formation_error_max", ":")],
                           "|p_i - p_j - d_j| over edges", "Formation error (mean, max)",
                           out / "formation_error.png", log=True))
    written.append(_series(plt, runs, [("min_obstacle_clearance", "-"),
                                       ("min_robot_distance", ":")],
                           "distance", "Minimum obstacle clearance |p - p_o| - r - R and "
                           "robot-robot distance", out / "clearance.png"))
    return written

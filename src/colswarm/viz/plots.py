"""The paper's figures from runs (matplotlib Figures on their own Agg canvas:
the caller's backend is left alone), one file each,
comparing any number of runs (e.g. the five patterns, or the cases of a sweep).

    fig7_vg                   Vg over steps (Fig. 7)
    fig8_trajectories         trajectories, the whole scene (Fig. 8), a panel per run
    fig9_trajectories_zoom    trajectories around the obstacles (Fig. 9), or in --window
    fig10_head_x              x of the leaders (a grid's head rank) over steps (Fig. 10)
    fig11_spectral_radius     spectral radius of A[k] over steps, overall and enlarged
                              (Fig. 11; runs made with --stability)
    formation_error           formation error over steps: mean (solid) and max (dashed)
    clearance                 minimum obstacle clearance (with its zero line) and
                              minimum robot distance over steps, on their own axes

Lengths are in world units, which are the formation spacing d in the paper's
scenarios (the axis labels say "d" when d = 1 in every run, "world units"
otherwise); time is the step k.  Each run has one colour in every figure;
its label is the pattern plus the parameters in which the runs differ (e.g.
"(e), ko = 3000"), or ``labels``.  What the runs share is in a caption.

``plot_runs`` never writes over a file it did not write: a figure name taken
by another program's file (or by one of ours changed since) is refused,
naming the file, before anything is drawn (records.output_problem).

Obstacles are outlines drawn over the paths, so a path that went into an
obstacle shows inside it; the recorded positions whose robot centre is inside
an obstacle are marked with red crosses, and the panel's title gives their count.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..metrics import inside_obstacles
from ..scene import shapes
from ..simulate import RunResult

#: Trajectory panels draw at most this many robots' paths (every k-th robot).
MAX_PATHS = 2500
#: Recorded positions inside an obstacle marked per panel at most (evenly thinned).
MAX_MARKS = 2000
#: Journal column and page widths, inches.
COLUMN_WIDTH = 3.5
PAGE_WIDTH = 7.16
FORMATS = ("png", "pdf", "svg")
#: The figures, with their titles in words and the paper's figure numbers.
TITLES = {
    "fig7_vg": ("Convergence to the target", "Fig. 7"),
    "fig8_trajectories": ("Trajectories", "Fig. 8"),
    "fig9_trajectories_zoom": ("Trajectories near the obstacles", "Fig. 9"),
    "fig10_head_x": ("Position of the head rank", "Fig. 10"),
    "fig11_spectral_radius": ("Largest eigenvalue of the linearised step A[k]", "Fig. 11"),
    "formation_error": ("Formation error", None),
    "clearance": ("Clearance to obstacles and between robots", None),
}
#: Short names for the scenario fields that label runs (others keep their dotted name).
SHORT = {"control.theta_s": "theta_s", "run.contacts": "contacts", "control.pattern": "pattern",
         "formation.seed": "seed", "target.xg": "xg"}
_RC = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
       "xtick.labelsize": 7, "ytick.labelsize": 7, "figure.titlesize": 9,
       "axes.grid": True, "grid.alpha": 0.3, "lines.linewidth": 1.0}


class PlotError(ValueError):
    """Options that cannot make a figure (a window, labels of the wrong count)."""


@dataclass(frozen=True)
class PlotOptions:
    """How ``plot_runs`` draws.

    Attributes
    ----------
    labels : sequence of str or None
        One legend label per run (default: pattern + differing parameters).
    window : (xmin, xmax, ymin, ymax) or None
        The region of the zoomed trajectory figure, in world units (default:
        around the obstacles).
    overlay : bool
        Trajectories and head-rank positions of all runs on one axis (coloured
        by run) instead of a panel per run.
    paper_titles : bool
        Prefix titles with the paper's figure number ("Fig. 9: ...").
    format : {"png", "pdf", "svg"}
        The files' format.
    dpi : int
        Resolution of PNGs (and of the rasterised paths in PDF/SVG), 20 to 2400.

    Raises
    ------
    colswarm.viz.plots.PlotError
        For a format that is none of these, a dpi out of range, or a window
        that is not finite with XMIN < XMAX and YMIN < YMAX.

    Examples
    --------
    >>> from colswarm.viz.plots import PlotOptions
    >>> PlotOptions(window=(120.0, 160.0, 180.0, 200.0), format="pdf").dpi
    300
    >>> PlotOptions(window=(160.0, 120.0, 180.0, 200.0))
    Traceback (most recent call last):
    ...
    colswarm.viz.plots.PlotError: --window 160,120,180,200: needs finite XMIN < XMAX and YMIN < YMAX
    """

    labels: Sequence[str] | None = None
    window: tuple[float, float, float, float] | None = None
    overlay: bool = False
    paper_titles: bool = False
    format: str = "png"
    dpi: int = 300

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise PlotError(f"--format {self.format}: one of {', '.join(FORMATS)}")
        if not (isinstance(self.dpi, int) and 20 <= self.dpi <= 2400):
            raise PlotError(f"--dpi {self.dpi}: an integer from 20 to 2400")
        if self.window is not None:
            x0, x1, y0, y1 = self.window
            if not all(np.isfinite(self.window)) or x1 <= x0 or y1 <= y0:
                raise PlotError(f"--window {','.join(f'{v:g}' for v in self.window)}: needs "
                                "finite XMIN < XMAX and YMIN < YMAX")


def parse_window(text: str) -> tuple[float, float, float, float]:
    """``"XMIN,XMAX,YMIN,YMAX"`` as four floats (PlotError if not).

    >>> parse_window("100,160,170,210")
    (100.0, 160.0, 170.0, 210.0)
    """
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise PlotError(f"--window {text}: four numbers XMIN,XMAX,YMIN,YMAX")
    return vals  # type: ignore[return-value]


class Figures:
    """What the figures need of pyplot, without pyplot: matplotlib.figure.Figure
    objects, which choose no backend and register nowhere, so that making them
    never changes the caller's backend (a notebook's inline one stays) nor its
    list of open figures.  A Figure saves itself (savefig) and a notebook
    shows it (display(fig)); it is freed with its last reference."""

    @staticmethod
    def subplots(*args: Any, figsize: tuple[float, float] | None = None,
                 layout: str | None = None, **kwargs: Any) -> tuple[Any, Any]:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize, layout=layout)  # type: ignore[arg-type]
        FigureCanvasAgg(fig)  # its own Agg canvas: no global backend is chosen
        return fig, fig.subplots(*args, **kwargs)

    @staticmethod
    def rc_context(rc: dict[str, Any]) -> Any:
        import matplotlib

        return matplotlib.rc_context(rc)  # type: ignore[arg-type]  # restored on leaving

    @staticmethod
    def close(fig: Any) -> None:
        """Nothing to close: no pyplot figure manager holds it."""


def _plt() -> Any:
    return Figures


# ------------------------------------------------------------------ text that fits
_MEASURE: list[Any] = []


def text_width(text: str, fontsize: float) -> float:
    """The drawn width of ``text`` (its widest line) at ``fontsize`` points, in
    inches, as the Agg renderer measures it (matplotlib's default font): the
    largest at 72, 100, 150 and 300 dpi, since hinting to pixels makes a text
    wider in inches at some resolutions than at others (by up to 7 %)."""
    if not _MEASURE:
        from matplotlib.backends.backend_agg import RendererAgg

        _MEASURE.extend(RendererAgg(10, 10, dpi) for dpi in (72, 100, 150, 300))
    from matplotlib.font_manager import FontProperties

    props = FontProperties(size=fontsize)
    widest = 0.0
    for line in text.split("\n"):
        if line:
            for renderer in _MEASURE:
                w, _, _ = renderer.get_text_width_height_descent(line, props, ismath=False)
                widest = max(widest, w / renderer.dpi)
    return widest


def wrap(text: str, fontsize: float, width: float) -> str:
    """``text`` on lines no wider than ``width`` inches at ``fontsize`` (broken
    at spaces, measured; a word longer than a line keeps its own line)."""
    out: list[str] = []
    for para in text.split("\n"):
        line = ""
        for word in para.split(" "):
            trial = f"{line} {word}" if line else word
            if line and text_width(trial, fontsize) > width:
                out.append(line)
                line = word
            else:
                line = trial
        out.append(line)
    return "\n".join(out)


#: room, inches, that a figure's layout leaves at each side of a caption
CAPTION_MARGIN = 0.1


def add_caption(fig: Any, text: str, fontsize: float = 6.0) -> Any:
    """The caption at the bottom of ``fig`` (its supxlabel, for which the
    constrained layout makes room), wrapped to the figure's width."""
    width = fig.get_size_inches()[0] - 2 * CAPTION_MARGIN
    return fig.supxlabel(wrap(text, fontsize, width), fontsize=fontsize, color="0.3")


def legend_columns(labels: Sequence[str], fontsize: float, width: float,
                   most: int | None = None) -> int:
    """How many columns of ``labels`` a legend ``width`` inches wide holds (>= 1):
    each column as wide as the widest label plus the handle and the spacings
    (matplotlib's defaults 2 + 0.8 + 2 em, and the frame's 2 x 0.4 + 0.5 em)."""
    if not labels:
        return 1
    em = fontsize / 72.0
    col = max(text_width(lab, fontsize) for lab in labels) + 4.8 * em
    n = max(1, min(len(labels), int((width - 1.3 * em + 2.0 * em) // col)))
    return min(n, most) if most else n


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _params(r: RunResult) -> dict[str, Any]:
    """The run's parameters by dotted name (obstacles as obstacle1.ko, ...)."""
    d = r.scenario.to_dict()
    d.pop("name", None)
    d.pop("description", None)
    obstacles = d.pop("obstacles")
    flat = _flat(d)
    # the formation fields its shape uses, at their defaults too (to_dict leaves
    # those out); not the fields it ignores (a wedge's files)
    from dataclasses import fields

    from ..config import SHAPE_FIELDS

    f = r.scenario.formation
    used = set(SHAPE_FIELDS[f.shape])
    for x in fields(f):
        key = f"formation.{x.name}"
        if x.name in ("ranks", "files", "half_angle", "angle", "count", "path") \
                and x.name not in used:
            flat.pop(key, None)
        else:
            flat[key] = getattr(f, x.name)
    flat.pop("run.checkpoint_every", None)
    flat["control.pattern"] = r.laws.label
    flat["run.contacts"] = r.contacts_mode
    flat["run.steps"] = r.steps_done
    for i, o in enumerate(obstacles):
        for k, v in o.items():
            flat[f"obstacle{i + 1}.{k}" if len(obstacles) > 1 else k] = v
    if len(obstacles) == 0:
        flat["obstacles"] = 0
    return flat


def _show(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


#: the longest line of a run's label in a legend or panel title
LABEL_WIDTH = 48


def differing(runs: Sequence[RunResult]) -> list[str]:
    """The parameters (dotted names) whose values differ between ``runs``."""
    ps = [_params(r) for r in runs]
    keys = sorted(set().union(*ps))
    return [k for k in keys if len({_show(p.get(k)) for p in ps}) > 1]


def run_labels(runs: Sequence[RunResult], labels: Sequence[str] | None = None) -> list[str]:
    """A label per run: the pattern, then ``name = value`` for each parameter in
    which the runs differ (other than the pattern)."""
    if labels is not None:
        if len(labels) != len(runs):
            raise PlotError(f"--labels: {len(labels)} labels for {len(runs)} runs")
        return list(labels)
    diff = [k for k in differing(runs) if k != "control.pattern"]
    if any(r.laws.user for r in runs):  # the labels name the laws: "own: mylaws.py:smooth"
        diff = [k for k in diff if k not in ("control.weight", "control.potential",
                                             "control.potential_hessian")]
    out = []
    for r in runs:
        p = _params(r)
        parts = [f"{SHORT.get(k, k.split('.', 1)[-1] if k.startswith('control.') else k)} = "
                 f"{_show(p[k])}" for k in diff if k in p]  # not a field its shape ignores
        out.append(", ".join([r.laws.label] + parts))
    if len(set(out)) < len(out):  # identical runs (the same folder twice): number them
        out = [f"{lab} [{i + 1}]" for i, lab in enumerate(out)]
    # a long label (runs that differ in many fields: two shapes) on lines of
    # LABEL_WIDTH characters, so that legends and panel titles leave the axes room
    return [textwrap.fill(lab, LABEL_WIDTH, break_long_words=False) if len(lab) > LABEL_WIDTH
            else lab for lab in out]


def caption(runs: Sequence[RunResult]) -> str:
    """What the runs share: scenario, robots, steps, contact mode."""
    first = runs[0]
    diff = set(differing(runs))
    parts = []
    names = {r.scenario.name for r in runs}
    if len(names) == 1:
        parts.append(f"scenario '{first.scenario.name}'")
    ns = {r.scenario.n_robots for r in runs}
    if len(ns) == 1:
        parts.append(f"{first.scenario.n_robots} robots")
    if "run.steps" not in diff:
        parts.append(f"{first.steps_done} steps")
    if "run.contacts" not in diff:
        parts.append(f"{first.contacts_mode} contacts")
    if "control.pattern" not in diff:
        parts.append(f"pattern {first.laws.label}")
    return ", ".join(parts)


def length_unit(runs: Sequence[RunResult]) -> str:
    """"d" when every run's spacing is 1 (lengths are in d), else "world units"."""
    return "d" if all(r.scenario.formation.spacing == 1.0 for r in runs) else "world units"


def _colours(n: int) -> list[Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


def _title(name: str, opt: PlotOptions) -> str:
    words, fig = TITLES[name]
    return f"{fig}: {words[0].lower() + words[1:]}" if opt.paper_titles and fig else words


def _obstacle_patch(o: Any, centre: Any, **style: Any) -> Any:
    """A circle, or a segment's or polygon's outline (core + R, colswarm.scene.shapes)
    with its reference point at ``centre``."""
    from matplotlib.patches import Circle, Polygon

    if o.shape == "circle":
        return Circle(tuple(centre), o.radius, **style)
    return Polygon(shapes.outline_of(o, centre), closed=True, **style)


def _obstacles(ax: Any, r: RunResult) -> None:
    if r.scenario.moving:  # the centres' paths, the disks at the first and last frame
        po = r.obstacle_positions
        for o, path in zip(r.scenario.obstacles, np.transpose(po, (1, 0, 2))):
            if o.moving:
                ax.plot(path[:, 0], path[:, 1], ":", color="0.3", lw=0.8, zorder=4)
                ax.add_patch(_obstacle_patch(o, path[0], facecolor="none",
                                             edgecolor="0.5", lw=0.6, ls="--", zorder=4))
        for o, (x, y) in zip(r.scenario.obstacles, po[-1]):
            ax.add_patch(_obstacle_patch(o, (x, y), facecolor=(0.5, 0.5, 0.5, 0.15),
                                         edgecolor="0.15", lw=0.8, zorder=4))
        return
    for o in r.scenario.obstacles:
        ax.add_patch(_obstacle_patch(o, (o.x, o.y), facecolor=(0.5, 0.5, 0.5, 0.15),
                                     edgecolor="0.15", lw=0.8, zorder=4))


def _inside_marks(ax: Any, r: RunResult) -> int:
    """Cross the recorded positions whose robot centre is inside an obstacle;
    return how many there are."""
    inside = inside_obstacles(r.positions, r.scenario.obstacles,
                              r.obstacle_positions if r.scenario.moving else None)
    pts = r.positions[inside]
    if len(pts):
        every = max(1, int(np.ceil(len(pts) / MAX_MARKS)))
        ax.plot(pts[::every, 0], pts[::every, 1], "x", color="red", ms=2.5, mew=0.6, zorder=5,
                label="robot centre inside an obstacle")
    return len(pts)


def _paths(ax: Any, r: RunResult, colour: Any) -> int:
    from matplotlib.collections import LineCollection

    pos = r.positions
    n = pos.shape[1]
    every = max(1, int(np.ceil(n / MAX_PATHS)))
    paths = np.transpose(pos[:, ::every, :], (1, 0, 2))
    ax.add_collection(LineCollection(list(paths), colors=[colour], linewidths=0.15,
                                     rasterized=True, zorder=2))
    return every


def _auto_window(runs: Sequence[RunResult]) -> tuple[float, float, float, float]:
    x = np.concatenate([r.positions[..., 0].ravel() for r in runs])
    y = np.concatenate([r.positions[..., 1].ravel() for r in runs])
    x0, x1 = np.percentile(x, 0.1), np.percentile(x, 99.9)
    y0, y1 = np.percentile(y, 0.1), np.percentile(y, 99.9)
    for r in runs:
        for o in r.scenario.obstacles:
            ex = shapes.extent(o)  # (x - R, x + R, ...) for a circle
            x0, x1 = min(x0, ex[0]), max(x1, ex[1])
            y0, y1 = min(y0, ex[2]), max(y1, ex[3])
    pad = 0.02 * max(x1 - x0, y1 - y0, 1e-9)
    return x0 - pad, x1 + pad, y0 - pad, y1 + pad


def obstacle_window(r: RunResult) -> tuple[float, float, float, float] | None:
    """The region around the obstacles of Fig. 9 (None without obstacles)."""
    obs = r.scenario.obstacles
    if not obs:
        return None
    R = max(o.radius for o in obs)
    pad = 6 * R
    if r.scenario.moving:  # around the centres' paths, as far as the swarm went
        po = r.obstacle_positions
        x, y = po[..., 0], po[..., 1]
        y_lo = max(float(y.min()), float(r.positions[..., 1].min()))
        y_hi = min(float(y.max()), float(r.positions[..., 1].max()))
        return (float(x.min()) - pad, float(x.max()) + 2 * pad,
                min(y_lo, y_hi) - pad, max(y_lo, y_hi) + pad)
    # the cores' extent (a circle's: its centre)
    core = [shapes.core_extent(o) for o in obs]
    return (min(c[0] for c in core) - pad, max(c[1] for c in core) + 2 * pad,
            min(c[2] for c in core) - pad, max(c[3] for c in core) + pad)


def _trajectory_figure(plt: Any, runs: Sequence[RunResult], labels: list[str], colours: list[Any],
                       opt: PlotOptions, name: str, zoom: bool) -> Any:
    unit = length_unit(runs)
    window = (opt.window or obstacle_window(runs[0]) or _auto_window(runs)) if zoom \
        else _auto_window(runs)
    aspect = (window[3] - window[2]) / (window[1] - window[0])
    panels = 1 if opt.overlay else len(runs)
    panel_h = min(max(PAGE_WIDTH * aspect, 1.2), 6.0) + 0.45
    fig, axes = _new(plt, caption(runs), panels, 1, squeeze=False, sharex=True,
                     figsize=(PAGE_WIDTH, panel_h * panels + 0.5))
    for i, (r, lab, col) in enumerate(zip(runs, labels, colours)):
        ax = axes[0 if opt.overlay else i, 0]
        every = _paths(ax, r, col if opt.overlay else "k")
        if opt.overlay:
            ax.plot([], [], color=col, label=lab)
        if i == 0 or not opt.overlay:
            _obstacles(ax, r)
        n_in = _inside_marks(ax, r)
        if not opt.overlay:
            bits = [lab] + ([f"every {every}th robot's path"] if every > 1 else [])
            if n_in:
                bits.append(f"{n_in} recorded positions inside an obstacle (red)")
            ax.set_title("; ".join(bits))
    for ax in axes[:, 0]:
        ax.set_aspect("equal")
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
        ax.set_ylabel(f"y [{unit}]")
    axes[-1, 0].set_xlabel(f"x [{unit}]")
    # equal-aspect panels leave the layout engine less room than it plans
    # for: a little more padding keeps the x label off the legend below
    fig.get_layout_engine().set(h_pad=0.1)
    if opt.overlay:
        _legend_below(fig, axes[0, 0], ncol=2)
    fig.suptitle(_title(name, opt))
    return fig


def _series_axes(plt: Any, cap: str, rows: int = 1, height: float = 2.4) -> tuple[Any, Any]:
    fig, axes = _new(plt, cap, rows, 1, figsize=(COLUMN_WIDTH, height * rows + 0.6),
                     squeeze=False, sharex=True)
    return fig, axes[:, 0]


def _new(plt: Any, cap: str, *args: Any, **kwargs: Any) -> tuple[Any, Any]:
    fig, axes = plt.subplots(*args, layout="constrained", **kwargs)
    fig._colswarm_caption = cap
    return fig, axes


def _legend_below(fig: Any, ax: Any, ncol: int = 1) -> None:
    """The axis' legend below the panels, with the caption as its title."""
    handles, labs = ax.get_legend_handles_labels()
    fig.legend(handles, labs, loc="outside lower center", ncol=ncol, frameon=False,
               title=fig._colswarm_caption, title_fontsize=6)
    fig._colswarm_caption = None


def figures(runs: Sequence[RunResult], options: PlotOptions | None = None) -> dict[str, Any]:
    """The figures of ``runs`` as matplotlib Figures, by name (see the module).

    Parameters
    ----------
    runs : sequence of RunResult
        From ``Simulation.run`` or ``colswarm.load_run``.
    options : PlotOptions, optional

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        By the names of the module docstring (``fig11_spectral_radius``
        only when some run has stability records); lengths in d ("world
        units" if some run's spacing is not 1), time in steps k.  The
        caller closes them (``plot_runs`` saves and closes them).

    Raises
    ------
    colswarm.viz.plots.PlotError
        For no runs, or labels of the wrong count.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from colswarm import Simulation, load_scenario
    >>> from colswarm.viz.plots import figures
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> figs = figures([Simulation(sc, pattern=p).run(steps=4) for p in "ae"])
    >>> sorted(figs)     # no stability records: no Fig. 11
    ['clearance', 'fig10_head_x', 'fig7_vg', 'fig8_trajectories', 'fig9_trajectories_zoom',
     'formation_error']
    >>> len(figs["fig10_head_x"].axes)   # a panel per run
    2
    >>> for f in figs.values():
    ...     plt.close(f)
    """
    opt = options or PlotOptions()
    if not runs:
        raise PlotError("no runs to plot")
    plt = _plt()
    labels = run_labels(runs, opt.labels)
    colours = _colours(len(runs))
    unit = length_unit(runs)
    cap = caption(runs)
    figs: dict[str, Any] = {}
    with plt.rc_context(_RC):
        figs["fig7_vg"] = _vg_figure(plt, runs, labels, colours, opt, unit, cap)
        # Figs. 8 and 9
        for name, zoom in (("fig8_trajectories", False), ("fig9_trajectories_zoom", True)):
            figs[name] = _trajectory_figure(plt, runs, labels, colours, opt, name, zoom)
        figs["fig10_head_x"] = _head_x_figure(plt, runs, labels, colours, opt, unit, cap)
        fig = _spectral_radius_figure(plt, runs, labels, colours, opt, cap)
        if fig is not None:
            figs["fig11_spectral_radius"] = fig
        figs["formation_error"] = _formation_error_figure(plt, runs, labels, colours, opt, unit,
                                                          cap)
        figs["clearance"] = _clearance_figure(plt, runs, labels, colours, opt, unit, cap)
        for f in figs.values():
            if f._colswarm_caption:  # not given to a legend below: at the bottom
                f.supxlabel(f._colswarm_caption, fontsize=6, color="0.3")
    return figs


def _vg_figure(plt: Any, runs: Sequence[RunResult], labels: list[str], colours: list[Any],
               opt: PlotOptions, unit: str, cap: str) -> Any:
    """Fig. 7: the target potential Vg per step, a line per run, log scale."""
    fig, (ax,) = _series_axes(plt, cap)
    for r, lab, col in zip(runs, labels, colours):
        ax.plot(r.metrics["step"], r.metrics["Vg"], color=col, label=lab)
    ax.set_yscale("log")
    ax.set_xlabel("step k")
    ax.set_ylabel(f"Vg = sum of kg (x - xg)^2 [{unit}^2]")
    fig.suptitle(_title("fig7_vg", opt))
    _legend_below(fig, ax)
    return fig


def _head_x_figure(plt: Any, runs: Sequence[RunResult], labels: list[str], colours: list[Any],
                   opt: PlotOptions, unit: str, cap: str) -> Any:
    """Fig. 10: the x of the head rank (a grid's) or the leaders per recorded
    step, with the target line; a panel per run unless overlaid."""
    panels = 1 if opt.overlay else len(runs)
    grids = all(r.scenario.formation.shape == "grid" for r in runs)
    fig, axes = _new(plt, cap, panels, 1, figsize=(COLUMN_WIDTH, 1.6 * panels + 0.9),
                     squeeze=False, sharex=True)
    for i, (r, lab, col) in enumerate(zip(runs, labels, colours)):
        ax = axes[0 if opt.overlay else i, 0]
        head = r.positions[:, r.scenario.graph.leaders, 0]
        lines = ax.plot(r.frame_steps, head, "-", color=col, lw=0.3)
        lines[0].set_label(lab)
        if i == 0 or not opt.overlay:
            ax.axhline(r.scenario.target.xg, color="k", lw=0.8, ls="--",
                       label=f"target xg = {r.scenario.target.xg:g}")
        if not opt.overlay:
            ax.set_title(lab)
        ax.set_ylabel(f"x of rank 0 [{unit}]" if grids else f"x of the leaders [{unit}]")
    axes[-1, 0].set_xlabel("step k")
    # "head rank" is a grid's word: a wedge's leader is its apex, a line's its head
    fig.suptitle(_title("fig10_head_x", opt) if grids else
                 _title("fig10_head_x", opt).replace("the head rank", "the leaders"))
    if opt.overlay:
        _legend_below(fig, axes[0, 0])
    else:
        axes[0, 0].legend(loc="lower right")
    return fig


def _spectral_radius_figure(plt: Any, runs: Sequence[RunResult], labels: list[str],
                            colours: list[Any], opt: PlotOptions, cap: str) -> Any | None:
    """Fig. 11: the spectral radius of A[k] of the runs with stability records
    (None where none has), overall (log scale) and enlarged (0.95 to 2)."""
    stab = [(r, lab, col) for r, lab, col in zip(runs, labels, colours)
            if r.stability is not None and len(r.stability)]
    if not stab:
        return None
    fig, axes = _new(plt, cap, 1, 2, figsize=(PAGE_WIDTH, 2.8))
    for ax, zoomed in zip(axes, (False, True)):
        for r, lab, col in stab:
            assert r.stability is not None
            if r.stability_scope == "max":  # only the steps that could hold the max
                ax.plot(r.stability["step"], r.stability["spectral_radius"], ".",
                        color=col, ms=2, label=f"{lab} (solved steps only)")
                continue
            ax.plot(r.stability["step"], r.stability["spectral_radius"], color=col,
                    lw=0.8, label=lab)
        ax.axhline(1.0, color="k", lw=0.6, ls="--")
        ax.set_xlabel("step k")
        ax.set_ylabel("spectral radius of A[k]")
        if zoomed:
            ax.set_ylim(0.95, 2.0)
            ax.set_title("enlarged (0.95 to 2)")
        else:
            ax.set_yscale("log")
            ax.set_title("overall")
    fig.suptitle(_title("fig11_spectral_radius", opt))
    _legend_below(fig, axes[0], ncol=min(len(stab), 3))
    return fig


def _formation_error_figure(plt: Any, runs: Sequence[RunResult], labels: list[str],
                            colours: list[Any], opt: PlotOptions, unit: str, cap: str) -> Any:
    """The formation error per step: a colour per run, mean solid, max dashed."""
    fig, (ax,) = _series_axes(plt, cap)
    for r, lab, col in zip(runs, labels, colours):
        ax.plot(r.metrics["step"], r.metrics["formation_error_mean"], "-", color=col,
                label=lab)
        ax.plot(r.metrics["step"], r.metrics["formation_error_max"], "--", color=col, lw=0.8)
    ax.plot([], [], "k-", label="mean over the grid's edges")
    ax.plot([], [], "k--", lw=0.8, label="max over the grid's edges")
    ax.set_yscale("log")
    ax.set_xlabel("step k")
    ax.set_ylabel(f"|p_i - p_j - d_ij| [{unit}]")
    fig.suptitle(_title("formation_error", opt))
    _legend_below(fig, ax)
    return fig


def _clearance_figure(plt: Any, runs: Sequence[RunResult], labels: list[str],
                      colours: list[Any], opt: PlotOptions, unit: str, cap: str) -> Any:
    """The obstacle clearance per step, on its own axis with its zero line, and
    the robot-robot distance below (with 2r where all runs share one radius)."""
    fig, (a1, a2) = _series_axes(plt, cap, rows=2, height=1.7)
    for r, lab, col in zip(runs, labels, colours):
        a1.plot(r.metrics["step"], r.metrics["min_obstacle_clearance"], color=col, label=lab)
        a2.plot(r.metrics["step"], r.metrics["min_robot_distance"], color=col)
    a1.axhline(0.0, color="r", lw=0.8, ls="--", label="0: touching (below: inside)")
    diam = {2 * r.scenario.robot.radius for r in runs}
    if len(diam) == 1:
        a2.axhline(diam.pop(), color="r", lw=0.8, ls="--", label="2r: touching")
        a2.legend(loc="best")
    a1.set_ylabel(f"min clearance [{unit}]")
    a1.set_title("obstacle clearance |p_i - p_o| - r - R (min over robots)")
    a2.set_ylabel(f"min distance [{unit}]")
    a2.set_title("robot-robot distance (min over pairs)")
    a2.set_xlabel("step k")
    fig.suptitle(_title("clearance", opt))
    _legend_below(fig, a1)
    return fig


def plot_runs(runs: Sequence[Path | str | RunResult], out: Path | str,
              options: PlotOptions | None = None, option: str = "-o") -> list[Path]:
    """Write the figures of ``runs`` into the folder ``out``.

    Parameters
    ----------
    runs : sequence of path or RunResult
        Run folders (read with ``colswarm.load_run``) or results.
    out : path
        The folder to write into (created).
    options : PlotOptions, optional
        Labels, window, overlay, titles, format and dpi.
    option : str
        The command-line option that gave ``out``, for the error messages.

    Returns
    -------
    list of Path
        The files written, ``out/<name>.<format>``.

    Raises
    ------
    colswarm.viz.plots.PlotError
        Before anything is written, if one of the files exists and colswarm
        did not write it (another program's file, or one of ours changed
        since: the folder's ledger ``.colswarm-outputs.json`` keeps the
        content hash of each file written, records.output_problem); such a
        file is never written over.

    Examples
    --------
    >>> import tempfile
    >>> from colswarm import Simulation, load_scenario
    >>> from colswarm.viz.plots import PlotOptions, plot_runs
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> runs = [Simulation(sc, pattern=p).run(steps=20) for p in "ae"]
    >>> paths = plot_runs(runs, tempfile.mkdtemp(), PlotOptions(format="svg", dpi=72))
    >>> sorted(p.name for p in paths)[:2]
    ['clearance.svg', 'fig10_head_x.svg']
    """
    from ..records import OutputError, load_run, output_problem, write_output

    opt = options or PlotOptions()
    results = [r if isinstance(r, RunResult) else load_run(Path(r)) for r in runs]
    out = Path(out)
    # the files it will write, checked before any is drawn or written
    stab = any(r.stability is not None and len(r.stability) for r in results)
    names = [n for n in TITLES if stab or n != "fig11_spectral_radius"]
    remedy = f"move it away, or choose another {option} folder"
    for name in names:
        try:
            problem = output_problem(out / f"{name}.{opt.format}", remedy)
        except OutputError as e:  # the folder's ledger is not colswarm's
            problem = str(e)
        if problem:
            raise PlotError(f"{option} {problem}")
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    written = []
    figs = figures(results, opt)
    try:
        for name, fig in figs.items():
            path = out / f"{name}.{opt.format}"
            try:
                write_output(path, lambda fh, f=fig: f.savefig(fh, format=opt.format, dpi=opt.dpi),
                             remedy=remedy)
            except OutputError as e:  # made there meanwhile, by another program
                raise PlotError(f"{option} {e}") from None
            written.append(path)
    finally:
        for fig in figs.values():
            plt.close(fig)
    return written

"""The paper's figures from runs (matplotlib Figures on their own Agg canvas:
the caller's backend is left alone), one file each,
comparing any number of runs (e.g. the five patterns, or the cases of a sweep).

    fig7_vg                   Vg over steps (Fig. 7); curves that coincide are one
                              line whose legend says so
    fig8_trajectories         trajectories, the whole scene (Fig. 8), a panel per run
    fig9_trajectories_zoom    trajectories around the obstacles (Fig. 9), or in --window
    fig10_head_x              x of the leaders (a grid's head rank) over steps (Fig. 10):
                              their mean, and a band from their min to their max
    fig11_spectral_radius     spectral radius of A[k] over steps, overall and enlarged
                              (Fig. 11; runs made with --stability)
    formation_error           formation error over steps: mean (solid) and max (dashed)
    clearance                 minimum obstacle clearance (with its zero line; symlog
                              where large clearances would hide penetrations) and
                              minimum robot distance over steps, on their own axes

Lengths are in world units, which are the formation spacing d in the paper's
scenarios (the axis labels say "d" when d = 1 in every run, "world units"
otherwise); time is the step k.  Each run has one colour in every figure;
its label is the pattern plus the parameters in which the runs differ (e.g.
"(e), ko = 3000"), or ``labels``.  Runs that differ only in a seed (SEED_KEYS)
are one curve: their mean, with a band from their min to their max
(``seed_groups``).  What the runs share is in a caption, wrapped to the
figure's width.  Figures are a journal column (3.5 in) or page (7.16 in) wide,
or ``PlotOptions.width``, and at most 9 in tall; their texts are wrapped from
measured sizes (``text_width``, ``wrap``, ``legend_columns``, ``add_caption``:
compare's, sweep's and tune's figures use them too).

``plot_runs`` never writes over a file it did not write: a figure name taken
by another program's file (or by one of ours changed since) is refused,
naming the file, before anything is drawn (records.output_problem).

Obstacles are outlines drawn over the paths, so a path that went into an
obstacle shows inside it; the recorded positions whose robot centre is inside
an obstacle are marked with red crosses, and the panel's title gives their count.
"""

from __future__ import annotations

import math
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
#: the narrowest and widest figure, inches (PlotOptions.width)
MIN_WIDTH, MAX_WIDTH = 2.5, 7.2
#: the tallest figure, inches (a journal page's text height)
MAX_HEIGHT = 9.0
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
    width : float or None
        Every figure's width in inches, from MIN_WIDTH (2.5) to MAX_WIDTH (7.2,
        a journal page); the heights follow (at most 9 in).  Default: a
        column (COLUMN_WIDTH, 3.5 in) for the series over steps, a page
        (PAGE_WIDTH, 7.16 in) for the trajectories and Fig. 11.

    Raises
    ------
    colswarm.viz.plots.PlotError
        For a format that is none of these, a dpi out of range, a width out of
        range, or a window that is not finite with XMIN < XMAX and YMIN < YMAX.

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
    width: float | None = None

    def __post_init__(self) -> None:
        if self.width is not None and not (isinstance(self.width, (int, float))
                                           and MIN_WIDTH <= self.width <= MAX_WIDTH):
            raise PlotError(f"--width {self.width}: inches from {MIN_WIDTH:g} to "
                            f"{MAX_WIDTH:g} (a journal page)")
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


def run_labels(runs: Sequence[RunResult], labels: Sequence[str] | None = None,
               ignore: Sequence[str] = ()) -> list[str]:
    """A label per run: the pattern, then ``name = value`` for each parameter in
    which the runs differ (other than the pattern and ``ignore``)."""
    if labels is not None:
        if len(labels) != len(runs):
            raise PlotError(f"--labels: {len(labels)} labels for {len(runs)} runs")
        return list(labels)
    diff = [k for k in differing(runs) if k != "control.pattern" and k not in ignore]
    if any(r.laws.user for r in runs):  # the labels name the laws: "own: mylaws.py:smooth"
        diff = [k for k in diff if k not in ("control.weight", "control.potential",
                                             "control.potential_hessian")]
    # steps that differ only because some runs stopped early: those say why, the
    # complete ones nothing ("run.steps = 101" read as a setting)
    stopped = "run.steps" in diff and len({r.steps_done for r in runs
                                          if r.status == "complete"}) <= 1
    out = []
    for r in runs:
        p = _params(r)
        parts = [f"{SHORT.get(k, k.split('.', 1)[-1] if k.startswith('control.') else k)} = "
                 f"{_show(p[k])}" for k in diff if k in p  # not a field its shape ignores
                 and not (stopped and k == "run.steps")]
        if stopped and r.status != "complete":
            parts.append(f"{r.status} at step {r.steps_done}")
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


@dataclass
class Group:
    """Runs drawn as one curve: a single run, or runs that differ only in a seed
    (SEED_KEYS), drawn as their mean with a band from their min to their max."""

    label: str
    colour: Any
    runs: list[RunResult]

    @property
    def seeds(self) -> int:
        return len(self.runs)


#: the scenario fields that are seeds: runs differing only in them are one curve
SEED_KEYS = ("formation.seed", "noise.seed")


def seed_groups(runs: Sequence[RunResult], labels: Sequence[str] | None = None) -> list[Group]:
    """The runs as curves: runs that differ only in a seed (SEED_KEYS) and have the
    same steps are one Group (labelled without the seed); every other run is a
    Group of its own.  Given ``labels`` (one per run), every run is its own Group."""
    diff = differing(runs)
    if labels is not None or not any(k in SEED_KEYS for k in diff) or len(runs) < 2:
        labs = run_labels(runs, labels)
        return [Group(lab, col, [r]) for r, lab, col in zip(runs, labs, _colours(len(runs)))]
    keep = [k for k in diff if k not in SEED_KEYS]
    keys: dict[tuple[str, ...], list[int]] = {}
    for i, r in enumerate(runs):
        p = _params(r)
        keys.setdefault(tuple(_show(p.get(k)) for k in keep), []).append(i)
    reps = [runs[ix[0]] for ix in keys.values()]
    labs = run_labels(reps, ignore=SEED_KEYS) if len(reps) > 1 else \
        [caption_label(reps[0])]
    cols = _colours(len(reps))
    out = []
    for lab, col, ix in zip(labs, cols, keys.values()):
        out.append(Group(lab + (f", {len(ix)} seeds" if len(ix) > 1 else ""), col,
                         [runs[i] for i in ix]))
    return out


def caption_label(r: RunResult) -> str:
    """The label of the only curve of a figure: its pattern."""
    return r.laws.label


def _stack(series: Sequence[np.ndarray]) -> np.ndarray:
    """Equal-length series (the shortest's length) as rows."""
    n = min(len(s) for s in series)
    return np.stack([np.asarray(s, dtype=float)[:n] for s in series])


def _curve(ax: Any, x: Any, ys: Sequence[np.ndarray], colour: Any, label: str | None,
           band: bool = True, **style: Any) -> Any:
    """One curve: the series itself, or the mean of several (a seed group) with a
    band from their min to their max (``band``)."""
    y = _stack(ys)
    n = y.shape[1]
    x = np.asarray(x)[:n]
    (line,) = ax.plot(x, y.mean(axis=0), color=colour, label=label, **style)
    if len(ys) > 1 and band:
        ax.fill_between(x, y.min(axis=0), y.max(axis=0), color=colour, alpha=0.2, lw=0)
    return line


#: the default widths, inches: a journal column (the series) and page (the rest)
def _width(opt: PlotOptions, default: float) -> float:
    return float(opt.width) if opt.width is not None else default


def _grid_of(n: int, width: float, aspect: float, extra: float = 0.45,
             room: float = MAX_HEIGHT - 0.9) -> tuple[int, int, float]:
    """(rows, cols, panel height in inches) for ``n`` equal-aspect panels
    (height/width ``aspect``) across ``width`` inches: the fewest columns whose
    rows fit ``room`` inches (each panel ``extra`` inches more for its title)."""
    for cols in range(1, n + 1):
        rows = math.ceil(n / cols)
        h = min(max(width / cols * aspect, 1.0), 6.0) + extra
        if rows * h <= room:
            return rows, cols, h
    cols = n
    return 1, cols, min(room, min(max(width / cols * aspect, 1.0), 6.0) + extra)


def _trajectory_figure(plt: Any, runs: Sequence[RunResult], groups: list[Group],
                       opt: PlotOptions, name: str, zoom: bool, cap: str) -> Any:
    unit = length_unit(runs)
    window = (opt.window or obstacle_window(runs[0]) or _auto_window(runs)) if zoom \
        else _auto_window(runs)
    aspect = (window[3] - window[2]) / (window[1] - window[0])
    width = _width(opt, PAGE_WIDTH)
    panels = 1 if opt.overlay else len(groups)
    rows, cols, panel_h = _grid_of(panels, width, aspect)
    notes = [cap]
    if any(g.seeds > 1 for g in groups):
        notes.append("a panel's seeds are drawn together")
    fig, axes = _new(plt, "; ".join(notes), rows, cols, squeeze=False, sharex=True,
                     sharey=True, figsize=(width, min(MAX_HEIGHT, panel_h * rows + 0.9)))
    flat = list(axes.flat)
    for i, g in enumerate(groups):
        ax = flat[0 if opt.overlay else i]
        every = 1
        n_in = 0
        for r in g.runs:
            every = _paths(ax, r, g.colour if opt.overlay else "k")
            n_in += _inside_marks(ax, r)
        if opt.overlay:
            ax.plot([], [], color=g.colour, label=g.label)
        if i == 0 or not opt.overlay:
            _obstacles(ax, g.runs[0])
        if not opt.overlay:
            bits = [g.label] + ([f"every {every}th robot's path"] if every > 1 else [])
            if n_in:
                bits.append(f"{n_in} recorded positions inside an obstacle (red)")
            ax.set_title(wrap("; ".join(bits), _RC["axes.titlesize"], width / cols - 0.5))
    for ax in flat[panels:]:
        ax.set_visible(False)
    for k, ax in enumerate(flat[:panels]):
        ax.set_aspect("equal")
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
        if k % cols == 0:
            ax.set_ylabel(f"y [{unit}]")
        else:
            ax.tick_params(labelleft=False)
        if k >= panels - cols:  # the lowest panel of its column
            ax.set_xlabel(f"x [{unit}]")
            ax.tick_params(labelbottom=True)
    # equal-aspect panels leave the layout engine less room than it plans
    # for: a little more padding keeps the x label off the legend below
    fig.get_layout_engine().set(h_pad=0.1)
    if opt.overlay:
        _legend_below(fig, flat[0])
    fig.suptitle(wrap(_title(name, opt), _RC["figure.titlesize"], width - 0.3))
    return fig


def _series_axes(plt: Any, cap: str, opt: PlotOptions, rows: int = 1, height: float = 2.0,
                 legend: int = 1) -> tuple[Any, Any]:
    """A column of ``rows`` axes sharing the step axis, ``height`` inches each,
    and room below for a legend of about ``legend`` entries and the caption."""
    width = _width(opt, COLUMN_WIDTH)
    room = 0.75 + 0.14 * legend * (1 if width < 5 else 0.6) + 0.1 * len(cap) / (12 * width)
    fig, axes = _new(plt, cap, rows, 1,
                     figsize=(width, min(MAX_HEIGHT, height * rows + room)),
                     squeeze=False, sharex=True)
    return fig, axes[:, 0]


def _new(plt: Any, cap: str, *args: Any, **kwargs: Any) -> tuple[Any, Any]:
    fig, axes = plt.subplots(*args, layout="constrained", **kwargs)
    fig._colswarm_caption = cap
    return fig, axes


def _legend_below(fig: Any, ax: Any, handles: list[Any] | None = None,
                  labels: list[str] | None = None) -> None:
    """A legend below the panels (``ax``'s entries, or these), as many columns as
    fit the figure's width, with the caption as its title, wrapped to fit."""
    if handles is None or labels is None:
        handles, labels = ax.get_legend_handles_labels()
    width = fig.get_size_inches()[0] - 2 * CAPTION_MARGIN
    fs = _RC["legend.fontsize"]
    labels = [wrap(lab, fs, width - 0.5) for lab in labels]
    cap = fig._colswarm_caption
    fig.legend(handles, labels, loc="outside lower center", frameon=False,
               ncol=legend_columns(labels, fs, width), alignment="left",
               title=wrap(cap, 6, width) if cap else None, title_fontsize=6)
    fig._colswarm_caption = None


def tick_text(x: float) -> str:
    r"""A tick value: a plain number from 0.001 to 99999 ("6500", "0.02"), else
    its mantissa times a power of ten, "1.8×10^6" (mathtext), never "1.8e+06".

    >>> tick_text(6500.0), tick_text(1.8e6), tick_text(2e-5)
    ('6500', '$1.8\\times10^{6}$', '$2\\times10^{-5}$')
    """
    if x == 0 or 1e-3 <= abs(x) < 1e5:
        return f"{x:.4g}"
    m, e = f"{x:.3e}".split("e")
    m = m.rstrip("0").rstrip(".")
    return f"${m}\\times10^{{{int(e)}}}$"


def _log_ticks(ax: Any, values: Sequence[np.ndarray], axis: str = "y") -> None:
    """Tick labels on a log axis whose data span less than three decades (one
    label, or none, otherwise): 1, 2, 5 x 10^k, or 1 .. 9 x 10^k, or evenly
    spaced values, until at least three fall inside; plain numbers."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter

    v = np.concatenate([np.asarray(x, dtype=float).ravel() for x in values])
    v = v[np.isfinite(v) & (v > 0)]
    if not len(v):
        return
    lo, hi = float(v.min()), float(v.max())
    if hi / lo >= 1e3:
        return
    exps = range(int(np.floor(np.log10(lo))), int(np.floor(np.log10(hi))) + 1)
    ticks: list[float] = []
    for subs in ((1.0,), (1.0, 2.0, 5.0), tuple(float(s) for s in range(1, 10))):
        ticks = [s * 10.0 ** e for e in exps for s in subs if lo <= s * 10.0 ** e <= hi]
        if len(ticks) >= 3:
            break
    if len(ticks) < 3:
        ticks = [t for t in MaxNLocator(4).tick_values(lo, hi) if lo <= t <= hi and t > 0]
    axis_ = ax.yaxis if axis == "y" else ax.xaxis
    axis_.set_major_locator(FixedLocator(ticks))
    axis_.set_major_formatter(FuncFormatter(lambda x, _: tick_text(x)))
    axis_.set_minor_formatter(NullFormatter())


#: Fig. 7's curves closer than this (relative, at every step) are one line
COINCIDE = 1e-4


def _joined_labels(labels: list[str]) -> str:
    """Labels of coinciding curves in one legend entry: what they share after
    their first ", " said once ("(a) conventional, xg = 400" and "(e) proposed
    1 + 2, xg = 400": "(a) conventional; (e) proposed 1 + 2 (each xg = 400)").

    >>> _joined_labels(["(a) x, jitter = 0", "(b) y, jitter = 0"])
    '(a) x; (b) y (each jitter = 0)'
    >>> _joined_labels(["(a) x", "(b) y"])
    '(a) x; (b) y'
    """
    flat = [" ".join(lab.split()) for lab in labels]  # (a label may come wrapped)
    heads = [lab.split(", ", 1) for lab in flat]
    tails = {h[1] if len(h) > 1 else "" for h in heads}
    if len(tails) == 1 and (tail := tails.pop()):
        return "; ".join(h[0] for h in heads) + f" (each {tail})"
    return "; ".join(flat)


def _vg_figure(plt: Any, groups: list[Group], opt: PlotOptions, unit: str, cap: str) -> Any:
    """Fig. 7: the target potential Vg per step, a line per run, log scale; runs
    whose curves coincide (within COINCIDE, relative) are one line, the legend
    saying so; the others differ in line style and staggered markers, and the
    caption says how close they are when within 1 %."""
    series = [(g, [r.metrics["Vg"] for r in g.runs], g.runs[0].metrics["step"]) for g in groups]
    clusters: list[list[int]] = []
    for i, (_, ys, _) in enumerate(series):
        for c in clusters:
            other = series[c[0]][1]
            if len(other) == len(ys) and all(len(a) == len(b) and np.allclose(a, b, rtol=COINCIDE, atol=0)
                                             for a, b in zip(other, ys)):
                c.append(i)
                break
        else:
            clusters.append([i])
    fig, (ax,) = _series_axes(plt, cap, opt, legend=len(clusters))
    styles = ("-", "--", "-.", ":")
    markers = ("o", "s", "^", "v", "D", "P", "X", "*")
    many = len(clusters) > 1
    for j, c in enumerate(clusters):
        g, ys, steps = series[c[0]]
        label = g.label if len(c) == 1 else \
            _joined_labels([series[i][0].label for i in c]) \
            + f": {len(c)} curves that coincide (within {100 * COINCIDE:g} %)"
        # curves that nearly coincide stay apart by their line styles and by
        # markers at staggered steps
        every = max(1, len(steps) // 8)
        style: dict[str, Any] = {"ls": styles[j % len(styles)], "marker": markers[j % len(markers)], "ms": 3,
                 "markevery": (j * every // len(clusters), every)} if many else {}
        _curve(ax, steps, ys, g.colour, label, **style)
    spread = _spread(series)
    if many and spread is not None and spread < 0.01:
        fig._colswarm_caption = (f"The curves lie within {100 * spread:.2g} % of each other. "
                                 + fig._colswarm_caption)
    ax.set_yscale("log")
    _log_ticks(ax, [y for _, ys, _ in series for y in ys])
    ax.set_xlabel("step k")
    ax.set_ylabel(f"Vg = sum kg (x - xg)^2 [{unit}^2]" if _width(opt, COLUMN_WIDTH) >= 5
                  else f"Vg [{unit}^2]")
    fig.suptitle(wrap(_title("fig7_vg", opt), _RC["figure.titlesize"], _width(opt, COLUMN_WIDTH)))
    if _width(opt, COLUMN_WIDTH) < 5:
        fig._colswarm_caption = "Vg = sum over the robots of kg (x - xg)^2. " \
            + fig._colswarm_caption
    _legend_below(fig, ax)
    return fig


def _spread(series: list[tuple[Group, list[np.ndarray], np.ndarray]]) -> float | None:
    """The largest relative difference between the (mean) curves, over their
    common steps (None for fewer than two)."""
    if len(series) < 2:
        return None
    y = _stack([_stack(ys).mean(axis=0) for _, ys, _ in series])
    scale = np.maximum(np.abs(y).max(axis=0), 1e-300)
    return float(((y.max(axis=0) - y.min(axis=0)) / scale).max())


def _head_x_figure(plt: Any, groups: list[Group], opt: PlotOptions, unit: str, cap: str) -> Any:
    """Fig. 10: the x of the head rank (a grid's) or the leaders per recorded
    step: a run's mean over those robots, with a band from their min to their
    max (and over a seed group's runs); the target line; a panel per run (or
    group) unless overlaid."""
    runs = [r for g in groups for r in g.runs]
    panels = 1 if opt.overlay or len(groups) > 6 else len(groups)
    grids = all(r.scenario.formation.shape == "grid" for r in runs)
    who = "rank 0" if grids else "the leaders"
    fig, axes = _series_axes(plt, cap, opt, rows=panels, height=min(1.6, 6.4 / panels),
                             legend=(len(groups) if panels == 1 else 0) + 2)
    for i, g in enumerate(groups):
        ax = axes[0 if panels == 1 else i]
        heads = [r.positions[:, r.scenario.graph.leaders, 0] for r in g.runs]
        n = min(len(h) for h in heads)
        stacked = np.concatenate([h[:n] for h in heads], axis=1)  # frames x robots
        x = g.runs[0].frame_steps[:n]
        ax.plot(x, stacked.mean(axis=1), color=g.colour, label=g.label if panels == 1 else None)
        if stacked.shape[1] > 1:
            ax.fill_between(x, stacked.min(axis=1), stacked.max(axis=1), color=g.colour,
                            alpha=0.25, lw=0)
        if i == 0 or panels > 1:
            ax.axhline(g.runs[0].scenario.target.xg, color="k", lw=0.8, ls="--")
        if panels > 1:
            ax.set_title(wrap(g.label, _RC["axes.titlesize"], _width(opt, COLUMN_WIDTH) - 0.6))
        ax.set_ylabel(f"x of {who} [{unit}]")
    axes[-1].set_xlabel("step k")
    # "head rank" is a grid's word: a wedge's leader is its apex, a line's its head
    title = _title("fig10_head_x", opt) if grids else \
        _title("fig10_head_x", opt).replace("the head rank", "the leaders")
    fig.suptitle(wrap(title, _RC["figure.titlesize"], _width(opt, COLUMN_WIDTH)))
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles, labels = axes[0].get_legend_handles_labels()
    seeds = " and seeds" if any(g.seeds > 1 for g in groups) else ""
    handles += [Line2D([], [], color="0.3"), Patch(color="0.3", alpha=0.25),
                Line2D([], [], color="k", lw=0.8, ls="--")]
    xg = {g.runs[0].scenario.target.xg for g in groups}
    labels += [f"mean over {who}{seeds}", f"min to max over {who}{seeds}",
               f"target xg = {xg.pop():g}" if len(xg) == 1 else "target xg"]
    _legend_below(fig, axes[0], handles, labels)
    return fig


def _spectral_radius_figure(plt: Any, groups: list[Group], opt: PlotOptions,
                            cap: str) -> Any | None:
    """Fig. 11: the spectral radius of A[k] of the runs with stability records
    (None where none has), overall (log scale) and enlarged (0.95 to 2)."""
    stab = [(r, g.label if g.seeds == 1 else f"{g.label} [{j + 1}]", g.colour)
            for g in groups for j, r in enumerate(g.runs)
            if r.stability is not None and len(r.stability)]
    if not stab:
        return None
    width = _width(opt, PAGE_WIDTH)
    side = width >= 5.0
    fig, axes = _new(plt, cap, 1 if side else 2, 2 if side else 1,
                     figsize=(width, (2.8 if side else 4.6) + 0.12 * len(stab)))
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
            _log_ticks(ax, [r.stability["spectral_radius"] for r, _, _ in stab
                            if r.stability is not None])
            ax.set_title("overall")
    fig.suptitle(wrap(_title("fig11_spectral_radius", opt), _RC["figure.titlesize"], width))
    _legend_below(fig, axes[0])
    return fig


def _links(groups: list[Group]) -> str:
    """What a formation error is measured over: "the grid's links", "the hex's
    links", or "the formations' links" for runs of several shapes."""
    shapes_ = {r.scenario.formation.shape for g in groups for r in g.runs}
    return f"the {shapes_.pop()} formation's links" if len(shapes_) == 1 else \
        "the formations' links"


def _formation_error_figure(plt: Any, groups: list[Group], opt: PlotOptions, unit: str,
                            cap: str) -> Any:
    """The formation error per step: a colour per run, mean solid, max dashed."""
    fig, (ax,) = _series_axes(plt, cap, opt, legend=len(groups) + 2)
    for g in groups:
        steps = g.runs[0].metrics["step"]
        _curve(ax, steps, [r.metrics["formation_error_mean"] for r in g.runs], g.colour, g.label)
        _curve(ax, steps, [r.metrics["formation_error_max"] for r in g.runs], g.colour, None,
               band=False, ls="--", lw=0.8)
    links = _links(groups)
    ax.plot([], [], "k-", label=f"mean over {links}")
    ax.plot([], [], "k--", lw=0.8, label=f"max over {links}")
    ax.set_yscale("log")
    _log_ticks(ax, [r.metrics[c] for g in groups for r in g.runs
                    for c in ("formation_error_mean", "formation_error_max")])
    ax.set_xlabel("step k")
    ax.set_ylabel(f"|p_i - p_j - d_ij| [{unit}]")
    fig.suptitle(wrap(_title("formation_error", opt), _RC["figure.titlesize"],
                      _width(opt, COLUMN_WIDTH)))
    _legend_below(fig, ax)
    return fig


#: the clearance axis is linear within this many length units of 0 and
#: logarithmic beyond, where its values reach ten times further (a 0-40 axis hid
#: penetrations of -0.3 to -1.3)
CLEARANCE_LINEAR = 1.0


def symlog_where_needed(ax: Any, values: Any, linear: float = CLEARANCE_LINEAR) -> bool:
    """A y axis linear within ``linear`` of 0 and logarithmic beyond (symlog,
    plain tick labels: "-1", "0", "1", "10") where ``values`` reach more than ten
    times ``linear`` from 0, so that small negative values (penetrations of
    -0.3 to -1.3 d) keep a visible part of the axis beside large positive ones
    (a start 40 d away); the bottom is below the lowest value.  True if it did.
    For any figure with such an axis (the clearance here, compare's bars)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if not len(v) or np.abs(v).max() <= 10 * linear:
        return False
    ax.set_yscale("symlog", linthresh=linear, linscale=1.0)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    lo = float(v.min())
    if lo < 0:  # the penetrations' depth in view, with a margin below
        ax.set_ylim(bottom=min(-linear, 1.3 * lo))
    return True


def _clearance_figure(plt: Any, groups: list[Group], opt: PlotOptions, unit: str,
                      cap: str) -> Any:
    """The obstacle clearance per step, on its own axis with its zero line, and
    the robot-robot distance below (with 2r where all runs share one radius)."""
    runs = [r for g in groups for r in g.runs]
    fig, (a1, a2) = _series_axes(plt, cap, opt, rows=2, height=1.6, legend=len(groups) + 2)
    width = _width(opt, COLUMN_WIDTH)
    for g in groups:
        steps = g.runs[0].metrics["step"]
        _curve(a1, steps, [r.metrics["min_obstacle_clearance"] for r in g.runs], g.colour,
               g.label)
        _curve(a2, steps, [r.metrics["min_robot_distance"] for r in g.runs], g.colour, None)
    a1.axhline(0.0, color="r", lw=0.8, ls="--", label="0: touching (below: inside)")
    clear = np.concatenate([r.metrics["min_obstacle_clearance"] for r in runs])
    clear = clear[np.isfinite(clear)]
    symlog_where_needed(a1, clear, CLEARANCE_LINEAR)
    diam = {2 * r.scenario.robot.radius for r in runs}
    if len(diam) == 1:
        a2.axhline(diam.pop(), color="r", lw=0.8, ls=":", label="2r: touching")
    low = float(clear.min()) if len(clear) else float("nan")
    a1.set_ylabel(f"min clearance [{unit}]")
    a1.set_title(wrap("obstacle clearance: distance to the core - r - R (min over robots)"
                      + (f"; least {low:.3g} {unit}" if np.isfinite(low) else ""),
                      _RC["axes.titlesize"], width - 0.6))
    a2.set_ylabel(f"min distance [{unit}]")
    a2.set_title(wrap("robot-robot distance (min over pairs)", _RC["axes.titlesize"],
                      width - 0.6))
    a2.set_xlabel("step k")
    fig.suptitle(wrap(_title("clearance", opt), _RC["figure.titlesize"], width))
    h1, l1 = a1.get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    _legend_below(fig, a1, h1 + h2, l1 + l2)
    return fig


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
    groups = seed_groups(runs, opt.labels)
    unit = length_unit(runs)
    cap = caption(runs)
    if any(g.seeds > 1 for g in groups):
        cap += ("; runs that differ only in a seed are one curve: their mean, and a band "
                "from their min to their max")
    figs: dict[str, Any] = {}
    with plt.rc_context(_RC):
        figs["fig7_vg"] = _vg_figure(plt, groups, opt, unit, cap)
        # Figs. 8 and 9
        for name, zoom in (("fig8_trajectories", False), ("fig9_trajectories_zoom", True)):
            figs[name] = _trajectory_figure(plt, runs, groups, opt, name, zoom, caption(runs))
        figs["fig10_head_x"] = _head_x_figure(plt, groups, opt, unit, cap)
        fig = _spectral_radius_figure(plt, groups, opt, caption(runs))
        if fig is not None:
            figs["fig11_spectral_radius"] = fig
        figs["formation_error"] = _formation_error_figure(plt, groups, opt, unit, cap)
        figs["clearance"] = _clearance_figure(plt, groups, opt, unit, cap)
        for f in figs.values():
            if f._colswarm_caption:  # not given to a legend below: at the bottom
                add_caption(f, f._colswarm_caption)
    return figs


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
    # a figure an earlier plot wrote here that these runs do not make (Fig. 11 of
    # runs with a stability analysis) would sit beside these as if of them:
    # removed, where colswarm wrote it and it is unchanged (output_problem)
    for name in TITLES:
        stale = out / f"{name}.{opt.format}"
        if stale not in written and stale.is_file() and output_problem(stale) is None:
            stale.unlink()
    return written

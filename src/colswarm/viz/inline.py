"""Runs in a notebook: one frame as an image, a run as an inline video, and the
short summary RunResult and Simulation show of themselves.

Each returns an object a notebook displays (``_repr_png_``, ``_repr_html_``)
and a script can save; nothing here needs a run folder, a display or pyplot.

    >>> from colswarm import Simulation, load_scenario
    >>> result = Simulation(load_scenario("scenarios/stability.toml").resized(4, 4)).run(steps=20)
    >>> frame = show(result, size=(320, 192))
    >>> frame.k, frame.rgb.shape, frame._repr_png_()[:4]
    (20, (192, 320, 3), b'\\x89PNG')
"""

from __future__ import annotations

import base64
import html
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .render import FrameRenderer, VideoOptions, trajectory_window

#: the default frame of show() and animate() (multiples of 16, as the videos)
SIZE = (640, 368)


@dataclass(frozen=True)
class Frame:
    """One rendered frame: ``rgb`` (H, W, 3) uint8 at step ``k``; a notebook
    shows it as a PNG, ``save(path)`` writes one."""

    k: int
    rgb: np.ndarray = field(repr=False)

    def png(self) -> bytes:
        """The frame as PNG bytes."""
        import imageio.v3 as iio

        return bytes(iio.imwrite("<bytes>", self.rgb, extension=".png"))

    def _repr_png_(self) -> bytes:
        return self.png()

    def save(self, path: str | Path) -> Path:
        """Write the frame as a PNG at ``path`` (a new file; an existing one is
        refused rather than written over)."""
        path = Path(path)
        with open(path, "xb") as fh:
            fh.write(self.png())
        return path


@dataclass(frozen=True)
class Video:
    """A rendered run as MP4 bytes (H.264); a notebook shows it inline as an
    HTML5 video, ``save(path)`` writes the file."""

    data: bytes = field(repr=False)
    frames: int
    size: tuple[int, int]

    def _repr_html_(self) -> str:
        src = base64.b64encode(self.data).decode("ascii")
        return (f'<video width="{self.size[0]}" height="{self.size[1]}" controls loop>'
                f'<source src="data:video/mp4;base64,{src}" type="video/mp4"></video>')

    def save(self, path: str | Path) -> Path:
        """Write the MP4 at ``path`` (a new file; an existing one is refused)."""
        path = Path(path)
        with open(path, "xb") as fh:
            fh.write(self.data)
        return path


def _renderer(result: Any, size: tuple[int, int], **options: Any) -> FrameRenderer:
    opt = VideoOptions(size=size, **options)
    window = trajectory_window(result.scenario, result.positions, size)
    return FrameRenderer(result.scenario, result.laws.label, opt, window)


def _frame_index(result: Any, k: int | None) -> int:
    """The recorded frame at or before step ``k`` (default the last)."""
    steps = np.asarray(result.frame_steps)
    if not len(steps):
        raise ValueError("the run recorded no frame (it stopped before its first state)")
    if k is None:
        return len(steps) - 1
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise TypeError(f"show: k must be a step (an integer), got {type(k).__name__}")
    i = int(np.searchsorted(steps, int(k), side="right")) - 1
    if i < 0:
        raise ValueError(f"show: k = {k}: the run's first frame is step {int(steps[0])}")
    return i


def show(result: Any, k: int | None = None, size: tuple[int, int] = SIZE,
         trails: bool = True, field: bool = False) -> Frame:
    """Frame ``k`` of a run (the recorded frame at or before step k; default the
    last) as colswarm's videos draw it, with the trails up to it.

    ``result``: a RunResult (``Simulation.run``, ``colswarm.load_run``)."""
    i = _frame_index(result, k)
    fr = _renderer(result, size, trails=trails, field=field)
    if trails:
        for p in result.positions[:i + 1]:
            fr._trails(p)
        fr.prev = None  # the trails are drawn; do not draw the last segment twice
    fr.draw(int(result.frame_steps[i]), result.positions[i])
    return Frame(int(result.frame_steps[i]), fr.rgb().copy())


def animate(result: Any, size: tuple[int, int] = SIZE, fps: int = 30, stride: int = 1,
            trails: bool = True, field: bool = False) -> Video:
    """The recorded frames of a run (every ``stride``-th) as an MP4, held in
    memory: a notebook shows it inline."""
    from .video import VideoWriter

    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"animate: stride must be an integer >= 1, got {stride!r}")
    if not len(result.frame_steps):
        raise ValueError("the run recorded no frame (it stopped before its first state)")
    fr = _renderer(result, size, trails=trails, field=field, fps=fps)
    with tempfile.TemporaryDirectory(prefix="colswarm-animate-") as tmp:
        path = Path(tmp) / "run.mp4"
        writer = VideoWriter(path, size, fps)
        try:
            n = 0
            for i, (k, p) in enumerate(zip(result.frame_steps, result.positions)):
                if trails:
                    fr._trails(p)
                if i % stride and i != len(result.frame_steps) - 1:
                    continue
                fr.draw(int(k), p)
                writer.write(fr.raw())
                n += 1
            writer.close()
        except BaseException:
            writer.abort()
            raise
        return Video(path.read_bytes(), n, (int(size[0]), int(size[1])))


def summary_rows(result: Any) -> list[tuple[str, str]]:
    """What a run's summary shows, as (name, value) rows."""
    sc = result.scenario
    rows = [("scenario", sc.name), ("laws", f"{result.laws.label} [{result.laws.description}]"),
            ("robots", f"{sc.n_robots}"), ("status", result.status + (
                f": {result.message}" if result.message else "")),
            ("steps", f"{result.steps_done} of {result.steps_requested}"),
            ("contacts", result.contacts_mode), ("frames", f"{len(result.frame_steps)}")]
    if len(result.metrics):
        col = result.column
        rows += [("formation error at the end (mean / max)",
                  f"{col('formation_error_mean')[-1]:.3g} / {col('formation_error_max')[-1]:.3g}")]
        clear = col("min_obstacle_clearance")
        if not np.isnan(clear[0]):
            rows.append(("smallest obstacle clearance", f"{np.nanmin(clear):.3g}"))
    rep = getattr(result, "contacts", None)
    if rep is not None and rep.rows:  # counted at every state (contacts.csv)
        a = rep.any
        rows.append(("robots inside obstacles", "none" if not a.inside_edge_robot_steps else
                     f"{a.inside_edge_robot_steps} robot-steps (edge), "
                     f"{a.inside_centre_robot_steps} (centre); {a.inside_edge_robots} robots; "
                     f"deepest {a.deepest_penetration:.3g} at step {a.deepest_step}"))
    if result.stability is not None and len(result.stability):
        rows.append(("largest spectral radius", f"{float(result.stability[:, 1].max()):.4g}"))
    if result.wall_time:
        rows.append(("wall time", f"{result.wall_time:.1f} s"))
    return rows


def summary_html(result: Any, size: tuple[int, int] = (480, 272)) -> str:
    """A run's summary table and its last frame, as HTML (RunResult._repr_html_)."""
    cells = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                    f"<td style='text-align:left'>{html.escape(v)}</td></tr>"
                    for k, v in summary_rows(result))
    out = f"<table>{cells}</table>"
    if len(result.frame_steps):
        png = base64.b64encode(show(result, size=size).png()).decode("ascii")
        out += f'<img src="data:image/png;base64,{png}" alt="the last frame">'
    return f"<div>{out}</div>"


def simulation_html(sim: Any, size: tuple[int, int] = (480, 272)) -> str:
    """A Simulation's summary and its current state drawn, as HTML."""
    sc = sim.scenario
    rows = [("scenario", sc.name), ("laws", f"{sim.laws.label} [{sim.laws.description}]"),
            ("robots", f"{sc.n_robots}"), ("contacts", sim.contacts_mode),
            ("step", f"{sim.k} (of run.steps = {sc.run.steps})")]
    cells = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                    f"<td style='text-align:left'>{html.escape(v)}</td></tr>" for k, v in rows)
    p = sim._stepper.p if sim._stepper is not None else sim.p0
    positions = np.asarray(p)[None]
    opt = VideoOptions(size=size, trails=False)
    fr = FrameRenderer(sc, sim.laws.label, opt, trajectory_window(sc, positions, size))
    fr.draw(int(sim.k), positions[0])
    png = base64.b64encode(Frame(int(sim.k), fr.rgb().copy()).png()).decode("ascii")
    return (f"<div><table>{cells}</table>"
            f'<img src="data:image/png;base64,{png}" alt="the current state"></div>')

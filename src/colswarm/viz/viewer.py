"""``colswarm view``: a live pygame-ce window on a simulation, or a replay of a
run folder with a timeline.

    viewer = Viewer(LiveSource(Simulation(scenario)), size=(1280, 720))
    viewer.frame()        # handle the queued events, step, draw, flip
    viewer.loop()         # until Q / Esc / the window is closed

The swarm is drawn by :class:`colswarm.viz.render.FrameRenderer` (vectorised: no
per-robot Python loop) on a surface the size of the window rounded down to a
multiple of 16 (the rest of the window, under 16 px at the right and the
bottom, is left white, so that the frame's tick labels are all in view); the
viewer moves its camera (``x0``, ``y_top``, ``scale``), adds the HUD, the
inspector of the selected robot, the contacts, the timeline and the help, and
records the window with the same encoder as ``--video``.

The viewer's overlays are laid out each frame from their measured text sizes
(``font.size``), each on a white box, off each other and off everything the
renderer drew besides the scene (its step line, parameter line, colour bars,
tick marks and labels, axis caption, scale label: the rectangles of its blits,
recorded as it draws, ``frame_rects()``).  They are placed in the order
timeline, HUD, help, inspector, each at the free spot nearest its corner
(``place``); where an overlay fits nowhere whole it drops lines in its stated
order (``hud_lines``, ``inspector_lines``, the help's columns) and, failing
all, is not drawn (``dropped``).  ``overlay_rects()`` gives what was drawn.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario
from ..controller import Control, Controller, Geometry, fresh_pairs
from ..laws import potentials as pot
from ..patterns import PATTERNS
from ..records import read_run, remove_stale_temps, run_scenario, write_output
from ..scene import shapes
from ..simulate import Diverged
from .render import (
    MAX_DOT_RADIUS_PX,
    TEMP_SUFFIX,
    WHITE,
    FrameRenderer,
    VideoOptions,
    VideoWriter,
    _pygame,
    scenario_window,
    trajectory_window,
)

CONTROLS = (
    ("space", "pause / resume"),
    ("Right / Left", "one step (live) or one frame (replay; Left: back)"),
    ("+ / -", "steps (live) or frames (replay) per drawn frame"),
    ("wheel", "zoom at the cursor"),
    ("drag", "pan"),
    ("click", "select a robot (inspector); click empty space: none"),
    ("F", "follow the swarm"),
    ("T", "trails"),
    ("G", "obstacle potential in force (as the selected robot sees it)"),
    ("E", "colour by formation error"),
    ("C", "contacts"),
    ("1-5", "pattern (a)-(e), live, from the next step on"),
    ("S", "screenshot PNG"),
    ("R", "start / stop recording the window to MP4"),
    ("Home / End", "replay: first / last frame (or click the timeline)"),
    ("H", "this help"),
    ("Q / Esc", "quit"),
)

HUD_BG = (255, 255, 255)
TEXT = (0, 0, 0)
RED = (220, 30, 30)
TERM_COLOURS = {"uf": (30, 90, 220), "ug": (30, 160, 60), "uc": (200, 120, 0),
                "uo": (200, 30, 160), "u": (0, 0, 0)}
ZOOM_STEP = 1.25
#: screenshots and recordings are SHOT_PREFIX<step>.png, SHOT_PREFIX<time>.mp4 (then -2, ...)
SHOT_PREFIX = "colswarm-view-"
CLICK_PX = 12  # a click selects the nearest robot within this many pixels
DRAG_PX = 4  # a press that moves farther is a drag (pan), not a click


class ViewError(Exception):
    """The viewer cannot start (no display): one line, exit 2."""


def display_problem() -> str | None:
    """Why no window can open here, or None."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return ("no display ($DISPLAY is not set): `colswarm view` needs a window; "
                "write a video instead with `colswarm run SCENARIO --video FILE.mp4` "
                "or `colswarm render RUN_DIR -o FILE.mp4`")
    return None


def _floor16(v: int) -> int:
    return max(16, v // 16 * 16)


# ------------------------------------------------------------------ layout
MARGIN = 4  # an overlay keeps this far from the window's edges
GAP = 3  # and this far from another overlay and from the frame's own texts
PAD = (5, 2)  # the box around an overlay's text, x and y
BORDER = (150, 150, 150)
TIMELINE_BAR = 12  # the timeline's bar height, pixels
QUANTUM = 8  # box widths round up to this (a HUD whose numbers change stays put)
COLUMN_GAP = 10  # between the columns of a box (the help's keys and what they do)
TRAIL_CHUNK = 250_000  # trail segments drawn per call when trails are drawn afresh
TRAIL_BUDGET = 500_000  # and at most this many (from every s-th frame beyond)
TRAIL_REST_S = 0.3  # trails scrolled with the view are drawn afresh once it rests this long


def place(size: tuple[int, int], taken: np.ndarray, bounds: tuple[int, int],
          want: tuple[float, float]) -> tuple[int, int] | None:
    """The top-left corner nearest to ``want`` (in x + y distance) at which a
    box of ``size`` lies inside ``bounds`` (MARGIN from each edge) and overlaps
    none of ``taken`` ((K, 4) rows x0, y0, x1, y1, grown by GAP already), or
    None where there is no such place.

    The candidates are the bounds and the edges of the taken boxes in each axis
    (any free place slides up and then left onto one of them), so a place is
    found whenever one exists."""
    w, h = size
    lo_x, hi_x = MARGIN, bounds[0] - MARGIN - w
    lo_y, hi_y = MARGIN, bounds[1] - MARGIN - h
    if hi_x < lo_x or hi_y < lo_y:
        return None
    t = np.asarray(taken, dtype=float).reshape(-1, 4)
    xs = np.unique(np.clip(np.round(np.concatenate(
        [[lo_x, hi_x, want[0]], t[:, 2], t[:, 0] - w])), lo_x, hi_x))
    ys = np.unique(np.clip(np.round(np.concatenate(
        [[lo_y, hi_y, want[1]], t[:, 3], t[:, 1] - h])), lo_y, hi_y))
    X, Y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    cost = np.abs(X - want[0]) + np.abs(Y - want[1])
    if len(t):  # one pass over the taken boxes, the candidates a vector
        hit = np.zeros(len(X), dtype=bool)
        for x0, y0, x1, y1 in t:
            hit |= (X < x1) & (X + w > x0) & (Y < y1) & (Y + h > y0)
        cost[hit] = np.inf
    k = int(np.argmin(cost))
    if not math.isfinite(cost[k]):
        return None
    return int(X[k]), int(Y[k])


def elide(font: Any, text: str, width: int, keep_end: bool = False) -> str:
    """``text`` as it is, or cut (with "...") to ``width`` pixels as the font
    measures it: its start kept, or its end (a file's name) with keep_end."""
    if font.size(text)[0] <= width:
        return text
    lo, hi = 0, len(text)  # the most characters that fit with the ellipsis
    while lo < hi:
        mid = (lo + hi + 1) // 2
        part = "..." + text[-mid:] if keep_end else text[:mid] + "..."
        if font.size(part)[0] <= width:
            lo = mid
        else:
            hi = mid - 1
    if lo == 0:
        return ""
    return "..." + text[-lo:] if keep_end else text[:lo] + "..."


@dataclasses.dataclass
class Overlay:
    """One overlay as laid out: its rectangle in the window, the lines it shows
    (cells split by tabs, set in measured columns) and how many it left out."""

    name: str
    rect: Any  # pygame.Rect
    lines: list[str]
    left_out: int = 0


def _recording_surface(pg: Any, size: tuple[int, int]) -> Any:
    """A 32-bit surface that keeps (source, rectangle) of every blit onto it:
    the frame's surface, so that the viewer knows where the renderer put its
    texts, tick marks and colour bars (``Viewer.frame_rects``)."""
    global _RECORDING
    if _RECORDING is None:
        class RecordingSurface(pg.Surface):  # type: ignore[name-defined,misc]
            def __init__(self, *args: Any, **kw: Any) -> None:
                super().__init__(*args, **kw)
                self.drawn: list[tuple[Any, Any]] = []

            def blit(self, source: Any, dest: Any, area: Any = None,
                     special_flags: int = 0) -> Any:
                r = super().blit(source, dest, area, special_flags)
                self.drawn.append((source, r))
                return r

            def blits(self, blit_sequence: Any, doreturn: Any = True) -> Any:
                out = [self.blit(*item) for item in blit_sequence]
                return out if doreturn else None

        _RECORDING = RecordingSurface
    return _RECORDING(size, depth=32)


_RECORDING: Any = None


class _DrawRecorder:
    """pygame.draw whose drawings on a recording surface are recorded there too
    (the frame's scale bar is lines, not a blit)."""

    def __init__(self, draw: Any):
        self._draw = draw

    def __getattr__(self, name: str) -> Any:
        fn = getattr(self._draw, name)
        if not callable(fn):
            return fn

        def recorded(surface: Any, *args: Any, **kw: Any) -> Any:
            r = fn(surface, *args, **kw)
            drawn = getattr(surface, "drawn", None)
            if drawn is not None and r is not None:
                drawn.append((None, r))
            return r
        return recorded


class _PygameRecorder:
    """pygame, its draw module a _DrawRecorder: the frame renderer's ``pg``."""

    def __init__(self, pg: Any):
        self._pg = pg
        self.draw = _DrawRecorder(pg.draw)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pg, name)


# ------------------------------------------------------------------ sources
class LiveSource:
    """A Simulation stepped as the viewer draws."""

    live = True

    def __init__(self, sim: Any):
        self.sim = sim
        self.scenario: Scenario = sim.scenario
        self.message = ""
        self.steps_done = 0  # simulated steps (for the steps/s of the HUD)

    @property
    def k(self) -> int:
        return int(self.sim.k)

    @property
    def positions(self) -> np.ndarray:
        return self.sim.state.positions

    @property
    def label(self) -> str:
        return str(self.sim.laws.label)

    def advance(self, n: int) -> None:

        for _ in range(n):
            try:
                self.sim.step()
            except Diverged as e:
                self.message = str(e)
                raise
            self.steps_done += 1

    def back(self) -> None:  # a live simulation does not go back
        pass

    def recorded_frames(self) -> np.ndarray:
        """The frames the simulation recorded so far (every run.record_every
        steps), (m, N, 2), a view: the path the trails are drawn from afresh."""
        st = self.sim._live()
        return st.frames.a[: len(st.recorded)]

    def metrics(self) -> dict[str, float]:
        return dict(self.sim.state.metrics)

    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        c = self.sim.state.contacts
        return c.robot_robot, c.robot_obstacle

    def control(self) -> tuple[Control, Geometry, Controller]:
        st = self.sim._live()
        st.record()
        return st.control, st.geom, st.ctrl

    def set_pattern(self, pattern: str) -> None:
        self.sim.set("control.pattern", pattern)
        self.scenario = self.sim.scenario


class ReplaySource:
    """The frames of a run folder, one at a time."""

    live = False

    def __init__(self, folder: Path):

        run = read_run(folder)
        self.folder = Path(folder)
        self.scenario = run_scenario(folder, run["manifest"], run["positions"].shape[1])
        self.label = str(run["manifest"]["pattern_label"])
        self.frames = run["positions"]
        self.steps = run["steps"].astype(int)
        self.metric_cols = run["metrics"]
        self.index = 0
        self.message = ""
        self.steps_done = 0
        self._ctrl: Controller | None = None
        self._cache: tuple[int, Control, Geometry] | None = None

    @property
    def k(self) -> int:
        return int(self.steps[self.index])

    @property
    def positions(self) -> np.ndarray:
        return self.frames[self.index]

    def seek(self, index: int) -> None:
        self.index = int(np.clip(index, 0, len(self.frames) - 1))

    def seek_step(self, k: int) -> None:
        """The recorded frame at or before step k."""
        self.seek(int(np.searchsorted(self.steps, k, side="right")) - 1)

    def advance(self, n: int) -> None:
        before = self.index
        self.seek(self.index + n)
        self.steps_done += self.index - before

    def back(self) -> None:
        self.seek(self.index - 1)

    def metrics(self) -> dict[str, float]:
        steps = self.metric_cols["step"]
        i = int(np.searchsorted(steps, self.k))
        i = min(i, len(steps) - 1)
        return {c: float(v[i]) for c, v in self.metric_cols.items()}

    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Overlapping circles at the frame (the run keeps counts, not pairs)."""

        sc, p = self.scenario, self.positions
        r = sc.robot.radius
        pi, pj = fresh_pairs(p, 2 * r)
        rr = np.stack([pi, pj], axis=1)
        ctrl = self.controller()
        if ctrl.shaped:  # the signed distance to each core (colswarm.scene.shapes)
            d = shapes.core_offsets(p, ctrl.po, ctrl.cores)[1]
        else:
            d = np.sqrt(((p[:, None, :] - ctrl.po[None]) ** 2).sum(-1)) if len(ctrl.R) else \
                np.zeros((len(p), 0))
        ro = np.argwhere(d < r + ctrl.R[None, :])
        return rr, ro

    def controller(self) -> Controller:
        if self._ctrl is None:
            self._ctrl = Controller(self.scenario, self.scenario.laws())
        return self._ctrl

    def control(self) -> tuple[Control, Geometry, Controller]:
        """The controller at the frame's positions (what it computed at that step)."""
        if self._cache is None or self._cache[0] != self.index:
            control, geom = self.controller()(self.positions)
            geom._settle()
            self._cache = (self.index, control, geom)
        return self._cache[1], self._cache[2], self.controller()

    def set_pattern(self, pattern: str) -> None:
        self.message = "a replay keeps its pattern"


# ------------------------------------------------------------------ viewer
@dataclasses.dataclass
class Inspection:
    """What the inspector shows of robot i: the controller's own values."""

    i: int
    rank: int
    file: int
    position: np.ndarray
    terms: dict[str, np.ndarray]  # uf, ug, uc, uo, u: (2,) each
    edges: dict[str, float]  # neighbour direction -> a_ij
    # per obstacle: ah, theta, w, sigma_x, sigma_y (your own potential: ah, theta, V, dV/dx, dV/dy)
    obstacles: list[dict[str, float]]


def inspect(ctrl: Controller, control: Control, geom: Geometry, i: int,
            p: np.ndarray) -> Inspection:
    """Robot i's terms, edge weights and obstacle shape, as the controller has them."""
    grid = ctrl.graph
    terms = {t: np.array(getattr(control, t)[i]) for t in Control.TERMS}
    terms["u"] = terms["uf"] + terms["ug"] + terms["uc"] + terms["uo"]
    src, dst = grid.edges
    edges = {}
    for name, j in grid.neighbours(i).items():
        hit = np.nonzero((src == i) & (dst == j))[0]
        if len(hit):
            edges[name] = float(geom.weights[hit[0]])
    c = ctrl.c
    diff, dist = geom.obstacle_diff[i:i + 1], geom.obstacle_dist[i:i + 1]
    detected = geom.detected[i:i + 1]
    theta = pot.relative_angle(diff, np.abs(dist) if ctrl.shaped else dist)
    obstacles = []
    if ctrl.user_potential:  # your own potential: V and its gradient, as the law gives them
        return Inspection(i, int(grid.rank[i]), int(grid.file[i]), np.array(p[i]), terms, edges,
                          _user_obstacles(ctrl, diff, dist, detected, theta))
    _, wx, wy = ctrl.obstacle_shape(diff, dist, detected)
    for o in range(len(ctrl.R)):
        ah = bool(detected[0, o])
        w = float(pot.obstacle_angle_weight(ctrl.potential, theta[:, o:o + 1], c)[0, 0])
        obstacles.append({"ah": float(ah), "theta": float(theta[0, o]), "w": w,
                          "sigma_x": float(wx[0, o] - ctrl.sigma_o[o]),
                          "sigma_y": float(wy[0, o] - ctrl.sigma_o[o])})
    return Inspection(i, int(grid.rank[i]), int(grid.file[i]), np.array(p[i]), terms, edges,
                      obstacles)


def _user_obstacles(ctrl: Controller, diff: np.ndarray, dist: np.ndarray, detected: np.ndarray,
                    theta: np.ndarray) -> list[dict[str, float]]:
    """Per obstacle, for a user potential (colswarm.laws.user): ah, theta, and
    where detected V and dV/dx, dV/dy at the robot (else 0: it feels nothing)."""
    rows, cols, dx, dy, ctx = ctrl._pair_context(diff, dist, detected)
    V = gx = gy = np.zeros(0)
    if len(rows):
        V, gx, gy = ctrl.potential.evaluate(dx, dy, ctx)
    out = []
    for o in range(len(ctrl.R)):
        hit = np.nonzero(cols == o)[0]
        k = int(hit[0]) if len(hit) else -1
        out.append({"ah": float(detected[0, o]), "theta": float(theta[0, o]),
                    "V": float(V[k]) if k >= 0 else 0.0,
                    "dV/dx": float(gx[k]) if k >= 0 else 0.0,
                    "dV/dy": float(gy[k]) if k >= 0 else 0.0})
    return out


class Viewer:
    """The window, its camera and its state; ``frame()`` does one frame."""

    def __init__(self, source: Any, size: tuple[int, int] = (1280, 720),
                 shots: Path | None = None, fps_cap: int | None = 60, headless: bool = False):
        """``headless``: draw into SDL's dummy display (no window, no X server):
        everything but what a real window adds (tests, the layout)."""

        pg = _pygame()
        self.pg = pg
        # render.py's frames default to SDL's dummy driver (no window): a viewer
        # needs the real one, unless headless; the variable is put back after
        # (SDL reads it when the display starts)
        saved = os.environ.get("SDL_VIDEODRIVER")
        if headless:
            os.environ["SDL_VIDEODRIVER"] = "dummy"
        elif (saved or "dummy") == "dummy":
            os.environ["SDL_VIDEODRIVER"] = "x11" if os.environ.get("DISPLAY") else "wayland"
        try:
            pg.display.init()
        finally:
            if saved is None:
                os.environ.pop("SDL_VIDEODRIVER", None)
            else:
                os.environ["SDL_VIDEODRIVER"] = saved
        self.source = source
        self.sc: Scenario = source.scenario
        self.screen = pg.display.set_mode(size, pg.RESIZABLE)
        pg.display.set_caption(f"colswarm view: {self.sc.name}")
        self.shots = Path(shots) if shots is not None else Path.cwd()
        self.paused = False
        self.per_frame = 1  # steps (live) or frames (replay) per drawn frame
        self.follow = False
        self.show_help = False
        self.show_contacts = False
        self.selected: int | None = None
        self.inspection: Inspection | None = None
        self.quit = False
        self.writer: VideoWriter | None = None
        self.recording_path: Path | None = None
        self.frames_drawn = 0
        self.fps_cap = fps_cap
        self.clock = pg.time.Clock()
        self._drag: tuple[tuple[int, int], tuple[int, int], bool] | None = None
        self._times: list[float] = []  # wall time of recent frames
        self._steps: list[tuple[float, int]] = []
        self.note = ""
        self._shot_due = False
        self._full = True
        self._dirty: list[Any] = []
        self._last_dirty: list[Any] = []
        self._last_box: Any = None
        # what the frame drew on the last frame (frame_rects), what the overlays
        # took (overlay_rects), the overlays that found no room, the layout's cache
        self._frame_drawn: list[tuple[Any, Any]] = []
        self.overlays: list[Overlay] = []
        self.dropped: list[str] = []
        self._layout_cache: dict[Any, Overlay | None] = {}
        # how far the trails are drawn: the replay's frame index (or, live, the
        # step); None: to be drawn afresh from the recorded path (_sync_trails)
        self._trail_at: int | None = None
        self._trail_moved: float | None = None  # when the trails last scrolled with the view
        w, h = self.screen.get_size()
        self.opt = VideoOptions(size=(_floor16(w), _floor16(h)), trails=True)
        if source.live:
            window = scenario_window(self.sc, self.opt.size)
        else:
            window = trajectory_window(self.sc, source.frames, self.opt.size)
        self.fr = self._renderer(window)
        self._fit(window, self.opt.size)
        self.font = self._font()

    def _renderer(self, window: tuple[float, float, float, float]) -> FrameRenderer:
        """The frame's renderer, drawing on a surface that records its blits."""
        fr = FrameRenderer(self.sc, self.source.label, self.opt, window)
        fr.surface = _recording_surface(self.pg, (fr.W, fr.H))
        fr.pg = _PygameRecorder(self.pg)  # its lines (the scale bar) recorded too
        return fr

    def _font(self) -> Any:
        """The overlays' font: 20 px at 720 px of height and more, down to 14."""
        self._layout_cache.clear()
        return self.pg.font.Font(None, int(np.clip(self.size[1] // 36, 14, 20)))

    # ---------------------------------------------------------------- camera
    def _fit(self, window: tuple[float, float, float, float], size: tuple[int, int]) -> None:
        x0, x1, y0, y1 = window
        w, h = size
        scale = min(w / (x1 - x0), h / (y1 - y0))
        self.set_camera((x0 + x1) / 2 - w / (2 * scale), (y0 + y1) / 2 + h / (2 * scale), scale)

    @property
    def size(self) -> tuple[int, int]:
        return self.screen.get_size()

    def set_camera(self, x0: float, y_top: float, scale: float) -> None:
        fr = self.fr
        # a move by whole pixels at the same scale (a drag, F): the trails scroll
        # with the view (drawn afresh from the path once the camera rests)
        sx, sy = (fr.x0 - x0) * scale, (y_top - fr.y_top) * scale
        scroll = (scale == fr.scale and self._trail_at is not None
                  and abs(sx - round(sx)) < 1e-3 and abs(sy - round(sy)) < 1e-3
                  and abs(sx) < fr.W and abs(sy) < fr.H)
        fr.x0, fr.y_top, fr.scale = float(x0), float(y_top), float(scale)
        r_px = min(self.sc.robot.radius * scale, float(MAX_DOT_RADIUS_PX))
        rad = max(math.floor(r_px), 0)
        oy, ox = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        inside = ox * ox + oy * oy <= max(r_px, 0.5) ** 2
        fr.disk, fr.dot_radius = (ox[inside], oy[inside]), rad
        fr.bars = []
        if scroll:
            self._scroll_trails(round(sx), round(sy))
        else:
            self._invalidate()

    def _scroll_trails(self, dx: int, dy: int) -> None:
        """The view moved by (dx, dy) pixels: the trails move with it, the strips
        it uncovered are blank until the camera rests (TRAIL_REST_S), when the
        trails are drawn afresh (the path that was out of view)."""
        fr = self.fr
        fr.trail.scroll(dx, dy)
        for strip in ((0, 0, dx, fr.H) if dx > 0 else (fr.W + dx, 0, -dx, fr.H),
                      (0, 0, fr.W, dy) if dy > 0 else (0, fr.H + dy, fr.W, -dy)):
            if strip[2] > 0 and strip[3] > 0:
                fr.trail.fill(WHITE, strip)
        self._full = True
        fr.base = None
        fr.obstacle_mask = None
        self._trail_moved = time.perf_counter()

    def _invalidate(self) -> None:
        self._full = True  # the next frame updates the whole window
        fr = self.fr
        fr.base = None
        fr.obstacle_mask = None
        fr.trail.fill(WHITE)
        fr.prev = None
        self._trail_at = None  # drawn afresh, from the recorded path (_sync_trails)

    def to_world(self, px: float, py: float) -> tuple[float, float]:
        """The world point at the centre of the window pixel (px, py)... at its corner."""
        fr = self.fr
        return fr.x0 + px / fr.scale, fr.y_top - py / fr.scale

    def to_pixel(self, x: float, y: float) -> tuple[float, float]:
        fr = self.fr
        return (x - fr.x0) * fr.scale, (fr.y_top - y) * fr.scale

    def zoom(self, factor: float, at: tuple[int, int]) -> None:
        """Zoom by ``factor`` keeping the world point under pixel ``at`` fixed."""
        wx, wy = self.to_world(*at)
        scale = self.fr.scale * factor
        span = max(self.size) / scale
        if not 1e-6 <= span <= 1e12:
            return
        self.set_camera(wx - at[0] / scale, wy + at[1] / scale, scale)

    def pan(self, dx: int, dy: int) -> None:
        fr = self.fr
        self.set_camera(fr.x0 - dx / fr.scale, fr.y_top + dy / fr.scale, fr.scale)

    def resize(self, size: tuple[int, int]) -> None:
        pg = self.pg
        w, h = max(size[0], 64), max(size[1], 64)
        if pg.display.get_surface() is None or self.screen.get_size() != (w, h):
            self.screen = pg.display.set_mode((w, h), pg.RESIZABLE)
        fr = self.fr
        cam = (fr.x0, fr.y_top, fr.scale)
        w, h = self.size
        self.opt = dataclasses.replace(self.opt, size=(_floor16(w), _floor16(h)))
        new = self._renderer((0.0, 1.0, 0.0, 1.0))
        new.field_at = fr.field_at
        self.fr = new
        self.font = self._font()
        self.set_camera(*cam)
        self._invalidate()  # a new renderer: its trails drawn afresh

    def _set_option(self, **kw: Any) -> None:
        """T, G, E: a renderer of the new options (its colour bars, the field's
        scale are its own, built once), the same camera; the trails drawn afresh."""
        self.opt = dataclasses.replace(self.opt, **kw)
        self.resize(self.size)

    # ---------------------------------------------------------------- select
    def select_at(self, px: int, py: int) -> int | None:
        """Select the robot nearest to pixel (px, py) within CLICK_PX, or none."""
        p = self.source.positions
        fx, fy = self.fr._pixel_floats(p)
        d2 = (fx - px) ** 2 + (fy - py) ** 2
        i = int(np.argmin(d2))
        self.selected = i if d2[i] <= CLICK_PX ** 2 else None
        if self.opt.field:
            self._invalidate()
        return self.selected

    def inspect(self) -> Inspection | None:
        if self.selected is None:
            self.inspection = None
            return None
        control, geom, ctrl = self.source.control()
        self.inspection = inspect(ctrl, control, geom, self.selected, self.source.positions)
        return self.inspection

    # ---------------------------------------------------------------- events
    def handle(self, ev: Any) -> None:
        pg = self.pg
        if ev.type == pg.QUIT:
            self.quit = True
        elif ev.type == pg.VIDEORESIZE:
            self.resize((ev.w, ev.h))
        elif ev.type == pg.KEYDOWN:
            self._key(ev)
        elif ev.type == pg.MOUSEWHEEL:
            at = ev.dict.get("pos") or pg.mouse.get_pos()
            if ev.y:
                self.zoom(ZOOM_STEP ** ev.y, at)
        elif ev.type == pg.MOUSEBUTTONDOWN and ev.button == 1:
            self._drag = (ev.pos, ev.pos, False)
        elif ev.type == pg.MOUSEMOTION and self._drag is not None:
            start, last, moved = self._drag
            moved = moved or math.dist(start, ev.pos) > DRAG_PX
            if moved:
                self.pan(ev.pos[0] - last[0], ev.pos[1] - last[1])
                self.follow = False
            self._drag = (start, ev.pos, moved)
        elif ev.type == pg.MOUSEBUTTONUP and ev.button == 1:
            drag, self._drag = self._drag, None
            if drag is not None and not drag[2]:
                if not self.source.live and self._timeline_hit(ev.pos):
                    return
                if any(ov.rect.collidepoint(ev.pos) for ov in self.overlays):
                    return  # a click on the HUD, the help or the inspector selects nothing
                self.select_at(*ev.pos)

    def _key(self, ev: Any) -> None:
        pg = self.pg
        key, src = ev.key, self.source
        if key in (pg.K_q, pg.K_ESCAPE):
            self.quit = True
        elif key == pg.K_SPACE:
            self.paused = not self.paused
        elif key == pg.K_RIGHT:
            self.paused = True
            self._advance(1)
        elif key == pg.K_LEFT:
            self.paused = True
            src.back()
            self._invalidate()
        elif key in (pg.K_PLUS, pg.K_EQUALS, pg.K_KP_PLUS):
            self.per_frame = min(self.per_frame * 2, 1024)
        elif key in (pg.K_MINUS, pg.K_KP_MINUS):
            self.per_frame = max(self.per_frame // 2, 1)
        elif key == pg.K_f:
            self.follow = not self.follow
        elif key == pg.K_t:
            self._set_option(trails=not self.opt.trails)
        elif key == pg.K_g:
            self._set_option(field=not self.opt.field)
        elif key == pg.K_e:
            self._set_option(colour="plain" if self.opt.colour == "error" else "error")
        elif key == pg.K_c:
            self.show_contacts = not self.show_contacts
            self._full = True
        elif key == pg.K_h:
            self.show_help = not self.show_help
            self._full = True
        elif key == pg.K_s:
            self._shot_due = True  # of this frame, once drawn
        elif key == pg.K_r:
            self.toggle_recording()
        elif key == pg.K_HOME and not src.live:
            src.seek(0)
            self._invalidate()
        elif key == pg.K_END and not src.live:
            src.seek(len(src.frames) - 1)
            self._invalidate()
        elif pg.K_1 <= key <= pg.K_5:
            pattern = list(PATTERNS)[key - pg.K_1]
            try:
                src.set_pattern(pattern)
            except Exception as e:  # noqa: BLE001 - a rejected parameter: shown, not fatal
                self.note = str(e)
                return
            self.sc = src.scenario
            self.resize(self.size)  # a renderer of the new laws (its parameter line), same camera
            self.note = src.message or f"pattern {src.label} from step {src.k}"

    def _timeline_rect(self) -> tuple[int, int, int, int]:
        """The timeline's bar (x, y, w, h) as last drawn ((0, 0, 0, 0) if not drawn)."""
        for ov in self.overlays:
            if ov.name == "timeline":
                return self._timeline_bar(ov)
        return 0, 0, 0, 0

    def _timeline_hit(self, pos: tuple[int, int]) -> bool:
        x, y, w, h = self._timeline_rect()
        if w <= 0 or not (x <= pos[0] <= x + w and y - 6 <= pos[1] <= y + h + 6):
            return False
        src = self.source
        src.seek(round((pos[0] - x) / max(w, 1) * (len(src.frames) - 1)))
        self.paused = True
        self._invalidate()
        return True

    def _advance(self, n: int) -> None:

        try:
            self.source.advance(n)
        except Diverged as e:
            self.paused = True
            self.note = str(e)
        self._steps.append((time.perf_counter(), self.source.steps_done))

    # ---------------------------------------------------------------- frames
    def frame(self) -> None:
        """Handle the queued events, advance (unless paused), draw and flip."""
        for ev in self.pg.event.get():
            self.handle(ev)
            if self.quit:
                return
        if not self.paused:
            self._advance(self.per_frame)
        self.draw()
        self.present()
        if self._shot_due:
            self._shot_due = False
            try:
                self.screenshot()
            except OSError as e:  # a full disk, an unwritable folder: shown, not fatal
                self.note = f"screenshot not written: {e.strerror or e}"
        if self.writer is not None:
            try:
                self.writer.write(self._window_bytes())
            except OSError as e:  # a full disk: the writer removed its file; shown, not fatal
                self.writer = None
                self.note = f"recording stopped, not written: {e}".splitlines()[0]
        self.frames_drawn += 1
        self._times.append(time.perf_counter())
        del self._times[:-30]
        del self._steps[:-30]
        if self.fps_cap:
            self.clock.tick(self.fps_cap)

    def present(self) -> None:
        """Show the frame: the whole window, or (nothing else having changed) only
        the rectangles drawn on this frame and the last: the swarm's box, the
        overlays, the frame's texts that changed.  Under X the copy to the
        server is most of a frame's cost."""
        pg = self.pg
        if self._full or self.show_help or self.follow:
            pg.display.flip()
        else:
            pg.display.update(self._dirty + self._last_dirty)
        self._last_dirty = self._dirty
        self._full = False

    def _swarm_rect(self, p: np.ndarray) -> Any:
        fx, fy = self.fr._pixel_floats(p)
        pad = self.fr.dot_radius + 4
        if not len(fx):
            return self.pg.Rect(0, 0, 0, 0)
        x0, x1 = int(np.floor(fx.min())) - pad, int(np.ceil(fx.max())) + pad
        y0, y1 = int(np.floor(fy.min())) - pad, int(np.ceil(fy.max())) + pad
        w, h = self.size
        x0, x1, y0, y1 = max(x0, 0), min(x1, w), max(y0, 0), min(y1, h)
        return self.pg.Rect(x0, y0, max(x1 - x0, 0), max(y1 - y0, 0))

    def draw(self) -> None:
        fr, src = self.fr, self.source
        p = src.positions
        w, h = self.size
        # the rectangles this frame changes (see present): the swarm where it was
        # and is, the frame's texts that changed, the overlays
        box = self._swarm_rect(p)
        self._dirty = [box, self._last_box]
        self._last_box = box
        if self.follow:
            c = np.median(p, axis=0)
            want = (float(c[0]) - w / (2 * fr.scale), float(c[1]) + h / (2 * fr.scale))
            if math.isfinite(want[0]) and math.isfinite(want[1]) \
                    and abs(want[0] - fr.x0) * fr.scale + abs(want[1] - fr.y_top) * fr.scale >= 1:
                # by whole pixels: the trails scroll with the view
                self.set_camera(fr.x0 + round((want[0] - fr.x0) * fr.scale) / fr.scale,
                                fr.y_top + round((want[1] - fr.y_top) * fr.scale) / fr.scale,
                                fr.scale)
        if self.opt.field:
            at = None if self.selected is None else p[self.selected].copy()
            if (at is None) != (fr.field_at is None) or at is not None:
                fr.field_at = at
                fr.base = None
        if self._trail_moved is not None and time.perf_counter() - self._trail_moved > TRAIL_REST_S:
            self._trail_moved = None  # the camera rests: the path that was out of view too
            self._trail_at = None
        if self.opt.trails:
            self._sync_trails(p)
        fr.surface.drawn.clear()
        fr.draw(src.k, p)
        before = {(id(s), tuple(r)) for s, r in self._frame_drawn}
        # the frame's own blits but the full-frame layers (background, trails);
        # the surfaces are kept (their ids stay unique) until the next frame's
        self._frame_drawn = [(s, r) for s, r in fr.surface.drawn
                             if (s is None or s.get_size() != (fr.W, fr.H)) and r.w > 0 and r.h > 0]
        self._dirty += [r for s, r in self._frame_drawn if (id(s), tuple(r)) not in before]
        self.screen.blit(fr.surface, (0, 0))
        if fr.W < w:  # the window beyond the frame (under 16 px): white
            self.screen.fill(WHITE, (fr.W, 0, w - fr.W, h))
        if fr.H < h:
            self.screen.fill(WHITE, (0, fr.H, w, h - fr.H))
        if self.show_contacts:
            self._draw_contacts(p)
        self.inspect()
        if self.inspection is not None:
            self._draw_arrows(self.inspection)
        if self.show_contacts or self.inspection is not None:
            for _, r in self._frame_drawn:  # the frame's texts and marks over those marks
                self.screen.blit(fr.surface, r, area=r)
        self._draw_overlays()

    # ---------------------------------------------------------------- trails
    def _sync_trails(self, p: np.ndarray) -> None:
        """Make the renderer's trails the path up to the frame shown.  A replay's
        trails are its recorded frames 0..index: after a seek, Left, Home, a
        zoom, G or T they are drawn afresh from the frames (they were wiped and
        only what followed was drawn); played forward, the frames skipped by
        ``+`` are drawn too.  Live, after a wipe they are drawn afresh from the
        simulation's recorded frames (every run.record_every steps) and the
        positions now, and then the renderer adds each frame's segment."""
        fr, src = self.fr, self.source
        if src.live:
            if self._trail_at is None:
                fr.trail.fill(WHITE)
                frames = src.recorded_frames()
                self._trail_segments(frames, 0, len(frames) - 1)
                if len(frames):
                    fr.prev = np.array(frames[-1], dtype=float)
                    fr._trails(p)  # the last recorded frame to now
                fr.prev = np.array(p, dtype=float)
            self._trail_at = src.k
            return
        i = src.index
        if self._trail_at is None or i < self._trail_at:
            fr.trail.fill(WHITE)
            self._trail_at = 0
        self._trail_segments(src.frames, self._trail_at, i)
        self._trail_at = i
        fr.prev = np.array(p, dtype=float)  # the renderer's own segment is nil

    def _trail_segments(self, frames: np.ndarray, a: int, b: int) -> None:
        """Draw the trail segments frames[j] -> frames[j + 1], j = a..b-1, into the
        renderer's trails, a few hundred thousand segments a call; beyond
        TRAIL_BUDGET segments, from every s-th frame (and frame b) only, so that
        drawing the trails afresh takes well under a second at 10,000 robots."""
        fr = self.fr
        n = frames.shape[1] if frames.ndim == 3 else 0
        if b <= a or not n:
            return
        stride = max(1, -(-(b - a) * n // TRAIL_BUDGET))
        at = np.unique(np.append(np.arange(a, b, stride), b))
        chunk = max(1, TRAIL_CHUNK // n)
        for j in range(0, len(at) - 1, chunk):
            e = min(j + chunk, len(at) - 1)
            fr.prev = np.asarray(frames[at[j:e]], dtype=float).reshape(-1, 2)
            fr._trails(np.asarray(frames[at[j + 1:e + 1]], dtype=float).reshape(-1, 2))

    # ---------------------------------------------------------------- overlays
    def frame_rects(self) -> list[Any]:
        """The rectangles of what the renderer drew over the scene on the last
        frame: its blits (texts, tick marks, colour bars) and lines (the scale
        bar), as recorded."""
        return [r for _, r in self._frame_drawn]

    def overlay_rects(self) -> dict[str, Any]:
        """The viewer's overlays drawn on the last frame: name -> pygame.Rect
        (timeline, hud, help, inspector; one left out for want of room is in
        ``dropped``)."""
        return {ov.name: ov.rect for ov in self.overlays}

    def _draw_contacts(self, p: np.ndarray) -> None:
        rr, ro = self.source.contacts()
        idx = np.unique(np.concatenate([rr.ravel(), ro[:, 0] if len(ro) else []]).astype(np.intp))
        if not len(idx):
            return
        px, py = self.fr.to_pixels(p[idx])
        w, h = self.size
        pixels = self.pg.surfarray.pixels2d(self.screen)
        col = self.screen.map_rgb(RED)
        for dx in range(-2, 3):  # a 5 x 5 red square per robot in contact
            for dy in range(-2, 3):
                x, y = px + dx, py + dy
                ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
                pixels[x[ok], y[ok]] = col
        del pixels

    def rates(self) -> tuple[float, float]:
        """(simulated steps/s, drawn frames/s) over the last frames."""
        fps = sps = 0.0
        if len(self._times) >= 2 and self._times[-1] > self._times[0]:
            fps = (len(self._times) - 1) / (self._times[-1] - self._times[0])
        if len(self._steps) >= 2 and self._steps[-1][0] > self._steps[0][0]:
            sps = (self._steps[-1][1] - self._steps[0][1]) / (self._steps[-1][0] - self._steps[0][0])
        return sps, fps

    def hud_lines(self) -> list[str]:
        """The HUD, whole: the step, pattern, robots and state; the rates; the
        contacts; the formation error; the recording; the last note; "H: help".
        Short of room it drops, in this order: "H: help", the rates, the
        formation error, the contacts, the note, the recording (the step line
        stays; a line too wide is cut to the width)."""
        return [t for t, _ in self._hud_items()]

    def _hud_items(self) -> list[tuple[str, int]]:
        """The HUD's lines, each with its rank in the order they are dropped
        (0: kept; 1 goes first)."""
        src = self.source
        m = src.metrics()
        sps, fps = self.rates()
        n_rr, n_ro = int(m["contacts_robot_robot"]), int(m["contacts_robot_obstacle"])
        state = "paused" if self.paused else f"x{self.per_frame}"
        items = [(f"step {src.k}   pattern {src.label}   {self.sc.n_robots} robots   {state}", 0),
                 (f"{sps:.0f} steps/s   {fps:.0f} frames/s", 2),
                 (f"contacts {n_rr} robot-robot, {n_ro} robot-obstacle", 4),
                 (f"formation error mean {m['formation_error_mean']:.3g}", 3)]
        if self.writer is not None:
            items.append((f"REC {self.recording_path} ({self.writer.frames} frames)", 6))
        if self.note:
            items.append((self.note, 5))
        items.append(("H: help", 1))
        return items

    def inspector_lines(self, ins: Inspection) -> list[str]:
        """The inspector, whole: the robot, p, |u|, the four terms, the a_ij,
        one line per obstacle.  Short of room it drops the obstacles from the
        last (saying how many), then the a_ij, the terms, |u| and p."""
        longest = max(float(np.hypot(*v)) for v in ins.terms.values()) or 1.0
        where = f"rank {ins.rank}, file {ins.file}" if ins.file >= 0 else f"{ins.rank} hops " \
            "from a leader"
        lines = [f"robot {ins.i}: {where}",
                 f"p = ({ins.position[0]:.4f}, {ins.position[1]:.4f})",
                 f"|u| = {float(np.hypot(*ins.terms['u'])):.4g}  (arrows: 60 px = {longest:.3g})"]
        for t in ("uf", "ug", "uc", "uo"):
            v = ins.terms[t]
            lines.append(f"{t} = ({v[0]:+.4g}, {v[1]:+.4g})")
        lines.append("a_ij: " + "  ".join(f"{k} {v:.4g}" for k, v in ins.edges.items()))
        for o, d in enumerate(ins.obstacles):
            if "V" in d:  # your own potential
                lines.append(f"obstacle {o}: ah {d['ah']:.0f} theta {d['theta']:.3f} "
                             f"V {d['V']:.4g} grad ({d['dV/dx']:+.4g}, {d['dV/dy']:+.4g})")
                continue
            lines.append(f"obstacle {o}: ah {d['ah']:.0f} theta {d['theta']:.3f} w {d['w']:.3g} "
                         f"sx {d['sigma_x']:.3g} sy {d['sigma_y']:.3g}")
        return lines

    def _hud_variants(self, width: int) -> list[tuple[int, list[str]]]:
        items = self._hud_items()
        keep_end = {len(items) - 2} if self.note else set()  # a note ends in a file's name
        lines = [elide(self.font, t, width, keep_end=i in keep_end) for i, (t, _) in enumerate(items)]
        out = []
        for drop in range(7):  # rank 1, then 2, ... left out
            shown = [t for t, (_, rank) in zip(lines, items) if rank == 0 or rank > drop]
            out.append((len(lines) - len(shown), shown))
        return out

    def _inspector_variants(self, ins: Inspection, width: int) -> list[tuple[int, list[str]]]:
        lines = [elide(self.font, t, width) for t in self.inspector_lines(ins)]
        n_obs = len(ins.obstacles)
        head = lines[: len(lines) - n_obs]
        out = []
        for k in range(n_obs, -1, -1):  # k obstacles shown, the rest said
            rest = [f"(+ {n_obs - k} obstacles not shown)"] if k < n_obs else []
            out.append((n_obs - k, head + lines[len(head):len(head) + k] + rest))
        for keep in (7, 3, 2, 1):  # then the a_ij, the terms, |u| and p go
            out.append((len(lines) - keep, head[:keep]))
        return out

    def _help_variants(self, width: int) -> list[tuple[int, list[str]]]:
        rows = [f"{k}\t{elide(self.font, v, width // 2)}" for k, v in CONTROLS]
        title = "colswarm view: controls"
        half = -(-len(rows) // 2)
        two = [f"{a}\t{b}" for a, b in zip(rows[:half], rows[half:] + [""])]
        out = [(0, [title, *rows]), (0, [title, *two])]
        for n in range(len(rows) - 1, 0, -1):  # the first n rows, and where the rest are
            out.append((len(rows) - n, [title, *rows[:n], "more: colswarm view --help"]))
        return out

    def _measure(self, lines: list[str]) -> tuple[int, int]:
        """A box's size from its lines' measured widths (tab-separated cells set
        in columns) and the font's line height, rounded up to QUANTUM in width
        (where the window is that wide)."""
        cols = self._columns(lines)
        w = sum(cols) + COLUMN_GAP * max(len(cols) - 1, 0) + 2 * PAD[0]
        h = len(lines) * self.font.get_linesize() + 2 * PAD[1]
        q = -(-w // QUANTUM) * QUANTUM
        return (q if q <= self.size[0] - 2 * MARGIN else w), h

    def _columns(self, lines: list[str]) -> list[int]:
        cols: list[int] = []
        for line in lines:
            for c, cell in enumerate(line.split("\t")):
                cw = self.font.size(cell)[0]
                if c < len(cols):
                    cols[c] = max(cols[c], cw)
                else:
                    cols.append(cw)
        return cols

    def _timeline_variants(self) -> list[tuple[int, tuple[int, int]]]:
        """The timeline's widths, widest first: from the right of the frame's left
        column (its y tick labels) to the right margin, the window's width, half."""
        w, h = self.size
        left = max([r.right for r in self.frame_rects()  # the y axis' labels, not the top texts
                    if r.left < 16 and r.right < w // 4 and r.top > h // 4], default=0)
        label = self.font.size(f"{int(self.source.steps[-1])}")[0]
        h = max(TIMELINE_BAR, self.font.get_linesize()) + 2 * PAD[1]
        least = label + 2 * PAD[0] + GAP + 40  # a bar of 40 px at least
        return [(0, (width, h)) for width in (w - 2 * MARGIN - left - GAP, w - 2 * MARGIN,
                                              (w - 2 * MARGIN) // 2) if width >= least]

    def _timeline_bar(self, ov: Overlay) -> tuple[int, int, int, int]:
        r = ov.rect
        label = self.font.size(f"{int(self.source.steps[-1])}")[0]
        return (r.x + PAD[0], r.centery - TIMELINE_BAR // 2,
                r.w - 2 * PAD[0] - GAP - label, TIMELINE_BAR)

    def _want(self, corner: str, size: tuple[int, int]) -> tuple[float, float]:
        w, h = self.size
        return {"top-right": (w - MARGIN - size[0], MARGIN), "top-left": (MARGIN, MARGIN),
                "centre": ((w - size[0]) / 2, (h - size[1]) / 2),
                "bottom-right": (w - MARGIN - size[0], h - MARGIN - size[1])}[corner]

    def _lay(self, name: str, corner: str, sizes: list[tuple[int, tuple[int, int], list[str]]],
             taken: np.ndarray) -> Overlay | None:
        """The first of an overlay's variants (fullest first) that has a place."""
        cache = self._layout_cache
        if len(cache) > 512:
            cache.clear()
        key_t = (self.size, taken.tobytes())
        for left_out, size, lines in sizes:
            key = (name, corner, size, key_t)
            if key not in cache:
                at = place(size, taken, self.size, self._want(corner, size))
                cache[key] = None if at is None else Overlay(name, self.pg.Rect(at, size), [])
            got = cache[key]
            if got is not None:
                return Overlay(name, got.rect.copy(), lines, left_out)
        return None

    def _draw_overlays(self) -> None:
        """Lay out the overlays (timeline, HUD, help, inspector, in that order,
        each off the frame's texts and the overlays before it) and draw them."""
        w, _ = self.size
        rects = [(r.left - GAP, r.top - GAP, r.right + GAP, r.bottom + GAP)
                 for r in self.frame_rects()]
        # snapped outward to 4 px: a step number one digit wider moves nothing
        taken = np.array(rects, dtype=float).reshape(-1, 4)
        taken[:, :2] = np.floor(taken[:, :2] / 4) * 4
        taken[:, 2:] = np.ceil(taken[:, 2:] / 4) * 4
        self.overlays, self.dropped = [], []
        text_w = max(w - 2 * MARGIN - 2 * PAD[0], 8)
        specs: list[tuple[str, str, list[tuple[int, tuple[int, int], list[str]]]]] = []
        if not self.source.live:
            label = f"{self.source.k}"
            specs.append(("timeline", "bottom-right",
                          [(n, size, [label]) for n, size in self._timeline_variants()]))
        hud_w = min(text_w, max(int(0.6 * w), 200))
        specs.append(("hud", "top-right", [(n, self._measure(ls), ls)
                                           for n, ls in self._hud_variants(hud_w)]))
        if self.show_help:
            specs.append(("help", "centre", [(n, self._measure(ls), ls)
                                             for n, ls in self._help_variants(text_w)]))
        if self.inspection is not None:
            specs.append(("inspector", "top-left",
                          [(n, self._measure(ls), ls)
                           for n, ls in self._inspector_variants(self.inspection, hud_w)]))
        for name, corner, sizes in specs:
            ov = self._lay(name, corner, sizes, taken)
            if ov is None:
                self.dropped.append(name)
                continue
            self.overlays.append(ov)
            r = ov.rect
            taken = np.vstack([taken, [r.left - GAP, r.top - GAP, r.right + GAP, r.bottom + GAP]])
            self._draw_overlay(ov)

    def _draw_overlay(self, ov: Overlay) -> None:
        pg, screen = self.pg, self.screen
        screen.fill(HUD_BG, ov.rect)
        pg.draw.rect(screen, BORDER, ov.rect, 1)
        self._dirty.append(ov.rect)
        if ov.name == "timeline":
            src = self.source
            x, y, w, h = self._timeline_bar(ov)
            pg.draw.rect(screen, (200, 200, 200), (x, y, w, h))
            n = max(len(src.frames) - 1, 1)
            pg.draw.rect(screen, (60, 60, 200), (x, y, round(w * src.index / n), h))
            img = self.font.render(ov.lines[0], True, TEXT)
            screen.blit(img, (ov.rect.right - PAD[0] - img.get_width(),
                              ov.rect.centery - img.get_height() // 2))
            return
        cols = self._columns(ov.lines)
        x0, y = ov.rect.x + PAD[0], ov.rect.y + PAD[1]
        for line in ov.lines:
            x = x0
            for c, cell in enumerate(line.split("\t")):
                if cell:
                    screen.blit(self.font.render(cell, True, TEXT), (x, y))
                x += cols[c] + COLUMN_GAP
            y += self.font.get_linesize()

    def _draw_arrows(self, ins: Inspection) -> None:
        """The selected robot's four terms and u as arrows (the longest 60 px)."""
        pg = self.pg
        cx, cy = self.to_pixel(*ins.position)
        self._dirty.append(self.pg.Rect(int(cx) - 66, int(cy) - 66, 132, 132))
        longest = max(float(np.hypot(*v)) for v in ins.terms.values()) or 1.0
        gain = 60.0 / longest  # the longest arrow is 60 px
        for t, v in ins.terms.items():
            end = (cx + v[0] * gain, cy - v[1] * gain)
            pg.draw.line(self.screen, TERM_COLOURS[t], (cx, cy), end, 2)
            pg.draw.circle(self.screen, TERM_COLOURS[t], end, 3)
        pg.draw.circle(self.screen, RED, (cx, cy), 8, 1)

    # ---------------------------------------------------------------- output
    def _window_bytes(self) -> bytes:
        """The window, cropped to multiples of 16, as B, G, R, X bytes (bgr0)."""
        w, h = self.size
        sub = self.screen.subsurface((0, 0, w // 16 * 16, h // 16 * 16))
        return bytes(self.pg.image.tobytes(sub, "BGRA"))

    def screenshot(self, path: Path | None = None) -> Path:
        """Save the window as a PNG: by default ``colswarm-view-<step>.png`` in
        the shots folder, or the first free ``colswarm-view-<step>-<n>.png``
        (records.place_new: never over an existing file, another view's, another
        run's or another program's); a given ``path`` only where no file, or
        one colswarm wrote and nobody changed, is (records.write_output)."""

        pg, screen = self.pg, self.screen
        if path is None:  # first the temporaries of screenshots that a kill cut short
            remove_stale_temps(self.shots, [SHOT_PREFIX], prefix=True)
            path = write_output(self.shots / f"{SHOT_PREFIX}{self.source.k:06d}.png",
                                lambda fh: pg.image.save(screen, fh, "png"), new_name=True)
        else:
            path = write_output(Path(path), lambda fh: pg.image.save(screen, fh, "png"))
        self.note = f"screenshot {path}"
        return Path(path)

    def toggle_recording(self, path: Path | None = None) -> Path | None:
        """Start recording the window to an MP4 (the --video encoder), or stop."""
        if self.writer is not None:
            writer, self.writer = self.writer, None
            try:
                out = writer.close()
            except (OSError, ValueError) as e:  # a full disk: shown, not fatal
                self.note = f"recording not written: {e}".splitlines()[0]
                return None
            self.recording_path = out  # the name it took
            self.note = f"recorded {out} ({writer.frames} frames)"
            return out
        w, h = self.size
        if w < 16 or h < 16:
            self.note = "window too small to record"
            return None
        new_name = path is None  # then -2, -3, ... rather than over another recording
        if path is None:

            # the temporaries of recordings that a kill cut short (other names)
            remove_stale_temps(self.shots, [SHOT_PREFIX], TEMP_SUFFIX, prefix=True)
            path = self.shots / f"{SHOT_PREFIX}{time.strftime('%Y%m%d-%H%M%S')}.mp4"
        try:
            self.writer = VideoWriter(Path(path), (w // 16 * 16, h // 16 * 16), 30,
                                      new_name=new_name)
        except (OSError, ValueError) as e:  # RenderError: a file not ours there, no folder
            self.note = f"not recording: {e}".splitlines()[0]
            return None
        self.recording_path = Path(path)
        return None

    def close(self) -> None:
        if self.writer is not None:
            self.toggle_recording()
        self.pg.display.quit()

    def loop(self, frames: int | None = None) -> float:
        """Draw until quit (or ``frames`` frames); returns the frames/s drawn."""
        t0 = time.perf_counter()
        n = 0
        while not self.quit and (frames is None or n < frames):
            self.frame()
            n += 1
        dt = time.perf_counter() - t0
        return n / dt if dt > 0 else float("nan")

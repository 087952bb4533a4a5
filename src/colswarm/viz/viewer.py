"""``colswarm view``: a live pygame-ce window on a simulation, or a replay of a
run folder with a timeline.

    viewer = Viewer(LiveSource(Simulation(scenario)), size=(1280, 720))
    viewer.frame()        # handle the queued events, step, draw, flip
    viewer.loop()         # until Q / Esc / the window is closed

The swarm is drawn by :class:`colswarm.viz.render.FrameRenderer` (vectorised: no
per-robot Python loop) on a surface the size of the window rounded up to a
multiple of 16; the viewer moves its camera (``x0``, ``y_top``, ``scale``),
adds the HUD, the inspector of the selected robot, the contacts and the
timeline, and records the window with the same encoder as ``--video``.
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


def _ceil16(v: int) -> int:
    return max(16, -(-v // 16) * 16)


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
                 shots: Path | None = None, fps_cap: int | None = 60):

        # render.py's frames default to SDL's dummy driver (no window): a viewer
        # needs the real one
        if os.environ.get("SDL_VIDEODRIVER", "dummy") == "dummy":
            os.environ["SDL_VIDEODRIVER"] = "x11" if os.environ.get("DISPLAY") else "wayland"
        pg = _pygame()
        self.pg = pg
        pg.display.init()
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
        self.opt = VideoOptions(size=(_ceil16(size[0]), _ceil16(size[1])), trails=True)
        if source.live:
            window = scenario_window(self.sc, size)
        else:
            window = trajectory_window(self.sc, source.frames, size)
        self.fr = FrameRenderer(self.sc, source.label, self.opt, window)
        self._fit(window, size)
        self.font = pg.font.Font(None, 20)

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
        fr.x0, fr.y_top, fr.scale = float(x0), float(y_top), float(scale)
        r_px = min(self.sc.robot.radius * scale, float(MAX_DOT_RADIUS_PX))
        rad = max(math.floor(r_px), 0)
        oy, ox = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        inside = ox * ox + oy * oy <= max(r_px, 0.5) ** 2
        fr.disk, fr.dot_radius = (ox[inside], oy[inside]), rad
        fr.bars = []
        self._invalidate()

    def _invalidate(self) -> None:
        self._full = True  # the next frame updates the whole window
        fr = self.fr
        fr.base = None
        fr.obstacle_mask = None
        fr.trail.fill(WHITE)
        fr.prev = None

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
        self.opt = dataclasses.replace(self.opt, size=(_ceil16(w), _ceil16(h)))
        new = FrameRenderer(self.sc, self.source.label, self.opt, (0.0, 1.0, 0.0, 1.0))
        new.field_at = fr.field_at
        self.fr = new
        self.set_camera(*cam)

    def _set_option(self, **kw: Any) -> None:
        self.opt = dataclasses.replace(self.opt, **kw)
        self.fr.opt = self.opt
        self._invalidate()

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
            self.fr.sc = self.sc
            self.fr.label = src.label
            self._invalidate()
            self.note = src.message or f"pattern {src.label} from step {src.k}"

    def _timeline_rect(self) -> tuple[int, int, int, int]:
        w, h = self.size
        return 60, h - 26, w - 120, 12

    def _timeline_hit(self, pos: tuple[int, int]) -> bool:
        x, y, w, h = self._timeline_rect()
        if not (x <= pos[0] <= x + w and y - 6 <= pos[1] <= y + h + 6):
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
        the rectangles drawn on this frame and the last: the swarm's box, the HUD,
        the inspector.  Under X the copy to the server is most of a frame's cost."""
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
        pg = self.pg
        w, h = self.size
        # the rectangles this frame changes (see present): the swarm where it was
        # and is, the overlay line and scale bar of the frame, the texts
        box = self._swarm_rect(p)
        self._dirty = [box, self._last_box, pg.Rect(0, 0, min(w, 700), 32),
                       pg.Rect(0, h - 30, min(w, 400), 30)]
        self._last_box = box
        if self.follow:
            c = np.median(p, axis=0)
            w, h = self.size
            want = (float(c[0]) - w / (2 * fr.scale), float(c[1]) + h / (2 * fr.scale))
            if math.isfinite(want[0]) and math.isfinite(want[1]) \
                    and abs(want[0] - fr.x0) * fr.scale + abs(want[1] - fr.y_top) * fr.scale >= 1:
                self.set_camera(want[0], want[1], fr.scale)
        if self.opt.field:
            at = None if self.selected is None else p[self.selected].copy()
            if (at is None) != (fr.field_at is None) or at is not None:
                fr.field_at = at
                fr.base = None
        fr.draw(src.k, p)
        self.screen.blit(fr.surface, (0, 0))
        if self.show_contacts:
            self._draw_contacts(p)
        self.inspect()
        if self.inspection is not None:
            self._draw_inspector(self.inspection)
        self._draw_hud()
        if not src.live:
            self._draw_timeline()
        if self.show_help:
            self._draw_help()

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

    def _text(self, lines: list[str], pos: tuple[int, int], right: bool = False) -> None:
        imgs = [self.font.render(t, True, TEXT) for t in lines]
        wmax = max((i.get_width() for i in imgs), default=0)
        hsum = sum(i.get_height() for i in imgs)
        x, y = pos
        if right:
            x -= wmax + 8
        rect = self.pg.Rect(x - 4, y - 2, wmax + 8, hsum + 4)
        self.screen.fill(HUD_BG, rect)
        self._dirty.append(rect)
        for img in imgs:
            self.screen.blit(img, (x, y))
            y += img.get_height()

    def rates(self) -> tuple[float, float]:
        """(simulated steps/s, drawn frames/s) over the last frames."""
        fps = sps = 0.0
        if len(self._times) >= 2 and self._times[-1] > self._times[0]:
            fps = (len(self._times) - 1) / (self._times[-1] - self._times[0])
        if len(self._steps) >= 2 and self._steps[-1][0] > self._steps[0][0]:
            sps = (self._steps[-1][1] - self._steps[0][1]) / (self._steps[-1][0] - self._steps[0][0])
        return sps, fps

    def hud_lines(self) -> list[str]:
        src = self.source
        m = src.metrics()
        sps, fps = self.rates()
        n_rr, n_ro = int(m["contacts_robot_robot"]), int(m["contacts_robot_obstacle"])
        state = "paused" if self.paused else f"x{self.per_frame}"
        lines = [f"step {src.k}   pattern {src.label}   {self.sc.n_robots} robots   {state}",
                 f"{sps:.0f} steps/s   {fps:.0f} frames/s",
                 f"contacts {n_rr} robot-robot, {n_ro} robot-obstacle",
                 f"formation error mean {m['formation_error_mean']:.3g}"]
        if self.writer is not None:
            lines.append(f"REC {self.recording_path} ({self.writer.frames} frames)")
        if self.note:
            lines.append(self.note[:120])
        lines.append("H: help")
        return lines

    def _draw_hud(self) -> None:
        self._text(self.hud_lines(), (self.size[0] - 4, 6), right=True)

    def _draw_inspector(self, ins: Inspection) -> None:
        pg, fr = self.pg, self.fr
        cx, cy = self.to_pixel(*ins.position)
        self._dirty.append(self.pg.Rect(int(cx) - 66, int(cy) - 66, 132, 132))
        longest = max(float(np.hypot(*v)) for v in ins.terms.values()) or 1.0
        gain = 60.0 / longest  # the longest arrow is 60 px
        for t, v in ins.terms.items():
            end = (cx + v[0] * gain, cy - v[1] * gain)
            pg.draw.line(self.screen, TERM_COLOURS[t], (cx, cy), end, 2)
            pg.draw.circle(self.screen, TERM_COLOURS[t], end, 3)
        pg.draw.circle(self.screen, RED, (cx, cy), 8, 1)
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
        del fr
        self._text(lines, (8, 40))

    def _draw_timeline(self) -> None:
        pg, src = self.pg, self.source
        x, y, w, h = self._timeline_rect()
        pg.draw.rect(self.screen, (200, 200, 200), (x, y, w, h))
        self._dirty.append(pg.Rect(x, y, w, h))
        n = max(len(src.frames) - 1, 1)
        pg.draw.rect(self.screen, (60, 60, 200), (x, y, round(w * src.index / n), h))
        self._text([f"{src.k}"], (x + w + 8, y - 3))

    def _draw_help(self) -> None:
        lines = ["colswarm view: controls"] + [f"{k:>14}  {v}" for k, v in CONTROLS]
        w, h = self.size
        self._text(lines, (w // 2 - 220, max(h // 2 - 10 * len(lines), 4)))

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

"""Off-screen frames with pygame-ce, and the videos and stills made of them.

Paper style: white background, robots as black dots, their trajectories as
thin trails, obstacles as gray disks under the trails (a robot whose
centre is inside an obstacle is drawn blue), world coordinates to scale with equal
axes (y up), and an overlay with the step, the pattern and a scale bar.

Only pygame's surfaces, drawing and font modules are used: no display and no
audio are initialised (``SDL_VIDEODRIVER=dummy`` is set if unset), so this
works with no X server and no GPU.  The MP4 files are colswarm.viz.video's
(VideoWriter and its helpers, importable from here as before): frames are
streamed one by one through imageio's FFMPEG plugin to ffmpeg (the surface's
own 32-bit buffer is handed over as ``bgr0``; ffmpeg converts it to yuv420p
H.264 in its own process), never holding the video in memory, into a
temporary file beside the target, ``.NAME.<host>.<pid>.<random>.tmp.mp4``,
renamed when complete.  No video or still is written over a file colswarm
did not write, or one of its own changed since (records.output_problem: the
folder's ledger ``.colswarm-outputs.json``): refused before the work
(RenderError naming the file), or, for a file made there while a video was
encoded, the video takes the first free name ``NAME-2.mp4``, ``NAME-3.mp4``, ...

Speed at 10,000 robots: robots are stamped into a ``pixels2d`` view of the
surface with numpy (no per-robot draw call), trails are sampled along each
robot's segment since the previous frame and stamped the same way.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario
from ..laws.potentials import sqnorm
from ..metrics import inside_obstacles
from ..records import OutputError, output_problem, read_run, run_scenario, write_output
from ..scene import shapes
from .underlay import obstacle_field
from .video import (  # noqa: F401 - the video files' names, importable from here as before
    TEMP_SUFFIX,
    RenderError,
    VideoWriter,
    _alive,
    _host_tag,
    _remedy,
    check_video_path,
    mp4_complete,
    remove_stale_temps,
)

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
GRAY = (115, 115, 115)
TRAIL = (190, 190, 190)
INSIDE = (0, 90, 255)  # a robot whose centre is inside an obstacle
LETTERBOX = (224, 224, 224)  # the frame outside a --window of another aspect
COLOUR_MODES = ("plain", "error")
# A robot's dot is at most this many pixels in radius: the stamping costs one
# numpy pass per pixel of the dot, so a tiny --window (1e-3 wide: a dot of
# 300 px radius) would otherwise take minutes a frame.  Documented in --window.
MAX_DOT_RADIUS_PX = 12
# --window spans, in world units: beyond these the pixel scale (7680 px over
# the span at most, 16 px at least) is no longer a sensible finite number.
MIN_SPAN, MAX_SPAN = 1e-6, 1e12
# A span must also be this fraction of its coordinates' size, or float64 cannot
# tell its pixels apart (1e-9 leaves some 10^7 distinct values across it).
MIN_RELATIVE_SPAN = 1e-9
# Pixel coordinates are clipped to this before the cast to int64: a robot far
# outside a tiny window would otherwise overflow and wrap into the frame.
_PIXEL_LIMIT = float(2 ** 40)
# At most this many trail pixels are stamped a frame (some 4 frames' worth of
# 1280 x 720): a bound whatever the zoom and the number of robots in view.
TRAIL_SAMPLES = 4_000_000


class RenderInterrupted(Exception):
    """``stop()`` asked a render to end (a signal): nothing was written."""


def _pygame() -> Any:
    """pygame with its fonts started.  Frames are drawn on Surfaces and need no
    display, so no SDL driver is chosen here; the caller's environment is left
    as it was (pygame's greeting is hidden only while it is imported)."""
    saved = os.environ.get("PYGAME_HIDE_SUPPORT_PROMPT")
    os.environ["PYGAME_HIDE_SUPPORT_PROMPT"] = "1"
    try:
        import pygame
    except ImportError as e:  # pragma: no cover - depends on the install
        raise RenderError(f"video needs pygame-ce ({e}); pip install 'colswarm'") from None
    finally:
        if saved is None:
            os.environ.pop("PYGAME_HIDE_SUPPORT_PROMPT", None)
        else:
            os.environ["PYGAME_HIDE_SUPPORT_PROMPT"] = saved
    if not pygame.font.get_init():
        pygame.font.init()
    return pygame


@dataclass(frozen=True)
class VideoOptions:
    """How frames look and how the MP4 is written."""

    size: tuple[int, int] = (1280, 720)  # pixels, each a multiple of 16
    fps: int = 30
    stride: int = 1  # render every K-th recorded frame
    window: tuple[float, float, float, float] | None = None  # xmin, xmax, ymin, ymax
    follow: bool = False  # a window that follows the swarm in x
    trails: bool = True
    field: bool = False  # underlay of the obstacle potential in force (obstacle_field)
    colour: str = "plain"  # "plain" or "error": shade robots by formation error
    preset: str = "veryfast"  # libx264 preset

    def __post_init__(self) -> None:
        w, h = self.size
        if w < 16 or h < 16 or w % 16 or h % 16:
            raise RenderError(f"--video-size {w}x{h}: width and height must be multiples of 16 "
                              f"and >= 16 (e.g. 1280x720)")
        if w * h > 7680 * 4320 or max(w, h) > 7680:
            raise RenderError(f"--video-size {w}x{h}: larger than 8K (7680x4320, or 4320x7680)")
        if not 1 <= self.fps <= 240:
            raise RenderError(f"--fps {self.fps}: must be between 1 and 240")
        if self.stride < 1:
            raise RenderError(f"--frame-stride {self.stride}: must be >= 1")
        if self.colour not in COLOUR_MODES:
            raise RenderError(f"--colour {self.colour!r}: must be one of {COLOUR_MODES}")
        if self.window is not None:
            problem = window_problem(self.window)
            if problem:
                raise RenderError(f"--window {','.join(f'{v:g}' for v in self.window)}: {problem}")
        if self.window is not None and self.follow:
            raise RenderError("--window and --follow exclude each other")


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RenderError(f"--video-size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720") from None
    return w, h


def window_problem(window: tuple[float, float, float, float]) -> str | None:
    """Why ``window`` (xmin, xmax, ymin, ymax) cannot be drawn, or None."""
    try:
        x0, x1, y0, y1 = (float(v) for v in window)
    except (TypeError, ValueError):
        return "expected four numbers XMIN,XMAX,YMIN,YMAX"
    if not all(math.isfinite(v) for v in (x0, x1, y0, y1)):
        return "XMIN,XMAX,YMIN,YMAX must be finite numbers"
    for axis, lo, hi in (("X", x0, x1), ("Y", y0, y1)):
        if not hi > lo:
            return f"{axis}MAX must be greater than {axis}MIN"
        span = hi - lo  # inf when the bounds are finite but their difference is not
        if not MIN_SPAN <= span <= MAX_SPAN:
            return (f"the {axis.lower()} span {span:g} must be between {MIN_SPAN:g} and "
                    f"{MAX_SPAN:g} world units (else the pixel scale is not finite)")
        if span < MIN_RELATIVE_SPAN * max(abs(lo), abs(hi)):
            return (f"the {axis.lower()} span {span:g} must be at least {MIN_RELATIVE_SPAN:g} "
                    f"of its bounds' size (float precision)")
    return None


def parse_window(text: str) -> tuple[float, float, float, float]:
    try:
        x0, x1, y0, y1 = (float(v) for v in text.split(","))
    except ValueError:
        raise RenderError(f"--window {text!r}: expected four numbers XMIN,XMAX,YMIN,YMAX") from None
    problem = window_problem((x0, x1, y0, y1))
    if problem:
        raise RenderError(f"--window {text!r}: {problem}")
    return x0, x1, y0, y1


def fit_window(x0: float, x1: float, y0: float, y1: float, size: tuple[int, int],
               margin: float = 0.04) -> tuple[float, float, float, float]:
    """Grow the box by ``margin`` and to the frame's aspect ratio (equal axes):
    the windows fitted to a scene.  A --window is shown as given, letterboxed
    (FrameRenderer)."""
    w, h = size
    dx, dy = max(x1 - x0, 1e-9), max(y1 - y0, 1e-9)
    x0, x1 = x0 - margin * dx, x1 + margin * dx
    y0, y1 = y0 - margin * dy, y1 + margin * dy
    dx, dy = x1 - x0, y1 - y0
    if dx / dy > w / h:
        grow = dx * h / w - dy
        y0, y1 = y0 - grow / 2, y1 + grow / 2
    else:
        grow = dy * w / h - dx
        x0, x1 = x0 - grow / 2, x1 + grow / 2
    return x0, x1, y0, y1


def scenario_window(sc: Scenario, size: tuple[int, int]) -> tuple[float, float, float, float]:
    """A fixed window for a run not yet made: the formation's start, the target
    and the obstacles."""
    q = sc.graph.reference
    xs = [q[:, 0].min(), q[:, 0].max(), sc.target.xg]
    ys = [q[:, 1].min(), q[:, 1].max()]
    for o in sc.obstacles:
        ex = shapes.extent(o)
        xs += [ex[0], ex[1]]
        ys += [ex[2], ex[3]]
    return fit_window(min(xs), max(xs), min(ys), max(ys), size)


def trajectory_window(sc: Scenario, positions: np.ndarray,
                      size: tuple[int, int]) -> tuple[float, float, float, float]:
    """A fixed window for a recorded run: where 99.8 % of the robots went, and the
    obstacles (a few robots kicked far away do not shrink the picture)."""
    x = positions[..., 0].ravel()
    y = positions[..., 1].ravel()
    x0, x1 = np.percentile(x, [0.1, 99.9])
    y0, y1 = np.percentile(y, [0.1, 99.9])
    xs, ys = [x0, x1], [y0, y1]
    for o in sc.obstacles:
        ex = shapes.extent(o)
        xs += [ex[0], ex[1]]
        ys += [ex[2], ex[3]]
    return fit_window(min(xs), max(xs), min(ys), max(ys), size)


def _potential_parameters(names: tuple[str, ...], c: Any) -> list[str]:
    """The parameter line's items for an obstacle potential's ``control`` fields:
    theta_s in radians and degrees, kx and ky together."""
    out = []
    for name in names:
        if name == "theta_s":
            out.append(f"theta_s = {c.theta_s:.4g} ({math.degrees(c.theta_s):.4g} deg)")
        elif name == "ky" and "kx" in names:
            continue
        elif name == "kx" and "ky" in names:
            out.append(f"kx = {c.kx:g}, ky = {c.ky:g}")
        else:
            out.append(f"{name} = {getattr(c, name):g}")
    return out


#: the smallest overlay font, pixels, and half the gap between a y tick's mark
#: and its label
MIN_FONT, TICK_GAP = 16, 4
#: a negative tick value's sign: the minus sign, wider than a hyphen (and apart
#: from the tick mark: "-20" beside a mark read "—20", "—-20")
MINUS = "\u2212"
_LEGIBLE: dict[int, int] = {}


def legible_size(pg: Any, base: int, most: int = 96) -> int:
    """The smallest font size >= ``base`` (and MIN_FONT) at which pygame's default
    font draws a decimal point: "0.1" at least 2 px wider than "01" and the
    point itself at least 2 px darker than mid-gray (at 12 px it was 1 px and
    "eps = 0.1" read "eps = 01")."""
    base = max(base, MIN_FONT)
    if base in _LEGIBLE:
        return _LEGIBLE[base]
    size = base
    while size < most:
        f = pg.font.Font(None, size)
        dot = pg.surfarray.array3d(f.render(".", True, BLACK, WHITE))[..., 0]
        if f.size("0.1")[0] - f.size("01")[0] >= 2 and int((dot < 128).sum()) >= 2:
            break
        size += 1
    _LEGIBLE[base] = size
    return size


def tick_label(v: float, digits: int) -> str:
    """A tick value as its label, a negative one with the minus sign (MINUS)."""
    text = f"{v:.{digits}f}"
    if text.startswith("-"):
        text = MINUS + text[1:] if float(text) != 0.0 else text[1:]  # "-0" is 0
    return text


def wrap_items(items: list[str], width: int, measure: Callable[[str], int],
               sep: str = ",  ") -> list[str]:
    """``items`` joined by ``sep`` on lines no wider than ``width`` pixels
    (``measure(text)``: its width), broken between items, never inside one
    (an item wider than a line has a line of its own)."""
    lines: list[str] = []
    line = ""
    for item in items:
        trial = f"{line}{sep}{item}" if line else item
        if line and measure(trial + sep.rstrip()) > width:
            lines.append(line + sep.rstrip())
            line = item
        else:
            line = trial
    if line:
        lines.append(line)
    return lines


def nice_length(span: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) near span / 8."""
    target = span / 8
    base = 10 ** math.floor(math.log10(target))
    for m in (1, 2, 5, 10):
        if m * base >= target:
            return m * base
    return 10 * base


class FrameRenderer:
    """Draws frames of one run.  ``draw(k, p)`` renders state p (N, 2) at step k
    and returns the pygame surface; ``rgb()`` gives it as (H, W, 3) uint8.

    ``window`` (xmin, xmax, ymin, ymax) is shown whole, centred, at equal scale:
    the limiting span fills the frame and the frame beyond the other span's
    bounds is a letterbox bar (none for the windows fitted to the frame's
    aspect by ``fit_window``)."""

    def __init__(self, scenario: Scenario, label: str, options: VideoOptions,
                 window: tuple[float, float, float, float]):
        pg = _pygame()
        self.pg = pg
        self.sc = scenario
        self.label = label
        self.opt = options
        self.W, self.H = options.size
        x0, x1, y0, y1 = (float(v) for v in window)
        # pixels per world unit, equal axes: whichever span is limiting sets it
        self.scale = min(self.W / (x1 - x0), self.H / (y1 - y0))
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise RenderError(f"window {window}: no finite pixel scale")
        # the world point at the frame's top-left corner: the window's centre
        # sits at the frame's centre
        self.x0 = (x0 + x1) / 2 - self.W / (2 * self.scale)
        self.y_top = (y0 + y1) / 2 + self.H / (2 * self.scale)
        left, right = ((x0 - self.x0) * self.scale, (x1 - self.x0) * self.scale)
        top, bottom = ((self.y_top - y1) * self.scale, (self.y_top - y0) * self.scale)
        left, top = (round(max(v, 0.0)) for v in (left, top))
        right, bottom = round(min(right, self.W)), round(min(bottom, self.H))
        # the letterbox bars, fixed in the frame (pixel rectangles x, y, w, h)
        self.bars = [r for r in ((0, 0, left, self.H), (right, 0, self.W - right, self.H),
                                 (0, 0, self.W, top), (0, bottom, self.W, self.H - bottom))
                     if r[2] > 0 and r[3] > 0]
        self.surface = pg.Surface((self.W, self.H), depth=32)
        self.trail = pg.Surface((self.W, self.H), depth=32)
        self.trail.fill(WHITE)
        self.trail.set_colorkey(WHITE)
        self.base: Any = None
        # the --field underlay: the shape in force at each point (None) or as the
        # robot at this position (2,) sees it (the viewer's selected robot)
        self.field_at: np.ndarray | None = None
        self.obstacle_mask: np.ndarray | None = None  # (W, H), with the background
        # sizes at which a decimal point shows (legible_size): at 368 px of
        # height the 12 px font drew "eps = 0.1" as "eps = 01"
        self.font = pg.font.Font(None, legible_size(pg, max(14, self.H // 36)))
        self.small_font = pg.font.Font(None, legible_size(pg, max(12, self.H // 48)))
        #: the overlay's text rectangles of the last frame drawn (ticks' labels,
        #: the parameter lines, the scale bar's label ...): inside the frame,
        #: none over another
        self.text_rects: list[Any] = []
        self._axes_rects: list[Any] = []  # the texts of _axes, with _scale_row the
        self._scale_row: int | None = None  # scale bar's row above the x labels
        self._texts: dict[tuple[str, bool, bool], Any] = {}
        self._bars: list[Any] | None = None
        self._field_top: float | None = None  # the --field scale's top (field_top)
        self._params: str | None = None
        self._axes_cache: tuple[float, list[tuple[Any, tuple[int, int]]]] | None = None
        self.prev: np.ndarray | None = None
        # the dot is capped (MAX_DOT_RADIUS_PX): its cost grows with its area
        r_px = min(scenario.robot.radius * self.scale, float(MAX_DOT_RADIUS_PX))
        rad = max(math.floor(r_px), 0)
        oy, ox = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        inside = ox * ox + oy * oy <= max(r_px, 0.5) ** 2
        self.disk = (ox[inside], oy[inside])  # pixel offsets of a robot's dot
        self.dot_radius = rad
        self.po = np.array([[o.x, o.y] for o in scenario.obstacles]).reshape(-1, 2)
        grid = scenario.graph
        self.src, self.dst = grid.edges
        self.offsets = grid.offsets
        self.degree = np.bincount(self.src, minlength=grid.size).astype(float)
        self._map = {c: self.surface.map_rgb(c) for c in (BLACK, TRAIL, GRAY, INSIDE)}

    # ------------------------------------------------------------ transform
    def _pixel_floats(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (N, 2) -> pixel coordinates as floats (y up in the world), far
        off-frame points clipped to +-2^40 (not inf, nan, or past int64)."""
        lim = _PIXEL_LIMIT
        fx = np.nan_to_num((p[:, 0] - self.x0) * self.scale, nan=-lim, posinf=lim, neginf=-lim)
        fy = np.nan_to_num((self.y_top - p[:, 1]) * self.scale, nan=-lim, posinf=lim, neginf=-lim)
        return np.clip(fx, -lim, lim), np.clip(fy, -lim, lim)

    def to_pixels(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (N, 2) -> integer pixel columns and rows (y up in the world).
        Far off-frame points are clipped, not wrapped, by the cast."""
        fx, fy = self._pixel_floats(p)
        return np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)

    def _follow(self, p: np.ndarray) -> None:
        """Move the window so the swarm's median x sits at the centre; shift the
        trails by whole pixels with it."""
        width = self.W / self.scale
        want = float(np.median(p[:, 0])) - width / 2
        if not math.isfinite(want):
            return
        shift = round((want - self.x0) * self.scale)
        if abs(shift) >= self.W:  # a jump past the frame: no trail stays in view
            self.trail.fill(WHITE)
        else:
            self.trail.scroll(-shift, 0)
            if shift > 0:
                self.trail.fill(WHITE, (self.W - shift, 0, shift, self.H))
            elif shift < 0:
                self.trail.fill(WHITE, (0, 0, -shift, self.H))
        if shift:
            self.x0 += shift / self.scale
            self.base = None
            self.obstacle_mask = None

    # --------------------------------------------------------------- layers
    def _background(self) -> Any:
        if self.base is not None:
            return self.base
        base = self.pg.Surface((self.W, self.H), depth=32)
        base.fill(WHITE)
        if self.opt.field and self.sc.obstacles:
            f = 4  # the field is evaluated on a 4x coarser grid
            V = self._field_values(f)
            kmax = self.field_top(V)
            level = np.clip(np.log1p(V) / np.log1p(kmax), 0.0, 1.0)
            level = np.repeat(np.repeat(level, f, 0), f, 1)[: self.W, : self.H]
            rgb = np.empty((self.W, self.H, 3), dtype=np.uint8)
            rgb[..., 0] = 255 - (level * 90).astype(np.uint8)
            rgb[..., 1] = 255 - (level * 60).astype(np.uint8)
            rgb[..., 2] = 255
            self.pg.surfarray.blit_array(base, rgb)
        self.base = base
        return base

    def _field_values(self, f: int = 4) -> np.ndarray:
        """The --field underlay's values on the frame's grid, f pixels a cell."""
        cx = self.x0 + (np.arange(0, self.W, f) + f / 2) / self.scale
        cy = self.y_top - (np.arange(0, self.H, f) + f / 2) / self.scale
        X, Y = np.meshgrid(cx, cy, indexing="ij")
        return obstacle_field(self.sc, X, Y, self.field_at)

    def field_top(self, V: np.ndarray | None = None) -> float:
        """The top of the --field colour scale: the largest obstacle gain ko (the
        peak of the paper's potentials); for your own potential (colswarm.laws.user),
        whose peak ko does not say, the largest value it takes in the frame."""
        if self._field_top is None:
            if getattr(self.sc.law_objects()[1], "user", False):
                top = float(np.max(self._field_values() if V is None else V, initial=0.0))
                self._field_top = top if top > 0.0 else 1.0
            else:
                self._field_top = max(o.ko for o in self.sc.obstacles) or 1.0
        return self._field_top

    def _obstacles(self) -> np.ndarray | None:
        """The obstacles' disks as a (W, H) mask of the frame, computed over each
        disk's bounding box clipped to the frame: the cost is bounded by the
        frame whatever the scale (pygame's circle of a 10^6 px radius is not).
        Pixel (i, j) is inside when its centre (i + 1/2, j + 1/2) is."""
        if self.obstacle_mask is not None or not self.sc.obstacles:
            return self.obstacle_mask
        mask = np.zeros((self.W, self.H), dtype=bool)
        for o, (ox, oy) in zip(self.sc.obstacles, self.po):
            if o.shape != "circle":
                self._shape_mask(mask, o, (ox, oy))
                continue
            cx = (ox - self.x0) * self.scale
            cy = (self.y_top - oy) * self.scale
            r = max(o.radius * self.scale, 1.0)
            if not (math.isfinite(cx) and math.isfinite(cy)):
                continue
            c0 = int(np.clip(np.floor(cx - r), 0, self.W))
            c1 = int(np.clip(np.ceil(cx + r) + 1, 0, self.W))
            r0 = int(np.clip(np.floor(cy - r), 0, self.H))
            r1 = int(np.clip(np.ceil(cy + r) + 1, 0, self.H))
            if c0 >= c1 or r0 >= r1:
                continue
            dx = np.arange(c0, c1) + 0.5 - cx
            dy = np.arange(r0, r1) + 0.5 - cy
            mask[c0:c1, r0:r1] |= dx[:, None] ** 2 + dy[None, :] ** 2 <= r * r
        self.obstacle_mask = mask
        return mask

    def _shape_mask(self, mask: np.ndarray, o: Any, ref: tuple[float, float]) -> None:
        """A segment's or polygon's pixels (core + R, at least a pixel thick) into
        mask, over its bounding box clipped to the frame."""
        ex = shapes.extent(o, ref)
        pad = 1.0 / self.scale
        c0 = int(np.clip(np.floor((ex[0] - pad - self.x0) * self.scale), 0, self.W))
        c1 = int(np.clip(np.ceil((ex[1] + pad - self.x0) * self.scale) + 1, 0, self.W))
        r0 = int(np.clip(np.floor((self.y_top - ex[3] - pad) * self.scale), 0, self.H))
        r1 = int(np.clip(np.ceil((self.y_top - ex[2] + pad) * self.scale) + 1, 0, self.H))
        if c0 >= c1 or r0 >= r1:
            return
        wx = self.x0 + (np.arange(c0, c1) + 0.5) / self.scale
        wy = self.y_top - (np.arange(r0, r1) + 0.5) / self.scale
        pts = np.stack(np.meshgrid(wx, wy, indexing="ij"), axis=-1).reshape(-1, 2)
        _, s, _ = shapes.offsets_of(o, pts, ref)
        mask[c0:c1, r0:r1] |= (s <= max(o.radius, pad)).reshape(c1 - c0, r1 - r0)

    def _stamp(self, pixels: np.ndarray, px: np.ndarray, py: np.ndarray, colour: Any) -> None:
        rad = self.dot_radius  # only the dots that reach into the frame cost anything
        near = (px >= -rad) & (px < self.W + rad) & (py >= -rad) & (py < self.H + rad)
        if not near.all():
            px, py = px[near], py[near]
            if not np.isscalar(colour):
                colour = colour[near]
        ox, oy = self.disk
        for dx, dy in zip(ox, oy):
            x, y = px + dx, py + dy
            ok = (x >= 0) & (x < self.W) & (y >= 0) & (y < self.H)
            pixels[x[ok], y[ok]] = colour if np.isscalar(colour) else colour[ok]

    def _trails(self, p: np.ndarray) -> None:
        """Add each robot's segment since the previous frame to the trails: the
        part of it inside the frame (clipped, Liang-Barsky), sampled once per
        pixel of its length.  A segment's cost is so bounded by the frame, not
        by the zoom, and a long one (a tiny window, --follow) has no gaps."""
        if self.prev is None or self.prev.shape != p.shape:
            self.prev = p.copy()
            return
        ax, ay = self._pixel_floats(self.prev)
        bx, by = self._pixel_floats(p)
        dx, dy = bx - ax, by - ay
        t0, t1 = np.zeros(len(p)), np.ones(len(p))
        with np.errstate(divide="ignore", invalid="ignore"):
            for d, q in ((-dx, ax), (dx, self.W - ax), (-dy, ay), (dy, self.H - ay)):
                r = q / d
                t0 = np.where(d < 0, np.maximum(t0, r), t0)
                t1 = np.where(d > 0, np.minimum(t1, r), t1)
                t1 = np.where((d == 0) & (q < 0), -1.0, t1)  # parallel, outside
        seen = t1 >= t0
        length = (t1 - t0) * np.hypot(dx, dy)
        n = np.where(seen, np.clip(np.ceil(np.nan_to_num(length)), 1, None), 0).astype(np.int64)
        total = int(n.sum())
        if total > TRAIL_SAMPLES:  # very many long segments in view: thin them evenly
            n = np.where(n > 0, np.maximum(n * TRAIL_SAMPLES // total, 1), 0)
        idx = np.repeat(np.arange(len(p)), n)
        start = np.repeat(np.cumsum(n) - n, n)
        # from just past the clipped start to the clipped end: the start was the
        # end of the previous frame's segment
        t = t0[idx] + (t1[idx] - t0[idx]) * (np.arange(len(idx)) - start + 1) / n[idx]
        px = np.floor(ax[idx] + t * dx[idx]).astype(np.int64)
        py = np.floor(ay[idx] + t * dy[idx]).astype(np.int64)
        ok = (px >= 0) & (px < self.W) & (py >= 0) & (py < self.H)
        pixels = self.pg.surfarray.pixels2d(self.trail)
        pixels[px[ok], py[ok]] = self._map[TRAIL]
        del pixels
        self.prev = p.copy()

    def robot_errors(self, p: np.ndarray) -> np.ndarray:
        """Per robot, the mean over its edges of |p_i - p_j - d_j| (N,)."""
        e = np.sqrt(sqnorm(p[self.src] - p[self.dst] - self.offsets))
        return np.bincount(self.src, e, minlength=len(p)) / np.maximum(self.degree, 1)

    # -------------------------------------------------------------- overlay
    def _text(self, text: str, small: bool = False, box: bool = True) -> Any:
        """A rendered text surface, cached: the tick labels and the captions repeat
        from frame to frame, and rendering text is the overlay's main cost."""
        key = (text, small, box)
        img = self._texts.get(key)
        if img is None:
            font = self.small_font if small else self.font
            img = font.render(text, True, BLACK, WHITE if box else None)
            if len(self._texts) > 512:  # --follow walks through many tick values
                self._texts.clear()
            self._texts[key] = img
        return img

    def parameters_text(self) -> str:
        """The scenario and the parameters that matter for the laws in force:
        those of the weight law and of the obstacle potential, the obstacles'
        gains and widths (one value per distinct value)."""
        sc, c = self.sc, self.sc.control
        parts = [f"scenario '{sc.name}'", f"{sc.run.contacts} contacts",
                 f"eps = {c.eps:g}", f"kg = {c.kg:g}", f"kc = {c.kc:g}", f"rho = {c.rho:g}"]
        weight, potential = sc.law_objects()
        own = c.params or {}
        if getattr(weight, "user", False):  # your own law: its name and its [control.params]
            parts.append(f"weights {weight.label}")
        # the control fields a built-in law reads, or a user law's own [control.params]
        parts += [f"{name} = {own[name] if getattr(weight, 'user', False) else getattr(c, name):g}"
                  for name in weight.parameters if name != "rho"]  # rho: always shown
        if sc.obstacles:
            for name in ("ko", "sigma_o"):
                vals = list(dict.fromkeys(getattr(o, name) for o in sc.obstacles))
                parts.append(f"{name} = " + "/".join(f"{v:g}" for v in vals))
            parts.append(f"D = {c.D:g}")
            if getattr(potential, "user", False):
                parts.append(f"potential {potential.label}")
                parts += [f"{name} = {own[name]:g}" for name in potential.parameters
                          if name not in weight.parameters]
            else:
                parts += _potential_parameters(potential.parameters, c)
        return ",  ".join(parts)

    def parameter_lines(self) -> list[str]:
        """parameters_text() on as many lines as the frame's width needs, broken
        between its items (never cut: the lines hold every item whole); where
        that takes more than two lines (a narrow frame), in its short form,
        "eps=0.1, kg=0.05", abbreviated, not cut."""
        if self._params is None:
            def measure(t: str) -> int:
                return int(self.small_font.size(t)[0])

            items = self.parameters_text().split(",  ")
            lines = wrap_items(items, self.W - 16, measure)
            if len(lines) > 2:
                short = [it.replace(" = ", "=").replace(" deg)", "deg)") for it in items]
                lines = wrap_items(short, self.W - 16, measure, sep=", ")
            self._params = "\n".join(lines)
        return self._params.split("\n")

    def _colour_bar(self, rgb: np.ndarray, title: str, low: str, high: str) -> Any:
        """A vertical colour bar (the top is ``rgb[-1]``) with its title and end
        labels, as one surface (built once)."""
        h = max(self.H // 4, 40)
        w = 12
        levels = np.linspace(1.0, 0.0, h)
        idx = np.round(levels * (len(rgb) - 1)).astype(int)
        bar = np.repeat(rgb[idx][None, :, :], w, axis=0)  # (w, h, 3)
        t, lo, hi = self._text(title, True), self._text(low, True), self._text(high, True)
        width = max(t.get_width(), w + 4 + max(lo.get_width(), hi.get_width()))
        surf = self.pg.Surface((width + 8, h + t.get_height() + 10), depth=32)
        surf.fill(WHITE)
        surf.blit(t, (4, 2))
        y0 = t.get_height() + 6
        block = self.pg.Surface((w, h), depth=32)
        self.pg.surfarray.blit_array(block, bar.astype(np.uint8))
        surf.blit(block, (4, y0))
        self.pg.draw.rect(surf, BLACK, (4, y0, w, h), 1)
        surf.blit(hi, (w + 8, y0))
        surf.blit(lo, (w + 8, y0 + h - lo.get_height()))
        return surf

    def _colour_bars(self) -> list[Any]:
        if self._bars is not None:
            return self._bars
        bars = []
        level = np.linspace(0.0, 1.0, 256)
        if self.opt.colour == "error":
            rgb = np.zeros((256, 3))
            rgb[:, 0] = np.round(level * 230)
            bars.append(self._colour_bar(rgb, "robot's edge error", "0",
                                         f">= d = {self.sc.formation.spacing:g}"))
        if self.opt.field and self.sc.obstacles:
            kmax = self.field_top()
            rgb = np.empty((256, 3))
            rgb[:, 0] = 255 - (level * 90).astype(np.uint8)
            rgb[:, 1] = 255 - (level * 60).astype(np.uint8)
            rgb[:, 2] = 255
            bars.append(self._colour_bar(rgb, "obstacle potential (log)", "0", f"{kmax:g}"))
        self._bars = bars
        return bars

    def ticks(self) -> tuple[float, np.ndarray, np.ndarray]:
        """The tick spacing in world units and the x and y tick values in view."""
        step = nice_length(self.W / self.scale)
        x1 = self.x0 + self.W / self.scale
        y0 = self.y_top - self.H / self.scale
        xs = np.arange(math.ceil(self.x0 / step), math.floor(x1 / step) + 1) * step
        ys = np.arange(math.ceil(y0 / step), math.floor(self.y_top / step) + 1) * step
        return step, xs, ys

    def _axes(self) -> list[tuple[Any, tuple[int, int]]]:
        """Ticks in world units along the bottom and the left edge, labelled, and
        the scale bar's and the units' labels, as the (surface, position) blits
        of one frame, laid out from the texts' measured sizes: a tick label
        apart from its mark (TICK_GAP), a negative value with a minus sign; a
        label that would leave the frame or fall on the parameter lines at the
        top or the labels at the bottom is left out (never cut).  Built again
        only when the window moves (--follow), so that a frame costs one
        ``blits`` call."""
        if self._axes_cache is not None and self._axes_cache[0] == self.x0:
            return self._axes_cache[1]
        pg = self.pg
        step, xs, ys = self.ticks()
        digits = max(0, -math.floor(math.log10(step) + 1e-9))
        out: list[tuple[Any, tuple[int, int]]] = []
        taken: list[Any] = []  # the rectangles of the texts placed

        def place(img: Any, pos: tuple[int, int]) -> bool:
            r = pg.Rect(pos, img.get_size())
            if r.left < 0 or r.top < 0 or r.right > self.W or r.bottom > self.H \
                    or r.collidelist(taken) >= 0:
                return False
            taken.append(r)
            out.append((img, pos))
            return True

        if len(xs) <= 40 and len(ys) <= 40:  # no sane frame has more; never thousands
            vtick, htick = pg.Surface((1, 7)), pg.Surface((7, 1))
            vtick.fill(BLACK)
            htick.fill(BLACK)
            # the reserved rows: the text block at the top, the bottom labels
            taken.append(pg.Rect(0, 0, self.W, self._top_block_height()))
            line = self.small_font.get_height()
            unit = self._text("x, y in world units", True)
            scale_row = self.H - 8 - line - 4 - max(unit.get_height(), self.font.get_height())
            for v in xs:
                c = round((v - self.x0) * self.scale)
                out.append((vtick, (c, self.H - 7)))
                lab = self._text(tick_label(v, digits), True)
                place(lab, (c - lab.get_width() // 2, self.H - 8 - lab.get_height()))
            place(unit, (self.W - unit.get_width() - 6, scale_row))
            self._scale_row = scale_row
            bar = self._scale_label()
            taken.append(pg.Rect(0, scale_row, 40 + self._scale_px() + 6 + bar.get_width() + 4,
                                 self.H - scale_row))
            for v in ys:
                r = round((self.y_top - v) * self.scale)
                out.append((htick, (0, r)))
                lab = self._text(tick_label(v, digits), True)
                # a clear gap past its mark's end: the mark touching the label's
                # first character at mid-height read as a minus ("—20")
                place(lab, (7 + 2 * TICK_GAP, r - lab.get_height() // 2))
        self._axes_cache = (self.x0, out)
        self._axes_rects = [pg.Rect(pos, img.get_size()) for img, pos in out
                            if img.get_width() > 1 and img.get_height() > 1]
        return out

    def _top_block_height(self) -> int:
        """The height of the text at the top: the first line, the parameter lines."""
        first = wrap_items([f"k = {self.sc.run.steps}", self.label, f"{self.sc.n_robots} robots"],
                           self.W - 16, lambda t: self.font.size(t)[0], sep="    ")
        return 6 + len(first) * self.font.get_linesize() + 2 + \
            len(self.parameter_lines()) * self.small_font.get_linesize() + 4

    def _scale_px(self) -> int:
        return round(nice_length(self.W / self.scale) * self.scale)

    def _scale_label(self) -> Any:
        length = nice_length(self.W / self.scale)
        return self._text(f"{length:g} (d = {self.sc.formation.spacing:g})")

    def _overlay(self, k: int) -> None:
        pg, s = self.pg, self.surface
        s.blits(self._axes(), doreturn=False)
        rects = list(self._axes_rects)
        # the first line, broken between its parts if the frame is narrow
        first = wrap_items([f"k = {k}", self.label, f"{self.sc.n_robots} robots"], self.W - 16,
                           lambda t: self.font.size(t)[0], sep="    ")
        y = 6
        for text in first:
            img = self.font.render(text, True, BLACK, WHITE)
            rects.append(s.blit(img, (8, y)))
            y += self.font.get_linesize()
        y += 2
        for text in self.parameter_lines():
            img = self._text(text, True)
            rects.append(s.blit(img, (8, y)))
            y += self.small_font.get_linesize()
        y += 4
        for bar in self._colour_bars():
            rects.append(s.blit(bar, (self.W - bar.get_width() - 8, y)))
            y += bar.get_height() + 8
        px = self._scale_px()
        lab = self._scale_label()
        row = self._scale_row if self._scale_row is not None else \
            self.H - 22 - self.small_font.get_height()
        y = row + lab.get_height() // 2
        x = 40
        pg.draw.line(s, BLACK, (x, y), (x + px, y), 2)
        pg.draw.line(s, BLACK, (x, y - 4), (x, y + 4), 2)
        pg.draw.line(s, BLACK, (x + px, y - 4), (x + px, y + 4), 2)
        rects.append(s.blit(lab, (x + 6 + px, row)))
        self.text_rects = rects

    def draw(self, k: int, p: np.ndarray) -> Any:
        pg, s = self.pg, self.surface
        if self.opt.follow:
            self._follow(p)
        s.blit(self._background(), (0, 0))
        if self.sc.moving:  # moving obstacles: drawn where they are at step k
            self.po = self.sc.obstacle_positions([k])[0]
            self.obstacle_mask = None
        # the obstacles under the trails and the robots: a path or a robot that
        # went into an obstacle stays visible on it, and a robot whose centre
        # is inside one is drawn in INSIDE
        mask = self._obstacles()
        if mask is not None:
            pixels = pg.surfarray.pixels2d(s)
            pixels[mask] = self._map[GRAY]
            del pixels
        if self.opt.trails:
            self._trails(p)
            s.blit(self.trail, (0, 0))
        px, py = self.to_pixels(p)
        pixels = pg.surfarray.pixels2d(s)
        if self.opt.colour == "error":
            # black (on formation) to red (an edge error of d or more)
            e = np.clip(self.robot_errors(p) / self.sc.formation.spacing, 0.0, 1.0)
            red = np.round(e * 230).astype(pixels.dtype)
            colour: Any = red << self.surface.get_shifts()[0]
        else:
            colour = self._map[BLACK]
        inside = inside_obstacles(p, self.sc.obstacles, self.po)
        if inside.any():
            colour = np.where(inside, self._map[INSIDE], colour).astype(pixels.dtype)
        self._stamp(pixels, px, py, colour)
        del pixels
        for bar in self.bars:  # the requested window's bounds are honoured
            s.fill(LETTERBOX, bar)
        self._overlay(k)
        return s

    def rgb(self) -> np.ndarray:
        """The current frame as (H, W, 3) uint8."""
        return np.ascontiguousarray(self.pg.surfarray.array3d(self.surface).transpose(1, 0, 2))

    def raw(self) -> bytes:
        """The surface's pixels in memory order: rows of B, G, R, X bytes."""
        return bytes(self.surface.get_buffer().raw)


class VideoRecorder:
    """Renders frames of a run as they come (``__call__(k, p)``, the simulation's
    ``on_frame``) and writes the MP4."""

    def __init__(self, path: Path, scenario: Scenario, label: str, options: VideoOptions,
                 window: tuple[float, float, float, float] | None = None):
        if window is None:
            window = options.window or scenario_window(scenario, options.size)
        self.renderer = FrameRenderer(scenario, label, options, window)
        self.writer = VideoWriter(path, options.size, options.fps, options.preset)
        self.stride = options.stride
        self.seen = 0

    def __call__(self, k: int, p: np.ndarray) -> None:
        if self.seen % self.stride == 0:
            self.renderer.draw(k, p)
            self.writer.write(self.renderer.raw())
        elif self.renderer.opt.trails:
            self.renderer._trails(p)  # keep trails continuous between rendered frames
        self.seen += 1

    def close(self) -> Path:
        return self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


def render_still(run_dir: Path, out: Path, options: VideoOptions, at: int | None = None,
                 stop: Callable[[], bool] | None = None) -> Path:
    """Render one frame of a saved run (the recorded frame at or before step
    ``at``; default the last), with the trails up to it, as a PNG.  When
    ``stop()`` says so (a signal), RenderInterrupted before anything is written."""

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise RenderError(f"-o {out}: a still frame must be a .png file")
    try:  # before the work: never over a file colswarm did not write
        problem = output_problem(out, _remedy("-o"))
    except OutputError as e:
        problem = str(e)
    if problem:
        raise RenderError(f"-o {problem}")
    run = read_run(run_dir)
    sc = run_scenario(run_dir, run["manifest"], run["positions"].shape[1])
    steps, positions = run["steps"], run["positions"]
    last = len(steps) - 1 if at is None else int(np.searchsorted(steps, at, side="right")) - 1
    if last < 0:
        raise RenderError(f"--at {at}: the run's first frame is step {int(steps[0])}")
    window = options.window or trajectory_window(sc, positions, options.size)
    fr = FrameRenderer(sc, run["manifest"]["pattern_label"], options, window)
    for k, p in zip(steps[: last + 1], positions[: last + 1]):
        if options.trails:
            fr._trails(p)
    fr.prev = None  # the trails are drawn; do not draw the last segment twice
    fr.draw(int(steps[last]), positions[last])
    if stop is not None and stop():
        raise RenderInterrupted(f"{out} not written")
    out.parent.mkdir(parents=True, exist_ok=True)
    pg = fr.pg
    try:
        return write_output(out, lambda fh: pg.image.save(fr.surface, fh, "png"),
                            remedy=_remedy("-o"))
    except OutputError as e:  # a file made there meanwhile: not written over
        raise RenderError(f"-o {e}") from None


def render_run(run_dir: Path, out: Path, options: VideoOptions, progress: bool = True,
               stop: Callable[[], bool] | None = None) -> Path:
    """Re-render a saved run folder to an MP4.  ``stop()`` is asked before each
    frame: when True (a signal) the temporary file is removed and
    RenderInterrupted raised, nothing written."""
    from tqdm import tqdm

    run = read_run(run_dir)
    sc = run_scenario(run_dir, run["manifest"], run["positions"].shape[1])
    label = run["manifest"]["pattern_label"]
    positions = run["positions"]
    window = options.window or (None if options.follow else
                                trajectory_window(sc, positions, options.size))
    rec = VideoRecorder(out, sc, label, options,
                        window or scenario_window(sc, options.size))
    try:
        for k, p in tqdm(zip(run["steps"], positions), total=len(positions), disable=not progress,
                         unit="frame", desc=f"render {Path(run_dir).name}", leave=False):
            if stop is not None and stop():
                raise RenderInterrupted(f"{out} not written")
            rec(int(k), p)
        return rec.close()
    except BaseException:
        rec.abort()
        raise

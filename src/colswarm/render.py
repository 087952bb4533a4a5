"""Off-screen frames with pygame-ce and MP4 through imageio-ffmpeg.

Paper style: white background, robots as black dots, their trajectories as
thin trails, obstacles as gray disks, world coordinates to scale with equal
axes (y up), and an overlay with the step, the pattern and a scale bar.

Only pygame's surfaces, drawing and font modules are used: no display and no
audio are initialised (``SDL_VIDEODRIVER=dummy`` is set if unset), so this
works with no X server and no GPU.  Frames are streamed to ffmpeg one by one
(the surface's own 32-bit buffer is handed over as ``bgr0``; ffmpeg converts
it to yuv420p H.264 in its own process), never holding the video in memory.
The MP4 is written to a temporary file beside the target and renamed when
complete.

Speed at 10,000 robots: robots are stamped into a ``pixels2d`` view of the
surface with numpy (no per-robot draw call), trails are sampled along each
robot's segment since the previous frame and stamped the same way.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import Scenario
from .laws.potentials import sqnorm

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
GRAY = (115, 115, 115)
TRAIL = (190, 190, 190)
COLOUR_MODES = ("plain", "error")


class RenderError(ValueError):
    """Bad video options or an unwritable video path."""


def _pygame() -> Any:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:  # pragma: no cover - depends on the install
        raise RenderError(f"video needs pygame-ce ({e}); pip install 'colswarm'") from None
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
    field: bool = False  # underlay of the obstacle potential (22), w = 1
    colour: str = "plain"  # "plain" or "error": shade robots by formation error
    preset: str = "veryfast"  # libx264 preset

    def __post_init__(self) -> None:
        w, h = self.size
        if w < 16 or h < 16 or w % 16 or h % 16:
            raise RenderError(f"--video-size {w}x{h}: width and height must be multiples of 16 "
                              f"and >= 16 (e.g. 1280x720)")
        if w * h > 7680 * 4320:
            raise RenderError(f"--video-size {w}x{h}: larger than 8K")
        if not 1 <= self.fps <= 240:
            raise RenderError(f"--fps {self.fps}: must be between 1 and 240")
        if self.stride < 1:
            raise RenderError(f"--frame-stride {self.stride}: must be >= 1")
        if self.colour not in COLOUR_MODES:
            raise RenderError(f"--colour {self.colour!r}: must be one of {COLOUR_MODES}")
        if self.window is not None:
            x0, x1, y0, y1 = self.window
            if not (all(math.isfinite(v) for v in self.window) and x1 > x0 and y1 > y0):
                raise RenderError("--window: expected XMIN,XMAX,YMIN,YMAX with XMAX > XMIN "
                                  "and YMAX > YMIN")
        if self.window is not None and self.follow:
            raise RenderError("--window and --follow exclude each other")


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RenderError(f"--video-size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720") from None
    return w, h


def parse_window(text: str) -> tuple[float, float, float, float]:
    try:
        x0, x1, y0, y1 = (float(v) for v in text.split(","))
    except ValueError:
        raise RenderError(f"--window {text!r}: expected XMIN,XMAX,YMIN,YMAX") from None
    return x0, x1, y0, y1


def fit_window(x0: float, x1: float, y0: float, y1: float, size: tuple[int, int],
               margin: float = 0.04) -> tuple[float, float, float, float]:
    """Grow the box by ``margin`` and to the frame's aspect ratio (equal axes)."""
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
    q = sc.grid.reference
    xs = [q[:, 0].min(), q[:, 0].max(), sc.target.xg]
    ys = [q[:, 1].min(), q[:, 1].max()]
    for o in sc.obstacles:
        xs += [o.x - o.radius, o.x + o.radius]
        ys += [o.y - o.radius, o.y + o.radius]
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
        xs += [o.x - o.radius, o.x + o.radius]
        ys += [o.y - o.radius, o.y + o.radius]
    return fit_window(min(xs), max(xs), min(ys), max(ys), size)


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
    and returns the pygame surface; ``rgb()`` gives it as (H, W, 3) uint8."""

    def __init__(self, scenario: Scenario, label: str, options: VideoOptions,
                 window: tuple[float, float, float, float]):
        pg = _pygame()
        self.pg = pg
        self.sc = scenario
        self.label = label
        self.opt = options
        self.W, self.H = options.size
        x0, x1, y0, y1 = window
        self.scale = self.W / (x1 - x0)  # pixels per world unit, equal axes
        self.x0, self.y_top = x0, y1
        self.surface = pg.Surface((self.W, self.H), depth=32)
        self.trail = pg.Surface((self.W, self.H), depth=32)
        self.trail.fill(WHITE)
        self.trail.set_colorkey(WHITE)
        self.base: Any = None
        self.font = pg.font.Font(None, max(14, self.H // 36))
        self.prev: np.ndarray | None = None
        r_px = scenario.robot.radius * self.scale
        rad = max(int(math.floor(r_px)), 0)
        oy, ox = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        inside = ox * ox + oy * oy <= max(r_px, 0.5) ** 2
        self.disk = (ox[inside], oy[inside])  # pixel offsets of a robot's dot
        self.po = np.array([[o.x, o.y] for o in scenario.obstacles]).reshape(-1, 2)
        grid = scenario.grid
        self.src, self.dst = grid.edges
        self.offsets = grid.offsets
        self.degree = np.bincount(self.src, minlength=grid.size).astype(float)
        self._map = {c: self.surface.map_rgb(c) for c in (BLACK, TRAIL)}

    # ------------------------------------------------------------ transform
    def to_pixels(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (N, 2) -> integer pixel columns and rows (y up in the world)."""
        px = np.floor((p[:, 0] - self.x0) * self.scale).astype(np.int64)
        py = np.floor((self.y_top - p[:, 1]) * self.scale).astype(np.int64)
        return px, py

    def _follow(self, p: np.ndarray) -> None:
        """Move the window so the swarm's median x sits at the centre; shift the
        trails by whole pixels with it."""
        width = self.W / self.scale
        want = float(np.median(p[:, 0])) - width / 2
        shift = int(round((want - self.x0) * self.scale))
        if shift:
            self.x0 += shift / self.scale
            self.trail.scroll(-shift, 0)
            if shift > 0:
                self.trail.fill(WHITE, (self.W - shift, 0, shift, self.H))
            else:
                self.trail.fill(WHITE, (0, 0, -shift, self.H))
            self.base = None

    # --------------------------------------------------------------- layers
    def _background(self) -> Any:
        if self.base is not None:
            return self.base
        base = self.pg.Surface((self.W, self.H), depth=32)
        base.fill(WHITE)
        if self.opt.field and self.sc.obstacles:
            f = 4  # the field is evaluated on a 4x coarser grid
            cx = self.x0 + (np.arange(0, self.W, f) + f / 2) / self.scale
            cy = self.y_top - (np.arange(0, self.H, f) + f / 2) / self.scale
            X, Y = np.meshgrid(cx, cy, indexing="ij")
            V = np.zeros_like(X)
            for o in self.sc.obstacles:
                V += o.ko * np.exp(-((X - o.x) ** 2 + (Y - o.y) ** 2) / o.sigma_o)
            kmax = max(o.ko for o in self.sc.obstacles) or 1.0
            level = np.clip(np.log1p(V) / np.log1p(kmax), 0.0, 1.0)
            level = np.repeat(np.repeat(level, f, 0), f, 1)[: self.W, : self.H]
            rgb = np.empty((self.W, self.H, 3), dtype=np.uint8)
            rgb[..., 0] = 255 - (level * 90).astype(np.uint8)
            rgb[..., 1] = 255 - (level * 60).astype(np.uint8)
            rgb[..., 2] = 255
            self.pg.surfarray.blit_array(base, rgb)
        self.base = base
        return base

    def _stamp(self, pixels: np.ndarray, px: np.ndarray, py: np.ndarray, colour: Any) -> None:
        ox, oy = self.disk
        for dx, dy in zip(ox, oy):
            x, y = px + dx, py + dy
            ok = (x >= 0) & (x < self.W) & (y >= 0) & (y < self.H)
            pixels[x[ok], y[ok]] = colour if np.isscalar(colour) else colour[ok]

    def _trails(self, p: np.ndarray) -> None:
        if self.prev is None or self.prev.shape != p.shape:
            self.prev = p.copy()
            return
        seg = (p - self.prev) * self.scale
        n = np.clip(np.ceil(np.sqrt(sqnorm(seg))), 1, 64).astype(np.int64)
        idx = np.repeat(np.arange(len(p)), n)
        start = np.repeat(np.cumsum(n) - n, n)
        t = (np.arange(len(idx)) - start + 1) / n[idx]
        pts = self.prev[idx] + t[:, None] * (p[idx] - self.prev[idx])
        px, py = self.to_pixels(pts)
        ok = (px >= 0) & (px < self.W) & (py >= 0) & (py < self.H)
        pixels = self.pg.surfarray.pixels2d(self.trail)
        pixels[px[ok], py[ok]] = self._map[TRAIL]
        del pixels
        self.prev = p.copy()

    def robot_errors(self, p: np.ndarray) -> np.ndarray:
        """Per robot, the mean over its edges of |p_i - p_j - d_j| (N,)."""
        e = np.sqrt(sqnorm(p[self.src] - p[self.dst] - self.offsets))
        return np.bincount(self.src, e, minlength=len(p)) / np.maximum(self.degree, 1)

    def _overlay(self, k: int) -> None:
        pg, s = self.pg, self.surface
        text = f"k = {k}    {self.label}    {self.sc.n_robots} robots"
        img = self.font.render(text, True, BLACK, WHITE)
        s.blit(img, (8, 6))
        span = self.W / self.scale
        length = nice_length(span)
        px = int(round(length * self.scale))
        y = self.H - 14
        pg.draw.line(s, BLACK, (12, y), (12 + px, y), 2)
        pg.draw.line(s, BLACK, (12, y - 4), (12, y + 4), 2)
        pg.draw.line(s, BLACK, (12 + px, y - 4), (12 + px, y + 4), 2)
        lab = self.font.render(f"{length:g} (d = {self.sc.formation.spacing:g})", True, BLACK)
        s.blit(lab, (18 + px, y - lab.get_height() // 2))

    def draw(self, k: int, p: np.ndarray) -> Any:
        pg, s = self.pg, self.surface
        if self.opt.follow:
            self._follow(p)
        s.blit(self._background(), (0, 0))
        if self.opt.trails:
            self._trails(p)
            s.blit(self.trail, (0, 0))
        for o in self.sc.obstacles:
            cx = (o.x - self.x0) * self.scale
            cy = (self.y_top - o.y) * self.scale
            pg.draw.circle(s, GRAY, (cx, cy), max(o.radius * self.scale, 1.0))
        px, py = self.to_pixels(p)
        pixels = pg.surfarray.pixels2d(s)
        if self.opt.colour == "error":
            # black (on formation) to red (an edge error of d or more)
            e = np.clip(self.robot_errors(p) / self.sc.formation.spacing, 0.0, 1.0)
            red = np.round(e * 230).astype(pixels.dtype)
            self._stamp(pixels, px, py, red << self.surface.get_shifts()[0])
        else:
            self._stamp(pixels, px, py, self._map[BLACK])
        del pixels
        self._overlay(k)
        return s

    def rgb(self) -> np.ndarray:
        """The current frame as (H, W, 3) uint8."""
        return np.ascontiguousarray(self.pg.surfarray.array3d(self.surface).transpose(1, 0, 2))

    def raw(self) -> bytes:
        """The surface's pixels in memory order: rows of B, G, R, X bytes."""
        return bytes(self.surface.get_buffer().raw)


def check_video_path(path: Path) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise RenderError(f"--video {path}: the file name must end in .mp4")
    if path.is_dir():
        raise RenderError(f"--video {path}: is a folder")
    from .records import writable_folder

    problem = writable_folder(path.parent)
    if problem:
        raise RenderError(f"--video {path}: cannot be written ({problem})")
    return path


class VideoWriter:
    """Streams frames to an MP4 (H.264, yuv420p) beside ``path``; renamed into
    place by ``close()``, removed by ``abort()``."""

    def __init__(self, path: Path, size: tuple[int, int], fps: int, preset: str = "veryfast"):
        import imageio_ffmpeg

        self.path = check_video_path(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".tmp.mp4",
                                   dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.frames = 0
        self._gen = imageio_ffmpeg.write_frames(
            str(self.tmp), size, fps=fps, codec="libx264", pix_fmt_in="bgr0",
            pix_fmt_out="yuv420p", quality=None, macro_block_size=16,
            output_params=["-preset", preset, "-crf", "23", "-movflags", "+faststart"],
        )
        self._gen.send(None)

    def write(self, raw: bytes) -> None:
        self._gen.send(raw)
        self.frames += 1

    def close(self) -> Path:
        self._gen.close()
        if self.frames == 0:
            self.tmp.unlink(missing_ok=True)
            raise RenderError(f"{self.path}: no frame to write")
        from .records import default_mode

        os.chmod(self.tmp, default_mode())
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        try:
            self._gen.close()
        except Exception:  # noqa: BLE001 - cleaning up after another error
            pass
        self.tmp.unlink(missing_ok=True)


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


def render_still(run_dir: Path, out: Path, options: VideoOptions, at: int | None = None) -> Path:
    """Render one frame of a saved run (the recorded frame at or before step
    ``at``; default the last), with the trails up to it, as a PNG."""
    from .config import Scenario
    from .records import atomic_write, load_run

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise RenderError(f"-o {out}: a still frame must be a .png file")
    run = load_run(run_dir)
    sc = Scenario.from_dict(run["manifest"]["scenario"], f"{run_dir}/manifest.json")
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
    out.parent.mkdir(parents=True, exist_ok=True)
    pg = fr.pg
    atomic_write(out, lambda fh: pg.image.save(fr.surface, fh, "png"))
    return out


def render_run(run_dir: Path, out: Path, options: VideoOptions, progress: bool = True) -> Path:
    """Re-render a saved run folder to an MP4."""
    from tqdm import tqdm

    from .config import Scenario
    from .records import load_run

    run = load_run(run_dir)
    sc = Scenario.from_dict(run["manifest"]["scenario"], f"{run_dir}/manifest.json")
    label = run["manifest"]["pattern_label"]
    positions = run["positions"]
    window = options.window or (None if options.follow else
                                trajectory_window(sc, positions, options.size))
    rec = VideoRecorder(out, sc, label, options,
                        window or scenario_window(sc, options.size))
    try:
        for k, p in tqdm(zip(run["steps"], positions), total=len(positions), disable=not progress,
                         unit="frame", desc=f"render {Path(run_dir).name}", leave=False):
            rec(int(k), p)
        return rec.close()
    except BaseException:
        rec.abort()
        raise

"""Frames, videos and figures, headless (SDL_VIDEODRIVER=dummy, Agg)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import Scenario
from colswarm.records import write_run
from colswarm.simulate import Simulation
from colswarm.viz.render import FrameRenderer, RenderError, VideoOptions, fit_window
from tests.helpers import small_scenario

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def read_png(path) -> np.ndarray:
    """A PNG file as (H, W, 3) uint8, decoded by pygame."""
    import pygame

    return pygame.surfarray.array3d(pygame.image.load(str(path))).transpose(1, 0, 2)


def three_robots() -> Scenario:
    """A 1 x 3 formation and one obstacle, in a 160 x 90 window: 8 px per unit."""
    return Scenario.from_dict({
        "formation": {"ranks": 1, "files": 3, "head_x": 20.0, "center_y": 45.0, "spacing": 10.0},
        "robot": {"radius": 0.5},
        "obstacles": [{"x": 120.0, "y": 30.0, "radius": 5.0, "ko": 1.0, "sigma_o": 1.0}],
    })


def test_frame_shape_and_pixels_at_known_positions():
    sc = three_robots()
    opt = VideoOptions(size=(160 * 8 // 8 * 8, 720), trails=False)  # 1280 x 720
    fr = FrameRenderer(sc, "(a) test", opt, (0.0, 160.0, 0.0, 90.0))
    assert fr.scale == 8.0
    p = np.array([[20.0, 55.0], [20.0, 45.0], [60.0, 10.0]])
    fr.draw(7, p)
    img = fr.rgb()
    assert img.shape == (720, 1280, 3) and img.dtype == np.uint8
    # world (x, y) -> pixel (col = 8 x, row = 8 (90 - y)); y points up
    for x, y in p:
        col, row = int(8 * x), int(8 * (90 - y))
        assert img[row, col].tolist() == [0, 0, 0], (x, y)
        # a flipped y axis would put the robot here instead:
        flipped = img[int(8 * y), col]
        if abs(y - 45) > 2:
            assert flipped.tolist() != [0, 0, 0]
    # the obstacle centre (120, 30) is gray, a point off any object is white
    assert img[(8 * 60), (8 * 120)].tolist() == [115, 115, 115]
    assert img[(8 * 80), (8 * 100)].tolist() == [255, 255, 255]
    # the third robot's dot, radius 0.5 x 8 = 4 px about (480, 640): on its row
    # exactly the columns 476..484 are black.  An offset of a pixel or more, a
    # wrong dot scale (a radius of 2 or 8 px), or a flip moves or resizes the run.
    black = np.flatnonzero((img[640] == 0).all(axis=1))
    assert black.tolist() == list(range(476, 485))
    # the obstacle's disk, radius 5 x 8 = 40 px about (960, 480): gray to 39 px
    # out from the centre, white from 41 px (a wrong radius or centre fails)
    assert img[480, 960 + 39].tolist() == [115, 115, 115]
    assert img[480, 960 + 41].tolist() == [255, 255, 255]
    assert img[480 - 39, 960].tolist() == [115, 115, 115]
    assert img[480 - 41, 960].tolist() == [255, 255, 255]


def test_trails_and_error_colours():
    sc = three_robots()
    fr = FrameRenderer(sc, "x", VideoOptions(colour="error"), (0.0, 160.0, 0.0, 90.0))
    p = np.array([[20.0, 55.0], [20.0, 45.0], [20.0, 35.0]])
    fr.draw(0, p)
    q = p + [40.0, 0.0]
    q[2, 1] += 5.0  # robot 2 off its place by half a spacing: shaded red
    fr.draw(1, q)
    img = fr.rgb()
    # the trail of robot 0 runs from x = 20 to 60 along y = 55
    row = 8 * (90 - 55)
    assert img[row, (8 * 40)].tolist() == [190, 190, 190]
    assert img[row, (8 * 60)][0] < 200  # robot 0 itself: dark
    r2 = img[(8 * (90 - 40)), (8 * 60)]
    assert r2[0] > 50 and r2[1] == 0  # red, by its formation error


def test_fit_window_keeps_aspect_and_box():
    x0, x1, y0, y1 = fit_window(0, 100, 0, 10, (1280, 720), margin=0)
    assert (x1 - x0) / (y1 - y0) == pytest.approx(1280 / 720)
    assert x0 <= 0 and x1 >= 100 and y0 <= 0 and y1 >= 10


def test_run_with_video_and_render_read_back(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        "[formation]\nranks = 6\nfiles = 6\nhead_x = 0.0\ncenter_y = 0.0\n[target]\nxg = 60.0\n"
        "[[obstacles]]\nx = 6.0\ny = 0.4\nradius = 1.0\nko = 450.0\nsigma_o = 1.5\n"
        "[run]\nsteps = 30\nrecord_every = 3\n")
    video = tmp_path / "v" / "run.mp4"
    assert main(["run", str(path), "--quiet", "--out", str(tmp_path / "r"), "--video", str(video),
                 "--video-size", "320x192", "--fps", "10"]) == 0
    gen = imageio_ffmpeg.read_frames(str(video))
    meta = next(gen)
    frames = list(gen)
    assert meta["size"] == (320, 192) and len(frames) == 11  # steps 0, 3, ..., 30
    # no temp left (the outputs ledger stays)
    assert not [f for f in os.listdir(video.parent)
                if f.startswith(".") and f != ".colswarm-outputs.json"]
    # re-render from the run folder, every 2nd frame, following the swarm
    out = tmp_path / "again.mp4"
    assert main(["render", str(tmp_path / "r"), "-o", str(out), "--quiet", "--frame-stride", "2",
                 "--follow", "--video-size", "256x144", "--field"]) == 0
    gen = imageio_ffmpeg.read_frames(str(out))
    meta = next(gen)
    assert meta["size"] == (256, 144) and sum(1 for _ in gen) == 6
    # a video path that is not .mp4 is refused before anything is written
    assert main(["render", str(tmp_path / "r"), "-o", str(tmp_path / "a.avi")]) == 2
    assert ".mp4" in capsys.readouterr().err
    assert not (tmp_path / "a.avi").exists()


def test_render_and_plot_reject_a_folder_that_is_not_a_run(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    assert main(["render", str(tmp_path / "x"), "-o", str(tmp_path / "a.mp4")]) == 2
    assert "not a colswarm run folder" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "x"), "-o", str(tmp_path / "f")]) == 2
    assert "not a colswarm run folder" in capsys.readouterr().err


@pytest.mark.integration  # the figures of two runs end to end (the default keeps test_plots.py's)
def test_plots_for_two_runs(tmp_path):
    dirs = []
    for pattern in ("a", "e"):
        sc = small_scenario(run={"steps": 40, "record_every": 2})
        r = Simulation(sc, pattern=pattern).run()
        dirs.append(write_run(r, tmp_path / pattern))
    out = tmp_path / "figs"
    assert main(["plot", *map(str, dirs), "-o", str(out), "--dpi", "100"]) == 0
    names = sorted(p.name for p in out.iterdir() if p.name != ".colswarm-outputs.json")
    assert names == sorted(["fig7_vg.png", "fig8_trajectories.png", "fig9_trajectories_zoom.png",
                            "fig10_head_x.png", "formation_error.png", "clearance.png"])
    # Read each figure back: it decodes (not truncated), is a column (3.5 in) or
    # a page (7.16 in) wide at 100 dpi, and shows its data in colour (a figure
    # with its axes and labels but no line is all grays).  Fig. 9 zooms on the
    # obstacle, an outline over a light gray fill (0.5 at alpha 0.15 on white:
    # 236); without it, a few antialiased pixels of that shade at most.
    widths = {"fig8_trajectories.png": 716, "fig9_trajectories_zoom.png": 716}
    for p in out.glob("*.png"):
        img = read_png(p).astype(int)
        assert img.shape[1] == widths.get(p.name, 350), p.name
        coloured = (img.max(axis=-1) - img.min(axis=-1) > 60).sum()
        if p.name.startswith(("fig8", "fig9")):
            assert coloured == 0, p.name  # black paths (one panel per run)
        else:
            assert coloured > 300, p.name  # (fig7: one line dashed, as curves that nearly coincide)
    fig9 = read_png(out / "fig9_trajectories_zoom.png").astype(int)
    assert (np.abs(fig9 - 236) <= 1).all(axis=-1).sum() > 1000


def test_still_frame_png(tmp_path):
    """The PNG read back shows the robots and the obstacle where the window puts
    them: (-8, 12) x (-5.5, 5.5) in 640 x 352 is 32 px per unit, pixel
    (32 (x + 8), 32 (5.5 - y)), y up; a robot (radius 0.1: 3.2 px) is a dot of
    37 pixels.  (At 320 x 176 the overlay's legible text, never cut, takes the
    frame's top third, over the robots there.)"""
    r = Simulation(small_scenario(run={"steps": 20, "record_every": 5})).run()
    run = write_run(r, tmp_path / "run")
    out = tmp_path / "still.png"
    assert main(["render", str(run), "-o", str(out), "--at", "12", "--video-size", "640x352",
                 "--window=-8,12,-5.5,5.5"]) == 0
    img = read_png(out)
    assert img.shape == (352, 640, 3)
    p = r.positions[2]  # --at 12: the frame of step 10 (frames every 5 steps)
    assert r.frame_steps[2] == 10
    cols, rows = np.floor(32 * (p[:, 0] + 8)).astype(int), np.floor(32 * (5.5 - p[:, 1])).astype(int)
    for c, w in zip(cols, rows):
        assert (img[w - 1:w + 2, c - 1:c + 2] == 0).all(), (c, w)
    # nothing else is black between the overlay's text and the scale bar, right
    # of the y ticks: 36 dots of 37 px (a dot too large or too small, a robot
    # drawn twice or missed, changes this)
    assert rows.min() > 60 and rows.max() < 300
    assert (img[60:300, 40:] == 0).all(axis=-1).sum() == 36 * 37
    # the obstacle (6, 0.4), radius 1 (32 px): centre (448, 163.2)
    assert img[163, 448].tolist() == [115, 115, 115]
    assert img[163, 448 + 28].tolist() == [115, 115, 115]
    assert img[163, 448 + 36].tolist() == [255, 255, 255]
    assert img[163 + 36, 448].tolist() == [255, 255, 255]
    assert main(["render", str(run), "-o", str(tmp_path / "x.png"), "--at", "-1"]) == 2


# ---------------------------------------------------------------- --window


@pytest.mark.parametrize("window, scale, x0, y_top, bars", [
    # tall: 20 x 90 in 1280 x 720 -> 8 px/unit from the height; 160 units wide,
    # centred on x = 10: the frame spans x -70..90; bars left of col 560 and
    # from col 720
    ((0.0, 20.0, 0.0, 90.0), 8.0, -70.0, 90.0, "cols"),
    # wide: 160 x 10 -> 8 px/unit from the width; 90 units tall centred on
    # y = 5: the frame spans y -40..50; bars above row 320 and from row 400
    ((0.0, 160.0, 0.0, 10.0), 8.0, 0.0, 50.0, "rows"),
])
def test_window_is_letterboxed_with_all_four_bounds(window, scale, x0, y_top, bars):
    sc = three_robots()
    opt = VideoOptions(size=(1280, 720), trails=False)
    fr = FrameRenderer(sc, "x", opt, window)
    xmin, xmax, ymin, ymax = window
    r = 0.5  # the robots' radius: the dots lie just inside the window's corners
    p = np.array([[xmin + r, ymin + r], [xmax - r, ymin + r], [xmin + r, ymax - r]])
    fr.draw(0, p)
    img = fr.rgb()
    for x, y in p:
        col, row = int(scale * (x - x0)), int(scale * (y_top - y))
        assert 0 <= col < 1280 and 0 <= row < 720
        assert img[row, col].tolist() == [0, 0, 0], (x, y)
    # the window's edges are where the letterbox bars begin (224 gray)
    bar = [224, 224, 224]
    if bars == "cols":
        assert img[360, 559].tolist() == bar and img[360, 560].tolist() != bar
        assert img[360, 719].tolist() != bar and img[360, 720].tolist() == bar
    else:
        assert img[319, 640].tolist() == bar and img[320, 640].tolist() != bar
        assert img[399, 640].tolist() != bar and img[400, 640].tolist() == bar
    # a robot outside the requested window is not shown (the bounds hold)
    outside = np.array([[xmin - 5.0, (ymin + ymax) / 2], [(xmin + xmax) / 2, ymin - 5.0]])
    fr.draw(1, outside)
    img = fr.rgb()
    for x, y in outside:
        col, row = int(scale * (x - x0)), int(scale * (y_top - y))
        if 0 <= col < 1280 and 0 <= row < 720:
            assert img[row, col].tolist() == bar, (x, y)


def test_tiny_window_caps_the_dot_and_renders():
    """A window 1e-3 wide is 7.2e5 px per unit: the robot (radius 0.5) would be a
    dot of 360,000 px; it is drawn MAX_DOT_RADIUS_PX = 12 px in radius, and the
    obstacle that covers the frame costs no more than the frame."""
    from colswarm.viz.render import MAX_DOT_RADIUS_PX

    assert MAX_DOT_RADIUS_PX == 12  # the figure the --window help gives
    sc = three_robots()
    fr = FrameRenderer(sc, "x", VideoOptions(size=(1280, 720)),
                       (20.0 - 5e-4, 20.0 + 5e-4, 45.0 - 5e-4, 45.0 + 5e-4))
    # half a pixel off the centre, so the robot sits in pixel (640, 360) exactly
    h = 0.5 / fr.scale
    p = np.array([[20.0 + h, 45.0 - h], [20.0 + 3e-4, 55.0], [119.9999, 30.0]])
    fr.draw(0, p)
    img = fr.rgb()
    # (away from the frame's edges, where the axes' ticks are)
    black = np.flatnonzero((img[360, 200:] == 0).all(axis=1)) + 200
    assert black.tolist() == list(range(640 - 12, 640 + 13))
    black = np.flatnonzero((img[100:680, 640] == 0).all(axis=1)) + 100
    assert black.tolist() == list(range(360 - 12, 360 + 13))
    # moved 1e-5: 7.2 px to the right, from pixel 640.5 to 647.7
    fr.draw(1, p + [1e-5, 0.0])
    black = np.flatnonzero((fr.rgb()[360, 200:] == 0).all(axis=1)) + 200
    assert black.tolist() == list(range(647 - 12, 647 + 13))
    # an obstacle filling the frame: a window inside the disk about (120, 30)
    fr = FrameRenderer(sc, "x", VideoOptions(size=(1280, 720), trails=False),
                       (120.0 - 5e-4, 120.0 + 5e-4, 30.0 - 5e-4, 30.0 + 5e-4))
    fr.draw(0, p)
    img = fr.rgb()
    # the square window is 720 px wide, centred: cols 280..999, the rest bars
    assert img[360, 640].tolist() == [115, 115, 115]
    assert img[100, 300].tolist() == [115, 115, 115] == img[680, 990].tolist()  # (not a label)
    assert img[360, 279].tolist() == [224, 224, 224] == img[360, 1000].tolist()


def test_window_help_states_the_dot_cap(capsys):
    with pytest.raises(SystemExit):
        main(["render", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "at most 12 px in radius" in text


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("saved")
    r = Simulation(small_scenario(run={"steps": 10, "record_every": 5})).run()
    return write_run(r, root / "run")


BAD_OPTIONS = [
    (["--window", "a,b,c,d"], "--window", "four numbers"),
    (["--window", "1,2,3"], "--window", "four numbers"),
    (["--window", "nan,1,0,1"], "--window", "finite"),
    (["--window", "0,inf,0,1"], "--window", "finite"),
    (["--window", "5,1,0,1"], "--window", "XMAX must be greater than XMIN"),
    (["--window", "0,1,2,2"], "--window", "YMAX must be greater than YMIN"),
    (["--window=-1e308,1e308,0,1"], "--window", "between 1e-06 and 1e+12"),  # was ZeroDivisionError
    (["--window", "0,1e-300,0,1"], "--window", "between 1e-06 and 1e+12"),
    (["--window", "1e9,1000000000.0001,0,1"], "--window", "precision"),
    (["--video-size", "abc"], "--video-size", "WIDTHxHEIGHT"),
    (["--video-size", "1000x700"], "--video-size", "multiples of 16"),
    (["--video-size", "0x0"], "--video-size", "multiples of 16"),
    (["--video-size", "16000x16"], "--video-size", "8K"),
    (["--fps", "0"], "--fps", "between 1 and 240"),
    (["--fps", "-3"], "--fps", "between 1 and 240"),
    (["--fps", "x"], "--fps", "invalid int"),
    (["--frame-stride", "0"], "--frame-stride", ">= 1"),
]


def cli(argv) -> int:
    """``main(argv)``'s exit code, also where argparse exits (a non-integer)."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def _one_line_error(capsys, option, rule):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert option in err and rule in err, err


@pytest.mark.parametrize("args, option, rule", BAD_OPTIONS)
def test_bad_render_options_are_one_line_errors(saved_run, tmp_path, capsys, args, option, rule):
    out = tmp_path / "v" / "a.mp4"
    assert cli(["render", str(saved_run), "-o", str(out), "--quiet", *args]) == 2
    _one_line_error(capsys, option, rule)
    assert not out.exists() and not (out.parent.exists() and os.listdir(out.parent))


@pytest.mark.parametrize("args, option, rule", BAD_OPTIONS[::3] + [BAD_OPTIONS[-1]])
def test_bad_video_options_of_run_are_one_line_errors(tmp_path, capsys, args, option, rule):
    path = tmp_path / "s.toml"
    path.write_text("[formation]\nranks = 3\nfiles = 3\n[run]\nsteps = 5\n")
    video = tmp_path / "v" / "run.mp4"
    assert cli(["run", str(path), "--quiet", "--out", str(tmp_path / "r"), "--video", str(video),
                *args]) == 2
    _one_line_error(capsys, option, rule)
    assert not video.exists() and not (tmp_path / "r").exists()


@pytest.mark.parametrize("name", ["x.avi", "x", "x.mp4.gif"])
def test_output_that_is_not_mp4_or_png(saved_run, tmp_path, capsys, name):
    out = tmp_path / name
    assert main(["render", str(saved_run), "-o", str(out)]) == 2
    _one_line_error(capsys, "-o", ".mp4 (a video) or .png")
    assert os.listdir(tmp_path) == []


def test_bad_window_built_in_code():
    with pytest.raises(RenderError, match="multiples of 16"):
        VideoOptions(size=(1000, 700))
    with pytest.raises(RenderError, match="--window 5,1,0,1: XMAX must be greater"):
        VideoOptions(window=(5.0, 1.0, 0.0, 1.0))
    with pytest.raises(RenderError, match="between"):
        VideoOptions(window=(-1e308, 1e308, 0.0, 1.0))


# ------------------------------------------------------ --follow and --field


def test_follow_keeps_the_swarm_at_its_column():
    """Following, the swarm's median x is at the frame's centre: a robot that
    moved 50 units right stays at its column, the world (the obstacle, the
    trails) moves 400 px left (8 px per unit)."""
    sc = three_robots()
    fr = FrameRenderer(sc, "x", VideoOptions(follow=True), (0.0, 160.0, 0.0, 90.0))
    p = np.array([[20.0, 55.0], [20.0, 45.0], [20.0, 35.0]])
    cols = []
    for k in range(3):
        fr.draw(k, p + [50.0 * k, 0.0])
        img = fr.rgb()
        black = np.flatnonzero((img[(8 * (90 - 45))] == 0).all(axis=1))
        cols.append(black.mean())
    assert all(abs(c - 640) <= 1 for c in cols), cols  # x = 20, 70, 120 at the centre
    # frame 2: the window spans x 40..200; the obstacle (120, 30) at col 640
    assert img[(8 * 60), 640 + 20].tolist() == [115, 115, 115]
    # the trail of robot 0 from x = 20 to 70 (drawn in frame 1, scrolled since):
    # world x = 60 is at col 8 (60 - 40) = 160; unscrolled it would be at 560
    row = 8 * (90 - 55)
    assert img[row, 160].tolist() == [190, 190, 190]
    # and without a gap: from the frame's left edge (x = 40) to the dot at 640 +- 4
    assert (img[row, :636] == 190).all()
    assert img[row + 8, 160].tolist() == [255, 255, 255]  # between the robots' rows


def test_field_is_strongest_at_the_obstacle_and_falls_off():
    """The underlay shades by log(1 + V) / log(1 + ko), V = ko exp(-d^2 / sigma_o):
    red = 255 - 90 level.  With ko = 1000, sigma_o = 100: d = 10 -> 179,
    d = 20 -> 217, d = 30 -> 254 (to a unit or two: the field is evaluated per
    4 x 4 block), the same in every direction about the obstacle's centre.
    Pattern (a) (the circular (22), w = 1) with a detection range D past the
    frame, so that the potential is in force everywhere."""
    sc = Scenario.from_dict({
        "formation": {"ranks": 1, "files": 1, "head_x": 5.0, "center_y": 5.0, "spacing": 1.0},
        "control": {"pattern": "a", "D": 1000.0},
        "obstacles": [{"x": 100.0, "y": 60.0, "radius": 1.0, "ko": 1000.0, "sigma_o": 100.0}],
    })
    fr = FrameRenderer(sc, "x", VideoOptions(field=True, trails=False), (0.0, 160.0, 0.0, 90.0))
    fr.draw(0, np.array([[5.0, 5.0]]))
    img = fr.rgb().astype(int)
    cx, cy = 800, 240  # pixel of (100, 60): y up, so row 8 (90 - 60)
    expected = {}
    for d in (2.0, 10.0, 20.0, 30.0):
        level = np.log1p(1000 * np.exp(-d * d / 100)) / np.log1p(1000)
        expected[d] = 255 - int(level * 90)
    for d, red in expected.items():
        px = int(8 * d)
        for row, col in ((cy, cx + px), (cy, cx - px), (cy - px, cx), (cy + px, cx)):
            if 0 <= row < 720:
                r, b = img[row, col, 0], img[row, col, 2]
                assert abs(r - red) <= 2 and b == 255, (d, row, col, r, red)
    reds = [img[cy, cx + int(8 * d), 0] for d in sorted(expected)]
    assert reds == sorted(reds) and reds[0] < 170 and reds[-1] >= 250
    # mirrored in y (a flipped underlay) the strongest shade would be at row 480
    assert img[480, cx + 16, 0] > 250


def test_field_is_the_potential_in_force():
    """The underlay's field for (e) is the controller's own (25): at each point,
    ko w ah exp(-[dx^2 / (sigma_o + sigma_x) + dy^2 / (sigma_o + sigma_y)]) with
    w, ah, sigma_x, sigma_y those Controller.obstacle_shape gives a robot there;
    as a selected robot sees it, the same shape frozen at that robot.  Behind the
    obstacle (theta >= theta_s) and beyond D it is 0, which (22) with w = 1 is not."""
    from colswarm.controller import Controller
    from colswarm.viz.render import obstacle_field

    sc = small_scenario(control={"pattern": "e"})
    o = sc.obstacles[0]
    xs, ys = np.meshgrid(np.linspace(-8, 20, 29), np.linspace(-9, 9, 19), indexing="ij")
    V = obstacle_field(sc, xs, ys)
    ctrl = Controller(sc, sc.laws())
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
    diff = pts[:, None, :] - ctrl.po[None]
    dist = np.sqrt((diff ** 2).sum(-1))
    detected = dist - ctrl.r - ctrl.R[None] <= sc.control.D
    strength, wx, wy = ctrl.obstacle_shape(diff, dist, detected)
    with np.errstate(all="ignore"):
        want = np.where(strength[:, 0] != 0, strength[:, 0] * np.exp(
            -(diff[:, 0, 0] ** 2 / wx[:, 0] + diff[:, 0, 1] ** 2 / wy[:, 0])), 0.0)
    assert np.allclose(V.ravel(), want, rtol=1e-12, atol=0)
    assert V[xs > o.x + 1].max() == 0.0  # passed it: w(theta >= theta_s) = 0
    assert V[np.abs(xs - 0) < 1e-9].max() > 0  # ahead, in range: in force
    # as the robot at (0, 1) sees it: its frozen shape, evaluated everywhere
    at = np.array([0.0, 1.0])
    Va = obstacle_field(sc, xs, ys, at)
    d0 = at - ctrl.po[0]
    s, wx0, wy0 = ctrl.obstacle_shape(d0[None, None], np.hypot(*d0)[None, None],
                                      np.array([[True]]))
    want = s[0, 0] * np.exp(-((xs - o.x) ** 2 / wx0[0, 0] + (ys - o.y) ** 2 / wy0[0, 0]))
    assert np.allclose(Va, want, rtol=1e-12, atol=0)
    assert wx0[0, 0] != wy0[0, 0]  # elliptic, not the circle of (22)


# ------------------------------------------------------------ temp files


def _dead_pid() -> int:
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_temp_files_of_dead_writers_are_removed(tmp_path):
    """A writer's temporary file is .NAME.<host>.<pid>.<random>.tmp.mp4; a new
    video NAME removes those whose pid is dead, and keeps a live process's,
    another name's, and another host's."""
    import re

    from colswarm.viz.render import VideoWriter

    first = VideoWriter(tmp_path / "run.mp4", (64, 48), 10)
    m = re.fullmatch(rf"\.run\.([A-Za-z0-9-]+)\.{os.getpid()}\.[a-z0-9_]+\.tmp\.mp4",
                     first.tmp.name)
    assert m, first.tmp.name
    host, dead = m[1], _dead_pid()
    stale = tmp_path / f".run.{host}.{dead}.abc123_x.tmp.mp4"  # a kill -9
    live = tmp_path / f".run.{host}.{os.getpid()}.zzz.tmp.mp4"
    other_name = tmp_path / f".run.v2.{host}.{dead}.abc.tmp.mp4"  # video run.v2.mp4's
    other_host = tmp_path / f".run.not-{host}.{dead}.abc.tmp.mp4"
    for f in (stale, live, other_name, other_host):
        f.write_bytes(b"partial")
    second = VideoWriter(tmp_path / "run.mp4", (64, 48), 10)
    assert not stale.exists()
    assert live.exists() and other_name.exists() and other_host.exists()
    assert first.tmp.exists()  # a live writer's file is never touched
    for w in (first, second):
        w.write(bytes(64 * 48 * 4))
    first.close()
    second.close()
    assert (tmp_path / "run.mp4").exists() and not first.tmp.exists() and not second.tmp.exists()


@pytest.mark.parametrize("sig, code", [("SIGTERM", 143), ("SIGINT", 130)])
@pytest.mark.subprocess
def test_signal_stops_render_and_leaves_nothing(tmp_path, sig, code):
    """A signal to `colswarm render` (600 frames at 1280 x 720: several seconds)
    once its temporary file exists: exit 143 / 130, no temp file, no video."""
    import signal
    import subprocess
    import sys
    import time

    import colswarm

    r = Simulation(small_scenario(run={"steps": 600, "record_every": 1})).run()
    run = write_run(r, tmp_path / "run")
    out_dir = tmp_path / "v"
    out_dir.mkdir()
    env = dict(os.environ, PYTHONPATH=str(Path(colswarm.__file__).parents[1]))
    proc = subprocess.Popen([sys.executable, "-m", "colswarm.cli", "render", str(run), "-o",
                             str(out_dir / "r.mp4"), "--quiet"], stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        for _ in range(6000):  # up to a minute for it to start
            if any(n.endswith(".tmp.mp4") for n in os.listdir(out_dir)) or proc.poll() is not None:
                break
            time.sleep(0.01)
        assert proc.poll() is None, "render ended before it could be signalled"
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in err and "not written" in err
    assert os.listdir(out_dir) == []


class _FailingPipe:
    """ffmpeg's stdin, failing after two frames as ``fail`` says."""

    def __init__(self, pipe, proc, fail):
        self.pipe, self.proc, self.fail, self.n = pipe, proc, fail, 0

    def write(self, data):
        self.n += 1
        if self.n > 2:
            if self.fail == "disk full":
                # what ffmpeg's write to a full disk comes to here: ENOSPC
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self.proc.kill()  # ffmpeg dies: the next write breaks the pipe
            self.proc.wait()
        return self.pipe.write(data)

    def __getattr__(self, name):
        return getattr(self.pipe, name)


@pytest.mark.parametrize("fail, why", [("disk full", "No space left on device"),
                                       ("ffmpeg killed", "the encoder (ffmpeg) stopped")])
@pytest.mark.parametrize("command", ["render", "run"])
def test_failed_video_write_is_one_line_and_leaves_no_temp(tmp_path, capsys, monkeypatch,
                                                           saved_run, fail, why, command):
    import subprocess

    real = subprocess.Popen

    def popen(cmd, *args, **kwargs):
        proc = real(cmd, *args, **kwargs)
        if "ffmpeg" in os.path.basename(str(cmd[0])) and proc.stdin is not None:  # the writer
            proc.stdin = _FailingPipe(proc.stdin, proc, fail)
        return proc

    monkeypatch.setattr(subprocess, "Popen", popen)
    video = tmp_path / "v" / "out.mp4"
    if command == "render":
        argv = ["render", str(saved_run), "-o", str(video), "--quiet", "--video-size", "320x176"]
    else:
        path = tmp_path / "s.toml"
        path.write_text("[formation]\nranks = 3\nfiles = 3\n[run]\nsteps = 8\n")
        argv = ["run", str(path), "--quiet", "--out", str(tmp_path / "r"), "--video", str(video),
                "--video-size", "320x176"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert str(video) in err and why in err, err
    assert os.listdir(video.parent) == []  # neither the video nor its temporary file


def test_mp4_complete_rejects_a_truncated_file(tmp_path):
    """The check that keeps a video cut short (ffmpeg killed or out of space
    while finishing) from being renamed into place."""
    from colswarm.viz.render import VideoWriter, mp4_complete

    w = VideoWriter(tmp_path / "a.mp4", (64, 48), 10)
    for _ in range(3):
        w.write(bytes(64 * 48 * 4))
    path = w.close()
    data = path.read_bytes()
    assert mp4_complete(path)
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) - 100])
    assert not mp4_complete(tmp_path / "cut.mp4")
    (tmp_path / "head.mp4").write_bytes(data[:40])
    assert not mp4_complete(tmp_path / "head.mp4")


def _ffmpeg_processes(monkeypatch) -> list:
    """Record the ffmpeg writers started from now on."""
    import subprocess

    real, procs = subprocess.Popen, []

    def popen(cmd, *args, **kwargs):
        proc = real(cmd, *args, **kwargs)
        if "ffmpeg" in os.path.basename(str(cmd[0])) and proc.stdin is not None:
            procs.append(proc)
        return proc

    monkeypatch.setattr(subprocess, "Popen", popen)
    return procs


def test_video_cut_short_is_not_renamed_into_place(tmp_path, monkeypatch):
    """ffmpeg killed (the OOM killer, say) after some frames, before it wrote
    the index: close() must not rename the truncated file into place."""
    from colswarm.viz.render import VideoWriter

    procs = _ffmpeg_processes(monkeypatch)
    w = VideoWriter(tmp_path / "a.mp4", (64, 48), 10)
    for _ in range(3):
        w.write(bytes(64 * 48 * 4))
    procs[0].kill()
    procs[0].wait()
    with pytest.raises(OSError) as e:
        w.close()
    assert e.value.filename == str(tmp_path / "a.mp4") and "incomplete" in str(e.value)
    assert os.listdir(tmp_path) == []


def test_broken_pipe_on_a_full_disk_says_so(tmp_path, monkeypatch):
    """A full disk kills ffmpeg; here only the pipe breaks (EPIPE): the message
    says why from the disk's free space."""
    import shutil
    from collections import namedtuple

    from colswarm.viz.render import VideoWriter

    procs = _ffmpeg_processes(monkeypatch)
    w = VideoWriter(tmp_path / "a.mp4", (64, 48), 10)
    w.write(bytes(64 * 48 * 4))
    procs[0].kill()
    procs[0].wait()
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(OSError) as e:
        w.write(bytes(64 * 48 * 4))
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "a.mp4")
    assert os.listdir(tmp_path) == []


def _top_boxes(path: Path) -> list[bytes]:
    """The kinds of an MP4's top-level boxes, in file order (32-bit sizes: small files)."""
    import struct

    data, pos, kinds = path.read_bytes(), 0, []
    while pos + 8 <= len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        kinds.append(kind)
        pos += n
    return kinds


def _bgr0_frame(w: int, h: int, left: tuple[int, int, int], right: tuple[int, int, int]) -> bytes:
    """A frame as the writer takes it (rows of B, G, R, X bytes): its left half
    the RGB colour ``left``, its right half ``right``."""
    frame = np.zeros((h, w, 4), dtype=np.uint8)
    for cols, (r, g, b) in ((slice(0, w // 2), left), (slice(w // 2, w), right)):
        frame[:, cols, :3] = (b, g, r)
    return frame.tobytes()


@pytest.mark.parametrize("preset, x264_options", [
    ("veryfast", (b"cabac=1 ", b"subme=2 ", b"me=hex ")),
    ("ultrafast", (b"cabac=0 ", b"subme=0 ", b"me=dia ")),
])
def test_video_stream_parameters(tmp_path, preset, x264_options):
    """What VideoWriter promises of the MP4, read back with imageio-ffmpeg's
    reader and from the file: H.264 (libx264 at crf 23 and the preset asked
    for, in the settings x264 writes into the stream), yuv420p, the size and
    fps given, one video frame per frame written, the index (moov) before the
    media (mdat: +faststart), and the frame's bytes read as B, G, R, X (a red
    half stays red: read as R, G, B, A it would come out blue)."""
    from colswarm.viz.render import VideoWriter

    w = VideoWriter(tmp_path / "a.mp4", (64, 48), 12, preset)
    for _ in range(5):
        w.write(_bgr0_frame(64, 48, left=(255, 0, 0), right=(0, 0, 255)))
    path = w.close()
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(48, 64, 3) for f in reader]
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["size"] == (64, 48) and meta["fps"] == 12.0 and len(frames) == 5
    data = path.read_bytes()
    assert b"libx264" in data and b"rc=crf" in data and b"crf=23.0 " in data
    for option in x264_options:
        assert option in data, option
    kinds = _top_boxes(path)
    assert kinds.index(b"moov") < kinds.index(b"mdat"), kinds
    for f in frames:  # away from the edge between the halves (4:2:0 chroma)
        assert np.abs(f[8:40, 4:24].astype(int) - [255, 0, 0]).max() <= 12
        assert np.abs(f[8:40, 40:60].astype(int) - [0, 0, 255]).max() <= 12


def test_video_writer_without_ffmpeg_fails_at_the_start_in_one_line(tmp_path, monkeypatch):
    """IMAGEIO_FFMPEG_EXE naming no program: the writer fails when made (before
    a run or a render does any work), an OSError naming the video, no file left."""
    from colswarm.viz.render import VideoWriter

    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "no-ffmpeg"))
    out = tmp_path / "v"
    out.mkdir()
    with pytest.raises(OSError) as e:
        VideoWriter(out / "a.mp4", (64, 48), 10)
    assert e.value.errno == errno.ENOENT and e.value.filename == str(out / "a.mp4")
    assert "video encoding failed" in str(e.value) and "\n" not in str(e.value)
    assert os.listdir(out) == []


def test_video_of_no_frame_and_a_frame_of_another_size_leave_nothing(tmp_path):
    """close() with no frame written: RenderError, no file; a frame whose size is
    not the video's (a viewer window resized while recording): an OSError naming
    the video, its temporary file removed, nothing renamed into place."""
    from colswarm.viz.render import RenderError, VideoWriter

    w = VideoWriter(tmp_path / "a.mp4", (64, 48), 10)
    with pytest.raises(RenderError, match="no frame to write"):
        w.close()
    assert os.listdir(tmp_path) == []
    w = VideoWriter(tmp_path / "a.mp4", (64, 48), 10)
    w.write(bytes(64 * 48 * 4))
    with pytest.raises(OSError) as e:
        w.write(bytes(80 * 48 * 4))
    assert e.value.filename == str(tmp_path / "a.mp4") and "64x48" in str(e.value)
    assert os.listdir(tmp_path) == [] and w.frames == 1


def test_obstacles_are_drawn_under_the_trails_and_robots_inside_are_marked():
    """A robot that went into the obstacle (120, 30), radius 5, is not hidden by
    it: its trail shows on the gray disk and its dot is drawn blue (INSIDE);
    the robots outside stay black."""
    from colswarm.viz.render import INSIDE

    sc = three_robots()
    fr = FrameRenderer(sc, "x", VideoOptions(), (0.0, 160.0, 0.0, 90.0))
    p = np.array([[20.0, 55.0], [20.0, 45.0], [110.0, 30.0]])
    fr.draw(0, p)
    q = p + [[0.0, 0.0], [0.0, 0.0], [8.0, 0.0]]  # the third robot to (118, 30): inside
    fr.draw(1, q)
    img = fr.rgb()
    assert img[8 * 60, 8 * 118].tolist() == list(INSIDE)
    assert img[8 * 35, 8 * 20].tolist() == [0, 0, 0]
    # its trail from x = 110 to 118 crosses the disk's edge at x = 115 (col 920):
    # trail colour on the disk at x = 116 (col 928), as off it at x = 112
    assert img[8 * 60, 928].tolist() == [190, 190, 190] == img[8 * 60, 896].tolist()
    # and the disk itself is still there beside the trail
    assert img[8 * 60 + 8, 8 * 120].tolist() == [115, 115, 115]


def test_overlay_ticks_are_at_world_positions():
    sc = three_robots()
    fr = FrameRenderer(sc, "x", VideoOptions(trails=False), (0.0, 160.0, 0.0, 90.0))
    step, xs, ys = fr.ticks()
    assert step == 20.0 and xs.tolist() == [0, 20, 40, 60, 80, 100, 120, 140, 160]
    assert ys.tolist() == [0, 20, 40, 60, 80]
    fr.draw(0, np.array([[20.0, 55.0], [20.0, 45.0], [20.0, 35.0]]))
    img = fr.rgb()
    # the x tick of x = 100 is a black mark in column 8 x 100, on the bottom 7 rows;
    # the columns beside it are not black (a tick at a wrong world x fails)
    assert (img[720 - 7:, 800] == 0).all()
    assert not (img[720 - 7:, 790] == 0).all() and not (img[720 - 7:, 810] == 0).all()
    # the y tick of y = 40 is a mark on row 8 (90 - 40) = 400, from the left edge
    assert (img[400, :7] == 0).all() and not (img[410, :7] == 0).all()
    # --follow moves the window, and the ticks with it
    fr.x0 += 30.0
    assert fr.ticks()[1].tolist()[0] == 40.0


def _right_strip(img):
    return img[:, -160:].reshape(-1, 3)


def test_colour_bars_for_error_and_field():
    sc = three_robots()
    p = np.array([[20.0, 55.0], [20.0, 45.0], [20.0, 35.0]])
    strips = {}
    for colour, field in (("plain", False), ("error", False), ("plain", True)):
        fr = FrameRenderer(sc, "x", VideoOptions(colour=colour, field=field, trails=False),
                           (0.0, 160.0, 0.0, 90.0))
        fr.draw(0, p)
        strips[colour, field] = _right_strip(fr.rgb())
    def reds(s):
        return (s[:, 0] >= 220) & (s[:, 1:] == 0).all(1)

    def blues(s):  # the field's shade near its strongest, (165, 195, 255)
        return (s[:, 0] <= 170) & (s[:, 1] <= 200) & (s[:, 2] == 255)

    full_red = reds(strips["error", False])
    assert full_red.sum() >= 10 * 3  # the top of the error bar: red of an error >= d
    full_field = blues(strips["plain", True])
    assert full_field.sum() >= 10  # the top of the field bar: the strongest shade
    # neither bar without its option
    for key in (("plain", False), ("plain", True)):
        s = strips[key]
        assert not reds(s).any()
    assert not blues(strips["plain", False]).any()


def test_overlay_names_the_scenario_and_the_parameters_in_force():
    base = three_robots().to_dict()
    base["name"] = "my_study"
    e = Scenario.from_dict({**base, "control": {"pattern": "e", "theta_s": 1.0}})
    a = Scenario.from_dict({**base, "control": {"pattern": "a", "theta_s": 1.0}})
    opt = VideoOptions(trails=False)
    te = FrameRenderer(e, "x", opt, (0.0, 160.0, 0.0, 90.0)).parameters_text()
    ta = FrameRenderer(a, "x", opt, (0.0, 160.0, 0.0, 90.0)).parameters_text()
    assert "scenario 'my_study'" in te and "ko = 1" in te and "sigma_o = 1" in te
    assert "theta_s = 1 (57.3 deg)" in te and "kx = 0.05, ky = 0.05" in te
    # pattern (a): the circular potential and (7) use neither theta_s nor kx, ky
    assert "theta_s" not in ta and "kx" not in ta and "rho = 50" in ta
    fr = FrameRenderer(e, "x", opt, (0.0, 160.0, 0.0, 90.0))
    fr.draw(0, np.array([[20.0, 55.0], [20.0, 45.0], [20.0, 35.0]]))
    h = fr.font.get_height()
    row = fr.rgb()[8 + h: 8 + h + fr.small_font.get_height(), 8:400]
    assert (row == 0).all(-1).sum() > 50  # the parameters' text is drawn under the first line


# ------------------------------------------------------------ overlay layout
def _trajectory_like(size=(640, 368)):
    """The paper's trajectory scene in small (pattern (e): the longest parameter
    line, theta_s, kx and ky included), in a frame of ``size``."""
    sc = small_scenario(name="trajectory", control={"pattern": "e"})
    p = sc.graph.reference
    window = fit_window(p[:, 0].min() - 8, 12.0, p[:, 1].min() - 3, p[:, 1].max() + 3, size)
    return FrameRenderer(sc, "(e) proposed 1 + 2", VideoOptions(size=size), window), p


@pytest.mark.parametrize("size", [(640, 368), (320, 176), (1280, 720)])
def test_overlay_fits_the_frame_whole_without_overlaps(size):
    """At 640 x 368 the parameter line ran off the frame ('... kx = 0.05, ky ='):
    now every text of the overlay is inside the frame, none over another, and
    the parameter lines hold every item of the parameter text, whole."""
    fr, p = _trajectory_like(size)
    fr.draw(1500, p)
    W, H = size
    rects = fr.text_rects
    assert len(rects) >= 5
    for r in rects:
        assert r.left >= 0 and r.top >= 0 and r.right <= W and r.bottom <= H, r
    for i, a in enumerate(rects):
        for b in rects[i + 1:]:
            assert not a.colliderect(b), (a, b)
    lines = fr.parameter_lines()
    # all there, in order (the short form only drops spaces)
    assert "".join(lines).replace(" ", "") == fr.parameters_text().replace(" ", "")
    assert all(fr.small_font.size(line)[0] <= W - 16 for line in lines)
    if size == (640, 368):
        assert len(lines) == 2  # wrapped, not abbreviated


def test_overlay_font_shows_decimal_points_at_368_px():
    """At 368 px of height the overlay's 12 px font drew "eps = 0.1" as "eps = 01"
    (the point 1 px wide, fainter than mid-gray): the fonts are now of a size
    at which "0.1" is at least 2 px wider than "01" and the point has 2 dark
    pixels or more."""
    fr, _ = _trajectory_like()
    for font in (fr.font, fr.small_font):
        assert font.size("eps = 0.1")[0] - font.size("eps = 01")[0] >= 2
        dot = fr.pg.surfarray.array3d(font.render(".", True, (0, 0, 0), (255, 255, 255)))
        assert (dot[..., 0] < 128).sum() >= 2
    # the size 12 of before fails the same rule (the rule can fail)
    old = fr.pg.font.Font(None, 12)
    dot = fr.pg.surfarray.array3d(old.render(".", True, (0, 0, 0), (255, 255, 255)))
    assert old.size("0.1")[0] - old.size("01")[0] < 2 or (dot[..., 0] < 128).sum() < 2


def test_y_tick_labels_are_apart_from_their_marks_with_a_minus_sign():
    """A y tick's mark (7 px from the left edge) touched its label's first
    character at mid-height, so that "20" read "—20" and "-20" read "—-20": the
    label now starts 2 TICK_GAP (8 px) of white past the mark's end, a negative
    value with the minus sign (U+2212)."""
    from colswarm.viz.render import TICK_GAP

    fr, p = _trajectory_like((1280, 720))
    fr.draw(0, p)
    _, _, ys = fr.ticks()
    assert ys.min() < 0 < ys.max()
    labels = {v: fr._text(f"{v:.0f}".replace("-", "\u2212"), True) for v in ys}
    placed = {id(img): pos for img, pos in fr._axes()}
    img = fr.rgb()
    for v in ys:
        row = round((fr.y_top - v) * fr.scale)
        assert (img[row, :7] == 0).all()  # the mark
        lab = labels[v]
        if id(lab) not in placed:  # left out where it met the text at the top
            continue
        x, y = placed[id(lab)]
        assert x >= 7 + 2 * TICK_GAP and y <= row < y + lab.get_height(), v  # apart, level
        assert (img[row, 7:x] == 255).all(), v  # white between the mark and the label
        if v < 0:
            assert "\u2212" in f"{v:.0f}".replace("-", "\u2212")
    assert any(v < 0 and id(labels[v]) in placed for v in ys)
    # no hyphen-minus in any tick label
    from colswarm.viz.render import tick_label

    assert tick_label(-20.0, 0) == "\u221220" and tick_label(-0.0001, 0) == "0"

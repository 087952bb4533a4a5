"""Frames, videos and figures, headless (SDL_VIDEODRIVER=dummy, Agg)."""

from __future__ import annotations

import os

import imageio_ffmpeg
import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import Scenario
from colswarm.records import write_run
from colswarm.render import FrameRenderer, RenderError, VideoOptions, fit_window
from colswarm.simulate import Simulation

from .conftest import small_scenario

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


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
    assert img[int(8 * 60), int(8 * 120)].tolist() == [115, 115, 115]
    assert img[int(8 * 80), int(8 * 100)].tolist() == [255, 255, 255]
    # a scale error of 2 would put the third robot at (120, 20) px: still white there
    assert img[int(8 * 90 - 4 * 10), 4 * 60].tolist() == [255, 255, 255]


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
    row = int(8 * (90 - 55))
    assert img[row, int(8 * 40)].tolist() == [190, 190, 190]
    assert img[row, int(8 * 60)][0] < 200  # robot 0 itself: dark
    r2 = img[int(8 * (90 - 40)), int(8 * 60)]
    assert r2[0] > 50 and r2[1] == 0  # red, by its formation error


def test_fit_window_keeps_aspect_and_box():
    x0, x1, y0, y1 = fit_window(0, 100, 0, 10, (1280, 720), margin=0)
    assert (x1 - x0) / (y1 - y0) == pytest.approx(1280 / 720)
    assert x0 <= 0 and x1 >= 100 and y0 <= 0 and y1 >= 10


def test_bad_video_options():
    with pytest.raises(RenderError, match="multiples of 16"):
        VideoOptions(size=(1000, 700))
    with pytest.raises(RenderError, match="--window"):
        VideoOptions(window=(5.0, 1.0, 0.0, 1.0))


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
    assert not [f for f in os.listdir(video.parent) if f.startswith(".")]  # no temp left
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


def test_plots_for_two_runs(tmp_path):
    dirs = []
    for pattern in ("a", "e"):
        sc = small_scenario(run={"steps": 40, "record_every": 2})
        r = Simulation(sc, pattern=pattern).run()
        dirs.append(write_run(r, tmp_path / pattern))
    out = tmp_path / "figs"
    assert main(["plot", *map(str, dirs), "-o", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["fig7_vg.png", "fig8_trajectories.png", "fig9_trajectories_zoom.png",
                            "fig10_head_x.png", "formation_error.png", "clearance.png"])
    for p in out.iterdir():
        assert p.stat().st_size > 5000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_still_frame_png(tmp_path):
    r = Simulation(small_scenario(run={"steps": 20, "record_every": 5})).run()
    run = write_run(r, tmp_path / "run")
    out = tmp_path / "still.png"
    assert main(["render", str(run), "-o", str(out), "--at", "12", "--video-size", "320x176"]) == 0
    import pygame

    img = pygame.image.load(str(out))
    assert img.get_size() == (320, 176)
    assert main(["render", str(run), "-o", str(tmp_path / "x.png"), "--at", "-1"]) == 2

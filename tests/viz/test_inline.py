"""Runs in a notebook (colswarm.viz.inline): short reprs, the HTML summary,
a frame as an image, a run as an inline video."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm import Simulation
from colswarm.viz.inline import show
from tests.helpers import small_scenario


@pytest.fixture(scope="module")
def result():
    sc = small_scenario(run={"steps": 30, "record_every": 5})
    return Simulation(sc).run(stability_every=10)


def test_the_reprs_are_one_short_line(result):
    text = repr(result)
    assert "\n" not in text and len(text) < 200, text
    assert text.startswith(f"RunResult({result.scenario.name!r}, {result.laws.label}, ")
    assert "complete, 30 of 30 steps, 7 frames" in text
    with Simulation(small_scenario()) as sim:
        sim.step()
        line = repr(sim)
    assert "\n" not in line and line.endswith("step 1)") and len(line) < 200


def test_the_html_summary_has_the_table_and_the_last_frame(result):
    page = result._repr_html_()
    assert "<table>" in page and "largest spectral radius" in page
    assert page.count("data:image/png;base64,") == 1
    with Simulation(small_scenario()) as sim:
        assert "<table>" in sim._repr_html_() and "data:image/png" in sim._repr_html_()


def test_show_draws_the_recorded_frame_at_or_before_k(result, tmp_path):
    frames = [result.show(k, size=(160, 96)) for k in (0, 7, 10, None)]
    assert [f.k for f in frames] == [0, 5, 10, 30]
    assert all(f.rgb.shape == (96, 160, 3) and f.rgb.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0].rgb, frames[-1].rgb)  # the swarm moved
    # the same frame as the renderer draws it without trails
    plain = show(result, 10, size=(160, 96), trails=False)
    assert not np.array_equal(plain.rgb, frames[2].rgb)  # the trails are drawn
    path = frames[1].save(tmp_path / "f.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(FileExistsError):
        frames[1].save(path)  # never written over
    with pytest.raises(ValueError, match="first frame is step 0"):
        result.show(-1)
    with pytest.raises(TypeError, match="k must be a step"):
        result.show(2.5)


def test_animate_holds_an_mp4_of_the_frames(result, tmp_path):
    video = result.animate(size=(160, 96), stride=2)
    assert video.frames == 4  # frames 0, 2, 4 of 7, and the last
    assert video.data[4:8] == b"ftyp"
    assert video._repr_html_().startswith('<video width="160" height="96"')
    assert video.save(tmp_path / "v.mp4").stat().st_size == len(video.data)
    import imageio.v3 as iio

    decoded = iio.imread(tmp_path / "v.mp4", plugin="FFMPEG", index=None)
    assert decoded.shape == (4, 96, 160, 3)  # what ffmpeg reads back: 4 frames of 160 x 96
    with pytest.raises(ValueError, match="stride must be an integer >= 1"):
        result.animate(stride=0)


def test_the_html_summary_says_how_many_robots_went_inside():
    from colswarm.config import Scenario

    sc = small_scenario(control={"pattern": "a"}, run={"steps": 60})
    sc = Scenario.from_dict({**sc.to_dict(), "obstacles": [
        {"x": 2.0, "y": 0.4, "radius": 1.0, "ko": 5.0, "sigma_o": 1.5}]}, "small")
    r = Simulation(sc).run(progress=False)
    a = r.contacts.any
    assert a.inside_edge_robot_steps > 0
    assert (f"{a.inside_edge_robot_steps} robot-steps (edge), {a.inside_centre_robot_steps} "
            f"(centre); {a.inside_edge_robots} robots") in r._repr_html_()

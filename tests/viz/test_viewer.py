"""``colswarm view`` in a real window under a real X server (Xvfb): events go
through pygame's event queue, as a user's would.

Xvfb comes from Debian's packages (``apt-get install -y xvfb``; ``.ci/run``
installs it and sets COLSWARM_REQUIRE_XVFB=1, so that there these tests fail
instead of skipping when it is missing)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from colswarm.controller import Controller
from colswarm.records import write_run
from colswarm.simulate import Simulation
from tests.helpers import ROOT, small_scenario

XVFB = shutil.which("Xvfb")
REQUIRED = os.environ.get("COLSWARM_REQUIRE_XVFB") == "1"


@pytest.fixture(scope="module")
def xdisplay():
    """An Xvfb server on a free display number (Xvfb picks it: -displayfd),
    stopped after the module; DISPLAY and SDL_VIDEODRIVER point at it meanwhile."""
    if XVFB is None:
        if REQUIRED:
            pytest.fail("Xvfb is not installed, and COLSWARM_REQUIRE_XVFB=1")
        pytest.skip("Xvfb is not installed (apt-get install -y xvfb): no X server for the "
                    "window tests")
    r, w = os.pipe()
    proc = subprocess.Popen([XVFB, "-displayfd", str(w), "-screen", "0", "1600x1000x24",
                             "-nolisten", "tcp"], pass_fds=(w,), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    os.close(w)
    number = b""
    deadline = time.monotonic() + 20
    while not number.endswith(b"\n") and time.monotonic() < deadline:
        chunk = os.read(r, 16)
        if not chunk:
            break
        number += chunk
    os.close(r)
    if not number.strip():
        proc.kill()
        pytest.fail("Xvfb did not start")
    saved = {k: os.environ.get(k) for k in ("DISPLAY", "SDL_VIDEODRIVER")}
    os.environ["DISPLAY"] = f":{number.decode().strip()}"
    os.environ["SDL_VIDEODRIVER"] = "x11"
    yield os.environ["DISPLAY"]
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    proc.terminate()
    proc.wait(10)


def _viewer(source, tmp_path, size=(640, 480)):
    from colswarm.viz.viewer import Viewer

    return Viewer(source, size, shots=tmp_path, fps_cap=None)


@pytest.fixture
def live(xdisplay, tmp_path):
    from colswarm.viz.viewer import LiveSource

    sim = Simulation(small_scenario(control={"pattern": "a"}, run={"steps": 200}))
    v = _viewer(LiveSource(sim), tmp_path)
    yield v, sim
    v.close()
    sim.close()


def key(v, name):
    pg = v.pg
    code = pg.key.key_code(name)
    pg.event.post(pg.event.Event(pg.KEYDOWN, key=code, mod=0, unicode=name, scancode=0))


def click(v, pos, button=1):
    pg = v.pg
    pos = (round(pos[0]), round(pos[1]))
    pg.event.post(pg.event.Event(pg.MOUSEBUTTONDOWN, pos=pos, button=button))
    pg.event.post(pg.event.Event(pg.MOUSEBUTTONUP, pos=pos, button=button))


@pytest.mark.display
def test_pause_then_step_advances_exactly_one_step(live):
    v, sim = live
    v.per_frame = 4
    v.frame()
    assert sim.k == 4  # running: per_frame steps a frame
    key(v, "space")
    v.frame()
    v.frame()
    assert v.paused and sim.k == 4
    key(v, "right")
    v.frame()
    assert sim.k == 5
    v.frame()
    assert sim.k == 5
    key(v, "space")
    v.frame()
    assert not v.paused and sim.k == 9


@pytest.mark.display
def test_wheel_zoom_keeps_the_point_under_the_cursor(live):
    v, _ = live
    pg = v.pg
    key(v, "space")
    v.frame()
    at = (200, 150)
    before = v.to_world(*at)
    scale = v.fr.scale
    pg.mouse.set_pos(at)
    for _ in range(20):  # let SDL see where the pointer went
        pg.event.pump()
        if pg.mouse.get_pos() == at:
            break
        time.sleep(0.05)
    assert pg.mouse.get_pos() == at
    pg.event.post(pg.event.Event(pg.MOUSEWHEEL, x=0, y=1, flipped=False, precise_x=0.0,
                                 precise_y=1.0))
    v.frame()
    assert v.fr.scale == pytest.approx(scale * 1.25, rel=1e-12)
    after = v.to_world(*at)
    assert after == pytest.approx(before, abs=1e-9)
    # and the centre moved: it was not a zoom about the window's centre
    assert v.to_world(320, 240) != pytest.approx(before, abs=1e-3)


@pytest.mark.display
def test_clicking_a_robot_selects_it_and_shows_the_controllers_values(live):
    v, sim = live
    key(v, "space")
    for _ in range(12):  # a few steps in, with the obstacle detected
        sim.step()
    v.frame()
    i = 27  # rank 4, file 3
    state = sim.state
    click(v, v.to_pixel(*state.positions[i]))
    v.frame()
    assert v.selected == i
    ins = v.inspection
    assert ins is not None and (ins.rank, ins.file) == (4, 3)
    for t in ("uf", "ug", "uc", "uo"):
        assert np.array_equal(ins.terms[t], getattr(state, t)[i]), t
    assert np.array_equal(ins.position, state.positions[i])
    # the obstacle's shape as the controller has it
    ctrl = Controller(sim.scenario, sim.laws)
    _, geom = ctrl(state.positions)
    strength, wx, wy = ctrl.obstacle_shape(geom.obstacle_diff, geom.obstacle_dist, geom.detected)
    o = ins.obstacles[0]
    assert o["ah"] == 1.0 and strength[i, 0] == pytest.approx(ctrl.ko[0] * o["w"])
    assert o["sigma_x"] == o["sigma_y"] == 0.0  # pattern (a): the circle (22)
    key(v, "5")  # (e): the angle weight and the elliptic widths
    v.frame()
    ins = v.inspection
    ctrl = Controller(sim.scenario, sim.laws)
    _, geom = ctrl(sim.state.positions)
    strength, wx, wy = ctrl.obstacle_shape(geom.obstacle_diff, geom.obstacle_dist, geom.detected)
    o = ins.obstacles[0]
    assert strength[i, 0] == pytest.approx(ctrl.ko[0] * o["w"], rel=1e-12)
    assert o["w"] < 1.0 and o["sigma_x"] > 0
    assert wx[i, 0] == pytest.approx(ctrl.sigma_o[0] + o["sigma_x"], rel=1e-12)
    assert wy[i, 0] == pytest.approx(ctrl.sigma_o[0] + o["sigma_y"], rel=1e-12)
    assert set(ins.edges) == {"F", "B", "L", "R"}
    src, dst = sim.scenario.grid.edges
    for name, j in sim.scenario.grid.neighbours(i).items():
        e = np.nonzero((src == i) & (dst == j))[0][0]
        assert ins.edges[name] == geom.weights[e], name
    assert len(set(ins.edges.values())) > 1  # (21): they differ edge by edge
    # a click on empty space selects none
    click(v, (5, 470))
    v.frame()
    assert v.selected is None and v.inspection is None


@pytest.mark.display
def test_screenshot_has_robots_and_obstacles_where_they_are(live, tmp_path):
    v, sim = live
    key(v, "space")
    key(v, "t")  # no trails
    v.frame()
    v.set_camera(-8.0, 8.0, 30.0)  # 30 px per unit: robot dots of 3 px radius
    key(v, "s")
    v.frame()
    shots = list(tmp_path.glob("colswarm-view-*.png"))
    assert len(shots) == 1
    img = v.pg.image.load(str(shots[0]))
    assert img.get_size() == (640, 480)
    o = sim.scenario.obstacles[0]
    ox, oy = (int(c) for c in v.to_pixel(o.x, o.y))
    assert tuple(img.get_at((ox, oy)))[:3] == (115, 115, 115)
    p = sim.state.positions
    for i in (0, 5, 30, 35):
        px, py = (int(c) for c in v.to_pixel(*p[i]))
        assert tuple(img.get_at((px, py)))[:3] == (0, 0, 0), i
    # between two robots of a rank, and off the swarm: background
    mid = (p[0] + p[1]) / 2
    assert tuple(img.get_at(tuple(int(c) for c in v.to_pixel(*mid))))[:3] == (255, 255, 255)


@pytest.mark.display
def test_recording_writes_an_mp4_of_the_frames_drawn(live, tmp_path):
    import imageio_ffmpeg

    v, _ = live
    key(v, "r")
    for _ in range(10):
        v.frame()
    key(v, "r")
    v.frame()
    assert v.writer is None
    videos = list(tmp_path.glob("colswarm-view-*.mp4"))
    assert len(videos) == 1 and not list(tmp_path.glob(".*tmp.mp4"))
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(videos[0]))
    assert frames == 10
    reader = imageio_ffmpeg.read_frames(str(videos[0]))
    meta = next(reader)
    assert tuple(meta["size"]) == (640, 480)
    reader.close()


@pytest.mark.display
def test_a_pattern_switch_changes_the_laws_from_the_next_step(live):
    v, sim = live
    key(v, "space")
    for _ in range(8):
        sim.step()
    v.frame()
    k = sim.k
    p = sim.state.positions.copy()
    u_a = sim.state.u.copy()
    key(v, "5")
    v.frame()
    assert sim.k == k and sim.laws.pattern == "e"
    sc_e = sim.scenario
    control, _ = Controller(sc_e, sc_e.laws())(p)
    assert not np.allclose(control.u, u_a)
    key(v, "right")
    v.frame()
    assert sim.k == k + 1
    assert np.array_equal(sim.state.positions, sim.world.predict(p, control.u))
    assert sim.result().changes == [{"step": k, "key": "control.pattern", "value": "e"}]
    assert "(e)" in v.hud_lines()[0]


@pytest.mark.display
def test_scrubbing_a_replay_shows_the_recorded_frame(xdisplay, tmp_path):
    from colswarm.viz.viewer import ReplaySource

    sc = small_scenario(run={"steps": 60, "record_every": 5})
    r = Simulation(sc).run()
    write_run(r, tmp_path / "run")
    v = _viewer(ReplaySource(tmp_path / "run"), tmp_path)
    try:
        key(v, "t")
        v.frame()
        src = v.source
        x, y, w, _ = v._timeline_rect()
        click(v, (x + w * 0.5, y + 5))  # the middle of the timeline: frame 6 of 0..12
        v.frame()
        assert src.index == 6 and src.k == 30 and v.paused
        assert np.array_equal(src.positions, r.positions[6])
        key(v, "s")
        v.frame()
        img = v.pg.image.load(str(next(tmp_path.glob("colswarm-view-000030.png"))))
        for i in (0, 35):
            now = tuple(int(c) for c in v.to_pixel(*r.positions[6][i]))
            then = tuple(int(c) for c in v.to_pixel(*r.positions[0][i]))
            assert tuple(img.get_at(now))[:3] == (0, 0, 0)
            assert tuple(img.get_at(then))[:3] != (0, 0, 0)
        key(v, "right")
        v.frame()
        assert src.k == 35
        key(v, "end")
        v.frame()
        assert src.k == 60
        key(v, "home")
        v.frame()
        assert src.k == 0
        src.seek_step(42)
        assert src.k == 40
    finally:
        v.close()


def _cli(args, env=None, timeout=300):
    e = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "colswarm", *args], capture_output=True,
                          text=True, timeout=timeout, check=False, env={k: v for k, v in e.items()
                                                           if v is not None}, cwd=ROOT)


@pytest.mark.display
@pytest.mark.subprocess
def test_view_bench_prints_frames_per_second(xdisplay, tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text('[formation]\nranks = 10\nfiles = 10\n')
    proc = _cli(["view", str(sc), "--bench", "20", "--size", "320x240"])
    assert proc.returncode == 0, proc.stderr
    assert "20 frames at 320x240, 100 robots (live" in proc.stdout
    assert float(proc.stdout.split(": ")[-1].split()[0]) > 0


@pytest.mark.subprocess
def test_view_without_a_display_is_one_line(tmp_path):
    env = {"DISPLAY": None, "WAYLAND_DISPLAY": None}
    e = {k: v for k, v in os.environ.items() if k not in env}
    e["PYTHONPATH"] = str(ROOT / "src")
    proc = subprocess.run([sys.executable, "-m", "colswarm", "view",
                           str(ROOT / "scenarios" / "trajectory.toml"), "--bench", "2"],
                          capture_output=True, text=True, timeout=120, env=e, cwd=ROOT,
                          check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--video" in lines[0]
    assert "colswarm render" in lines[0]


@pytest.mark.subprocess
def test_view_help_lists_the_controls():
    proc = _cli(["view", "--help"])
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    for k in ("space", "Q / Esc", "G: obstacle potential in force", "R: start / stop recording",
              "1-5"):
        assert k in text, k


@pytest.mark.display
@pytest.mark.subprocess
def test_bench_reports_the_viewer(xdisplay, tmp_path):
    """`colswarm bench` has a view line (the speed goal of 30 frames/s at N =
    10,000 is measured there, not asserted in the suite); without a display it
    says it skipped the viewer, and --no-view leaves the line out."""
    sc = tmp_path / "s.toml"
    sc.write_text('[formation]\nranks = 10\nfiles = 10\n')
    base = ["bench", "--sizes", "100", "--steps", "5", "--no-stability", "--no-render",
            "--scenario", str(sc)]
    proc = _cli(base)
    assert proc.returncode == 0, proc.stderr
    line = [x for x in proc.stdout.splitlines() if x.startswith("view")]
    assert len(line) == 1 and "N = 100:" in line[0], proc.stdout
    assert float(line[0].split(": ")[-1].split()[0]) > 0
    proc = _cli(base, env={"DISPLAY": None, "WAYLAND_DISPLAY": None})
    assert proc.returncode == 0, proc.stderr
    assert "view: skipped (no display" in proc.stdout
    proc = _cli([*base, "--no-view"])
    assert proc.returncode == 0
    assert not [x for x in proc.stdout.splitlines() if x.startswith("view")], proc.stdout


@pytest.mark.subprocess
def test_bad_view_arguments_are_one_line(tmp_path):
    for args, want in ((["view", str(tmp_path / "nope.toml")], "nope.toml"),
                       (["view", str(ROOT / "scenarios" / "trajectory.toml"), "--at", "5"],
                        "--at K applies"),
                       (["view", str(ROOT / "scenarios" / "trajectory.toml"), "--size", "3x3"],
                        "--size")):
        proc = _cli(args, env={"DISPLAY": ":0"})
        assert proc.returncode == 2, args
        assert len(proc.stderr.strip().splitlines()) == 1 and want in proc.stderr, proc.stderr
    assert Path(tmp_path).exists()


TRAIL_RGB = (190, 190, 190)  # render.TRAIL: the trails' grey


def _trail_hits(v, run, upto, avoid):
    """Of the recorded positions of frames 1..upto (each one the end of a trail
    segment, so a stamped pixel), those away from the robots now and from
    ``avoid`` (the selected robot's arrows): (is the pixel trail grey, pixel)."""
    img = v.screen
    w, h = v.size
    now = np.array([v.to_pixel(*q) for q in v.source.positions])
    # the HUD, inspector, timeline, and the renderer's own texts (ticks, parameter line)
    boxes = list(getattr(v, "overlay_rects", dict)().values()) + list(v.frame_rects())
    out = []
    for j in range(1, upto + 1):
        for q in run.positions[j]:
            x, y = v.to_pixel(*q)
            if not (40 <= y < h - 40 and 0 <= x < w):  # the frame's texts at the edges
                continue
            if any(b.collidepoint(x, y) for b in boxes):
                continue
            if np.hypot(*(now - (x, y)).T).min() < v.fr.dot_radius + 3:
                continue
            if avoid is not None and np.hypot(x - avoid[0], y - avoid[1]) < 75:
                continue
            out.append((tuple(img.get_at((int(x), int(y))))[:3] == TRAIL_RGB, (int(x), int(y))))
    return out


@pytest.mark.display
def test_replay_trails_survive_select_g_left_t(xdisplay, tmp_path):
    """The issue's report: in a replay, after selecting a robot and pressing G,
    Left, T (twice: off, on) the trails vanished until Home and play.  The
    trails of a replay are the recorded path up to the frame shown, whatever
    was pressed: here after the select, G and Left (frame 7), and after T T;
    T alone turns them off.  Fails on the code that wiped the trails on every
    redraw of the background (G, Left, zoom) and drew only what followed."""
    from colswarm.viz.viewer import ReplaySource

    sc = small_scenario(run={"steps": 60, "record_every": 5})
    r = Simulation(sc).run()
    write_run(r, tmp_path / "run")
    v = _viewer(ReplaySource(tmp_path / "run"), tmp_path)
    try:
        for _ in range(8):  # playing: frames 1..8
            v.frame()
        assert v.source.index == 8
        i = 14
        at = v.to_pixel(*r.positions[8][i])
        click(v, at)
        key(v, "space")
        v.frame()
        assert v.selected == i and v.paused
        key(v, "g")
        v.frame()
        key(v, "left")
        v.frame()
        assert v.source.index == 7 and v.opt.field and v.opt.trails
        sel = v.to_pixel(*r.positions[7][i])
        hits = _trail_hits(v, r, 7, sel)
        assert len(hits) > 40
        missing = [p for ok, p in hits if not ok]
        assert not missing, f"{len(missing)} of {len(hits)} trail pixels missing, e.g. {missing[:3]}"
        # the segments 7 -> 8 were drawn while playing: after Left they are not part
        # of the path (where a frame-8 position is 3 px off every earlier segment)
        px = np.array([[v.to_pixel(*q) for q in f] for f in r.positions[:8]])  # (8, N, 2)
        a, b = px[:-1].reshape(-1, 2), px[1:].reshape(-1, 2)
        gone = []
        for q in r.positions[8]:
            c = np.array(v.to_pixel(*q))
            t = np.clip(((c - a) * (b - a)).sum(1) / np.maximum(((b - a) ** 2).sum(1), 1e-12), 0, 1)
            if np.hypot(*(a + t[:, None] * (b - a) - c).T).min() > 3 and 40 <= c[1] < v.size[1] - 40:
                gone.append(tuple(v.screen.get_at((int(c[0]), int(c[1]))))[:3] != TRAIL_RGB)
        assert len(gone) >= 3 and all(gone), gone
        key(v, "t")
        v.frame()
        assert not v.opt.trails
        assert not any(ok for ok, _ in _trail_hits(v, r, 7, sel))
        key(v, "t")
        v.frame()
        assert v.opt.trails and all(ok for ok, _ in _trail_hits(v, r, 7, sel))
        key(v, "home")  # the first frame: no path yet
        v.frame()
        assert not any(ok for ok, _ in _trail_hits(v, r, 7, v.to_pixel(*r.positions[0][i])))
        key(v, "end")  # the last: the whole path, drawn at once
        v.frame()
        last = len(r.positions) - 1
        hits = _trail_hits(v, r, last, v.to_pixel(*r.positions[last][i]))
        assert len(hits) > 100 and all(ok for ok, _ in hits)
    finally:
        v.close()


@pytest.mark.display
def test_live_trails_survive_a_zoom_and_a_pan(live):
    """Live, the trails are the path so far after a zoom (drawn afresh from the
    simulation's recorded frames) and after a drag (scrolled with the view, and
    the path that was out of view drawn once the camera rests).  Fails on the
    code that wiped them on every zoom and pan."""
    from colswarm.viz.viewer import TRAIL_REST_S

    v, sim = live
    for _ in range(40):  # playing: 40 steps, a trail segment a frame
        v.frame()
    key(v, "space")
    v.frame()
    k = sim.k
    path = sim.result()  # every recorded frame, to step k
    assert path.frame_steps[-1] == k and len(path.positions) == k + 1
    v.zoom(2.0, tuple(int(c) for c in v.to_pixel(*np.median(sim.state.positions, axis=0))))
    v.frame()
    hits = _trail_hits(v, path, k, None)
    assert len(hits) > 40 and all(ok for ok, _ in hits), [p for ok, p in hits if not ok][:3]
    v.pan(150, 0)  # a drag to the right: the path left of the view comes in
    v.frame()
    moved = _trail_hits(v, path, k, None)
    inside = [ok for ok, (x, _) in moved if x >= 152]  # was in view: scrolled with it
    assert len(inside) > 20 and all(inside)
    time.sleep(TRAIL_REST_S + 0.05)
    v.frame()  # the camera rests: all of the path, drawn afresh
    moved = _trail_hits(v, path, k, None)
    assert len(moved) > 40 and all(ok for ok, _ in moved)

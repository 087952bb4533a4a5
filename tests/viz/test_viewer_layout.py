"""The viewer's overlays (timeline, HUD, help, inspector) against what the
frame's renderer draws (its step and parameter lines, colour bars, tick marks
and labels, axis caption, scale bar), at several window sizes, drawn headless
(SDL's dummy display: no X server needed).

What the renderer drew over the scene is found from the pixels, not from the
viewer: the frame is drawn again with the renderer's overlay left out, and
the pixels that differ are its texts and marks."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.records import write_run
from colswarm.simulate import Simulation
from tests.helpers import small_scenario

SIZES = [(640, 368), (1280, 720), (1920, 1080), (1000, 700), (480, 800), (400, 240),
         (586, 305), (1900, 100), (256, 1063)]  # the last three: the scale bar, the arrows
NOTE = "screenshot /tmp/a/rather/long/folder/of/screenshots/colswarm-view-000030-2.png"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("layout") / "run"
    sc = small_scenario(control={"pattern": "e"}, run={"steps": 60, "record_every": 5})
    write_run(Simulation(sc).run(), folder)
    return folder


def _viewer(source, size, tmp_path):
    from colswarm.viz.viewer import Viewer

    return Viewer(source, size, shots=tmp_path, fps_cap=None, headless=True)


def _everything_on(v, i=14):
    """A robot selected (the inspector), the potential (G) and the error colours
    (E, with their colour bars), the help, a long note: every overlay at once."""
    v.paused = True
    v.selected = i
    v._set_option(field=True, colour="error")
    v.show_help = True
    v.note = NOTE
    v.frame()


def _rgb(pg, surface, w, h):
    return pg.surfarray.array3d(surface)[:w, :h].astype(np.int16)


def _check_layout(v):
    """No overlay over another, outside the window, or over any pixel the frame's
    renderer drew on top of the scene; the overlays drew only inside their
    rectangles (and the selected robot's arrows around it)."""
    pg, fr = v.pg, v.fr
    W, H = v.size
    fw, fh = min(fr.W, W), min(fr.H, H)
    framed = _rgb(pg, fr.surface, fw, fh)  # the frame as the renderer drew it
    screen = _rgb(pg, v.screen, fw, fh)
    fr._overlay = lambda k: None  # the same frame without the renderer's texts and marks
    try:
        fr.draw(v.source.k, v.source.positions)
    finally:
        del fr._overlay
    bare = _rgb(pg, fr.surface, fw, fh)
    frame_ink = (framed != bare).any(-1)
    viewer_ink = (screen != framed).any(-1)
    assert frame_ink.sum() > 500  # the renderer's texts are there to be found
    # every text and mark of the renderer inside the window (the frame is the
    # window rounded down to 16 px, not up: its bottom and right labels show)
    assert fr.W <= W and fr.H <= H
    boxes = v.overlay_rects()
    # the HUD is there, but in a window so narrow that the renderer's wrapped
    # parameter line and ticks leave it no room (256 px wide), where it is dropped
    assert "hud" in boxes or (W < 320 and "hud" in v.dropped), (W, H, v.dropped)
    window = pg.Rect(0, 0, W, H)
    names = list(boxes)
    for a in names:
        assert window.contains(boxes[a]), (a, boxes[a], (W, H))
        for b in names[names.index(a) + 1:]:
            assert not boxes[a].colliderect(boxes[b]), (a, boxes[a], b, boxes[b])
    covered = viewer_ink & frame_ink
    assert not covered.any(), f"the overlays cover {covered.sum()} pixels of the frame's texts " \
        f"at {(W, H)}, e.g. {np.argwhere(covered)[:3].tolist()}"
    inside = np.zeros((fw, fh), dtype=bool)
    for r in boxes.values():
        inside[r.left:r.right, r.top:r.bottom] = True
    if v.inspection is not None:  # the arrows (60 px at most) and circles at the robot
        cx, cy = (int(c) for c in v.to_pixel(*v.inspection.position))
        inside[max(cx - 66, 0):cx + 66, max(cy - 66, 0):cy + 66] = True
    stray = viewer_ink & ~inside
    assert not stray.any(), f"drawn outside the overlays' rectangles: {np.argwhere(stray)[:3]}"
    # each overlay on its box: the background around its text
    for name, r in boxes.items():
        strip = screen[r.left + 1:r.right - 1, r.top + 1]
        assert (strip == 255).all(), name
    return boxes


@pytest.mark.parametrize("size", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_replay_overlays_keep_off_each_other_and_the_axes(run_dir, tmp_path, size):
    """Fails on the code before: the HUD over the end of the parameter line,
    the timeline over the x tick labels and the axis caption, the inspector
    over the parameter line, the help over whatever was under it."""
    from colswarm.viz.viewer import ReplaySource

    v = _viewer(ReplaySource(run_dir), size, tmp_path)
    try:
        for _ in range(6):
            v.frame()
        _check_layout(v)  # playing: the timeline and the HUD
        _everything_on(v)
        boxes = _check_layout(v)
        assert "timeline" in boxes
        if size[0] >= 1280 and size[1] >= 700:  # room for all of it, whole
            assert set(boxes) == {"timeline", "hud", "help", "inspector"}
            assert all(ov.left_out == 0 for ov in v.overlays) and not v.dropped
        # the timeline's bar is where a click scrubs
        x, y, w, h = v._timeline_rect()
        assert boxes["timeline"].contains(v.pg.Rect(x, y, w, h)) and w >= 40
    finally:
        v.close()


@pytest.mark.parametrize("size", [(640, 368), (1280, 720)], ids=["640x368", "1280x720"])
def test_live_overlays_keep_off_each_other_and_the_axes(tmp_path, size):
    from colswarm.viz.viewer import LiveSource

    sim = Simulation(small_scenario(control={"pattern": "e"}, run={"steps": 100}))
    v = _viewer(LiveSource(sim), size, tmp_path)
    try:
        for _ in range(8):
            v.frame()
        _everything_on(v)
        boxes = _check_layout(v)
        assert "timeline" not in boxes
        v.show_help = False
        v.frame()
        assert set(_check_layout(v)) == {"hud", "inspector"}
    finally:
        v.close()
        sim.close()


@pytest.mark.parametrize("size", [(400, 240), (714, 126)], ids=["400x240", "714x126"])
def test_short_of_room_lines_go_in_the_stated_order(run_dir, tmp_path, size):
    """With everything on, not all fits (400 x 240: the inspector gives up
    lines, maybe the HUD; 714 x 126: the HUD too): what is left out follows the order of
    docs/guide/viewer.md -- the HUD drops "H: help", then the rates, the
    formation error, the contacts, the note; the inspector its obstacles,
    then the a_ij, the terms, |u| and p -- and nothing overlaps."""
    from colswarm.viz.viewer import ReplaySource

    v = _viewer(ReplaySource(run_dir), size, tmp_path)
    try:
        _everything_on(v)
        _check_layout(v)
        shown = {ov.name: ov for ov in v.overlays}
        left_out = sum(ov.left_out for ov in v.overlays) + len(v.dropped)
        assert shown["inspector"].left_out > 0  # the window is too small for all of it
        hud = shown["hud"].lines
        order = ["H: help", "steps/s", "formation error", "contacts", ".png"]  # first to last
        present = [any(key in line for line in hud) for key in order]
        assert present == sorted(present), (order, present)  # only a prefix is gone
        assert hud[0].startswith("step ")
        if size == (714, 126):  # (at 400 x 240 the renderer's legible fonts may leave
            assert shown["hud"].left_out > 0  # the HUD short of room as well)
        ins = shown["inspector"].lines
        order = ["obstacle 0", "a_ij", "uo =", "|u|", "p = ("]
        present = [any(line.startswith(key) for line in ins) for key in order]
        assert present == sorted(present), (order, present)
        assert ins[0].startswith("robot 14")
        v.show_help = False  # with the help gone there is room again for more
        v.frame()
        assert sum(ov.left_out for ov in v.overlays) + len(v.dropped) < left_out
        _check_layout(v)
    finally:
        v.close()


def test_place_finds_the_nearest_free_spot():
    from colswarm.viz.viewer import MARGIN, place

    taken = np.array([[0, 0, 300, 40]], dtype=float)  # a parameter line across the top
    assert place((100, 50), taken, (400, 300), (296, MARGIN)) == (296, 40)
    assert place((100, 50), np.zeros((0, 4)), (400, 300), (296, MARGIN)) == (296, MARGIN)
    full = np.array([[0, 0, 400, 300]], dtype=float)
    assert place((10, 10), full, (400, 300), (0, 0)) is None
    assert place((500, 10), taken, (400, 300), (0, 0)) is None  # wider than the window
    # a gap just wide enough between two boxes is found
    two = np.array([[0, 100, 180, 200], [220, 100, 400, 200]], dtype=float)
    assert place((40, 100), two, (400, 300), (300, 100)) == (180, 100)
    assert place((41, 90), two, (400, 300), (300, 100)) == (300, 10)  # too wide: above them


def test_a_resize_lays_the_overlays_out_again(run_dir, tmp_path):
    from colswarm.viz.viewer import ReplaySource

    v = _viewer(ReplaySource(run_dir), (1280, 720), tmp_path)
    try:
        _everything_on(v)
        _check_layout(v)
        for size in ((640, 368), (1000, 700), (1920, 1080)):
            v.resize(size)
            v.frame()
            assert v.size == size
            _check_layout(v)
    finally:
        v.close()


def test_a_pattern_switch_redraws_the_parameter_line_and_colour_bars(tmp_path):
    """After 5 (pattern (e)), E and G the frame is what a renderer of (e) and of
    those options draws, pixel for pixel: its parameter line (theta_s, ...) and
    its colour bars.  Fails on the code that changed the renderer's scenario
    and options in place: its parameter line and colour bars are built once,
    so (a)'s line stayed and no bar showed."""
    from colswarm.viz.render import FrameRenderer
    from colswarm.viz.viewer import LiveSource

    sim = Simulation(small_scenario(control={"pattern": "a"}, run={"steps": 100}))
    v = _viewer(LiveSource(sim), (1280, 720), tmp_path)
    try:
        v.frame()
        pg = v.pg
        for name in ("t", "5", "e", "g"):  # no trails: a fresh renderer has none
            pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.key.key_code(name), mod=0,
                                         unicode=name, scancode=0))
        v.paused = True
        v.frame()
        assert sim.laws.pattern == "e" and v.opt.colour == "error" and v.opt.field
        fr = v.fr
        fresh = FrameRenderer(sim.scenario, sim.laws.label, v.opt, (0.0, 1.0, 0.0, 1.0))
        fresh.x0, fresh.y_top, fresh.scale = fr.x0, fr.y_top, fr.scale
        fresh.disk, fresh.dot_radius, fresh.bars = fr.disk, fr.dot_radius, []
        fresh.draw(sim.k, sim.state.positions)
        got, want = (pg.surfarray.array3d(s) for s in (fr.surface, fresh.surface))
        assert got.shape == want.shape
        differ = (got != want).any(-1)
        assert not differ.any(), f"{differ.sum()} pixels differ, e.g. {np.argwhere(differ)[:3]}"
        _check_layout(v)
    finally:
        v.close()
        sim.close()


def test_a_click_on_an_overlay_keeps_the_selection(run_dir, tmp_path):
    """A click on the HUD or the inspector's box selects no robot under it and
    keeps the one selected; on the scene's empty space it deselects.  Fails on
    the code that took every click outside the timeline for the scene."""
    from colswarm.viz.viewer import ReplaySource

    v = _viewer(ReplaySource(run_dir), (1280, 720), tmp_path)
    try:
        v.paused = True
        v.frame()
        pg = v.pg
        at = v.to_pixel(*v.source.positions[14])
        for pos in (at, v.overlay_rects()["hud"].center):
            for t in (pg.MOUSEBUTTONDOWN, pg.MOUSEBUTTONUP):
                pg.event.post(pg.event.Event(t, pos=(round(pos[0]), round(pos[1])), button=1))
            v.frame()
            assert v.selected == 14, pos
        ins = v.overlay_rects()["inspector"]
        for t in (pg.MOUSEBUTTONDOWN, pg.MOUSEBUTTONUP):
            pg.event.post(pg.event.Event(t, pos=ins.center, button=1))
        v.frame()
        assert v.selected == 14
        empty = (v.size[0] // 2, v.size[1] - 120)  # below the swarm, above the timeline
        assert not any(r.collidepoint(empty) for r in v.overlay_rects().values())
        for t in (pg.MOUSEBUTTONDOWN, pg.MOUSEBUTTONUP):
            pg.event.post(pg.event.Event(t, pos=empty, button=1))
        v.frame()
        assert v.selected is None
    finally:
        v.close()

"""Obstacle motion: a constant velocity, or a path of waypoints at a speed."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: what an obstacle does at the end of its path
PATH_ENDS = ("stop", "loop", "reverse")


def path_positions(start: Sequence[float], path: Sequence[Sequence[float]], speed: float,
                   path_end: str, steps: object) -> np.ndarray:
    """The centre (len(steps), 2) at the steps given, moving from ``start``
    through the waypoints ``path`` at ``speed`` (d per step): the arc length
    speed k along the polyline, then as ``path_end`` says ("stop" there,
    "loop" on to the start and round again, "reverse" back and forth)."""
    pts = np.array([tuple(start), *map(tuple, path)], dtype=float)
    if path_end == "loop" and not np.array_equal(pts[-1], pts[0]):
        pts = np.vstack([pts, pts[:1]])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    s = speed * np.asarray(steps, dtype=float).ravel()
    if path_end == "stop":
        s = np.minimum(s, total)
    elif path_end == "loop":
        s = np.mod(s, total)
    else:
        s = np.mod(s, 2.0 * total)
        s = np.where(s > total, 2.0 * total - s, s)
    j = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[j]) / seg[j]
    return pts[j] + t[:, None] * (pts[j + 1] - pts[j])

"""Forests: many circles placed at random in a region, reproducibly."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .shapes import offsets_of

#: random tries for one circle before a packing is given up
FOREST_TRIES = 2000


class ForestError(ValueError):
    """A forest that cannot be placed: the message names the field (``where.count``...)."""


def place_circles(count: int, radius: tuple[float, float],
                  region: tuple[float, float, float, float], min_gap: float, seed: int,
                  others: Sequence[Any], where: str = "forest"
                  ) -> list[tuple[float, float, float]]:
    """(x, y, R) of ``count`` circles placed one after the other by
    ``numpy.random.default_rng(seed)``: radius uniform in [lo, hi], then the
    centre uniform where the circle lies inside the region, drawn again (up to
    FOREST_TRIES times) while it comes nearer than min_gap, edge to edge, to a
    circle placed before or to one of ``others`` (obstacles with x, y, radius,
    shape; a segment or polygon: to its core grown by R).  Deterministic: the
    same arguments give the same circles.  A packing that cannot be done raises
    ForestError naming the field (``where``.radius, .region, .count)."""
    lo, hi = radius
    x0, x1, y0, y1 = region
    if lo > hi:
        raise ForestError(f"{where}.radius: must be [lo, hi] with lo <= hi, got [{lo:g}, {hi:g}]")
    if x0 >= x1 or y0 >= y1:
        raise ForestError(f"{where}.region: must be [xmin, xmax, ymin, ymax] with xmin < xmax "
                          f"and ymin < ymax, got [{x0:g}, {x1:g}, {y0:g}, {y1:g}]")
    if 2 * hi > min(x1 - x0, y1 - y0):
        raise ForestError(f"{where}.region: a circle of the largest radius {hi:g} does not fit "
                          f"inside it ({x1 - x0:g} x {y1 - y0:g})")
    # the discs of radius R + gap / 2 are disjoint and lie in the region grown by gap / 2
    area = (x1 - x0 + min_gap) * (y1 - y0 + min_gap)
    least = count * math.pi * (lo + 0.5 * min_gap) ** 2
    if least > area:
        raise ForestError(
            f"{where}.count: {count} circles of radius >= {lo:g} with min_gap {min_gap:g} "
            f"need at least {least:.4g} of area, but the region (grown by min_gap / 2) has "
            f"{area:.4g}: lower count, radius or min_gap, or widen the region")
    rng = np.random.default_rng(seed)
    circles = [o for o in others if o.shape == "circle"]
    walls = [o for o in others if o.shape != "circle"]  # by the distance to their cores
    cx = [o.x for o in circles]
    cy = [o.y for o in circles]
    cr = [o.radius for o in circles]
    out: list[tuple[float, float, float]] = []
    for t in range(count):
        r = float(rng.uniform(lo, hi))
        ox, oy, orr = np.array(cx), np.array(cy), np.array(cr)
        for _ in range(FOREST_TRIES):
            x = float(rng.uniform(x0 + r, x1 - r))
            y = float(rng.uniform(y0 + r, y1 - r))
            if (not len(ox) or np.all(np.hypot(ox - x, oy - y) >= orr + r + min_gap)) and all(
                    offsets_of(w, np.array([[x, y]]))[1][0] >= w.radius + r + min_gap
                    for w in walls):
                break
        else:
            raise ForestError(
                f"{where}.count: placed {t} of {count} circles, then found no room for the next "
                f"(radius {r:.3g}, min_gap {min_gap:g}) in {FOREST_TRIES} random tries: lower "
                f"count, radius or min_gap, or widen the region")
        cx.append(x)
        cy.append(y)
        cr.append(r)
        out.append((x, y, r))
    return out

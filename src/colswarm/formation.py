"""The column formation: an m x n grid of robots, its neighbour graph (Fig. 2)
and the desired offsets d_j of (11).

Robot (a, b) has rank a = 0..m-1 counted from the head (a = 0 is the front
line) and file b = 0..n-1 counted from the left; the heading is +x, so left is
+y.  Its index is ``i = a * n + b``.  The reference (desired) position is

    q_(a,b) = (head_x - a d,  center_y + ((n - 1) / 2 - b) d)

so that d_j = q_i - q_j gives d_R = (0, d), d_L = (0, -d), d_F = (-d, 0) and
d_B = (d, 0) as in (11).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Grid:
    """An m x n column formation with spacing d."""

    ranks: int  # m
    files: int  # n
    spacing: float  # d
    head_x: float
    center_y: float

    @property
    def size(self) -> int:
        return self.ranks * self.files

    @cached_property
    def rank(self) -> np.ndarray:
        """(N,) rank a of each robot (0 = head)."""
        return np.repeat(np.arange(self.ranks), self.files)

    @cached_property
    def file(self) -> np.ndarray:
        """(N,) file b of each robot (0 = leftmost, largest y)."""
        return np.tile(np.arange(self.files), self.ranks)

    @cached_property
    def reference(self) -> np.ndarray:
        """(N, 2) desired positions q_i of the formation at its initial place."""
        q = np.empty((self.size, 2))
        q[:, 0] = self.head_x - self.rank * self.spacing
        q[:, 1] = self.center_y + ((self.files - 1) / 2.0 - self.file) * self.spacing
        return q

    @cached_property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Directed edges (src, dst), (E,) each: j = dst is in N_i for i = src.
        Every undirected grid edge appears twice, once each way; the first half
        of the arrays holds each undirected edge once (src < dst)."""
        idx = np.arange(self.size).reshape(self.ranks, self.files)
        # back neighbour (a+1, b) and right neighbour (a, b+1)
        s1, d1 = idx[:-1, :].ravel(), idx[1:, :].ravel()
        s2, d2 = idx[:, :-1].ravel(), idx[:, 1:].ravel()
        src = np.concatenate([s1, s2])
        dst = np.concatenate([d1, d2])
        return np.concatenate([src, dst]), np.concatenate([dst, src])

    @property
    def n_undirected(self) -> int:
        return len(self.edges[0]) // 2

    @cached_property
    def offsets(self) -> np.ndarray:
        """(E, 2) desired offsets d_j = q_i - q_j of (11) for each directed edge."""
        src, dst = self.edges
        return self.reference[src] - self.reference[dst]

    def neighbours(self, i: int) -> dict[str, int]:
        """The named neighbours F, B, L, R of robot i that exist (Fig. 2)."""
        a, b = divmod(i, self.files)
        out = {}
        if a > 0:
            out["F"] = i - self.files
        if a < self.ranks - 1:
            out["B"] = i + self.files
        if b > 0:
            out["L"] = i - 1
        if b < self.files - 1:
            out["R"] = i + 1
        return out

    def label(self, i: int) -> str:
        """'robot i (rank a, file b)' for messages."""
        a, b = divmod(int(i), self.files)
        return f"robot {int(i)} (rank {a}, file {b})"

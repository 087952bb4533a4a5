"""Formations as graphs: N robots with desired (reference) positions q_i and
the links between neighbours; every link is a pair of directed edges (i, j)
and (j, i) with the desired offsets d_ij = q_i - q_j of (11).

:class:`Formation` is what the laws, the metrics, the stability analysis and
the plots use: ``reference`` (N, 2), ``edges`` (src, dst) of the E = 2H
directed edges -- the H links once (src = first end), then the same links
reversed -- their ``offsets`` (E, 2), the per-robot CSR of the edges leaving
each robot (``csr``: in the order of the directed edges), the ``leaders``
(the robots at the front: the "head rank" of a grid) and ``depth`` (how far
behind the leaders each robot stands, for the per-rank target (Fig. 7)).

The built-in shapes (config ``formation.shape``): :class:`Grid`, the paper's
column formation and the default, and :func:`wedge`, :func:`hex_lattice`,
:func:`line` and :func:`from_file` (offsets and links from a CSV or NPZ
file, README: Formation files), which give a general :class:`Graph`.

The grid is a specialised fast path of the same abstraction: its edges are
in the order of the general CSR (back, right, then front, left for each
robot), and its ``edge_vectors``/``scatter_edges`` and the grid kernels
(kernels.laws.formation) use the m x n arithmetic, which lives only here
and in those kernels; the general kernels (kernels.graph) give a grid the
same numbers bit for bit (tests/scene/test_formation.py).

The grid: robot (a, b) has rank a = 0..m-1 counted from the head (a = 0 is
the front line) and file b = 0..n-1 counted from the left; the heading is +x,
so left is +y.  Its index is ``i = a * n + b``.  The reference position is

    q_(a,b) = (head_x - a d,  center_y + ((n - 1) / 2 - b) d)

so that d_j = q_i - q_j gives d_R = (0, d), d_L = (0, -d), d_F = (-d, 0) and
d_B = (d, 0) as in (11).
"""

from __future__ import annotations

import io
import math
import stat
import zipfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

#: the shapes of config ``formation.shape``
SHAPES = ("grid", "wedge", "hex", "line", "file")
#: two robots whose reference positions are nearer than this many spacings
#: count as the same place; the leaders are the robots within it of the front
SAME_PLACE = 1e-9


class FormationError(ValueError):
    """A formation that cannot be built: ``field`` (of config's [formation])
    and the rule it breaks, one line."""

    def __init__(self, field: str, rule: str):
        from ..expr import one_line

        super().__init__(one_line(f"{field}: {rule}"))
        self.field = field
        self.rule = rule


class Formation:
    """What every formation gives (see the module's doc).  Subclasses set
    ``spacing``, ``reference`` and ``links`` (H, 2); the rest follows."""

    spacing: float
    shape: str = "graph"

    # ---------------------------------------------------------------- graph
    @property
    def reference(self) -> np.ndarray:  # (N, 2), set by subclasses
        raise NotImplementedError

    @property
    def links(self) -> np.ndarray:  # (H, 2): the undirected edges, each once
        raise NotImplementedError

    @property
    def size(self) -> int:
        return len(self.reference)

    @cached_property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Directed edges (src, dst), (E,) each: j = dst is in N_i for i = src.
        Every link appears twice, once each way; the first half of the arrays
        holds each link once (src = its first end)."""
        la = np.ascontiguousarray(self.links[:, 0], dtype=np.int64)
        lb = np.ascontiguousarray(self.links[:, 1], dtype=np.int64)
        return np.concatenate([la, lb]), np.concatenate([lb, la])

    @property
    def n_undirected(self) -> int:
        return len(self.links)

    @cached_property
    def offsets(self) -> np.ndarray:
        """(E, 2) desired offsets d_j = q_i - q_j of (11) for each directed edge."""
        src, dst = self.edges
        return self.reference[src] - self.reference[dst]

    @cached_property
    def csr(self) -> tuple[np.ndarray, np.ndarray]:
        """(start (N + 1,), edge (E,)): the directed edges leaving robot i are
        edge[start[i]:start[i + 1]], in the order of ``edges`` (for a grid:
        back, right, front, left, the order of the grid kernel's sums)."""
        src, _ = self.edges
        order = np.argsort(src, kind="stable").astype(np.int64)
        start = np.zeros(self.size + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=self.size), out=start[1:])
        return start, order

    @cached_property
    def leaders(self) -> np.ndarray:
        """The robots at the front (largest reference x, within SAME_PLACE
        spacings), in index order: the grid's head rank."""
        x = self.reference[:, 0]
        return np.nonzero(x >= x.max() - SAME_PLACE * self.spacing)[0].astype(np.int64)

    @cached_property
    def depth(self) -> np.ndarray:
        """(N,) how far behind the leaders each robot stands in the formation
        (x of the leaders minus its reference x; a d for rank a of a grid)."""
        return self.reference[self.leaders[0], 0] - self.reference[:, 0]

    @cached_property
    def rank(self) -> np.ndarray:
        """(N,) hops from the nearest leader along the edges (a grid's rank a)."""
        start, order = self.csr
        _, dst = self.edges
        hops = np.full(self.size, -1, dtype=np.int64)
        hops[self.leaders] = 0
        front = list(self.leaders)
        while front:
            nxt = []
            for i in front:
                for e in order[start[i]:start[i + 1]]:
                    j = dst[e]
                    if hops[j] < 0:
                        hops[j] = hops[i] + 1
                        nxt.append(j)
            front = nxt
        return hops

    @property
    def file(self) -> np.ndarray:
        """(N,) the grid's file b; -1 for other shapes."""
        return np.full(self.size, -1, dtype=np.int64)

    # ------------------------------------------------------- reference numpy
    def edge_vectors(self, p: np.ndarray) -> np.ndarray:
        """p_i - p_j (H, 2) for the links (i, j), in the order of ``links``."""
        return p[self.links[:, 0]] - p[self.links[:, 1]]

    def scatter_edges(self, v: np.ndarray) -> np.ndarray:
        """sum_{j in N_i} v_ij for every robot i (N, 2), for v (E, 2) given per
        directed edge in the order of ``edges`` (summed in the CSR order)."""
        out = np.zeros((self.size, 2))
        np.add.at(out, self.edges[0], v)
        return out

    # ------------------------------------------------------------- messages
    def neighbours(self, i: int) -> dict[str, int]:
        """The neighbours of robot i by name (a grid's F, B, L, R; else 'j')."""
        start, order = self.csr
        _, dst = self.edges
        return {str(int(dst[e])): int(dst[e]) for e in order[start[i]:start[i + 1]]}

    def label(self, i: int) -> str:
        """'robot i (...)' for messages."""
        return f"robot {int(i)} ({self.shape}, {int(self.rank[int(i)])} hops from a leader)"


@dataclass(frozen=True)
class Grid(Formation):
    """An m x n column formation with spacing d."""

    ranks: int  # m
    files: int  # n
    spacing: float  # d
    head_x: float
    center_y: float
    shape = "grid"

    @property
    def size(self) -> int:
        return self.ranks * self.files

    @cached_property
    def links(self) -> np.ndarray:
        """(H, 2): the back edges (a, b) -> (a + 1, b), then the right edges
        (a, b) -> (a, b + 1), each in index order."""
        src, dst = self.edges
        return np.stack([src[: len(src) // 2], dst[: len(src) // 2]], axis=1)

    @cached_property
    def leaders(self) -> np.ndarray:
        """The head rank (rank 0): robots 0 .. n-1."""
        return np.arange(self.files, dtype=np.int64)

    @cached_property
    def depth(self) -> np.ndarray:
        """a d for rank a (the per-rank target xg - a d of Fig. 7)."""
        return self.rank * self.spacing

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

    def edge_vectors(self, p: np.ndarray) -> np.ndarray:
        """p_i - p_j (H, 2) for the grid's links, in the order of ``links``: back
        edges first, then right edges.  Plain slices of the (m, n, 2) grid,
        much faster than gathering by index."""
        g = p.reshape(self.ranks, self.files, 2)
        back = (g[:-1, :] - g[1:, :]).reshape(-1, 2)
        right = (g[:, :-1] - g[:, 1:]).reshape(-1, 2)
        return np.concatenate([back, right])

    def scatter_edges(self, v: np.ndarray) -> np.ndarray:
        """sum_{j in N_i} v_ij for every robot i (N, 2), for v (E, 2) given per
        directed edge in the order of ``edges``, by slices of the grid."""
        m, n = self.ranks, self.files
        nb, nr = (m - 1) * n, m * (n - 1)
        h = nb + nr
        out = np.zeros((m, n, 2))
        out[:-1, :] += v[:nb].reshape(m - 1, n, 2)
        out[:, :-1] += v[nb:h].reshape(m, n - 1, 2)
        out[1:, :] += v[h:h + nb].reshape(m - 1, n, 2)
        out[:, 1:] += v[h + nb:].reshape(m, n - 1, 2)
        return out.reshape(-1, 2)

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


class Graph(Formation):
    """A general formation: reference positions (N, 2) and links (H, 2)."""

    def __init__(self, shape: str, spacing: float, reference: np.ndarray, links: np.ndarray):
        self.shape = shape
        self.spacing = float(spacing)
        self._reference = np.ascontiguousarray(reference, dtype=float).reshape(-1, 2)
        self._links = np.ascontiguousarray(links, dtype=np.int64).reshape(-1, 2)
        #: a file's offsets as read (from head_x, center_y), for the run folder
        self.file_offsets: np.ndarray | None = None

    @property
    def reference(self) -> np.ndarray:
        return self._reference

    @property
    def links(self) -> np.ndarray:
        return self._links

    def __repr__(self) -> str:
        return f"Graph({self.shape!r}, {self.size} robots, {self.n_undirected} links)"


def wedge(rows: int, half_angle: float, spacing: float, head_x: float,
          center_y: float) -> Graph:
    """A V heading +x: the apex (robot 0) at (head_x, center_y), then for each
    row k = 1 .. rows-1 a robot on the left arm and one on the right arm, k d
    from the apex at ``half_angle`` degrees either side of the heading; each
    arm's robots linked one after the other from the apex (every link d long)."""
    t = math.radians(half_angle)
    ref = [(head_x, center_y)]
    links = []
    for k in range(1, rows):
        for side, sign in ((0, 1.0), (1, -1.0)):
            ref.append((head_x - k * spacing * math.cos(t), center_y + sign * k * spacing * math.sin(t)))
            i = len(ref) - 1
            links.append((0 if k == 1 else i - 2, i))
    return Graph("wedge", spacing, np.array(ref), np.array(links, dtype=np.int64))


def hex_lattice(ranks: int, files: int, spacing: float, head_x: float,
                center_y: float) -> Graph:
    """``ranks`` rows of ``files`` robots on a hexagonal (triangular) lattice:
    rows sqrt(3)/2 d apart along the heading, every other row shifted d/2 to
    the right; robot a * files + b is row a, place b from the left; each robot
    linked to its (up to 6) lattice neighbours, all d away."""
    a, b = np.divmod(np.arange(ranks * files), files)
    ref = np.empty((ranks * files, 2))
    ref[:, 0] = head_x - a * (math.sqrt(3.0) / 2.0) * spacing
    ref[:, 1] = center_y + ((files - 1) / 2.0 - b - 0.5 * (a % 2)) * spacing
    links = []
    for i in range(ranks * files):
        ai, bi = divmod(i, files)
        if bi + 1 < files:
            links.append((i, i + 1))
        if ai + 1 < ranks:
            # the row behind: places b and b - 1 (an even row) or b and b + 1 (odd)
            for bj in ((bi - 1, bi) if ai % 2 == 0 else (bi, bi + 1)):
                if 0 <= bj < files:
                    links.append((i, (ai + 1) * files + bj))
    return Graph("hex", spacing, ref, np.array(links, dtype=np.int64).reshape(-1, 2))


def line(count: int, angle: float, spacing: float, head_x: float, center_y: float) -> Graph:
    """``count`` robots on a straight line, each linked to the next, d apart:
    robot 0 at the head, the line at ``angle`` degrees to the heading (0: one
    behind the other, in line ahead; 90: abreast, across the heading), centred
    on center_y."""
    t = math.radians(angle)
    k = np.arange(count)
    ref = np.empty((count, 2))
    ref[:, 0] = head_x - k * spacing * (0.0 if angle == 90.0 else math.cos(t))
    ref[:, 1] = center_y + ((count - 1) / 2.0 - k) * spacing * math.sin(t)
    links = np.stack([k[:-1], k[1:]], axis=1)
    return Graph("line", spacing, ref, links)


#: the most robots a formation file may hold (config.MAX_ROBOTS checks the total)
MAX_FILE_ROBOTS = 1_000_000
#: the largest formation file read (checked before reading: /dev/zero, a FIFO)
MAX_FILE_BYTES = 256 * 2**20
#: edge indices beyond this name no robot (and would not fit int64 arithmetic)
MAX_INDEX = 2**40
#: the most edges a formation file may hold (4 per robot of the largest file; a
#: hexagonal lattice has 3 per robot)
MAX_FILE_EDGES = 4 * MAX_FILE_ROBOTS
#: the most members of an NPZ formation file (it needs two)
MAX_NPZ_MEMBERS = 1000


def _npz_array(z: zipfile.ZipFile, key: str, rows: int, kinds: str, what: str,
               path: Path) -> np.ndarray | None:
    """The array ``key`` of an NPZ archive (None if it has none), read only after
    its zip entry's size and its .npy header (shape, dtype) are checked: at
    most ``rows`` rows of 2 values of a dtype kind in ``kinds``, so that a
    small compressed file cannot unpack to gigabytes."""
    name = "formation.path"
    info = next((z.getinfo(m) for m in (f"{key}.npy", key) if m in z.NameToInfo), None)
    if info is None:
        return None
    limit = rows * 2 * 16 + 4096  # 16 bytes: the widest number (longdouble) + the header
    if info.file_size > limit:
        raise FormationError(name, f"{path}: its array {key!r} unpacks to {info.file_size} "
                             f"bytes, more than {what} can take ({limit} bytes: at most {rows} "
                             "rows of 2 numbers)")
    with z.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version not in ((1, 0), (2, 0), (3, 0)):
            raise ValueError(f"unknown .npy version {version}")
        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                       else np.lib.format.read_array_header_2_0)
        shape, _, dtype = read_header(fh, max_header_size=10000)
    count = math.prod(shape)
    if dtype.kind not in kinds or dtype.hasobject or dtype.subdtype is not None \
            or not (count == 0 or (len(shape) == 2 and shape[1] == 2)):
        noun = "integers" if kinds == "iu" else "numbers"
        raise FormationError(name, f"{path}: {key!r} must be an ({'H' if kinds == 'iu' else 'N'}"
                             f", 2) array of {noun}, got shape {shape} of {dtype}")
    if count > 2 * rows:
        raise FormationError(name, f"{path}: {key!r} has {shape[0]} rows, more than {what} may "
                             f"hold ({rows})")
    with z.open(info) as fh:
        arr: np.ndarray = np.lib.format.read_array(fh, allow_pickle=False,
                                                   max_header_size=10000)
    return arr


def read_formation_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (N, 2), links (H, 2)) of a formation file (README: Formation
    files), or FormationError("formation.path", why).

    * CSV (any suffix but .npz): one record a line, ``robot,x,y`` (the next
      robot's offset from (head_x, center_y)) or ``edge,i,j`` (a link between
      robots i and j, 0-based, in the order of the robot lines); blank lines
      and lines starting with # are skipped.
    * NPZ: arrays ``offsets`` (N, 2) of floats and ``edges`` (H, 2) of integers.
    """
    path = Path(path)
    raw = _read_bytes(path)
    if path.suffix.lower() == ".npz":
        off, edges = _npz_members(raw, path)
        return _check_npz_arrays(off, edges, path)
    return _read_csv(raw, path)


def _read_bytes(path: Path) -> bytes:
    """The bytes of a formation file, read only if it is a regular file of at
    most MAX_FILE_BYTES (checked before opening: a FIFO would block, /dev/zero
    never end); FormationError for any other file or a read that fails."""
    name = "formation.path"
    try:
        st = path.stat()  # before opening: a FIFO would block, /dev/zero never end
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(st.st_mode):
            raise FormationError(name, f"{path}: not a regular file (a device, FIFO or socket); "
                                 "a formation file is a CSV or NPZ file")
        if st.st_size > MAX_FILE_BYTES:
            raise FormationError(name, f"{path}: {st.st_size} bytes, more than a formation file "
                                 f"may hold ({MAX_FILE_BYTES} bytes)")
        with open(path, "rb") as fh:  # read(n) allocates n bytes first: not more than the file
            raw = fh.read(min(st.st_size, MAX_FILE_BYTES) + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise FormationError(name, f"{path}: more than {MAX_FILE_BYTES} bytes")
    except FileNotFoundError:
        raise FormationError(name, f"{path}: no such formation file") from None
    except IsADirectoryError:
        raise FormationError(name, f"{path}: is a folder, not a formation file") from None
    except OSError as e:
        raise FormationError(name, f"{path}: cannot be read ({e.strerror or e})") from None
    except ValueError as e:  # a NUL in the path
        if isinstance(e, FormationError):
            raise
        raise FormationError(name, f"{path}: cannot be read ({e})") from None
    return raw


def _npz_members(raw: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The arrays 'offsets' and 'edges' of an NPZ formation file's bytes, each
    checked by _npz_array before it is unpacked; FormationError where the bytes
    are not a readable zip archive of at most MAX_NPZ_MEMBERS members holding
    both."""
    name = "formation.path"
    if not raw.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        what = " (it is a .npy array: save offsets and edges with numpy.savez)" \
            if raw.startswith(b"\x93NUMPY") else ""
        raise FormationError(name, f"{path}: not an NPZ (zip) archive{what}; an NPZ formation "
                             "file holds the arrays 'offsets' (N, 2) and 'edges' (H, 2)")
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            if len(z.infolist()) > MAX_NPZ_MEMBERS:
                raise FormationError(name, f"{path}: {len(z.infolist())} members, more "
                                     f"than an NPZ formation file may hold "
                                     f"({MAX_NPZ_MEMBERS}; it needs 'offsets' and 'edges')")
            got = (_npz_array(z, "offsets", MAX_FILE_ROBOTS, "iuf", "a formation file", path),
                   _npz_array(z, "edges", MAX_FILE_EDGES, "iu", "a formation file", path))
    except FormationError:
        raise
    except Exception as e:  # noqa: BLE001 - damaged: zip, zlib, lzma, .npy header errors
        what = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        raise FormationError(name, f"{path}: not a readable NPZ file ({what})") from None
    missing = [k for k, a in zip(("offsets", "edges"), got) if a is None]
    if missing:
        raise FormationError(name, f"{path}: an NPZ formation file needs the arrays "
                             f"'offsets' (N, 2) and 'edges' (H, 2); missing "
                             f"{', '.join(missing)}")
    off, edges = got
    assert off is not None and edges is not None
    return off, edges


def _check_npz_arrays(off: np.ndarray, edges: np.ndarray,
                      path: Path) -> tuple[np.ndarray, np.ndarray]:
    """An NPZ formation file's offsets and edges checked (shapes, dtypes, finite
    offsets, at most MAX_FILE_ROBOTS robots, indices within +-MAX_INDEX) and
    returned as float and int64 arrays."""
    name = "formation.path"
    if off.ndim != 2 or off.shape[1] != 2 or not np.issubdtype(off.dtype, np.number) \
            or np.issubdtype(off.dtype, np.complexfloating) or off.dtype == bool:
        raise FormationError(name, f"{path}: 'offsets' must be an (N, 2) array of numbers, "
                             f"got shape {off.shape} of {off.dtype}")
    if edges.size == 0:
        edges = edges.reshape(0, 2)
    if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
        raise FormationError(name, f"{path}: 'edges' must be an (H, 2) array of integers, "
                             f"got shape {edges.shape} of {edges.dtype}")
    off = off.astype(float)
    bad = np.nonzero(~np.isfinite(off).all(axis=1))[0]
    if len(bad):
        raise FormationError(name, f"{path}: the offset of robot {int(bad[0])} must be finite, "
                             f"got {off[bad[0]].tolist()}")
    if len(off) > MAX_FILE_ROBOTS:
        raise FormationError(name, f"{path}: more than {MAX_FILE_ROBOTS} robots")
    if edges.size and (edges.max() > MAX_INDEX or edges.min() < -MAX_INDEX):
        k = int(np.argmax(np.any((edges > MAX_INDEX) | (edges < -MAX_INDEX), axis=1)))
        raise FormationError(name, f"{path}: edge {k} {edges[k].tolist()} names a robot that "
                             f"does not exist (robots are 0 .. {len(off) - 1})")
    return off, edges.astype(np.int64)


def _read_csv(raw: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, links) of a CSV formation file's bytes: UTF-8 (a byte-order
    mark dropped), ``robot,x,y`` and ``edge,i,j`` lines, blank lines and #
    comments skipped; FormationError naming the line of anything else."""
    name = "formation.path"
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise FormationError(name, f"{path}: not a text (UTF-8) file: byte {e.start}; a formation "
                             "file is CSV (robot,x,y and edge,i,j lines) or .npz") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark (spreadsheets write one)
    robots: list[tuple[float, float]] = []
    links: list[tuple[int, int]] = []
    for no, row in enumerate(text.splitlines(), 1):
        row = row.strip()
        if not row or row.startswith("#"):
            continue
        cells = [c.strip() for c in row.split(",")]
        where = f"{path} line {no}"
        if len(cells) == 3 and cells[0] == "robot":
            robots.append(_csv_robot(cells, row, where))
            if len(robots) > MAX_FILE_ROBOTS:
                raise FormationError(name, f"{path}: more than {MAX_FILE_ROBOTS} robots")
        elif len(cells) == 3 and cells[0] == "edge":
            links.append(_csv_edge(cells, row, where))
            if len(links) > MAX_FILE_EDGES:
                raise FormationError(name, f"{path}: more than {MAX_FILE_EDGES} edges")
        else:
            raise FormationError(name, f"{where}: expected 'robot,x,y' or 'edge,i,j', got "
                                 f"{row[:60]!r}")
    return np.array(robots, dtype=float).reshape(-1, 2), np.array(links, dtype=np.int64).reshape(-1, 2)


def _csv_robot(cells: list[str], row: str, where: str) -> tuple[float, float]:
    """The offset (x, y) of a ``robot,x,y`` line: two finite numbers."""
    name = "formation.path"
    try:
        x, y = float(cells[1]), float(cells[2])
    except ValueError:
        raise FormationError(name, f"{where}: 'robot,x,y' needs two numbers, got "
                             f"{row[:60]!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise FormationError(name, f"{where}: the offset must be finite, got {row[:60]!r}")
    return x, y


def _csv_edge(cells: list[str], row: str, where: str) -> tuple[int, int]:
    """The robots (i, j) of an ``edge,i,j`` line: two integers within +-MAX_INDEX."""
    name = "formation.path"
    try:
        i, j = int(cells[1]), int(cells[2])
    except ValueError:
        raise FormationError(name, f"{where}: 'edge,i,j' needs two robot indices "
                             f"(integers), got {row[:60]!r}") from None
    if max(abs(i), abs(j)) > MAX_INDEX:
        raise FormationError(name, f"{where}: edge ({i}, {j}) names a robot that does not "
                             f"exist (at most {MAX_FILE_ROBOTS} robots)")
    return i, j


def check_graph(ref: np.ndarray, links: np.ndarray, spacing: float, where: str) -> None:
    """The rules every formation file obeys, or FormationError(where, rule):
    at least two robots and one edge, edges between existing robots, no
    self-loop or repeated edge, no two robots at the same place, connected."""
    n = len(ref)
    if n == 0:
        raise FormationError(where, "the formation has no robots")
    if len(links) == 0:
        raise FormationError(where, f"the formation has no edges ({n} robots): every robot needs "
                             "a neighbour to keep the formation")
    bad = np.nonzero((links < 0) | (links >= n))[0]
    if len(bad):
        i, j = links[bad[0]]
        raise FormationError(where, f"edge {bad[0]} ({i}, {j}) names a robot that does not exist "
                             f"(robots are 0 .. {n - 1})")
    loop = np.nonzero(links[:, 0] == links[:, 1])[0]
    if len(loop):
        raise FormationError(where, f"edge {loop[0]} links robot {links[loop[0], 0]} to itself")
    key = np.sort(links, axis=1)
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        k = int(np.nonzero(counts > 1)[0][0])
        i, j = key[first[k]]
        raise FormationError(where, f"the edge between robots {i} and {j} is given twice (an edge "
                             "links both robots both ways)")
    order = np.lexsort((ref[:, 1], ref[:, 0]))
    step = np.hypot(*np.diff(ref[order], axis=0).T) if n > 1 else np.zeros(0)
    same = np.nonzero(step <= SAME_PLACE * spacing)[0]
    if len(same):
        i, j = sorted((int(order[same[0]]), int(order[same[0] + 1])))
        raise FormationError(where, f"robots {i} and {j} have the same offset "
                             f"({ref[i, 0]:g}, {ref[i, 1]:g}): duplicate robots")
    seen = np.zeros(n, dtype=bool)
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, j in links.tolist():
        adj[i].append(j)
        adj[j].append(i)
    stack = [0]
    seen[0] = True
    while stack:
        for j in adj[stack.pop()]:
            if not seen[j]:
                seen[j] = True
                stack.append(j)
    if not seen.all():
        k = int(np.nonzero(~seen)[0][0])
        raise FormationError(where, f"the graph is not connected: robot {k} cannot be reached "
                             f"from robot 0 along the edges ({int(seen.sum())} of {n} robots "
                             "can); a formation is one connected graph")


def from_file(path: str | Path, spacing: float, head_x: float, center_y: float) -> Graph:
    """The formation of a file (read_formation_file), its offsets placed from
    (head_x, center_y), checked by check_graph."""
    off, links = read_formation_file(path)
    check_graph(off, links, spacing, "formation.path")
    ref = np.empty_like(off)
    ref[:, 0] = head_x + off[:, 0]
    ref[:, 1] = center_y + off[:, 1]
    g = Graph("file", spacing, ref, links)
    g.file_offsets = off
    return g

"""Grid searches over points and line pieces in a local metric frame, in numpy.

What build-graph needs from a spatial index, without scipy (whose import alone costs
the command more than reading the file): point pairs closer than a radius, pairs of
pieces whose bounding boxes overlap, the connected components of an edge list, and
the nearest line piece to a point. Each answer is exact; ties between pieces at the
same distance are broken by a stated rule (:class:`PieceIndex`). The brute-force
checks are in ``tests/pipeline/test_spatial.py``.

>>> pts = np.array([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [3.0, 0.9]])
>>> close_pairs(pts, 1.0).tolist()
[[0, 1], [2, 3]]
>>> components(4, np.array([0]), np.array([2]))[1].tolist()
[0, 1, 0, 2]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipeline import geo

_WIDE = 1 << 24  # cell keys x * _WIDE + y: room for 16 million cells a side
_OFFSETS = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))  # half the 3 x 3 cells: each pair once


def _cells(points: NDArray, size: float) -> tuple[NDArray, int]:
    """Cell key of each point on a grid of ``size`` metres, and the key step of one x cell.

    Keys are ``x cell * width + y cell`` with a free cell on every side, so the key of a
    neighbour cell is ``key + dx * width + dy`` for ``dx, dy`` in -1..1.
    """
    cell = np.floor(points / size).astype(np.int64)
    cell -= cell.min(axis=0) - 1
    width = int(cell[:, 1].max()) + 2
    return cell[:, 0] * width + cell[:, 1], width


def _ranges(sorted_keys: NDArray, keys: NDArray) -> tuple[NDArray, NDArray]:
    """Start and length of the run of each of ``keys`` in ``sorted_keys``."""
    lo = np.searchsorted(sorted_keys, keys, side="left")
    return lo, np.searchsorted(sorted_keys, keys, side="right") - lo


def _expand(lo: NDArray, count: NDArray) -> tuple[NDArray, NDArray]:
    """For runs ``[lo, lo + count)``: the run of each element and the element's position."""
    owner = np.repeat(np.arange(len(lo)), count)
    first = np.cumsum(count) - count
    return owner, lo[owner] + np.arange(len(owner)) - first[owner]


def close_pairs(points: NDArray, r: float) -> NDArray[np.int64]:
    """Pairs ``(i, j)``, ``i < j``, of rows of ``points`` no farther apart than ``r``.

    The distance test is ``dx**2 + dy**2 <= r**2``; pairs come sorted by ``(i, j)``.
    """
    if len(points) < 2:
        return np.zeros((0, 2), np.int64)
    key, width = _cells(points, max(float(r), 1.0))
    order = np.argsort(key, kind="stable")
    skey = key[order]
    found = []
    for dx, dy in _OFFSETS:
        lo, count = _ranges(skey, skey + dx * width + dy)
        if dx == dy == 0:  # the same cell: only the points after this one
            start = np.arange(len(skey)) + 1
            count, lo = lo + count - start, start
        i, j = _expand(lo, count)
        found.append(np.column_stack([order[i], order[j]]))
    pairs = np.concatenate(found)
    gap = points[pairs[:, 0]] - points[pairs[:, 1]]
    pairs = pairs[gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1] <= r * r]
    pairs.sort(axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def components(n: int, a: NDArray, b: NDArray) -> tuple[int, NDArray[np.int64]]:
    """Connected components of ``n`` nodes and the undirected edges ``a[k] - b[k]``.

    Returns the number of components and each node's label; labels are numbered in
    the order of each component's smallest node (as scipy's ``connected_components``).
    """
    parent = np.arange(n, dtype=np.int64)
    a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
    while True:
        ra, rb = parent[a], parent[b]
        apart = ra != rb
        if not apart.any():
            break
        lo, hi = np.minimum(ra[apart], rb[apart]), np.maximum(ra[apart], rb[apart])
        np.minimum.at(parent, hi, lo)  # hook the larger root under the smaller
        while True:  # pointer jumping: every node straight to its root
            up = parent[parent]
            if np.array_equal(up, parent):
                break
            parent = up
    roots, label = np.unique(parent, return_inverse=True)
    return len(roots), label.astype(np.int64)


def box_pairs(a: NDArray, b: NDArray, size: float) -> NDArray[np.int64]:
    """Pairs ``(i, j)``, ``i < j``, of pieces ``a -> b`` whose bounding boxes overlap.

    Each piece is entered in every grid cell (``size`` metres) its box covers; pairs
    sharing a cell are kept where the boxes overlap. Sorted by ``(i, j)``.
    """
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    origin = lo.min(axis=0) if len(a) else np.zeros(2)
    c0 = np.floor((lo - origin) / size).astype(np.int64)
    c1 = np.floor((hi - origin) / size).astype(np.int64)
    nx, ny = c1[:, 0] - c0[:, 0] + 1, c1[:, 1] - c0[:, 1] + 1
    piece, k = _expand(np.zeros(len(a), np.int64), nx * ny)
    width = int(c1[:, 1].max()) + 1 if len(a) else 1
    cell = (c0[piece, 0] + k // ny[piece]) * width + c0[piece, 1] + k % ny[piece]
    order = np.lexsort((piece, cell))
    cell, piece = cell[order], piece[order]
    end = np.searchsorted(cell, cell, side="right")
    start = np.arange(len(cell)) + 1
    i, j = _expand(start, end - start)
    first, second = piece[i], piece[j]
    overlap = ((lo[first] <= hi[second]) & (lo[second] <= hi[first])).all(axis=1)
    key = np.unique(first[overlap] * len(a) + second[overlap])
    return np.column_stack([key // len(a), key % len(a)])


class PieceIndex:
    """Nearest line piece ``a[k] -> b[k]`` to query points, within ``max_m``.

    A piece is a candidate for a point when one of its samples (every ``step_m``) lies
    in the grid cells around the point; the cells grow only for the points not settled
    yet, and a point is settled when every nearer piece must have been a candidate, so
    the answer is exact. Ties (the same distance to the last bit: pieces meeting at the
    nearest vertex, or two ways drawn over the same nodes) go to a ``forward`` piece
    first, then to the lowest piece index.
    """

    def __init__(self, a: NDArray, b: NDArray, forward: NDArray[np.bool_], step_m: float,
                 max_m: float):
        self.a, self.b, self.forward, self.max_m = a, b, forward, max_m
        self.half = step_m / 2  # every point of a piece is this close to one of its samples
        self.samples, self.sample_piece = geo.densify(a, b, step_m)
        self.origin = self.samples.min(axis=0) - 1.0 if len(a) else np.zeros(2)
        self.sizes = []  # cells of 4, 16, 64... steps, the last one max_m + half
        size = 4 * step_m
        while size < max_m + self.half:
            self.sizes.append(size)
            size *= 4
        self.sizes.append(max_m + self.half)
        self._grids: dict[float, tuple[NDArray, NDArray]] = {}

    def _grid(self, size: float) -> tuple[NDArray, NDArray]:
        """``(cell key, piece)`` of the samples on a grid of ``size`` metres, by key.

        A piece's next sample mostly falls in the same cell: only the samples that enter
        a new cell are kept (a piece that comes back to a cell is listed twice: harmless).
        """
        if size not in self._grids:
            cell = np.floor((self.samples - self.origin) / size).astype(np.int64) + 1
            key = cell[:, 0] * _WIDE + cell[:, 1]
            enter = np.r_[True, (key[1:] != key[:-1])
                          | (self.sample_piece[1:] != self.sample_piece[:-1])]
            key, piece = key[enter], self.sample_piece[enter]
            order = np.argsort(key, kind="stable")
            self._grids[size] = (key[order], piece[order])
        return self._grids[size]

    def nearest(self, xy: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """``(piece, t, distance)`` per row of ``xy``: the fraction ``t`` along the piece
        of its nearest point and the distance; inf distance (piece 0, t 0) where no piece
        is within ``max_m``."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        piece, t_best = np.zeros(len(xy), np.int64), np.zeros(len(xy))
        d_best = np.full(len(xy), np.inf)
        todo = np.arange(len(xy)) if len(self.a) else np.zeros(0, np.int64)
        for n, size in enumerate(self.sizes):
            if not len(todo):
                break
            last = n == len(self.sizes) - 1
            q, e = self._candidates(xy[todo], size)
            t, d = geo.project_on_segments(xy[todo][q], self.a[e], self.b[e])
            first = self._first(q, e, d, len(todo))
            found = first >= 0
            sure = found.copy()
            sure[found] = d[first[found]] <= (self.max_m if last else size - self.half - 1e-6)
            rows, first = todo[sure], first[sure]
            piece[rows], t_best[rows], d_best[rows] = e[first], t[first], d[first]
            todo = todo[~sure]
        return piece, t_best, d_best

    def _first(self, q: NDArray, e: NDArray, d: NDArray, n: int) -> NDArray:
        """Per query row, the candidate (index into ``q``) that wins; -1 where none."""
        nearest = np.full(n, np.inf)
        np.minimum.at(nearest, q, d)
        tie = np.flatnonzero(d == nearest[q])
        rank = np.where(self.forward[e[tie]], 0, len(self.a)) + e[tie]  # the tie rule
        best = np.full(n, 2 * len(self.a) + 1)
        np.minimum.at(best, q[tie], rank)
        first = np.full(n, -1)
        winner = tie[rank == best[q[tie]]]
        first[q[winner]] = winner  # repeated (row, piece) pairs: any copy will do
        return first

    def _candidates(self, xy: NDArray, size: float) -> tuple[NDArray, NDArray]:
        """(query row, piece) pairs: pieces with a sample in the 3 x 3 cells around a row."""
        skey, spiece = self._grid(size)
        cell = np.floor((xy - self.origin) / size).astype(np.int64) + 1
        qkey = cell[:, 0] * _WIDE + cell[:, 1]
        found = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                q, pos = _expand(*_ranges(skey, qkey + dx * _WIDE + dy))
                found.append(q * (len(self.a) + 1) + spiece[pos])
        pairs = np.concatenate(found)  # a (row, piece) pair may repeat: harmless
        return pairs // (len(self.a) + 1), pairs % (len(self.a) + 1)

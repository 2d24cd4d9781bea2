"""pipeline.spatial's grid searches against brute force over every pair (written apart).

The checks below loop over all pairs in plain Python/numpy broadcasting; they share
nothing with the grid code but ``geo.project_on_segments`` (the distance rule itself).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import geo, spatial


def _cloud(seed: int, n: int, span: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    points = rng.uniform(0, span, size=(n, 2))
    points[: n // 4] = np.round(points[: n // 4])  # repeated and grid-aligned points
    return points


@pytest.mark.parametrize(("seed", "r"), [(0, 1.0), (1, 3.0), (2, 0.0), (3, 0.05)])
def test_close_pairs_are_every_pair_within_r(seed: int, r: float) -> None:
    points = _cloud(seed, 300, 40.0)
    gap = points[:, None, :] - points[None, :, :]
    near = gap[..., 0] ** 2 + gap[..., 1] ** 2 <= r * r
    expected = [[i, j] for i in range(len(points)) for j in range(i + 1, len(points))
                if near[i, j]]
    assert spatial.close_pairs(points, r).tolist() == expected
    assert len(expected) > 0


def test_components_match_a_search_by_hand() -> None:
    rng = np.random.default_rng(5)
    n = 200
    a, b = rng.integers(0, n, 150), rng.integers(0, n, 150)
    label = [-1] * n
    count = 0
    for start in range(n):  # depth-first search, labels in order of the smallest node
        if label[start] >= 0:
            continue
        stack, label[start] = [start], count
        while stack:
            u = stack.pop()
            for x, y in zip(a.tolist(), b.tolist(), strict=True):
                for v in ((y,) if x == u else ()) + ((x,) if y == u else ()):
                    if label[v] < 0:
                        label[v] = count
                        stack.append(v)
        count += 1
    found, labels = spatial.components(n, a, b)
    assert found == count and labels.tolist() == label


def test_box_pairs_are_every_pair_of_overlapping_boxes() -> None:
    rng = np.random.default_rng(7)
    a = rng.uniform(0, 500, size=(150, 2))
    b = a + rng.normal(0, 30, size=(150, 2))
    b[:5] = a[:5] + np.array([[400, 10], [10, -300], [250, 250], [-200, 0], [0, 0]])  # long
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    expected = [[i, j] for i in range(150) for j in range(i + 1, 150)
                if (lo[i] <= hi[j]).all() and (lo[j] <= hi[i]).all()]
    assert spatial.box_pairs(a, b, 40.0).tolist() == expected


def test_nearest_piece_is_the_brute_force_nearest_with_the_tie_rule() -> None:
    rng = np.random.default_rng(11)
    a = np.round(rng.uniform(0, 800, size=(120, 2)))
    b = a + np.round(rng.normal(0, 40, size=(120, 2)))
    a[60:70], b[60:70] = b[50:60], a[50:60]  # reversed duplicates: exact ties
    a[70:80], b[70:80] = a[40:50], b[40:50]  # duplicates drawn the same way
    forward = rng.random(120) < 0.5
    queries = np.concatenate([rng.uniform(-100, 900, size=(300, 2)),
                              (a[40:60] + b[40:60]) / 2, a[:10]])
    max_m = 120.0
    index = spatial.PieceIndex(a, b, forward, 10.0, max_m)
    piece, t, dist = index.nearest(queries)
    settled = 0
    for k, q in enumerate(queries):
        tq, dq = geo.project_on_segments(q, a, b)
        if dq.min() > max_m:
            assert dist[k] == np.inf
            continue
        ties = np.flatnonzero(dq == dq.min())
        winner = min(ties.tolist(), key=lambda e: (not forward[e], e))
        assert (piece[k], t[k], dist[k]) == (winner, tq[winner], dq[winner])
        settled += 1
    assert settled > 250

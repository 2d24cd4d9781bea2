"""Tiny hand-made graphs in a local metric frame, for hand-checked tests.

Coordinates are metres east (x) and north (y) of a reference point; lat/lon
are derived so tables look like real annotate-segments output.

>>> net = make_network({1: (0, 0), 2: (0, 100)}, [(1, 2)])
>>> float(net.length_m[0]), float(net.bearing_start_deg[0])
(100.0, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.network import Network

LAT0, LON0 = 48.72, 2.37
M_PER_DEG_LAT = 111_320.0

# Nodes 1 (O), 2 (J), 3 (T), 4 (K), 5 (M): the direct way O-J-T turns 135 deg at J; the legal
# way goes round K and M (90 deg each).
DETOUR = {1: (0, 0), 2: (0, 100), 3: (60, 40), 4: (100, 100), 5: (100, 40)}
DETOUR_SEGS = [(1, 2), (2, 3), (2, 4), (4, 5), (5, 3)]


def _latlon(x: float, y: float) -> tuple[float, float]:
    lat = LAT0 + y / M_PER_DEG_LAT
    lon = LON0 + x / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))
    return lat, lon


def _bearing(p: tuple[float, float], q: tuple[float, float]) -> float:
    return math.degrees(math.atan2(q[0] - p[0], q[1] - p[1])) % 360.0


def segment_rows(nodes: Mapping[int, tuple[float, float]],
                 segments: Sequence[tuple], *, oneway: Sequence[int] = ()) -> list[dict]:
    """Rows of a segments table; each segment is ``(u, v)`` or ``(u, v, [via points])``."""
    rows = []
    for k, seg in enumerate(segments):
        u, v = seg[0], seg[1]
        via = list(seg[2]) if len(seg) > 2 else []
        pts = [nodes[u], *via, nodes[v]]
        headings = [_bearing(p, q) for p, q in zip(pts, pts[1:], strict=False)]
        turns = [abs((b - a + 180.0) % 360.0 - 180.0)
                 for a, b in zip(headings, headings[1:], strict=False)]
        length = sum(math.dist(p, q) for p, q in zip(pts, pts[1:], strict=False))
        rows.append({
            "segment_id": k, "u": u, "v": v, "length_m": length,
            "bearing_start_deg": headings[0], "bearing_end_deg": headings[-1],
            "curvature_deg": float(sum(turns)), "aeroway": "taxiway", "ref": f"T{k}",
            "name": None, "speed_limit_kt": 30.0, "turning": sum(turns) > 30.0,
            "oneway": k in oneway, "way_id": 1000 + k,
            "geometry": [list(_latlon(*p))[::-1] for p in pts],
        })
    return rows


def make_frames(nodes: Mapping[int, tuple[float, float]], segments: Sequence[tuple],
                *, oneway: Sequence[int] = ()) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Nodes and segments tables in the annotate-segments format."""
    node_rows = []
    for node_id, (x, y) in nodes.items():
        lat, lon = _latlon(x, y)
        node_rows.append({"node_id": np.int64(node_id), "lat": lat, "lon": lon,
                          "kind": "junction", "ref": None, "holding_type": None, "name": None})
    return pd.DataFrame(node_rows), pd.DataFrame(segment_rows(nodes, segments, oneway=oneway))


def make_network(nodes: Mapping[int, tuple[float, float]], segments: Sequence[tuple],
                 *, oneway: Sequence[int] = ()) -> Network:
    """A :class:`Network` from metric coordinates and ``(u, v[, via])`` segments."""
    return Network.from_frames(*make_frames(nodes, segments, oneway=oneway))

"""Geometric conflict zones of a graph: where two aircraft can come within separation (DESIGN §8).

Two aircraft are in conflict when they are closer than ``separation_m`` in
straight-line distance, wherever they are on the movement area. The zones
say where that can happen, once per graph:

- every segment polyline (in the local metric projection of
  :class:`~pipeline.traffic.trajectory.Polylines`) is cut into straight
  *pieces* of at most ``piece_m`` metres (each polyline edge on its own, so a
  piece never bends);
- two pieces are *close* when the exact minimum distance between them is
  below ``separation_m`` (candidates from a ``cKDTree`` on the midpoints,
  then the segment-to-segment distance); a piece is close to itself;
- a *zone* is a connected set of close piece pairs of one pair of segments,
  reported as the pair of along-track intervals it spans (``a0_m..a1_m`` on
  ``segment_a``, ``b0_m..b1_m`` on ``segment_b``, metres from each segment's
  ``u`` along its polyline). Its ``kind`` is ``same`` (one segment),
  ``adjacent`` (the segments share a node), ``crossing`` (the polylines cross
  without a shared node) or ``near`` (parallel or nearby taxiways).

The close-piece lists are what the detector
(:mod:`pipeline.traffic.separation`) and the planners use; the zone table is
their summary (counts, figures, QGIS). Besides the zones:

- *intersection zones*: for every junction of degree >= 3, the along-track
  interval of each segment within ``separation_m`` of the junction point;
- *runway strips*: runway segments (``aeroway=runway``) and everything
  within ``strip_half_width_m`` of a runway centreline;
- *waiting rules* (:func:`waiting_allowed`): where an aircraft may stop.

Zones depend on the geometry and ``separation_m`` only; :func:`zones_for`
caches them per graph fingerprint in memory.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.cost_model import StateGraph
from pipeline.errors import ConfigError
from pipeline.geo import project_on_segments, segment_intersections
from pipeline.traffic.trajectory import Polylines

log = logging.getLogger(__name__)

ZONE_KINDS = ("same", "adjacent", "crossing", "near")
HOLDING_KINDS = ("holding_position",)
DEFAULT_PIECE_M = 10.0
DEFAULT_STRIP_HALF_WIDTH_M = 75.0


@dataclass(frozen=True)
class ConflictZones:
    """Pieces, close piece pairs, zones, intersection zones and runway strips of one graph.

    Attributes
    ----------
    graph : StateGraph
    separation_m, piece_m, strip_half_width_m : float
    lines : Polylines
        The segment polylines in local metres.
    piece_segment : int64 [P]
        Segment of each piece; the pieces of segment ``k`` are
        ``seg_piece_ptr[k]:seg_piece_ptr[k + 1]``, ordered from ``u``.
    piece_s0, piece_s1 : float64 [P]
        Along-track metres of each piece's ends from its segment's ``u`` (polyline length).
    piece_p0, piece_p1 : float64 [P, 2]
        Local x, y of the piece's ends.
    piece_edge : int64 [P]
        Polyline edge each piece lies on, named by the index (in ``lines.xy``) of the
        edge's first point (u side).
    close_ptr, close_idx : int64 [P + 1], [C]
        CSR: the pieces closer than ``separation_m`` to piece ``i`` (itself included)
        are ``close_idx[close_ptr[i]:close_ptr[i + 1]]``, sorted.
    zones : DataFrame
        One row per zone: ``zone, segment_a, a0_m, a1_m, segment_b, b0_m, b1_m, kind,
        min_distance_m`` (``segment_a <= segment_b``).
    node_zones : DataFrame
        ``node`` (dense index), ``node_id``, ``segment``, ``s0_m``, ``s1_m``: the stretch of
        each segment within ``separation_m`` of a junction of degree >= 3.
    intersection : bool [N]
        Junction of degree >= 3.
    runway_segment : bool [S]
    piece_in_strip : bool [P]
        The piece comes within ``strip_half_width_m`` of a runway centreline.
    node_on_runway, node_in_strip : bool [N]
        Incident to a runway segment; within ``strip_half_width_m`` of a runway centreline.
    node_clear : bool [N]
        No piece of a segment not incident to the node is within ``separation_m`` of it.
    edge_close_ptr, edge_close_idx : int64 [len(lines.xy) + 1], [E]
        CSR over polyline edges (named by their first point): the edges holding a piece
        close to a piece of this edge (what the detector joins on).
    """

    graph: StateGraph
    separation_m: float
    piece_m: float
    strip_half_width_m: float
    lines: Polylines
    piece_segment: np.ndarray
    piece_s0: np.ndarray
    piece_s1: np.ndarray
    piece_p0: np.ndarray
    piece_p1: np.ndarray
    piece_edge: np.ndarray
    seg_piece_ptr: np.ndarray
    close_ptr: np.ndarray
    close_idx: np.ndarray
    zones: pd.DataFrame
    node_zones: pd.DataFrame
    intersection: np.ndarray
    runway_segment: np.ndarray
    piece_in_strip: np.ndarray
    node_on_runway: np.ndarray
    node_in_strip: np.ndarray
    node_clear: np.ndarray
    edge_close_ptr: np.ndarray
    edge_close_idx: np.ndarray

    @classmethod
    def build(cls, graph: StateGraph, separation_m: float = 60.0, *,
              piece_m: float = DEFAULT_PIECE_M,
              strip_half_width_m: float = DEFAULT_STRIP_HALF_WIDTH_M) -> ConflictZones:
        """Compute the zones of a graph (vectorised; LFPO about 1 s, LFPG 4-12 s here).

        Parameters
        ----------
        graph
            The state graph (its network's ``geometry`` column, else straight segments).
        separation_m
            Straight-line separation (``simulate.separation_m``).
        piece_m
            Longest piece; the zone intervals are exact to about one piece.
        strip_half_width_m
            Half-width of the runway strip, from the centreline.

        Raises
        ------
        ConfigError
            A non-positive separation or piece length, or a negative strip half-width.
        """
        if separation_m <= 0 or piece_m <= 0 or strip_half_width_m < 0:
            raise ConfigError("separation_m and piece_m must be > 0 and strip_half_width_m "
                              f">= 0 (got {separation_m}, {piece_m}, {strip_half_width_m}); "
                              "fix simulate.separation_m / zones.*.")
        lines = Polylines.of(graph)
        seg, s0, s1, p0, p1, edge, ptr = _pieces(lines, graph.net.n_segments, piece_m)
        close_i, close_j, dist = _close_pairs(p0, p1, separation_m, piece_m)
        n = len(seg)
        order = np.lexsort((close_j, close_i))
        close_i, close_j, dist = close_i[order], close_j[order], dist[order]
        close_ptr = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(close_i, minlength=n), out=close_ptr[1:])
        net = graph.net
        runway = _runway_segments(graph)
        intersection = _intersections(graph)
        node_xy = _node_xy(graph, lines)
        on_runway = np.zeros(net.n_nodes, bool)
        on_runway[net.seg_u[runway]] = True
        on_runway[net.seg_v[runway]] = True
        piece_strip, node_strip = _strips(p0, p1, seg, runway, node_xy, strip_half_width_m)
        zones = _merge_zones(graph, seg, s0, s1, ptr, close_i, close_j, dist)
        node_zones = _node_zones(graph, node_xy, intersection, seg, s0, s1, p0, p1,
                                 separation_m, piece_m)
        clear = _node_clear(graph, node_xy, seg, p0, p1, separation_m, piece_m)
        edge_ptr, edge_idx = _edge_close(edge[close_i], edge[close_j], len(lines.xy))
        out = cls(graph, float(separation_m), float(piece_m), float(strip_half_width_m), lines,
                  seg, s0, s1, p0, p1, edge, ptr, close_ptr, close_j.astype(np.int64), zones,
                  node_zones, intersection, runway, piece_strip, on_runway, node_strip, clear,
                  edge_ptr, edge_idx)
        log.info("Built %s conflict zones over %s pieces (%s close piece pairs, %s intersection "
                 "zones)", f"{len(zones):,}", f"{n:,}", f"{len(close_j):,}",
                 f"{int(intersection.sum()):,}")
        return out

    @property
    def n_pieces(self) -> int:
        return len(self.piece_segment)

    def counts(self) -> dict[str, int]:
        """Zone counts by kind, pieces, close pairs and the node/strip marks (for reports)."""
        out = {"pieces": self.n_pieces, "close_piece_pairs": int((len(self.close_idx)
                                                                  - self.n_pieces) // 2),
               "zones": len(self.zones)}
        for kind in ZONE_KINDS:
            out[f"zones_{kind}"] = int((self.zones["kind"] == kind).sum())
        out["intersections"] = int(self.intersection.sum())
        out["runway_segments"] = int(self.runway_segment.sum())
        out["nodes_in_strip"] = int(self.node_in_strip.sum())
        out["waiting_nodes"] = int(waiting_allowed(self).sum())
        return out


def _node_xy(graph: StateGraph, lines: Polylines) -> np.ndarray:
    from pipeline.geo import local_xy

    return local_xy(graph.net.lat, graph.net.lon, lines.lat0, lines.lon0)


def _pieces(lines: Polylines, n_segments: int, piece_m: float
            ) -> tuple[np.ndarray, ...]:
    """Cut every polyline edge into ``ceil(length / piece_m)`` equal straight pieces.

    Every polyline has two points or more (:meth:`Polylines.of`), so every segment
    gets a piece (a zero-length edge gives one zero-length piece).
    """
    xy, cum, offset = lines.xy, lines.cum, lines.offset
    point_seg = np.repeat(np.arange(n_segments), np.diff(offset))
    is_edge = np.ones(len(xy), bool)
    is_edge[offset[1:] - 1] = False  # the last point of a segment starts no edge
    e = np.flatnonzero(is_edge)
    a, b = xy[e], xy[e + 1]
    ca, length = cum[e], cum[e + 1] - cum[e]
    count = np.maximum(np.ceil(length / piece_m - 1e-9).astype(np.int64), 1)
    owner = np.repeat(np.arange(len(e)), count)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    f0, f1 = k / count[owner], (k + 1) / count[owner]
    p0 = a[owner] + f0[:, None] * (b - a)[owner]
    p1 = a[owner] + f1[:, None] * (b - a)[owner]
    s0 = ca[owner] + f0 * length[owner]
    s1 = ca[owner] + f1 * length[owner]
    seg = point_seg[e][owner]
    ptr = np.zeros(n_segments + 1, np.int64)
    np.cumsum(np.bincount(seg, minlength=n_segments), out=ptr[1:])
    return seg.astype(np.int64), s0, s1, p0, p1, e[owner].astype(np.int64), ptr


def _edge_close(ei: np.ndarray, ej: np.ndarray, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR of distinct close edge pairs from the close piece pairs."""
    code = np.unique(ei * n_points + ej)
    src, dst = code // n_points, code % n_points
    ptr = np.zeros(n_points + 1, np.int64)
    np.cumsum(np.bincount(src, minlength=n_points), out=ptr[1:])
    return ptr, dst.astype(np.int64)


def piece_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
                   ) -> np.ndarray:
    """Exact minimum distance between straight pieces ``p0p1`` and ``q0q1``, row by row.

    >>> d = piece_distance(np.array([[0.0, 0]]), np.array([[10.0, 0]]),
    ...                    np.array([[5.0, 3]]), np.array([[5.0, 9]]))
    >>> float(d[0])
    3.0
    """
    hit, _, _ = segment_intersections(p0, p1, q0, q1)
    _, d1 = project_on_segments(p0, q0, q1)
    _, d2 = project_on_segments(p1, q0, q1)
    _, d3 = project_on_segments(q0, p0, p1)
    _, d4 = project_on_segments(q1, p0, p1)
    return np.where(hit, 0.0, np.minimum(np.minimum(d1, d2), np.minimum(d3, d4)))


def _close_pairs(p0: np.ndarray, p1: np.ndarray, sep: float, piece_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Symmetric list of piece pairs closer than ``sep`` (self pairs included)."""
    mid = 0.5 * (p0 + p1)
    half = 0.5 * np.hypot(*(p1 - p0).T)
    tree = cKDTree(mid)
    pairs = tree.query_pairs(sep + 2 * float(half.max(initial=0.0)) + 1e-6,
                             output_type="ndarray")
    i, j = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    gap = np.hypot(*(mid[i] - mid[j]).T) - half[i] - half[j]
    keep = gap < sep  # midpoint bound first: most far candidates go without the exact test
    i, j = i[keep], j[keep]
    d = piece_distance(p0[i], p1[i], p0[j], p1[j])
    keep = d < sep
    i, j, d = i[keep], j[keep], d[keep]
    n = len(p0)
    diag = np.arange(n, dtype=np.int64)
    return (np.concatenate([i, j, diag]), np.concatenate([j, i, diag]),
            np.concatenate([d, d, np.zeros(n)]))


def _near(points: np.ndarray, mid: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All (point i, piece j) with the piece midpoint within ``radius`` of the point."""
    if len(points) == 0 or len(mid) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    hits = cKDTree(points).sparse_distance_matrix(cKDTree(mid), radius, output_type="ndarray")
    return hits["i"].astype(np.int64), hits["j"].astype(np.int64)


def _runway_segments(graph: StateGraph) -> np.ndarray:
    seg = graph.net.segments
    if "aeroway" not in seg:
        return np.zeros(graph.net.n_segments, bool)
    return (seg["aeroway"].astype(str) == "runway").to_numpy()


def _intersections(graph: StateGraph) -> np.ndarray:
    return graph.net.degree() >= 3


def _strips(p0: np.ndarray, p1: np.ndarray, seg: np.ndarray, runway: np.ndarray,
            node_xy: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Pieces and nodes within ``half_width`` of a runway piece."""
    rw = np.flatnonzero(runway[seg])
    piece_in = np.zeros(len(seg), bool)
    node_in = np.zeros(len(node_xy), bool)
    if len(rw) == 0:
        return piece_in, node_in
    mid = 0.5 * (p0 + p1)
    half = float(0.5 * np.hypot(*(p1 - p0).T).max())
    i, j = _near(mid, mid[rw], half_width + 2 * half + 1e-6)
    d = piece_distance(p0[i], p1[i], p0[rw[j]], p1[rw[j]])
    piece_in[i[d < half_width]] = True
    piece_in[rw] = True
    v, j = _near(node_xy, mid[rw], half_width + half + 1e-6)
    _, d = project_on_segments(node_xy[v], p0[rw[j]], p1[rw[j]])
    node_in[v[d < half_width]] = True
    return piece_in, node_in


def _merge_zones(graph: StateGraph, seg: np.ndarray, s0: np.ndarray, s1: np.ndarray,
                 ptr: np.ndarray, ci: np.ndarray, cj: np.ndarray, dist: np.ndarray
                 ) -> pd.DataFrame:
    """Connected groups (8-neighbourhood of piece ranks) of close pairs, per segment pair."""
    keep = seg[ci] < seg[cj]
    keep |= (seg[ci] == seg[cj]) & (ci <= cj)
    i, j, d = ci[keep], cj[keep], dist[keep]
    ka, kb = seg[i], seg[j]
    ra, rb = i - ptr[ka], j - ptr[kb]
    width = int(np.diff(ptr).max(initial=1)) + 2
    n_seg = graph.net.n_segments
    key = ((ka * n_seg + kb) * width + (ra + 1)) * width + (rb + 1)
    order = np.argsort(key)
    sorted_key = key[order]
    rows, cols = [], []
    for da, db in ((0, 1), (1, -1), (1, 0), (1, 1)):  # half the 8-neighbourhood: undirected
        probe = key + da * width + db
        at = np.minimum(np.searchsorted(sorted_key, probe), len(sorted_key) - 1)
        hit = sorted_key[at] == probe
        rows.append(np.flatnonzero(hit))
        cols.append(order[at[hit]])
    r, c = np.concatenate(rows), np.concatenate(cols)
    m = len(i)
    _, label = connected_components(coo_matrix((np.ones(len(r)), (r, c)), shape=(m, m)),
                                    directed=False)
    frame = pd.DataFrame({"label": label, "segment_a": ka, "segment_b": kb,
                          "a0_m": s0[i], "a1_m": s1[i], "b0_m": s0[j], "b1_m": s1[j],
                          "d": d})
    agg = frame.groupby("label", sort=False).agg(
        segment_a=("segment_a", "first"), a0_m=("a0_m", "min"), a1_m=("a1_m", "max"),
        segment_b=("segment_b", "first"), b0_m=("b0_m", "min"), b1_m=("b1_m", "max"),
        min_distance_m=("d", "min"))
    agg = agg.sort_values(["segment_a", "segment_b", "a0_m", "b0_m"]).reset_index(drop=True)
    agg.insert(0, "zone", np.arange(len(agg), dtype=np.int64))
    agg["kind"] = _zone_kinds(graph, agg)
    return agg[["zone", "segment_a", "a0_m", "a1_m", "segment_b", "b0_m", "b1_m", "kind",
                "min_distance_m"]]


def _zone_kinds(graph: StateGraph, zones: pd.DataFrame) -> np.ndarray:
    net = graph.net
    a, b = zones["segment_a"].to_numpy(), zones["segment_b"].to_numpy()
    shared = ((net.seg_u[a] == net.seg_u[b]) | (net.seg_u[a] == net.seg_v[b])
              | (net.seg_v[a] == net.seg_u[b]) | (net.seg_v[a] == net.seg_v[b]))
    crossing = zones["min_distance_m"].to_numpy() <= 1e-9
    return np.where(a == b, "same", np.where(shared, "adjacent",
                                             np.where(crossing, "crossing", "near")))


def _node_zones(graph: StateGraph, node_xy: np.ndarray, intersection: np.ndarray,
                seg: np.ndarray, s0: np.ndarray, s1: np.ndarray, p0: np.ndarray,
                p1: np.ndarray, sep: float, piece_m: float) -> pd.DataFrame:
    """Stretch of every segment within ``sep`` of each junction of degree >= 3."""
    nodes = np.flatnonzero(intersection)
    k, p = _near(node_xy[nodes], 0.5 * (p0 + p1), sep + piece_m)
    _, d = project_on_segments(node_xy[nodes[k]], p0[p], p1[p])
    v, p = nodes[k[d < sep]], p[d < sep]
    frame = pd.DataFrame({"node": v, "segment": seg[p], "s0_m": s0[p], "s1_m": s1[p]})
    out = frame.groupby(["node", "segment"], as_index=False).agg(
        s0_m=("s0_m", "min"), s1_m=("s1_m", "max"))
    out.insert(1, "node_id", graph.net.node_ids[out["node"].to_numpy(np.int64)])
    return out


def _node_clear(graph: StateGraph, node_xy: np.ndarray, seg: np.ndarray, p0: np.ndarray,
                p1: np.ndarray, sep: float, piece_m: float) -> np.ndarray:
    """Whether no piece of a segment not incident to the node is within ``sep`` of it."""
    net = graph.net
    v, p = _near(node_xy, 0.5 * (p0 + p1), sep + piece_m)
    other = (net.seg_u[seg[p]] != v) & (net.seg_v[seg[p]] != v)
    v, p = v[other], p[other]
    _, d = project_on_segments(node_xy[v], p0[p], p1[p])
    clear = np.ones(net.n_nodes, bool)
    clear[v[d < sep]] = False
    return clear


def waiting_allowed(zones: ConflictZones, nodes: np.ndarray | None = None) -> np.ndarray:
    """Where an aircraft may stop and wait, per dense node (DESIGN §8).

    - holding positions;
    - any other node (a stand or gate passed on the way included: those are
      waited at before pushback only, as a gate delay) outside the runway strips
      (``strip_half_width_m``) and clear of every other segment (no piece of a
      segment not incident to the node within ``separation_m``);
    - but never at a junction of degree >= 3 (inside an intersection: within
      0 m of three segments), a stand on a taxilane included, and never on a
      runway (a node of a runway segment).

    A gate delay (before the aircraft appears, off the movement area) needs
    none of this: the planners always allow it.

    Parameters
    ----------
    nodes
        Dense node indices to answer for (default: every node).

    Returns
    -------
    bool array, one per node asked.
    """
    net = zones.graph.net
    kind = (net.nodes["kind"].astype(str).to_numpy() if "kind" in net.nodes
            else np.full(net.n_nodes, "junction"))
    named = np.isin(kind, HOLDING_KINDS)
    clear_taxiway = ~zones.node_in_strip & zones.node_clear
    allowed = (named | clear_taxiway) & ~zones.intersection & ~zones.node_on_runway
    return allowed if nodes is None else allowed[np.asarray(nodes, np.int64)]


def wait_at_head(zones: ConflictZones) -> np.ndarray:
    """Per state: may an aircraft that drove it wait at its head node (bool [2S])."""
    return waiting_allowed(zones)[zones.graph.head]


def graph_key(graph: StateGraph) -> str:
    """Fingerprint of what the zones depend on: node coordinates, ends and polylines."""
    digest = hashlib.sha256()
    net = graph.net
    for array in (net.lat, net.lon, net.seg_u, net.seg_v):
        digest.update(np.ascontiguousarray(array).tobytes())
    if "geometry" in net.segments:
        for g in net.segments["geometry"]:
            digest.update(np.asarray([list(p) for p in g], float).tobytes())
    if "aeroway" in net.segments:
        digest.update("|".join(net.segments["aeroway"].astype(str)).encode())
    return digest.hexdigest()


_CACHE: dict[tuple, ConflictZones] = {}


def zones_for(graph: StateGraph, separation_m: float = 60.0, *,
              piece_m: float = DEFAULT_PIECE_M,
              strip_half_width_m: float = DEFAULT_STRIP_HALF_WIDTH_M) -> ConflictZones:
    """:meth:`ConflictZones.build`, cached in memory per graph fingerprint and parameters."""
    key = (graph_key(graph), float(separation_m), float(piece_m), float(strip_half_width_m))
    if key not in _CACHE:
        _CACHE[key] = ConflictZones.build(graph, separation_m, piece_m=piece_m,
                                          strip_half_width_m=strip_half_width_m)
    cached = _CACHE[key]
    if cached.graph is not graph:  # same geometry, another StateGraph object
        from dataclasses import replace

        cached = replace(cached, graph=graph)
    return cached

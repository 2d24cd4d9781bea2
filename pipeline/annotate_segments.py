"""``annotate-segments``: segment attributes; its artifact is "the graph" (brief: graph contract).

Lengths, bearings and curvature are computed on the sphere from each
segment's polyline (u -> v), vectorised over all polyline pieces at once.
Pieces of zero length are skipped for bearings and curvature.
"""

from __future__ import annotations

import logging
import shutil
from json.encoder import encode_basestring_ascii
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from pipeline import build_graph as bg
from pipeline import geo
from pipeline.artifacts import Artifact, ArtifactStore, StageResult
from pipeline.config import AnnotateSegmentsConfig, Config, section_dict
from pipeline.graph_figure import render_polylines
from pipeline.progress import ProgressCallback, no_progress
from pipeline.stages import ANNOTATE_SEGMENTS, BUILD_GRAPH
from pipeline.tables import (
    is_null,
    numeric,
    read_parquet,
    to_numpy,
    value_counts,
    with_pandas_metadata,
)

if TYPE_CHECKING:
    import pandas as pd

    from pipeline.network import Network

log = logging.getLogger(__name__)

SEGMENT_COLUMNS = ["segment_id", "u", "v", "length_m", "bearing_start_deg", "bearing_end_deg",
                   "curvature_deg", "aeroway", "ref", "name", "speed_limit_kt", "turning",
                   "oneway", "way_id", "geometry"]
NODE_COLUMNS = ["node_id", "lat", "lon", "kind", "ref", "holding_type", "name", "degree",
                "snap_m", "osm_way_id"]


def polyline_arrays(geometry: pa.ChunkedArray | pa.ListArray) -> tuple[NDArray, NDArray]:
    """Flat ``(P, 2)`` ``[lon, lat]`` points and ``S + 1`` row offsets of a geometry column."""
    column = geometry.combine_chunks() if isinstance(geometry, pa.ChunkedArray) else geometry
    offsets = to_numpy(column.offsets)  # into the points (``flatten`` imports pyarrow.compute)
    pairs = to_numpy(column.values.offsets)  # into the coordinates, 2 per point
    flat = to_numpy(column.values.values)[pairs[offsets[0]]:pairs[offsets[-1]]]
    return flat.reshape(-1, 2), offsets - offsets[0]


def segment_measures(points: NDArray, offsets: NDArray) -> dict[str, NDArray]:
    """Length, start/end bearing and curvature of each polyline (u -> v).

    >>> pts = np.array([[0.0, 0.0], [0.0, 0.001], [0.001, 0.001]])  # north, then east
    >>> m = segment_measures(pts, np.array([0, 3]))
    >>> [round(float(m[k][0]), 3) for k in ("bearing_start_deg", "bearing_end_deg",
    ...                                       "curvature_deg")]
    [0.0, 90.0, 90.0]
    """
    n_seg = len(offsets) - 1
    seg = np.repeat(np.arange(n_seg), np.diff(offsets))
    inner = seg[:-1] == seg[1:]
    lon, lat = points[:, 0], points[:, 1]
    piece_seg = seg[:-1][inner]
    a, b = np.flatnonzero(inner), np.flatnonzero(inner) + 1
    piece_len = geo.haversine_m(lat[a], lon[a], lat[b], lon[b])
    length = np.bincount(piece_seg, weights=piece_len, minlength=n_seg)
    real = piece_len > 1e-6
    piece_seg, a, b = piece_seg[real], a[real], b[real]
    bearing = geo.initial_bearing_deg(lat[a], lon[a], lat[b], lon[b])
    start = np.zeros(n_seg)
    end = np.zeros(n_seg)
    # piece_seg is sorted: the first/last piece of each segment start/end its run.
    first = np.flatnonzero(np.r_[True, piece_seg[1:] != piece_seg[:-1]]) if len(a) else a
    last = np.flatnonzero(np.r_[piece_seg[1:] != piece_seg[:-1], True]) if len(a) else a
    start[piece_seg[first]] = bearing[first]
    end[piece_seg[last]] = bearing[last]
    same = piece_seg[1:] == piece_seg[:-1]
    turns = np.abs(geo.heading_change_deg(bearing[:-1], bearing[1:]))[same]
    curvature = np.bincount(piece_seg[1:][same], weights=turns, minlength=n_seg)
    return {"length_m": length, "bearing_start_deg": start, "bearing_end_deg": end,
            "curvature_deg": curvature}


def annotate(nodes: pd.DataFrame, segments: pa.Table,
             cfg: AnnotateSegmentsConfig | None = None) -> tuple[pd.DataFrame, pa.Table]:
    """Add length, bearings, curvature, speed limit and the turning flag to the segments.

    Returns the node table (contract columns) and the segment table (contract
    columns, in contract order).
    """
    return nodes[NODE_COLUMNS].reset_index(drop=True), annotate_table(segments, cfg)


def annotate_table(segments: pa.Table, cfg: AnnotateSegmentsConfig | None = None) -> pa.Table:
    """The segment table of :func:`annotate` (contract columns, in contract order)."""
    cfg = cfg or AnnotateSegmentsConfig()
    points, offsets = polyline_arrays(segments.column("geometry"))
    measures = segment_measures(points, offsets)
    speeds = {"taxiway": cfg.taxiway_speed_kt, "taxilane": cfg.taxilane_speed_kt,
              "runway": cfg.runway_speed_kt, "parking_position": cfg.stand_speed_kt,
              bg.STAND_LINK: cfg.stand_speed_kt}
    aeroway = segments.column("aeroway").to_pylist()
    speed = np.array([speeds.get(a, cfg.taxiway_speed_kt) for a in aeroway], dtype=np.float64)
    columns: dict[str, Any] = {name: segments.column(name) for name in segments.column_names}
    columns.update({k: numeric(v) for k, v in measures.items()})
    columns["speed_limit_kt"] = numeric(speed)
    turning = measures["curvature_deg"] > cfg.turning_curvature_deg
    columns["turning"] = numeric(turning)
    # way_forward (route.oneway overrides) is absent from graphs built before it existed
    table = pa.table({name: columns[name] for name in [*SEGMENT_COLUMNS, "way_forward"]
                      if name in columns})
    log.info("Annotated %s segments (%.1f km, %s turning)", f"{table.num_rows:,}",
             measures["length_m"].sum() / 1000, f"{int(turning.sum()):,}")
    return table


def run_annotate_segments(store: ArtifactStore, cfg: Config, graph_ref: str = "latest",
                          *, force: bool = False, progress: ProgressCallback = no_progress
                          ) -> StageResult:
    """Annotate a build-graph artifact and write the graph artifact (skips when up to date).

    Reads the ``annotate_segments`` section of ``cfg``.

    Raises
    ------
    ArtifactError
        No build-graph artifact matches ``graph_ref``, or it is corrupt or stale.
    """
    built = store.require_fresh(store.resolve(BUILD_GRAPH, graph_ref))
    writer, done = store.begin(ANNOTATE_SEGMENTS, built.label,
                               config=section_dict(cfg.annotate_segments), inputs=[built],
                               force=force)
    if done is not None:
        return done
    progress("annotate-segments", 0, 3, step="measure")
    nodes = read_parquet(built.file("nodes.parquet"))
    segments = read_parquet(built.file("segments.parquet"))
    dropped = read_parquet(built.file("dropped.parquet"))
    table = annotate_table(segments, cfg.annotate_segments)
    with writer:
        if nodes.column_names == NODE_COLUMNS:  # the node table passes through as it is
            shutil.copyfile(built.file("nodes.parquet"), writer.path / "nodes.parquet")
            writer.record_rows("nodes.parquet", nodes.num_rows)
        else:
            nodes = with_pandas_metadata(nodes.select(NODE_COLUMNS))
            bg.write_arrow(writer, "nodes.parquet", nodes)
        bg.write_arrow(writer, "segments.parquet", table)
        progress("annotate-segments", 1, 3, step="geojson")
        points, offsets = polyline_arrays(table.column("geometry"))
        _write_geojson(writer.path / "graph.geojson", nodes, table, points, offsets)
        progress("annotate-segments", 2, 3, step="figure")
        render_polylines(writer.path / "graph.png", nodes, points, offsets,
                         np.asarray(table.column("aeroway").to_pylist()), dropped,
                         f"{built.label}: {nodes.num_rows:,} nodes, {table.num_rows:,} segments")
        result = store.finish(writer, _summary(built, nodes, table))
    progress("annotate-segments", 3, 3, step="done")
    return result


def _summary(built: Artifact, nodes: pa.Table, table: pa.Table) -> dict[str, Any]:
    length = to_numpy(table.column("length_m"))
    return {
        "nodes": nodes.num_rows, "segments": table.num_rows,
        "length_km": round(float(length.sum()) / 1000, 3),
        "turning_segments": int(np.sum(to_numpy(table.column("turning")))),
        "loops": int(np.sum(to_numpy(table.column("u")) == to_numpy(table.column("v")))),
        "kinds": value_counts(nodes.column("kind").to_pylist()),
        "segment_types": value_counts(table.column("aeroway").to_pylist()),
        "components_dropped": built.summary.get("components_dropped", 0),
    }


def _write_geojson(path: Path, nodes: pa.Table, table: pa.Table, points: NDArray,
                   offsets: NDArray) -> None:
    """One FeatureCollection: a LineString per segment, then a Point per node.

    Written in one pass from the columns, as ``json.dumps(doc, separators=(",", ":"))``
    writes the same document (``tests/pipeline/test_annotate_segments.py`` holds the two
    equal): keys in column order, ASCII with escapes, floats by ``repr``, a node's NaN as null.
    """
    names = [c for c in table.column_names if c != "geometry"]
    node_points = np.column_stack([to_numpy(nodes.column("lon")), to_numpy(nodes.column("lat"))])
    pieces = _json_points(np.concatenate([points, node_points]))  # nodes end segments
    pieces, lonlat = pieces[:len(points)], pieces[len(points):]
    bounds = offsets.tolist()
    coords = ["[" + ",".join(pieces[a:b]) + "]" for a, b in zip(bounds[:-1], bounds[1:],
                                                               strict=True)]
    parts = [_features("LineString", names, [_json_column(table, c, nan=True) for c in names],
                       coords)]
    names = [c for c in nodes.column_names if c not in ("lat", "lon")]
    parts.append(_features("Point", names, [_json_column(nodes, c, nan=False) for c in names],
                           lonlat))
    body = ",".join(p for p in parts if p)
    path.write_bytes(('{"type":"FeatureCollection","attribution":'
                      + encode_basestring_ascii("© OpenStreetMap contributors")
                      + ',"features":[' + body + "]}").encode("ascii"))


def _features(kind: str, names: list[str], values: list[list[str]], coords: list[str]) -> str:
    """Comma-joined JSON features of one geometry type from JSON-encoded columns."""
    head = '{"type":"Feature","properties":{'
    template = head + ",".join(encode_basestring_ascii(n).replace("%", "%%") + ":%s"
                               for n in names)
    template += '},"geometry":{"type":"' + kind + '","coordinates":%s}}'
    return ",".join(map(template.__mod__, zip(*values, coords, strict=True)))


def _json_points(points: NDArray) -> list[str]:
    """``[x,y]`` JSON text of each row of a ``(P, 2)`` float array."""
    flat = _json_floats(points.ravel())
    return list(map("[{},{}]".format, flat[0::2], flat[1::2]))


def _json_floats(values: NDArray, null: NDArray | None = None) -> list[str]:
    """JSON text of floats: ``repr``, NaN and Infinity as json.dumps writes them, and
    ``null`` where the mask ``null`` is set.

    Each distinct value is formatted once (segment ends repeat their nodes' coordinates:
    half the coordinates of a graph are repeats); -0.0, which equals 0.0 but prints
    apart, is formatted value by value.
    """
    values = np.asarray(values, dtype=float)
    if np.any((values == 0) & np.signbit(values)):
        text = [_json_float(v) for v in values.tolist()]
    else:
        distinct, inverse = np.unique(values, return_inverse=True)
        if np.isfinite(distinct).all():
            formatted = list(map(float.__repr__, distinct.tolist()))
        else:
            formatted = [_json_float(v) for v in distinct.tolist()]
        text = np.array(formatted, dtype=object)[inverse.ravel()].tolist()
    if null is not None:
        for i in np.flatnonzero(null).tolist():
            text[i] = "null"
    return text


def _json_float(value: float) -> str:
    if value != value:
        return "NaN"
    if value in (float("inf"), float("-inf")):
        return "Infinity" if value > 0 else "-Infinity"
    return float.__repr__(value)


def _json_column(table: pa.Table, name: str, *, nan: bool) -> list[str]:
    """One column's values as JSON text, as json.dumps writes them; nulls as null, float
    NaN as NaN (``nan``) or as null."""
    column = table.column(name)
    if pa.types.is_floating(column.type):
        values = to_numpy(column)  # nulls come out as NaN
        null = is_null(column) if nan else np.isnan(values)
        return _json_floats(values, null)
    if pa.types.is_null(column.type):
        return ["null"] * len(column)
    values = column.to_pylist()
    if pa.types.is_boolean(column.type):
        encode: Any = {True: "true", False: "false"}.__getitem__
    elif pa.types.is_integer(column.type):
        encode = int.__repr__
    else:
        encode = encode_basestring_ascii
    if not column.null_count:
        return list(map(encode, values))
    return ["null" if v is None else encode(v) for v in values]


def graph_from_osm(path: str | Path, config: Config | None = None) -> Network:
    """The annotated graph of an OSM file, in memory (no artifact): build-graph + annotate.

    For benchmarks and tests that need a real airport's :class:`~pipeline.network.Network`
    without an artifact store; the stages write the same tables as artifacts.
    """
    from pipeline import network  # pandas: imported here, not at the stage's start
    from pipeline.build_graph import build_graph
    from pipeline.osm_reader import read_osm

    config = config or Config()
    built = build_graph(read_osm(Path(path)), config.build_graph)
    nodes, segments = annotate(built.nodes, built.segments, config.annotate_segments)
    return network.Network.from_frames(nodes, segments.to_pandas())

"""``annotate-segments``: segment attributes; its artifact is "the graph" (brief: graph contract).

Lengths, bearings and curvature are computed on the sphere from each
segment's polyline (u -> v), vectorised over all polyline pieces at once.
Pieces of zero length are skipped for bearings and curvature.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from pipeline import build_graph as bg
from pipeline import geo
from pipeline.artifacts import Artifact, ArtifactStore, StageResult
from pipeline.config import AnnotateSegmentsConfig, Config, section_dict
from pipeline.graph_figure import render_graph
from pipeline.network import Network
from pipeline.progress import ProgressCallback, no_progress
from pipeline.stages import ANNOTATE_SEGMENTS, BUILD_GRAPH

log = logging.getLogger(__name__)

SEGMENT_COLUMNS = ["segment_id", "u", "v", "length_m", "bearing_start_deg", "bearing_end_deg",
                   "curvature_deg", "aeroway", "ref", "name", "speed_limit_kt", "turning",
                   "oneway", "way_id", "geometry"]
NODE_COLUMNS = ["node_id", "lat", "lon", "kind", "ref", "holding_type", "name", "degree",
                "snap_m", "osm_way_id"]


def polyline_arrays(geometry: pa.ChunkedArray | pa.ListArray) -> tuple[NDArray, NDArray]:
    """Flat ``(P, 2)`` ``[lon, lat]`` points and ``S + 1`` row offsets of a geometry column."""
    column = geometry.combine_chunks() if isinstance(geometry, pa.ChunkedArray) else geometry
    offsets = column.offsets.to_numpy() - column.offsets[0].as_py()
    points = column.flatten().flatten().to_numpy(zero_copy_only=False).reshape(-1, 2)
    return points, offsets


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
    cfg = cfg or AnnotateSegmentsConfig()
    points, offsets = polyline_arrays(segments.column("geometry"))
    measures = segment_measures(points, offsets)
    speeds = {"taxiway": cfg.taxiway_speed_kt, "taxilane": cfg.taxilane_speed_kt,
              "runway": cfg.runway_speed_kt, "parking_position": cfg.stand_speed_kt,
              bg.STAND_LINK: cfg.stand_speed_kt}
    aeroway = segments.column("aeroway").to_pylist()
    speed = np.array([speeds.get(a, cfg.taxiway_speed_kt) for a in aeroway], dtype=np.float64)
    columns: dict[str, Any] = {name: segments.column(name) for name in segments.column_names}
    columns.update({k: pa.array(v) for k, v in measures.items()})
    columns["speed_limit_kt"] = pa.array(speed)
    turning = measures["curvature_deg"] > cfg.turning_curvature_deg
    columns["turning"] = pa.array(turning)
    # way_forward (route.oneway overrides) is absent from graphs built before it existed
    table = pa.table({name: columns[name] for name in [*SEGMENT_COLUMNS, "way_forward"]
                      if name in columns})
    log.info("Annotated %s segments (%.1f km, %s turning)", f"{table.num_rows:,}",
             measures["length_m"].sum() / 1000, f"{int(turning.sum()):,}")
    return nodes[NODE_COLUMNS].reset_index(drop=True), table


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
    nodes = built.read_table("nodes.parquet")
    segments = pq.read_table(built.file("segments.parquet"))
    dropped = built.read_table("dropped.parquet")
    nodes, table = annotate(nodes, segments, cfg.annotate_segments)
    with writer:
        writer.write_table("nodes.parquet", nodes)
        bg.write_arrow(writer, "segments.parquet", table)
        progress("annotate-segments", 1, 3, step="geojson")
        points, offsets = polyline_arrays(table.column("geometry"))
        lines = np.split(points, offsets[1:-1])
        _write_geojson(writer.path / "graph.geojson", nodes, table, points, offsets)
        progress("annotate-segments", 2, 3, step="figure")
        render_graph(writer.path / "graph.png", nodes, lines,
                     np.asarray(table.column("aeroway").to_pylist()), dropped,
                     f"{built.label}: {len(nodes):,} nodes, {table.num_rows:,} segments")
        result = store.finish(writer, _summary(built, nodes, table))
    progress("annotate-segments", 3, 3, step="done")
    return result


def _summary(built: Artifact, nodes: pd.DataFrame, table: pa.Table) -> dict[str, Any]:
    length = np.asarray(table.column("length_m"))
    aeroway = pd.Series(table.column("aeroway").to_pylist())
    return {
        "nodes": len(nodes), "segments": table.num_rows,
        "length_km": round(float(length.sum()) / 1000, 3),
        "turning_segments": int(np.sum(np.asarray(table.column("turning")))),
        "loops": int(np.sum(np.asarray(table.column("u")) == np.asarray(table.column("v")))),
        "kinds": {str(k): int(v) for k, v in nodes["kind"].value_counts().items()},
        "segment_types": {str(k): int(v) for k, v in aeroway.value_counts().items()},
        "components_dropped": built.summary.get("components_dropped", 0),
    }


def _write_geojson(path: Path, nodes: pd.DataFrame, table: pa.Table, points: NDArray,
                   offsets: NDArray) -> None:
    coords = points.tolist()
    bounds = offsets.tolist()
    props = table.drop_columns(["geometry"]).to_pylist()
    features = [{"type": "Feature", "properties": p,
                 "geometry": {"type": "LineString", "coordinates": coords[a:b]}}
                for p, a, b in zip(props, bounds[:-1], bounds[1:], strict=True)]
    names = [c for c in nodes.columns if c not in ("lat", "lon")]
    values = [_json_values(nodes[c]) for c in names]  # column by column: no per-cell boxing
    for row, lon, lat in zip(zip(*values, strict=True), nodes["lon"].tolist(),
                             nodes["lat"].tolist(), strict=True):
        features.append({"type": "Feature", "properties": dict(zip(names, row, strict=True)),
                         "geometry": {"type": "Point", "coordinates": [lon, lat]}})
    doc = {"type": "FeatureCollection", "attribution": "© OpenStreetMap contributors",
           "features": features}
    path.write_text(json.dumps(doc, separators=(",", ":")), encoding="utf-8")


def _json_values(column: pd.Series) -> list[Any]:
    """A column's values as Python objects for JSON, missing ones (None, NaN) as None."""
    missing = column.isna().to_numpy()
    values = column.tolist()
    if missing.any():
        for i in np.flatnonzero(missing).tolist():
            values[i] = None
    return values


def graph_from_osm(path: str | Path, config: Config | None = None) -> Network:
    """The annotated graph of an OSM file, in memory (no artifact): build-graph + annotate.

    For benchmarks and tests that need a real airport's :class:`~pipeline.network.Network`
    without an artifact store; the stages write the same tables as artifacts.
    """
    from pipeline.build_graph import build_graph
    from pipeline.osm_reader import read_osm

    config = config or Config()
    built = build_graph(read_osm(Path(path)), config.build_graph)
    nodes, segments = annotate(built.nodes, built.segments, config.annotate_segments)
    return Network.from_frames(nodes, segments.to_pandas())

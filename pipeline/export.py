"""Graph exports for the tools users already have: GeoParquet, GeoPackage, GeoJSON, GraphML.

The graph (an annotate-segments artifact) becomes either two GeoDataFrames
(nodes as points, segments as polylines, EPSG:4326) written with geopandas
(GeoParquet with real ``geo`` metadata and WKB geometry, GeoPackage and
GeoJSON through pyogrio), or an OSMnx-style ``networkx.MultiDiGraph``:

- nodes keyed by OSM node id with ``x`` (lon) and ``y`` (lat);
- one edge per drivable direction (a two-way segment gives u -> v and v -> u,
  ``reversed`` marks the second), with ``osmid`` (way id), ``length`` (m),
  ``geometry`` (a shapely LineString in the edge's direction), ``speed_kph``,
  ``travel_time`` (s) and the project's attributes (``segment_id``,
  ``aeroway``, ``ref``, ``name``, ``speed_limit_kt``, ``turning``, bearings in
  the edge's direction, ``curvature_deg``);
- graph attributes ``crs`` (``epsg:4326``), ``name`` and ``simplified``.

GraphML stores every value as text, as :func:`osmnx.save_graphml` does, so
``osmnx.load_graphml(path)`` restores the OSMnx attributes; pass
``edge_dtypes=EDGE_DTYPES`` / ``node_dtypes=NODE_DTYPES`` for the project's.

geopandas, shapely and pyogrio are the ``geo`` extra (``pip install
'airground[geo]'``); they are imported only here, when an export runs.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd

from pipeline.cost_model import KNOT_M_S
from pipeline.errors import UsageError
from pipeline.network import Network

log = logging.getLogger(__name__)

FORMATS = ("geoparquet", "graphml", "geojson", "gpkg")
CRS = "EPSG:4326"
KPH_PER_KT = 1.852
# GeoParquet writes a folder of two tables; the others one file.
GEOPARQUET_FILES = ("nodes.parquet", "edges.parquet")


def _bool(value: str | bool) -> bool:
    if isinstance(value, bool):
        return value
    if value not in {"True", "False"}:
        raise ValueError(f"not a boolean: {value!r}")
    return value == "True"


NODE_DTYPES: dict[str, Callable[[str], Any]] = {"degree": int, "snap_m": float,
                                                "osm_way_id": int}
EDGE_DTYPES: dict[str, Callable[[str], Any]] = {
    "segment_id": int, "speed_limit_kt": float, "turning": _bool,
    "bearing_start_deg": float, "bearing_end_deg": float, "curvature_deg": float}


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_graph` wrote."""

    format: str
    path: Path
    files: list[Path]
    nodes: int
    edges: int


def _geo() -> Any:
    try:
        import geopandas
        import shapely  # noqa: F401  (geopandas needs it; named for the message)
    except ImportError as exc:
        raise UsageError(f"exports need geopandas and shapely ({exc.name} is missing); "
                         "install them with `pip install 'airground[geo]'`.") from None
    return geopandas


def graph_frames(graph: Network) -> tuple[Any, Any]:
    """Nodes (points) and segments (polylines, u -> v) as GeoDataFrames in EPSG:4326.

    Columns are those of the artifact's tables; segment ``geometry`` becomes a
    shapely LineString, and nodes get a Point from ``lon``/``lat``.
    """
    gpd = _geo()
    import shapely

    nodes = graph.nodes.reset_index(drop=True)
    node_gdf = gpd.GeoDataFrame(nodes, geometry=gpd.points_from_xy(nodes["lon"], nodes["lat"]),
                                crs=CRS)
    segments = graph.segments.sort_values("segment_id").reset_index(drop=True)
    lines = [shapely.LineString(np.asarray([list(p) for p in g], float))
             for g in segments["geometry"]]
    edge_gdf = gpd.GeoDataFrame(segments.drop(columns=["geometry"]), geometry=lines, crs=CRS)
    return node_gdf, edge_gdf


def to_networkx(graph: Network, label: str = "graph") -> nx.MultiDiGraph:
    """The graph as an OSMnx-style MultiDiGraph (see the module doc).

    A two-way segment ``u - v`` gives edges ``(u, v)`` and ``(v, u)`` (the latter
    ``reversed``, its geometry and bearings turned around); a one-way one only
    ``(u, v)``. Parallel segments get keys 0, 1, ... as in OSMnx.
    """
    _geo()
    import shapely

    G = nx.MultiDiGraph(crs=CRS.lower(), name=label, simplified=True,
                        created_with="airground")
    for row in graph.nodes.to_dict("records"):
        attrs = {k: v for k, v in row.items() if k not in {"node_id", "lat", "lon"}
                 and not _missing(v)}
        G.add_node(int(row["node_id"]), x=float(row["lon"]), y=float(row["lat"]), **attrs)
    for row in graph.segments.sort_values("segment_id").to_dict("records"):
        points = np.asarray([list(p) for p in row["geometry"]], float)
        base = _edge_attrs(row)
        G.add_edge(int(row["u"]), int(row["v"]), geometry=shapely.LineString(points),
                   reversed=False, **base)
        if not row.get("oneway", False):
            back = {**base, "bearing_start_deg": (row["bearing_end_deg"] + 180.0) % 360.0,
                    "bearing_end_deg": (row["bearing_start_deg"] + 180.0) % 360.0}
            G.add_edge(int(row["v"]), int(row["u"]), geometry=shapely.LineString(points[::-1]),
                       reversed=True, **back)
    return G


def _edge_attrs(row: dict[str, Any]) -> dict[str, Any]:
    speed_kt = float(row["speed_limit_kt"])
    attrs: dict[str, Any] = {
        "length": float(row["length_m"]), "speed_kph": speed_kt * KPH_PER_KT,
        "travel_time": float(row["length_m"]) / (speed_kt * KNOT_M_S),
        "oneway": bool(row.get("oneway", False)), "segment_id": int(row["segment_id"]),
        "speed_limit_kt": speed_kt, "turning": bool(row["turning"]),
        "bearing_start_deg": float(row["bearing_start_deg"]),
        "bearing_end_deg": float(row["bearing_end_deg"]),
        "curvature_deg": float(row["curvature_deg"])}
    if not _missing(row.get("way_id")) and int(row["way_id"]) >= 0:
        attrs["osmid"] = int(row["way_id"])
    for key in ("aeroway", "ref", "name"):
        if not _missing(row.get(key)):
            attrs[key] = str(row[key])
    return attrs


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA


def write_graphml(G: nx.MultiDiGraph, path: Path) -> None:
    """GraphML with every value as text (geometry as WKT), as ``osmnx.save_graphml`` writes."""
    out = G.copy()
    out.graph = {k: str(v) for k, v in G.graph.items()}
    for _, data in out.nodes(data=True):
        data.update({k: str(v) for k, v in data.items()})
    for _, _, data in out.edges(keys=False, data=True):
        data.update({k: (v.wkt if k == "geometry" else str(v)) for k, v in data.items()})
    nx.write_graphml(out, path)


def export_graph(graph: Network, fmt: str, out: Path, label: str = "graph") -> ExportResult:
    """Write the graph in ``fmt`` to ``out`` (atomically: a temporary name, then a rename).

    Parameters
    ----------
    fmt
        ``geoparquet`` (a folder holding ``nodes.parquet`` and ``edges.parquet``),
        ``gpkg`` (one file, layers ``nodes`` and ``edges``), ``geojson`` (one
        FeatureCollection of segments then nodes, a ``feature`` column tells them
        apart) or ``graphml`` (one file, see :func:`to_networkx`).

    Raises
    ------
    UsageError
        An unknown format, or the geo extra not installed.
    """
    if fmt not in FORMATS:
        raise UsageError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}.")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        staged = tmp / out.name
        nodes, edges = _WRITERS[fmt](graph, staged, label)
        _replace(staged, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    files = [out / name for name in GEOPARQUET_FILES] if fmt == "geoparquet" else [out]
    log.info("Exported %s: %d nodes and %d edges to %s", fmt, nodes, edges, out)
    return ExportResult(fmt, out, files, nodes, edges)


def _replace(staged: Path, out: Path) -> None:
    if out.is_dir() and not staged.is_dir():
        raise UsageError(f"--out {out} is a folder; name a file.")
    if out.exists() and staged.is_dir():
        if not out.is_dir():
            raise UsageError(f"--out {out} is a file; geoparquet writes a folder.")
        if any(p.name not in GEOPARQUET_FILES for p in out.iterdir()):
            raise UsageError(f"--out {out} holds other files; name a new or empty folder.")
        shutil.rmtree(out)
    os.replace(staged, out)


def _write_geoparquet(graph: Network, path: Path, label: str) -> tuple[int, int]:
    nodes, edges = graph_frames(graph)
    path.mkdir()
    nodes.to_parquet(path / "nodes.parquet", index=False)
    edges.to_parquet(path / "edges.parquet", index=False)
    return len(nodes), len(edges)


def _write_gpkg(graph: Network, path: Path, label: str) -> tuple[int, int]:
    nodes, edges = graph_frames(graph)
    nodes.to_file(path, layer="nodes", driver="GPKG", engine="pyogrio")
    edges.to_file(path, layer="edges", driver="GPKG", engine="pyogrio")
    return len(nodes), len(edges)


def _write_geojson(graph: Network, path: Path, label: str) -> tuple[int, int]:
    gpd = _geo()
    nodes, edges = graph_frames(graph)
    both = pd.concat([edges.assign(feature="segment"), nodes.assign(feature="node")],
                     ignore_index=True)
    gpd.GeoDataFrame(both, geometry="geometry", crs=CRS).to_file(path, driver="GeoJSON",
                                                                 engine="pyogrio")
    return len(nodes), len(edges)


def _write_graphml(graph: Network, path: Path, label: str) -> tuple[int, int]:
    G = to_networkx(graph, label)
    write_graphml(G, path)
    return G.number_of_nodes(), G.number_of_edges()


_WRITERS: dict[str, Callable[[Network, Path, str], tuple[int, int]]] = {
    "geoparquet": _write_geoparquet, "gpkg": _write_gpkg, "geojson": _write_geojson,
    "graphml": _write_graphml}

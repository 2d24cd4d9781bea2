"""Network exports read back by the real libraries: geopandas, pyogrio and OSMnx, on LFPO.

Each check compares what the reader returns with the artifact's own tables
(the polylines, lengths and endpoints), not with the exporter's output.
"""

from __future__ import annotations

import json
from pathlib import Path

import geopandas as gpd
import matplotlib
import matplotlib.pyplot
import numpy as np
import pyarrow.parquet as pq
import pyogrio
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import Config
from pipeline.errors import UsageError
from pipeline.export import EDGE_DTYPES, NODE_DTYPES, export_graph
from pipeline.fetch_osm import run_fetch_osm
from pipeline.network import Network, load_network

matplotlib.use("Agg")
ox = pytest.importorskip("osmnx")  # the dev extra installs it; tests only
runner = CliRunner()


@pytest.fixture(scope="module")
def lfpo(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Network]:
    root = tmp_path_factory.mktemp("export") / "artifacts"
    store, cfg = ArtifactStore(root), Config()
    run_fetch_osm(store, cfg, "LFPO", mirror=osm_mirror, environ={})
    run_build_graph(store, cfg, "LFPO")
    run_annotate_segments(store, cfg, "latest")
    return root, load_network(store)[0]


def polyline(graph: Network, segment_id: int) -> np.ndarray:
    row = graph.segments.set_index("segment_id").loc[segment_id]
    return np.asarray([list(p) for p in row["geometry"]], float)


def test_graphml_loads_in_osmnx_with_every_attribute(lfpo: tuple[Path, Network],
                                                     tmp_path: Path) -> None:
    _, graph = lfpo
    out = export_graph(graph, "graphml", tmp_path / "lfpo.graphml").path
    G = ox.load_graphml(out, node_dtypes=NODE_DTYPES, edge_dtypes=EDGE_DTYPES)
    segs, nodes = graph.segments, graph.nodes.set_index("node_id")
    oneway = segs["oneway"].to_numpy(bool)
    assert G.number_of_nodes() == len(nodes) == 762
    assert G.number_of_edges() == 2 * (~oneway).sum() + oneway.sum()
    assert G.graph["crs"] == "epsg:4326" and G.graph["simplified"] is True
    for node_id, data in G.nodes(data=True):  # node ids are the OSM ids, x/y are lon/lat
        assert (data["x"], data["y"]) == pytest.approx(
            (nodes.at[node_id, "lon"], nodes.at[node_id, "lat"]))
    by_id = segs.set_index("segment_id")
    for u, v, data in G.edges(data=True):
        seg = by_id.loc[data["segment_id"]]
        coords = np.asarray(data["geometry"].coords)
        expected = polyline(graph, data["segment_id"])
        if data["reversed"]:
            assert (u, v) == (seg["v"], seg["u"]) and not seg["oneway"]
            expected = expected[::-1]
        else:
            assert (u, v) == (seg["u"], seg["v"])
        np.testing.assert_allclose(coords, expected)
        assert data["length"] == pytest.approx(seg["length_m"])
        assert data["aeroway"] == seg["aeroway"]
        assert data.get("osmid") == (seg["way_id"] if seg["way_id"] >= 0 else None)
        assert isinstance(data["turning"], bool) and data["turning"] == seg["turning"]
    stands = [n for n, d in G.nodes(data=True) if d["kind"] == "stand"]
    assert len(stands) == (graph.nodes["kind"] == "stand").sum() > 100


def test_osmnx_draws_and_routes_on_the_export(lfpo: tuple[Path, Network], tmp_path: Path) -> None:
    _, graph = lfpo
    G = ox.load_graphml(export_graph(graph, "graphml", tmp_path / "g.graphml").path)
    png = tmp_path / "osmnx.png"
    fig, ax = ox.plot_graph(G, show=False, close=False, save=True, filepath=png, bgcolor="k",
                            edge_color="w", node_size=0, dpi=80)
    matplotlib.pyplot.close(fig)
    lines = [c for c in ax.collections if len(c.get_paths()) == G.number_of_edges()]
    assert len(lines) == 1  # one drawn path per edge
    pixels = matplotlib.image.imread(png)[..., :3]
    lit = pixels.mean(axis=2) > 0.5
    assert lit.mean() > 0.005  # the white network shows on the black background
    assert lit.any(axis=0).mean() > 0.5 and lit.any(axis=1).mean() > 0.3  # spread, not a dot
    nodes, edges = ox.graph_to_gdfs(G)
    assert len(nodes) == 762 and edges.crs.to_epsg() == 4326
    u, v = stands_far_apart(graph)
    path = ox.routing.shortest_path(G, u, v, weight="length")
    assert path[0] == u and path[-1] == v and len(path) > 3


def stands_far_apart(graph: Network) -> tuple[int, int]:
    stands = graph.nodes[graph.nodes["kind"] == "stand"].sort_values("lon")
    return int(stands["node_id"].iloc[0]), int(stands["node_id"].iloc[-1])


def test_geoparquet_has_geo_metadata_and_wkb(lfpo: tuple[Path, Network], tmp_path: Path) -> None:
    _, graph = lfpo
    result = export_graph(graph, "geoparquet", tmp_path / "lfpo")
    assert [p.name for p in result.files] == ["nodes.parquet", "edges.parquet"]
    for file, kind in zip(result.files, ("Point", "LineString"), strict=True):
        geo = json.loads(pq.read_schema(file).metadata[b"geo"])
        column = geo["columns"][geo["primary_column"]]
        assert column["encoding"] == "WKB" and column["geometry_types"] == [kind]
        assert column["crs"]["id"] == {"authority": "EPSG", "code": 4326}
        assert pq.read_schema(file).field("geometry").type == "binary"
    edges = gpd.read_parquet(result.files[1])
    nodes = gpd.read_parquet(result.files[0])
    assert edges.crs.to_epsg() == 4326 and len(edges) == len(graph.segments)
    for row in edges.sample(50, random_state=0).itertuples():
        np.testing.assert_allclose(np.asarray(row.geometry.coords),
                                   polyline(graph, row.segment_id))
    assert set(graph.segments.columns) - {"geometry"} <= set(edges.columns)
    np.testing.assert_allclose(nodes.geometry.x, graph.nodes["lon"])
    np.testing.assert_allclose(nodes.geometry.y, graph.nodes["lat"])
    assert nodes["ref"].tolist()[:5] == graph.nodes["ref"].tolist()[:5]


def test_geopackage_and_geojson(lfpo: tuple[Path, Network], tmp_path: Path) -> None:
    _, graph = lfpo
    gpkg = export_graph(graph, "gpkg", tmp_path / "lfpo.gpkg").path
    layers = dict(pyogrio.list_layers(gpkg).tolist())
    assert layers == {"nodes": "Point", "edges": "LineString"}
    edges = gpd.read_file(gpkg, layer="edges")
    assert len(edges) == len(graph.segments) and edges.crs.to_epsg() == 4326
    assert edges["length_m"].sum() == pytest.approx(graph.segments["length_m"].sum())
    both = gpd.read_file(export_graph(graph, "geojson", tmp_path / "lfpo.geojson").path)
    assert both["feature"].value_counts().to_dict() == {"segment": len(graph.segments),
                                                        "node": len(graph.nodes)}


def test_bad_format_and_occupied_folder_leave_nothing(lfpo: tuple[Path, Network],
                                                      tmp_path: Path) -> None:
    _, graph = lfpo
    with pytest.raises(UsageError, match=r"--format 'shp': expected one of geoparquet"):
        export_graph(graph, "shp", tmp_path / "x.shp")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(UsageError, match=r"holds other files"):
        export_graph(graph, "geoparquet", busy)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy"]  # no temporary left
    assert [p.name for p in busy.iterdir()] == ["notes.txt"]


def test_export_cli(lfpo: tuple[Path, Network], tmp_path: Path) -> None:
    root, _ = lfpo
    out = tmp_path / "lfpo.graphml"
    result = runner.invoke(app, ["--artifacts", str(root), "export", "--format", "graphml",
                                 "--out", str(out), "--airport", "LFPO", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["edges"] == ox.load_graphml(out).number_of_edges()
    bad = runner.invoke(app, ["--artifacts", str(root), "export", "--format", "kml",
                              "--out", str(tmp_path / "x.kml")])
    assert bad.exit_code == 2 and "expected one of" in bad.output
    assert len(bad.output.strip().splitlines()) == 1

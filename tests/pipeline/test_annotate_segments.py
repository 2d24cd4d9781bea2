"""annotate-segments: hand-checked bearings, curvature, speeds; the graph contract on disk."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.annotate_segments import (
    _write_geojson,
    annotate,
    polyline_arrays,
    run_annotate_segments,
    segment_measures,
)
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import AnnotateSegmentsConfig, BuildGraphConfig, Config
from pipeline.errors import ArtifactError
from pipeline.graph_figure import SEGMENT_STYLE
from pipeline.network import load_network
from tests.figures import assert_drawn
from tests.osm_data import STEP_M, T_JUNCTION, build

CURVE = """
    n1 x0.000 y0.000
    n2 x0.000 y0.001
    n3 x0.001 y0.001
    n4 x0.002 y0.002
    w10 Taeroway=taxiway,ref=K Nn1,n2,n3,n4
"""


def annotated(tmp_path: Path, opl: str, **cfg: object) -> pd.DataFrame:
    built = build(tmp_path, opl)
    return annotate(built.nodes, built.segments, AnnotateSegmentsConfig(**cfg))[1].to_pandas()


def test_curve_bearings_and_curvature(tmp_path: Path) -> None:
    # North 111.195 m, east 111.195 m, then north-east 157.25 m: turns of 90 and 45 degrees.
    seg = annotated(tmp_path, CURVE).iloc[0]
    assert seg["length_m"] == pytest.approx(STEP_M * (2 + np.sqrt(2)), rel=1e-4)
    assert seg["curvature_deg"] == pytest.approx(135.0, abs=0.01)
    assert bool(seg["turning"]) is True
    if seg["u"] == 1:
        assert (seg["bearing_start_deg"], seg["bearing_end_deg"]) == pytest.approx((0, 45),
                                                                                  abs=0.01)
    else:  # the same polyline read from n4: south-west first, south last
        assert (seg["bearing_start_deg"], seg["bearing_end_deg"]) == pytest.approx((225, 180),
                                                                                  abs=0.01)


def test_t_junction_lengths_and_bearings(tmp_path: Path) -> None:
    seg = annotated(tmp_path, T_JUNCTION)
    expected = {(1, 2): 90.0, (2, 1): 270.0, (2, 3): 90.0, (3, 2): 270.0, (2, 4): 0.0,
                (4, 2): 180.0}
    for row in seg.itertuples():
        assert row.length_m == pytest.approx(STEP_M, rel=1e-4)
        assert row.bearing_start_deg == pytest.approx(expected[(row.u, row.v)], abs=1e-6)
        assert row.bearing_start_deg == pytest.approx(row.bearing_end_deg, abs=1e-6)
        assert row.curvature_deg == pytest.approx(0.0, abs=1e-9) and not row.turning


def test_speed_limits_and_turning_rule_come_from_the_config(tmp_path: Path) -> None:
    opl = CURVE + """
        n5 x0.003 y0.002
        n6 x0.003 y0.003
        w11 Taeroway=taxilane Nn4,n5
        w12 Taeroway=parking_position,ref=S1 Nn5,n6
    """
    seg = annotated(tmp_path, opl, taxiway_speed_kt=25, taxilane_speed_kt=12,
                    stand_speed_kt=4, turning_curvature_deg=140).set_index("aeroway")
    assert seg["speed_limit_kt"].to_dict() == {"taxiway": 25.0, "taxilane": 12.0,
                                               "parking_position": 4.0}
    assert not seg["turning"].any()  # 135 degrees of curvature < 140


def test_zero_length_pieces_do_not_make_bearings() -> None:
    points = np.array([[0.0, 0.0], [0.0, 0.0], [0.001, 0.0], [0.001, 0.0]])
    m = segment_measures(points, np.array([0, 4]))
    assert m["bearing_start_deg"][0] == pytest.approx(90.0)
    assert m["bearing_end_deg"][0] == pytest.approx(90.0) and m["curvature_deg"][0] == 0.0


def _store_with_graph(tmp_path: Path) -> tuple[ArtifactStore, Path]:
    source = tmp_path / "tiny.opl"
    opl = T_JUNCTION + """
        n5 x0.001 y0.002
        n6 x0.002 y0.002
        w12 Taeroway=taxiway,ref=C Nn4,n5,n6
    """
    lines = [line.strip() for line in opl.splitlines() if line.strip()]
    lines.sort(key=lambda line: line[0] != "n")  # pyosmium needs nodes before their ways
    source.write_text("\n".join(lines) + "\n", encoding="utf-8")
    store = ArtifactStore(tmp_path / "artifacts")
    run_build_graph(store, Config(), source)
    return store, source


def test_graph_artifact_follows_the_contract(tmp_path: Path) -> None:
    store, _ = _store_with_graph(tmp_path)
    result = run_annotate_segments(store, Config(), "latest")
    art = result.artifact
    assert not result.reused and art.label == "TINY"
    assert {"nodes.parquet", "segments.parquet", "graph.geojson", "graph.png"} <= set(
        art.manifest["outputs"])
    net, _ = load_network(store)
    seg, nodes = net.segments, net.nodes
    assert list(seg.columns[:15]) == [
        "segment_id", "u", "v", "length_m", "bearing_start_deg", "bearing_end_deg",
        "curvature_deg", "aeroway", "ref", "name", "speed_limit_kt", "turning", "oneway",
        "way_id", "geometry"]
    schema = pq.read_schema(art.file("segments.parquet"))
    assert str(schema.field("geometry").type) == "list<element: list<element: double>>"
    for name in ("segment_id", "u", "v", "way_id"):
        assert str(schema.field(name).type) == "int64"
    assert seg["segment_id"].tolist() == list(range(len(seg)))
    assert nodes["node_id"].dtype == np.int64 and nodes["node_id"].is_unique
    where = nodes.set_index("node_id")[["lon", "lat"]]
    for row in seg.itertuples():
        assert list(row.geometry[0]) == pytest.approx(where.loc[row.u].tolist())
        assert list(row.geometry[-1]) == pytest.approx(where.loc[row.v].tolist())
    doc = json.loads(art.file("graph.geojson").read_text())
    types = [f["geometry"]["type"] for f in doc["features"]]
    assert types.count("LineString") == len(seg) and types.count("Point") == len(nodes)
    # three taxiways drawn (the legend swatch alone is about 20 pixels of their colour)
    assert_drawn(art.file("graph.png"), {SEGMENT_STYLE["taxiway"][0]: 500})


def test_up_to_date_graph_is_skipped_and_stale_graph_refused(tmp_path: Path) -> None:
    store, source = _store_with_graph(tmp_path)
    first = run_annotate_segments(store, Config(), "latest").artifact
    again = run_annotate_segments(store, Config(), "latest")
    assert again.reused and again.artifact.id == first.id
    run_build_graph(store, Config(build_graph=BuildGraphConfig(keep_components="all")), source)
    with pytest.raises(ArtifactError, match="stale"):
        load_network(store, "latest")  # the graph it was made from has been rebuilt
    assert load_network(store, first.id)[1].id == first.id  # named by id: still usable


def _geojson_by_json_dumps(nodes: pd.DataFrame, table: pa.Table) -> str:
    """The GeoJSON as the stage wrote it before it was written from columns (json.dumps)."""
    points, offsets = polyline_arrays(table.column("geometry"))
    coords, bounds = points.tolist(), offsets.tolist()
    features = [{"type": "Feature", "properties": p,
                 "geometry": {"type": "LineString", "coordinates": coords[a:b]}}
                for p, a, b in zip(table.drop_columns(["geometry"]).to_pylist(), bounds[:-1],
                                   bounds[1:], strict=True)]
    names = [c for c in nodes.columns if c not in ("lat", "lon")]
    for _, row in nodes.iterrows():
        props = {c: (None if pd.isna(row[c]) else row[c]) for c in names}
        props = {c: (v.item() if hasattr(v, "item") else v) for c, v in props.items()}
        features.append({"type": "Feature", "properties": props,
                         "geometry": {"type": "Point",
                                      "coordinates": [float(row["lon"]), float(row["lat"])]}})
    return json.dumps({"type": "FeatureCollection", "attribution": "© OpenStreetMap contributors",
                       "features": features}, separators=(",", ":"))


def test_geojson_is_what_json_dumps_writes(tmp_path: Path) -> None:
    opl = CURVE.replace("ref=K", "ref=K%22%,name=Rue%20%de%20%l'été") + """
        n5 x0.003 y0.000 Taeroway=holding_position,ref=H%25%1
        w11 Taeroway=taxilane Nn4,n5
    """
    built = build(tmp_path, opl)
    nodes, table = annotate(built.nodes, built.segments)
    lengths = table.column("length_m").to_numpy().copy()
    lengths[0] = np.nan  # a NaN in a segment column is written NaN, as json.dumps does
    table = table.set_column(table.column_names.index("length_m"), "length_m",
                             pa.array(lengths))
    node_table = pa.Table.from_pandas(nodes, preserve_index=False)
    points, offsets = polyline_arrays(table.column("geometry"))
    _write_geojson(tmp_path / "g.geojson", node_table, table, points, offsets)
    written = (tmp_path / "g.geojson").read_text(encoding="utf-8")
    assert written == _geojson_by_json_dumps(nodes, table)
    assert '"length_m":NaN' in written and '"snap_m":null' in written and "\\u00e9" in written

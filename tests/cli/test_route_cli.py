"""``airground route`` through typer's CliRunner on a hand-made graph artifact (and LFPO)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.network import load_network
from pipeline.stages import ANNOTATE_SEGMENTS
from tests.policies import write_detour_graph

write_graph = write_detour_graph


@pytest.fixture
def root(tmp_path: Path) -> Path:
    write_graph(tmp_path)
    return tmp_path


@pytest.fixture
def command() -> list[str]:
    """``airground route`` on the hand-made graph; stand S1 is a plain end point here, so the
    DESIGN turn rule applies to it too (no apron manoeuvres)."""
    return ["-q", "route", "--set", "route.free_turns_at_stands=false"]


def test_help_lists_the_options(airground) -> None:
    result = airground("route", "--help")
    assert result.exit_code == 0
    for option in ("--from", "--to", "--graph", "--json", "--geojson", "--pairs", "--plain"):
        assert option in result.stdout


def test_table_and_totals(root: Path, invoke) -> None:
    result = invoke(root, "--from", "1", "--to", "S1")
    assert result.exit_code == 0, result.output
    assert "optimal route node 1 -> stand S1" in result.stdout
    for label in ("cost (s)", "taxi time (s)", "length (m)", "largest turn (deg)"):
        assert label in result.stdout
    assert "300.0" in result.stdout  # length of the detour


def test_json_prints_only_the_documented_object(root: Path, invoke) -> None:
    result = invoke(root, "--from", "1", "--to", "S1", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["nodes"] == [1, 2, 4, 5, 3]
    assert data["segments"] == [{"segment_id": k, "forward": True} for k in (0, 2, 3, 4)]
    assert data["length_m"] == pytest.approx(300.0)
    assert data["n_nodes"] == 5 and data["max_turn_deg"] == pytest.approx(90.0)
    assert data["cost_s"] > data["taxi_time_s"] > 0
    assert Path(data["artifact"]).is_dir()


def test_plain_route_takes_the_sharp_turn(root: Path, invoke) -> None:
    result = invoke(root, "--from", "1", "--to", "3", "--plain", "--json")
    data = json.loads(result.stdout)
    assert data["nodes"] == [1, 2, 3] and data["sharp_turns"] == 1
    assert data["max_turn_deg"] == pytest.approx(135.0)


def test_geojson_file(root: Path, tmp_path: Path, invoke) -> None:
    out = tmp_path / "r" / "route.geojson"
    result = invoke(root, "--from", "1", "--to", "3", "--geojson", str(out))
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    whole, *rest = doc["features"]
    segments = [f for f in rest if f["geometry"]["type"] == "LineString"]
    points = [f["properties"] for f in rest if f["geometry"]["type"] == "Point"]
    assert whole["geometry"]["type"] == "LineString"
    assert len(whole["geometry"]["coordinates"]) == 5 and len(segments) == 4
    assert doc["meta"]["route"]["max_turn_deg"] == 90.0
    # departure and destination points, every point with the same property types
    assert [p["kind"] for p in points] == ["departure", "destination"]
    assert [p["node"] for p in points] == [1, 3]
    assert {tuple(sorted((k, type(v).__name__) for k, v in p.items())) for p in points} == {
        (("distance_m", "float"), ("kind", "str"), ("node", "int"), ("ref", "str"),
         ("runway", "str"))}


def test_batch_parquet_and_csv(root: Path, tmp_path: Path, invoke) -> None:
    pairs = tmp_path / "pairs.csv"
    pd.DataFrame({"from": ["1", "1", "2", "S1"], "to": ["S1", "4", "2", "1"]}).to_csv(
        pairs, index=False)
    result = invoke(root, "--pairs", str(pairs), "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["pairs"] == 4 and data["routed"] == 3 and data["without_route"] == 1
    table = pq.read_table(data["output"])
    meta = json.loads(table.schema.metadata[b"airground"])
    assert meta["route"]["max_turn_deg"] == 90.0 and meta["graph_artifact"].startswith("TEST-")
    frame = table.to_pandas()
    assert list(frame.loc[0, "nodes"]) == [1, 2, 4, 5, 3]
    assert frame.loc[0, "segments"][0] == {"segment_id": 0, "forward": True}
    assert "same node" in frame.loc[2, "error"]
    assert list(root.glob("cache/route-table-*.npy"))  # the cost-to-go table was cached
    csv = tmp_path / "out.csv"
    assert invoke(root, "--pairs", str(pairs), "--out", str(csv)).exit_code == 0
    again = pd.read_csv(csv)
    assert json.loads(again.loc[0, "nodes"]) == [1, 2, 4, 5, 3]
    assert json.loads((tmp_path / "out.csv.json").read_text())["plain"] is False


def test_unknown_endpoint_lists_close_matches(root: Path, invoke, one_error) -> None:
    one_error(invoke(root, "--from", "1", "--to", "S2"), 1, "close matches: S1")


def test_unknown_names_in_pairs_are_all_reported(root: Path, tmp_path: Path, invoke,
                                                 one_error) -> None:
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("from,to\n1,S1\nX9,S1\n1,Y7\n")
    one_error(invoke(root, "--pairs", str(pairs)), 1, "2 endpoint name(s)")


def test_pairs_without_the_columns(root: Path, tmp_path: Path, invoke, one_error) -> None:
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("a,b\n1,2\n")
    one_error(invoke(root, "--pairs", str(pairs)), 1, "lacks column(s) from, to")


def test_empty_or_non_utf8_pairs_file(root: Path, tmp_path: Path, invoke, one_error) -> None:
    pairs = tmp_path / "pairs.csv"
    pairs.write_bytes(b"")
    one_error(invoke(root, "--pairs", str(pairs)), 1, "is empty")
    pairs.write_bytes("from,to\n1,Stand \xe91\n".encode("latin-1"))
    one_error(invoke(root, "--pairs", str(pairs)), 1, "is not UTF-8 text")


def test_bad_output_suffix_is_refused_before_routing(root: Path, tmp_path: Path, invoke,
                                                     one_error) -> None:
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("from,to\n1,S1\n")
    one_error(invoke(root, "--pairs", str(pairs), "--out", str(tmp_path / "r.txt")), 2,
              "must end in .parquet or .csv")
    assert not (root / "cache").exists()  # no cost-to-go table was built
    assert not (tmp_path / "r.txt").exists()


def test_same_departure_and_destination(root: Path, invoke, one_error) -> None:
    one_error(invoke(root, "--from", "3", "--to", "S1"), 1, "are the same node 3")


def test_unreachable_pair_says_why(root: Path, invoke, one_error) -> None:
    # standing at 2 heading north, 1 is straight behind and no loop leads back to it
    result = invoke(root, "--from", "2", "--to", "1", "--heading", "0")
    one_error(result, 1, "respects max_turn_deg=90")


def test_via_and_avoid(root: Path, tmp_path: Path, invoke, one_error) -> None:
    """The only legal way 1 -> S1 is T0 T2 T3 T4 (1-2-4-5-3)."""
    data = json.loads(invoke(root, "--from", "1", "--to", "S1", "--via", "T2, T3",
                             "--json").stdout)
    assert data["nodes"] == [1, 2, 4, 5, 3] and data["via"] == ["T0", "T2", "T3", "T4"]
    one_error(invoke(root, "--from", "1", "--to", "S1", "--via", "T3,T2"), 1,
              "via T3 then T2 in that order")
    one_error(invoke(root, "--from", "1", "--to", "S1", "--via", "W2"), 2,
              "--via: 'W2' is not a taxiway or runway ref of this graph (close matches: T2; "
              "its refs: T0, T1")
    one_error(invoke(root, "--from", "1", "--to", "S1", "--via", ","), 2, "names no taxiway")
    one_error(invoke(root, "--from", "1", "--to", "S1", "--avoid", "T3"), 1,
              "with T3 closed (route.closed / --avoid)")
    one_error(invoke(root, "--from", "1", "--to", "S1", "--set", "route.closed=[T3]"), 1,
              "with T3 closed")
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("from,to\n1,S1\n")
    one_error(invoke(root, "--pairs", str(pairs), "--via", "T2"), 2, "not --pairs")
    result = invoke(root, "--pairs", str(pairs), "--avoid", "T3", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["without_route"] == 1  # the batch follows --avoid too


def test_graph_of_an_older_schema(root: Path, invoke, one_error) -> None:
    (art,) = (root / ANNOTATE_SEGMENTS.name).iterdir()
    manifest = json.loads((art / "manifest.json").read_text())
    manifest["schema_version"] = 0
    (art / "manifest.json").write_text(json.dumps(manifest))
    one_error(invoke(root, "--from", "1", "--to", "3"), 1, "schema version 0")


def test_max_turn_out_of_range(root: Path, invoke, one_error) -> None:
    result = invoke(root, "--from", "1", "--to", "3", "--set", "route.max_turn_deg=200")
    one_error(result, 2, "route.max_turn_deg")


def test_missing_endpoints_or_both_modes(root: Path, tmp_path: Path, invoke, one_error) -> None:
    one_error(invoke(root, "--from", "1"), 2, "pass --from and --to")
    one_error(invoke(root, "--from", "1", "--to", "3", "--pairs", str(tmp_path / "p.csv")), 2,
              "not both")


def test_no_graph_yet(tmp_path: Path, invoke, one_error) -> None:
    one_error(invoke(tmp_path, "--from", "1", "--to", "3"), 1, "annotate-segments")


@pytest.mark.airports
def test_lfpo_stand_to_runway(osm_mirror: Path, tmp_path: Path, airground, invoke) -> None:
    base = ["--artifacts", str(tmp_path), "-q"]
    for args in (["fetch-osm", "LFPO", "--mirror", str(osm_mirror)], ["build-graph", "LFPO"],
                 ["annotate-segments"]):
        assert airground(*base, *args).exit_code == 0
    geojson = tmp_path / "route.geojson"
    optimal = json.loads(invoke(tmp_path, "--from", "K30", "--to", "06", "--json", "--geojson",
                                str(geojson)).stdout)
    assert optimal["from"] == "stand K30" and optimal["to"] == "runway 06"
    assert optimal["max_turn_deg"] <= 90.0
    # on taxiways to an entry near the 06 threshold, lined up towards 062 (never along 06/24)
    store = ArtifactStore(tmp_path)
    net, _ = load_network(store)
    seg = net.segments.set_index("segment_id")
    driven = [seg.loc[s["segment_id"], "aeroway"] for s in optimal["segments"]]
    assert "runway" not in driven
    steps = optimal["instructions"]
    assert steps[-1]["kind"] == "line_up" and steps[-1]["ref"] == "06"
    assert any(h["runway"] == "06/24" for h in optimal["hold_short"])
    assert optimal["via"] and all(isinstance(v, str) and v for v in optimal["via"])
    assert optimal["text"].startswith("taxi via ") and optimal["text"].endswith("line up 06")
    assert 0 <= optimal["end_cost_s"] <= 9.0  # the line-up turn: at most 90 deg at 0.1 s/deg
    features = json.loads(geojson.read_text())["features"]
    lines = [f for f in features[1:] if f["geometry"]["type"] == "LineString"]
    kinds = [f["properties"]["kind"] for f in features if f["geometry"]["type"] == "Point"]
    assert kinds[0] == "departure" and kinds[-1] == "destination" and "hold_short" in kinds
    for a, b in zip(lines, lines[1:], strict=False):  # each segment starts where the last ended
        assert a["geometry"]["coordinates"][-1] == b["geometry"]["coordinates"][0]
    # the arrival from 06 starts at an exit, heading off the runway, and enters stand K30
    arrival = json.loads(invoke(tmp_path, "--from", "06", "--to", "K30", "--json").stdout)
    assert arrival["instructions"][-1]["kind"] == "enter_stand"
    assert "runway" not in [seg.loc[s["segment_id"], "aeroway"] for s in arrival["segments"]]

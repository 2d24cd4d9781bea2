"""``airground endpoints`` on a hand-made graph with a stand, a gate, a hold and a runway.

DETOUR (tests/graphs.py) with stand S1 at node 3, gate G1 at node 1, holding position
H1@18/36 at node 2 and segment 3 (node 4 north -> node 5 south) a runway ``18/36``:
designator 18 starts at node 4 (heading 180), 36 at node 5; an arrival on 18 leaves the
runway at node 5 (segment T4), one on 36 at node 4 (segment T2).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.stages import ANNOTATE_SEGMENTS
from tests.graphs import DETOUR, DETOUR_SEGS, make_frames


def write_graph(root: Path, label: str = "TEST") -> None:
    nodes, segments = make_frames(DETOUR, DETOUR_SEGS)
    for node, kind, ref in ((3, "stand", "S1"), (1, "gate", "G1"),
                            (2, "holding_position", "H1@18/36")):
        nodes.loc[nodes["node_id"] == node, ["kind", "ref"]] = [kind, ref]
    segments.loc[3, ["aeroway", "ref"]] = ["runway", "18/36"]
    writer = ArtifactStore(root).writer(ANNOTATE_SEGMENTS, label, config={})
    with writer:
        writer.write_table("nodes.parquet", nodes)
        writer.write_table("segments.parquet", segments)
        writer.commit()


@pytest.fixture
def root(tmp_path: Path) -> Path:
    write_graph(tmp_path)
    return tmp_path


@pytest.fixture
def command() -> list[str]:
    return ["-q", "endpoints"]


def test_json_lists_every_kind(root: Path, invoke) -> None:
    result = invoke(root, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["airport"] == "TEST" and data["graph"].startswith("TEST-")
    rows = {(e["kind"], e["name"]): e for e in data["endpoints"]}
    assert set(rows) == {("stand", "S1"), ("gate", "G1"), ("hold", "H1@18/36"),
                         ("runway", "18"), ("runway", "36"), ("exit", "exit of 18"),
                         ("exit", "exit of 36")}
    assert rows["stand", "S1"]["node_id"] == 3 and rows["stand", "S1"]["use"] == "S1"
    assert rows["hold", "H1@18/36"]["runway"] == "18/36"
    assert rows["runway", "18"]["node_id"] == 4
    assert rows["runway", "18"]["heading_deg"] == pytest.approx(180.0)
    assert rows["exit", "exit of 18"]["node_id"] == 5
    assert rows["exit", "exit of 36"]["node_id"] == 4
    assert rows["stand", "S1"]["heading_deg"] is None


def test_table_by_kind_fits_80_columns(root: Path, airground) -> None:
    result = airground("--artifacts", root, "-q", "endpoints", "--kind", "runway")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("endpoints of graph TEST-") and lines[0].endswith(": 2")
    assert max(map(len, lines)) <= 80
    assert "18/36" in result.stdout and "S1" not in result.stdout


def test_every_use_name_routes(root: Path, airground) -> None:
    """What the listing says to pass is what route accepts (for the stand, gate, hold)."""
    data = json.loads(airground("--artifacts", root, "-q", "endpoints", "--json").stdout)
    uses = [e["use"] for e in data["endpoints"] if e["kind"] in ("stand", "gate", "hold")]
    for name in uses:
        result = airground("--artifacts", root, "-q", "route", "--from", name, "--to", "5",
                           "--json")
        assert result.exit_code in (0, 1), result.output
        assert "is not a node id" not in result.output


def test_bad_kind_and_unknown_names_point_here(root: Path, invoke, airground,
                                               one_error) -> None:
    one_error(invoke(root, "--kind", "apron"), 2, "is not one of stand, gate, hold, runway")
    result = airground("--artifacts", root, "-q", "route", "--from", "S9", "--to", "G1")
    one_error(result, 1, "looked up in graph TEST-")
    one_error(result, 1, "`airground endpoints` lists the names")

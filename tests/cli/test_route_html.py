"""``airground route --html``: one offline page whose Leaflet map a real chromium draws."""

from __future__ import annotations

import re
from pathlib import Path

from typer.testing import CliRunner

from cli.main import app
from pipeline.artifacts import ArtifactStore
from pipeline.stages import ANNOTATE_SEGMENTS
from tests.browser import dump_dom, svg_paths
from tests.graphs import DETOUR, DETOUR_SEGS, make_frames

runner = CliRunner()


def write_graph(root: Path) -> None:
    """DETOUR with stand S1 at node 3 and holding position H1 at node 4."""
    nodes, segments = make_frames(DETOUR, DETOUR_SEGS)
    nodes.loc[nodes["node_id"] == 3, ["kind", "ref"]] = ["stand", "S1"]
    nodes.loc[nodes["node_id"] == 4, ["kind", "ref"]] = ["holding_position", "H1"]
    writer = ArtifactStore(root).writer(ANNOTATE_SEGMENTS, "TEST", config={})
    with writer:
        writer.write_table("nodes.parquet", nodes)
        writer.write_table("segments.parquet", segments)
        writer.commit()


def test_route_html_page_draws_the_route_offline(tmp_path: Path) -> None:
    write_graph(tmp_path / "artifacts")
    page = tmp_path / "out" / "route.html"
    result = runner.invoke(app, ["--artifacts", str(tmp_path / "artifacts"), "-q", "route",
                                 "--from", "1", "--to", "S1", "--html", str(page),
                                 "--set", "route.free_turns_at_stands=false"])
    assert result.exit_code == 0, result.output
    text = page.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=", text)  # nothing to fetch
    assert "© OpenStreetMap contributors" in text and "Leaflet" in text
    dom = dump_dom(page.as_uri(), tmp_path / "profile")
    assert len(svg_paths(dom, "ag-segment")) == len(DETOUR_SEGS)
    route = svg_paths(dom, "ag-route")
    assert len(route) == 1 and route[0].count(0) < len(route[0])
    assert len(svg_paths(dom, "ag-hold")) == 1 and len(svg_paths(dom, "ag-stand")) == 1
    assert len(svg_paths(dom, "ag-point")) == 2
    # the route table under the map: 1 -> 2 -> 4 -> 5 -> 3, four segments (by hand)
    assert len(re.findall(r"<tr>\s*<td>\d+</td>", text)) == 4


def test_route_html_needs_one_pair(tmp_path: Path) -> None:
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("from,to\n1,3\n")
    result = runner.invoke(app, ["--artifacts", str(tmp_path), "route", "--pairs", str(pairs),
                                 "--html", str(tmp_path / "x.html")])
    assert result.exit_code == 2 and "--html draws one route" in result.output
    assert not (tmp_path / "x.html").exists()

"""All real extracts through build-graph + annotate-segments, figures checked against ranges.

Where the ranges come from:

- ``SOURCES.csv`` in the mirror counts each file's gate, parking_position and
  holding_position features independently of airground. Every one of them is
  either attached or counted as dropped (farther than ``snap_max_m`` from the
  kept network); at least 90 % are attached, and every parking_position way is.
- Airport taxi graphs are near-planar: stands and dead ends hang off a grid,
  so the mean degree 2 S / N lies between 2 and 3.3 (measured 2.15 CYHZ to
  3.15 KPHL, which has no stands) and no movement node (counting taxiway,
  taxilane and runway segments only) has more than 6 (DESIGN §9; stands and
  gates snapped to one point may add more, they are not counted).
- Turning segments (curvature > 30 degrees): 3-40 % (EGCC's 2014 tagging
  has few curve vertices: 5 %; EHLE 38 %).
- The network is one airport: the kept component holds at least 97 % of the
  network nodes; OSM crossings without a shared node are mapping slips, a few
  per cent of the segments at most; duplicate nodes are rarer still.

Measured with the default config (kept / dropped components, stands = stand
lines + stand nodes attached, crossings = same-level crossings without node):

    ICAO  junctions segments comps dropped stands gates holding crossings
    CYHZ     231      248      1     0       41     32     19       0
    EDDF    2262     2767      1     0      449    128    348      49
    EGCC     427      470      1     0        0     54      0       8
    EHAM    1555     1921     10     9      296    133     94      35
    EHLE     240      300      1     0       12      0     12       0
    KATL    1068     1478      1     0        0    194      1      16
    KCLT    1063     1406      1     0      104    110     86       2
    KDFW    1435     1851      2     1      221    172      4      21
    KIAH     951     1314      3     2        7    147     41      41
    KJFK     461      614      1     0        0      0    128      18
    KLAS    1179     1567      2     1      155    110     47      92
    KLAX    1588     1917      2     1      281    146    180      20
    KPHL     530      834      1     0        0      0      0      16
    KPHX    1333     1837      2     1      183    102     19       7
    LFBO     569      691      2     1      125     35     21       1
    LFPG    2850     3595      2     1      554    297    156      40
    LFPO     762      903      1     0      171     95     29       7
    LIRF     773      984      1     0      147     53     65      26
    LLBG     454      583      1     0       67     38      0       9
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import MOVEMENT, run_build_graph
from pipeline.config import load_config
from pipeline.graph_figure import SEGMENT_STYLE
from pipeline.network import load_network
from tests.figures import assert_drawn
from tests.mirror import airport_params

pytestmark = pytest.mark.airports


def sources(mirror: Path) -> dict[str, dict[str, Any]]:
    with (mirror / "SOURCES.csv").open(encoding="utf-8") as handle:
        return {row["icao"]: row for row in csv.DictReader(handle)}


@pytest.mark.parametrize("icao", airport_params())
def test_airport_builds_and_annotates(icao: str, osm_mirror: Path, tmp_path: Path,
                                      caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    cfg = load_config()
    store = ArtifactStore(tmp_path)
    built = run_build_graph(store, cfg, osm_mirror / f"{icao}.osm").artifact
    art = run_annotate_segments(store, cfg, "latest").artifact
    graph, _ = load_network(store, art.id)
    s, nodes, seg = built.summary, graph.nodes, graph.segments
    src = {k: int(v) for k, v in sources(osm_mirror)[icao].items()
           if k in ("gate", "parking_position_nodes", "parking_position_ways",
                    "holding_position")}

    # Every stand, gate and holding position is attached or counted as dropped.
    assert s["holding_positions"] + s["holding_positions_dropped"] == src["holding_position"]
    assert s["holding_positions"] >= 0.9 * src["holding_position"]
    assert s["gates_attached"] + s["gates_dropped"] == src["gate"]
    assert s["gates_attached"] >= 0.9 * src["gate"]
    assert s["stand_nodes_attached"] + s["stand_nodes_dropped"] == src["parking_position_nodes"]
    assert s["stand_ways_attached"] == src["parking_position_ways"]
    snapped = nodes[nodes["kind"].isin(["stand", "gate", "holding_position"])]["snap_m"]
    assert (snapped <= cfg.build_graph.snap_max_m).all()

    # Graph shape.
    assert 200 <= len(nodes) <= 3000 and len(seg) >= len(nodes)
    assert 2.0 <= 2 * len(seg) / len(nodes) <= 3.3
    movement = seg[seg["aeroway"].isin(MOVEMENT)]
    degree = np.bincount(np.searchsorted(np.sort(nodes["node_id"]),
                                         np.r_[movement["u"], movement["v"]]))
    assert degree.max() <= 6
    assert s["components"] <= 12
    assert s["nodes_dropped"] <= 0.03 * sum(s["component_nodes"])
    assert s["crossings_without_node"] <= 0.06 * len(seg)
    assert s["level_crossings_kept_apart"] <= 5
    assert s["duplicate_nodes_merged"] <= 0.01 * len(nodes)
    assert s["ways_missing_nodes"] == 0

    # The graph contract on real data.
    assert seg["segment_id"].tolist() == list(range(len(seg)))
    assert nodes["node_id"].is_unique and set(seg["u"]) | set(seg["v"]) == set(nodes["node_id"])
    assert (seg["length_m"] > 0).all() and seg["length_m"].max() < 6000
    for column in ("bearing_start_deg", "bearing_end_deg"):
        assert ((seg[column] >= 0) & (seg[column] < 360)).all()
    assert 0.03 <= seg["turning"].mean() <= 0.4
    assert 10 <= art.summary["length_km"] <= 400
    where = nodes.set_index("node_id")[["lon", "lat"]]
    first = np.array([g[0] for g in seg["geometry"]])
    assert np.allclose(first, where.loc[seg["u"]].to_numpy())
    # the taxiways drawn (the legend swatch alone is about 20 pixels of their colour)
    assert_drawn(art.file("graph.png"), {SEGMENT_STYLE["taxiway"][0]: 300})

"""build-graph on hand-made OSM snippets (OPL: one object a line) with hand-checked answers.

Coordinates sit on the equator so that 0.001 degree is 111.195 m both ways
(6,371,008.8 m * pi / 180 / 1000) and bearings are plain compass directions.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.build_graph import BuiltGraph
from pipeline.errors import InputDataError
from tests.osm_data import STEP_M, T_JUNCTION, build


def segments(built: BuiltGraph) -> pd.DataFrame:
    return built.segments.to_pandas()


def ends(built: BuiltGraph) -> set[frozenset[int]]:
    return {frozenset((u, v)) for u, v in zip(segments(built)["u"], segments(built)["v"],
                                              strict=True)}


def kinds(built: BuiltGraph) -> dict[int, str]:
    return dict(zip(built.nodes["node_id"], built.nodes["kind"], strict=True))


def test_t_junction(tmp_path: Path) -> None:
    built = build(tmp_path, T_JUNCTION)
    assert ends(built) == {frozenset((1, 2)), frozenset((2, 3)), frozenset((2, 4))}
    assert kinds(built) == {1: "dead_end", 2: "junction", 3: "dead_end", 4: "dead_end"}
    assert built.nodes.set_index("node_id")["degree"].to_dict() == {1: 1, 2: 3, 3: 1, 4: 1}
    refs = segments(built).set_index("v")["ref"].to_dict() | segments(built).set_index("u")[
        "ref"].to_dict()
    assert refs[4] == "B" and refs[1] == "A" and refs[3] == "A"
    assert built.summary["components"] == 1 and built.summary["crossings_without_node"] == 0


def test_shape_points_are_contracted_into_one_polyline(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.000 y0.001
        n3 x0.001 y0.001
        n4 x0.002 y0.002
        w10 Taeroway=taxiway Nn1,n2,n3,n4
    """)
    seg = segments(built)
    assert len(seg) == 1 and len(built.nodes) == 2
    geometry = [list(p) for p in seg["geometry"][0]]
    forward = [[0.0, 0.0], [0.0, 0.001], [0.001, 0.001], [0.002, 0.002]]
    assert geometry == (forward if seg["u"][0] == 1 else forward[::-1])


def test_way_type_change_stays_a_node(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.001 y0.000
        n3 x0.002 y0.000
        n5 x0.003 y0.000
        w10 Taeroway=taxiway,ref=A Nn1,n2
        w11 Taeroway=taxiway,ref=B Nn2,n3
        w12 Taeroway=taxiway,ref=B Nn3,n5
    """)
    # n2 splits A from B; n3 joins two ways with the same type and ref: contracted.
    assert ends(built) == {frozenset((1, 2)), frozenset((2, 5))}
    assert kinds(built)[2] == "type_change"


def test_duplicate_nodes_are_merged(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.001 y0.000
        n3 x0.001 y0.000
        n4 x0.002 y0.000
        w10 Taeroway=taxiway Nn1,n2
        w11 Taeroway=taxiway Nn3,n4
    """)
    assert built.summary["duplicate_nodes_merged"] == 1
    assert built.summary["components"] == 1
    # n3 folds into n2 (smaller id), a plain shape point: one segment n1 - n4.
    assert ends(built) == {frozenset((1, 4))}


def test_node_listed_twice_keeps_its_tags(tmp_path: Path) -> None:
    built = build(tmp_path, """
        <?xml version="1.0" encoding="UTF-8"?>
        <osm version="0.6">
          <node id="1" lat="0.0" lon="0.0"/>
          <node id="2" lat="0.0" lon="0.001">
            <tag k="aeroway" v="holding_position"/>
            <tag k="ref" v="A1"/>
            <tag k="holding_position:type" v="runway"/>
          </node>
          <node id="2" lat="0.0" lon="0.001"/>
          <node id="3" lat="0.0" lon="0.002"/>
          <way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/>
            <tag k="aeroway" v="taxiway"/></way>
        </osm>
    """, suffix=".osm")
    node = built.nodes.set_index("node_id").loc[2]
    assert (node["kind"], node["ref"], node["holding_type"]) == ("holding_position", "A1",
                                                                 "runway")
    assert ends(built) == {frozenset((1, 2)), frozenset((2, 3))}
    assert node["snap_m"] == 0.0


CROSSING = """
    n1 x0.000 y0.000
    n2 x0.002 y0.000
    n3 x0.001 y-0.001
    n4 x0.001 y0.001
    w10 Taeroway=runway,ref=09/27 Nn1,n2
    w11 Taeroway=taxiway,ref=A Nn3,n4
"""


def test_runway_crossing_without_shared_node_is_reported_not_connected(tmp_path: Path) -> None:
    built = build(tmp_path, CROSSING, keep_components="all")
    s = built.summary
    assert (s["crossings_without_node"], s["runway_crossings_without_node"],
            s["crossings_connected"]) == (1, 1, 0)
    assert s["components"] == 2 and ends(built) == {frozenset((1, 2)), frozenset((3, 4))}
    assert "way 10 x way 11 at 0.000000,0.001000" in built.problems[0]


def test_runway_crossing_connected_when_configured(tmp_path: Path) -> None:
    built = build(tmp_path, CROSSING, connect_crossings=True)
    assert built.summary["crossings_connected"] == 1 and built.summary["components"] == 1
    made = built.nodes.set_index("node_id").loc[-1]  # the first node airground creates
    assert (made["kind"], made["degree"]) == ("junction", 4)
    assert made["lon"] == pytest.approx(0.001, abs=1e-9) and made["lat"] == pytest.approx(0.0)
    assert ends(built) == {frozenset((1, -1)), frozenset((-1, 2)), frozenset((3, -1)),
                           frozenset((-1, 4))}


def test_bridge_over_a_taxiway_is_kept_apart(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.002 y0.000
        n3 x0.001 y-0.001
        n4 x0.001 y0.001
        w10 Taeroway=taxiway Nn1,n2
        w11 Taeroway=taxiway,bridge=yes,layer=1 Nn3,n4
    """, connect_crossings=True, keep_components="all")
    s = built.summary
    assert (s["level_crossings_kept_apart"], s["crossings_without_node"]) == (1, 0)
    assert s["crossings_connected"] == 0 and s["components"] == 2


def test_bridge_vertex_above_a_taxiway_vertex_is_not_a_duplicate(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n5 x0.001 y0.000
        n2 x0.002 y0.000
        n3 x0.001 y-0.001
        n6 x0.001 y0.000
        n4 x0.001 y0.001
        w10 Taeroway=taxiway Nn1,n5,n2
        w11 Taeroway=taxiway,bridge=yes,layer=1 Nn3,n6,n4
    """, keep_components="all")
    assert built.summary["duplicate_nodes_merged"] == 0 and built.summary["components"] == 2
    assert ends(built) == {frozenset((1, 2)), frozenset((3, 4))}


def test_stand_off_the_network_is_snapped(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.002 y0.000
        n10 x0.001 y0.0005 Taeroway=parking_position,ref=A1
        n11 x0.002 y0.001
        n12 x0.001 y0.1 Taeroway=gate,ref=G9
        w10 Taeroway=taxilane Nn1,n2
        w20 Taeroway=parking_position,ref=B2 Nn2,n11
    """)
    nodes = built.nodes.set_index("node_id")
    s = built.summary
    # A1 snaps to the middle of the taxilane: a new node -1 there, 0.0005 deg = 55.6 m away.
    assert nodes.loc[10, "kind"] == "stand" and nodes.loc[10, "ref"] == "A1"
    assert nodes.loc[10, "snap_m"] == pytest.approx(STEP_M / 2, rel=1e-3)
    assert nodes.loc[-1, "lon"] == pytest.approx(0.001) and nodes.loc[-1, "degree"] == 3
    # B2 is a parking_position way touching the taxilane at n2: its far end is the stand.
    assert nodes.loc[11, "kind"] == "stand" and nodes.loc[11, "ref"] == "B2"
    assert nodes.loc[11, "snap_m"] == 0.0 and nodes.loc[11, "osm_way_id"] == 20
    # G9 is 11 km away, beyond snap_max_m: dropped and counted.
    assert 12 not in nodes.index and s["gates_dropped"] == 1
    assert s["stands_attached"] == 2 and s["stand_nodes_snapped"] == 1
    seg = segments(built).set_index("v")
    assert seg.loc[10, "aeroway"] == "stand_link" and seg.loc[10, "u"] == -1
    assert seg.loc[11, "aeroway"] == "parking_position" and seg.loc[11, "u"] == 2
    assert ends(built) == {frozenset((1, -1)), frozenset((-1, 2)), frozenset((-1, 10)),
                           frozenset((2, 11))}


def test_disconnected_piece_is_dropped_unless_all_kept(tmp_path: Path) -> None:
    opl = T_JUNCTION + """
        n20 x0.010 y0.010
        n21 x0.011 y0.010
        w12 Taeroway=taxiway,ref=Z Nn20,n21
    """
    built = build(tmp_path, opl)
    s = built.summary
    assert (s["components"], s["components_dropped"], s["nodes_dropped"]) == (2, 1, 2)
    assert 20 not in set(built.nodes["node_id"]) and len(built.dropped) == 1
    assert built.dropped["a_lon"][0] == pytest.approx(0.010)
    assert any("dropped 1 of 2 components" in p for p in built.problems)
    kept_all = build(tmp_path, opl, keep_components="all")
    assert kept_all.summary["components_dropped"] == 0 and len(kept_all.segments) == 4


def test_holding_position_vertex_stays_a_node(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.001 y0.000 Taeroway=holding_position,ref=A%20%CAT%20%I
        n3 x0.002 y0.000
        w10 Taeroway=taxiway Nn1,n2,n3
    """)
    assert ends(built) == {frozenset((1, 2)), frozenset((2, 3))}
    assert kinds(built)[2] == "holding_position"
    assert built.nodes.set_index("node_id").loc[2, "ref"] == "A CAT I"


def test_ring_of_shape_points_is_one_loop(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.001 y0.000
        n3 x0.001 y0.001
        w10 Taeroway=taxiway Nn1,n2,n3,n1
    """)
    seg = segments(built)
    assert len(seg) == 1 and seg["u"][0] == seg["v"][0] == 1
    assert kinds(built) == {1: "loop_anchor"} and built.summary["loops"] == 1


def test_parallel_segments_are_kept(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.002 y0.000
        n3 x0.001 y0.001
        n4 x0.001 y-0.001
        n5 x-0.001 y0.000
        n6 x0.003 y0.000
        w10 Taeroway=taxiway Nn1,n3,n2
        w11 Taeroway=taxiway Nn1,n4,n2
        w12 Taeroway=taxiway Nn5,n1
        w13 Taeroway=taxiway Nn2,n6
    """)
    seg = segments(built)
    assert len(seg[(seg["way_id"] == 10) | (seg["way_id"] == 11)]) == 2
    assert ends(built) == {frozenset((1, 2)), frozenset((1, 5)), frozenset((2, 6))}


def test_oneway_segment_runs_in_way_direction(tmp_path: Path) -> None:
    built = build(tmp_path, """
        n1 x0.000 y0.000
        n2 x0.001 y0.000
        n3 x0.002 y0.000
        n4 x0.001 y0.001
        w10 Taeroway=taxiway,oneway=yes Nn3,n2
        w11 Taeroway=taxiway,oneway=-1 Nn2,n1
        w12 Taeroway=taxiway Nn2,n4
    """)
    seg = segments(built)
    one = seg[seg["oneway"]]
    assert set(zip(one["u"], one["v"], strict=True)) == {(3, 2), (1, 2)}


def test_no_taxiway_fails_clearly(tmp_path: Path) -> None:
    with pytest.raises(InputDataError, match="no aeroway=taxiway or taxilane ways"):
        build(tmp_path, """
            n1 x0.000 y0.000
            n2 x0.001 y0.000
            w10 Taeroway=runway Nn1,n2
        """)


def test_ways_with_missing_nodes_are_dropped_with_a_count(tmp_path: Path) -> None:
    built = build(tmp_path, T_JUNCTION + "    w12 Taeroway=taxiway Nn3,n99\n")
    assert built.summary["ways_missing_nodes"] == 1
    assert any("way 12 -> node 99" in p for p in built.problems)
    assert len(built.segments) == 3


def test_all_ways_with_missing_nodes_fail(tmp_path: Path) -> None:
    with pytest.raises(InputDataError, match=r"all 1 movement ways .* way 10 -> node 7"):
        build(tmp_path, "n1 x0 y0\nw10 Taeroway=taxiway Nn1,n7\n")

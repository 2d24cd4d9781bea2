"""Conflict zones and the exact detector on hand-made graphs with hand-computed answers.

tests/graphs.py places nodes with 111,320 m per degree of latitude around
``LAT0``; the local projection of the polylines uses the sphere (6,371,008.8 m)
around the graph's mean latitude, so a local distance is the nominal one times
``F`` (0.99888) north-south and ``fx(graph)`` east-west; times use the nominal
segment lengths (``length_m``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.geo import EARTH_RADIUS_M
from pipeline.traffic.separation import detect_encounters, summarize_encounters
from pipeline.traffic.trajectory import build_trajectories
from pipeline.traffic.zones import ConflictZones, waiting_allowed, zones_for
from tests.graphs import LAT0, M_PER_DEG_LAT, make_frames, make_network

F = EARTH_RADIUS_M * math.pi / 180.0 / M_PER_DEG_LAT
V30 = 30 * KNOT_M_S  # 15.4333 m/s
V10 = 10 * KNOT_M_S
SEP = 60.0


def fx(graph: StateGraph) -> float:
    """East-west scale of the local projection (cos of the mean latitude, not of LAT0)."""
    return F * math.cos(math.radians(float(np.mean(graph.net.lat)))) / math.cos(
        math.radians(LAT0))


def graph_of(nodes, segments, **kw) -> StateGraph:
    return StateGraph.build(make_network(nodes, segments, **kw))


def zone_rows(zones: ConflictZones, a: int, b: int):
    z = zones.zones
    return z[(z["segment_a"] == a) & (z["segment_b"] == b)]


# --- crossing without a shared node ---------------------------------------------------

CROSS_NODES = {1: (-200, 0), 2: (200, 0), 3: (0, -200), 4: (0, 200)}
CROSS_SEGS = [(1, 2), (3, 4)]


def test_crossing_without_a_shared_node_is_one_crossing_zone():
    graph = graph_of(CROSS_NODES, CROSS_SEGS)
    assert fx(graph) == pytest.approx(F, rel=1e-12)  # symmetric about LAT0
    zones = ConflictZones.build(graph, SEP)
    assert sorted(zones.zones["kind"]) == ["crossing", "same", "same"]
    row = zone_rows(zones, 0, 1).iloc[0]
    # within 60 m of the crossing point (200 F along each), to the piece (40 of 10 F):
    # 200 F - 60 = 139.78 falls in the piece from 130 F, 200 F + 60 = 259.78 in the one to 270 F
    for lo, hi in [("a0_m", "a1_m"), ("b0_m", "b1_m")]:
        assert row[lo] == pytest.approx(130 * F) and row[hi] == pytest.approx(270 * F)
    assert row["min_distance_m"] == 0.0


def test_two_aircraft_crossing_meet_at_the_crossing():
    graph = graph_of(CROSS_NODES, CROSS_SEGS)
    traj = build_trajectories(graph, [[0], [2]], [0.0, 0.0])  # east on 1-2, north on 3-4
    enc = detect_encounters(ConflictZones.build(graph, SEP), traj)
    assert len(enc) == 1
    e = enc.iloc[0]
    # d(t) = F * sqrt(2) * |200 - v t| < 60
    half = SEP / (F * math.sqrt(2)) / V30
    assert (e["a"], e["b"], e["kind"]) == (0, 1, "crossing")
    assert e["start_s"] == pytest.approx(200 / V30 - half, abs=1e-9)
    assert e["end_s"] == pytest.approx(200 / V30 + half, abs=1e-9)
    assert e["t_min_s"] == pytest.approx(200 / V30, abs=1e-9)
    assert e["min_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert (e["segment_a"], e["segment_b"]) == (0, 1)


def test_crossing_apart_in_time_is_no_encounter():
    graph = graph_of(CROSS_NODES, CROSS_SEGS)
    # the second aircraft passes the crossing 8 s later: 8 * 15.43 * F / sqrt(2) * 2 ... closest
    # approach of two perpendicular tracks offset by dt: v dt / sqrt(2) = 87.3 m > 60
    traj = build_trajectories(graph, [[0], [2]], [0.0, 8.0])
    assert detect_encounters(ConflictZones.build(graph, SEP), traj).empty
    # 5 s later: v dt F / sqrt(2) = 54.5 m < 60, one encounter at that minimum
    traj = build_trajectories(graph, [[0], [2]], [0.0, 5.0])
    enc = detect_encounters(ConflictZones.build(graph, SEP), traj)
    assert len(enc) == 1
    assert enc["min_distance_m"].iloc[0] == pytest.approx(V30 * 5 * F / math.sqrt(2), rel=1e-9)


# --- head-on on one taxiway -----------------------------------------------------------

def test_head_on_on_one_taxiway():
    graph = graph_of({1: (0, 0), 2: (0, 500)}, [(1, 2)])
    traj = build_trajectories(graph, [[0], [1]], [0.0, 0.0])  # from each end at once
    enc = detect_encounters(ConflictZones.build(graph, SEP), traj)
    assert len(enc) == 1
    e = enc.iloc[0]
    # gap F (500 - 2 v t) closes at 2v; below 60 m for 60 / F / (2 v) either side of 250 / v
    assert e["kind"] == "head_on"
    assert e["start_s"] == pytest.approx((500 - SEP / F) / (2 * V30), abs=1e-9)
    assert e["end_s"] == pytest.approx((500 + SEP / F) / (2 * V30), abs=1e-9)
    assert e["min_distance_m"] == pytest.approx(0.0, abs=1e-6)


# --- converging on adjacent segments around a node -------------------------------------

def test_converging_at_a_junction_on_adjacent_segments():
    # two 300 m segments meeting at node 3 (0, 0) at a right angle: west 1 -> 3, south 2 -> 3
    graph = graph_of({1: (-300, 0), 2: (0, -300), 3: (0, 0)}, [(1, 3), (2, 3)])
    k = fx(graph)
    zones = ConflictZones.build(graph, SEP)
    row = zone_rows(zones, 0, 1).iloc[0]
    assert row["kind"] == "adjacent" and row["min_distance_m"] == pytest.approx(0.0, abs=1e-9)
    # within 60 m of the other segment: the last 60 m of each, to the piece (10 fx, 10 F)
    assert row["a0_m"] == pytest.approx(230 * k) and row["a1_m"] == pytest.approx(300 * k)
    assert row["b0_m"] == pytest.approx(230 * F) and row["b1_m"] == pytest.approx(300 * F)
    # both reach node 3 at 300 / v and vacate there: d(t) = (300 - v t) sqrt(k^2 + F^2)
    traj = build_trajectories(graph, [[0], [2]], [0.0, 0.0])
    e = detect_encounters(zones, traj).iloc[0]
    assert e["kind"] == "converging"
    assert e["start_s"] == pytest.approx(300 / V30 - SEP / math.hypot(k, F) / V30, abs=1e-9)
    assert e["end_s"] == pytest.approx(300 / V30, abs=1e-9)
    assert e["min_distance_m"] == pytest.approx(0.0, abs=1e-6)


# --- parallel taxiways ----------------------------------------------------------------

def parallel(gap: float) -> StateGraph:
    """Two 500 m taxiways ``gap`` apart, symmetric about LAT0 (east-west scale F)."""
    y = gap / 2
    return graph_of({1: (0, -y), 2: (500, -y), 3: (0, y), 4: (500, y)}, [(1, 2), (3, 4)])


def test_parallel_taxiways_40_m_apart_are_one_near_zone_80_m_none():
    near = ConflictZones.build(parallel(40), SEP)
    row = zone_rows(near, 0, 1)
    assert list(row["kind"]) == ["near"]
    assert row["a0_m"].iloc[0] == 0 and row["a1_m"].iloc[0] == pytest.approx(500 * F)
    assert row["min_distance_m"].iloc[0] == pytest.approx(40 * F)
    far = ConflictZones.build(parallel(80), SEP)
    assert zone_rows(far, 0, 1).empty and sorted(far.zones["kind"]) == ["same", "same"]


def test_opposite_directions_on_parallel_taxiways():
    # east on 1-2, west on 4-3; dx = F (500 - 2 v t), dy = 40 F
    traj = build_trajectories(parallel(40), [[0], [3]], [0.0, 0.0])
    enc = detect_encounters(ConflictZones.build(parallel(40), SEP), traj)
    assert len(enc) == 1
    e = enc.iloc[0]
    half = math.sqrt((SEP / F) ** 2 - 40 ** 2) / (2 * V30)
    assert e["kind"] == "head_on"
    assert e["start_s"] == pytest.approx(250 / V30 - half, abs=1e-9)
    assert e["end_s"] == pytest.approx(250 / V30 + half, abs=1e-9)
    assert e["min_distance_m"] == pytest.approx(40 * F, rel=1e-9)
    far = build_trajectories(parallel(80), [[0], [3]], [0.0, 0.0])
    assert detect_encounters(ConflictZones.build(parallel(80), SEP), far).empty


def test_side_by_side_on_parallel_taxiways_the_whole_way():
    traj = build_trajectories(parallel(40), [[0], [2]], [0.0, 0.0])
    e = detect_encounters(ConflictZones.build(parallel(40), SEP), traj).iloc[0]
    assert e["kind"] == "following"
    assert e["start_s"] == 0.0 and e["end_s"] == pytest.approx(500 / V30)
    assert e["min_distance_m"] == pytest.approx(40 * F, rel=1e-9)


# --- following on one segment ---------------------------------------------------------

FOLLOW_NODES = {4: (0, -100), 2: (0, 0), 3: (600, 0)}
FOLLOW_SEGS = [(4, 2), (2, 3)]  # segment 0 north into node 2, segment 1 east out of it


def test_following_at_46_m_for_the_whole_shared_time():
    graph = graph_of({2: (0, 0), 3: (600, 0)}, [(2, 3)])
    traj = build_trajectories(graph, [[0], [0]], [0.0, 3.0])  # 3 s behind at 30 kt
    enc = detect_encounters(ConflictZones.build(graph, SEP), traj)
    assert len(enc) == 1
    e = enc.iloc[0]
    assert (e["a"], e["b"], e["kind"]) == (0, 1, "following")
    # the follower appears at 3 s; the leader vacates at 600 / v
    assert e["start_s"] == 3.0 and e["end_s"] == pytest.approx(600 / V30)
    assert e["min_distance_m"] == pytest.approx(3 * V30 * fx(graph), rel=1e-9)
    traj = build_trajectories(graph, [[0], [0]], [0.0, 4.0])  # 61.7 m x F = 61.6 m: clear
    assert detect_encounters(ConflictZones.build(graph, SEP), traj).empty


def test_a_faster_follower_overtakes_on_one_segment():
    graph = graph_of(FOLLOW_NODES, FOLLOW_SEGS)
    # aircraft 0 turns 90 deg onto segment 1 (10 kt there); aircraft 1 starts on it 20 s later
    t_a = 100 / V30
    traj = build_trajectories(graph, [[0, 2], [2]], [0.0, t_a + 20.0])
    assert traj.speed_m_s[1] == pytest.approx(V10) and traj.speed_m_s[2] == pytest.approx(V30)
    enc = detect_encounters(ConflictZones.build(graph, SEP), traj)
    assert len(enc) == 1
    e = enc.iloc[0]
    t_b = t_a + 20.0
    t_meet = (V30 * t_b - V10 * t_a) / (V30 - V10)  # both 154.3 m along
    half = SEP / fx(graph) / (V30 - V10)
    assert e["kind"] == "following"
    assert e["t_min_s"] == pytest.approx(t_meet, abs=1e-9)
    assert e["start_s"] == pytest.approx(t_meet - half, abs=1e-9)
    assert e["end_s"] == pytest.approx(t_meet + half, abs=1e-9)
    assert e["min_distance_m"] == pytest.approx(0.0, abs=1e-6)


# --- waiting at a node, and where waiting is allowed ----------------------------------

WAIT_NODES = {1: (-300, 0), 2: (300, 0), 5: (0, -300), 6: (0, -40), 7: (0, -20),
              8: (0, -500), 9: (0, -100)}
WAIT_SEGS = [(1, 2), (8, 9), (9, 5), (5, 6), (6, 7)]


def test_an_aircraft_waiting_near_a_taxiway_is_an_at_node_encounter():
    graph = graph_of(WAIT_NODES, WAIT_SEGS)
    # aircraft 0: north 5 -> 6, waits 100 s at node 6 (40 m from the x axis), then on to 7
    route = [6, 8]
    traj = build_trajectories(graph, [route, [0]], [0.0, 30.0],
                              waits=[np.array([0.0, 100.0]), np.array([0.0])])
    enc = detect_encounters(ConflictZones.build(graph, SEP), traj)
    assert len(enc) == 1
    e = enc.iloc[0]
    # B at x(t) = v (t - 30) - 300 (scale fx), A 40 m (scale F) south of the axis
    half = math.sqrt(SEP ** 2 - (40 * F) ** 2) / fx(graph) / V30
    assert e["kind"] == "at_node"
    assert e["start_s"] == pytest.approx(30 + 300 / V30 - half, abs=1e-9)
    assert e["end_s"] == pytest.approx(30 + 300 / V30 + half, abs=1e-9)
    assert e["min_distance_m"] == pytest.approx(40 * F, rel=1e-9)
    summary = summarize_encounters(enc, 2)
    assert summary["encounters_per_100"] == 50.0 and summary["distinct_pairs"] == 1
    assert summary["aircraft_in_loss"] == 2


def test_waiting_allowed_clear_nodes_stands_holding_positions_never_junctions_or_runways():
    nodes = {1: (-300, 0), 2: (300, 0), 3: (0, 0), 5: (0, -300), 6: (0, -40), 9: (0, -100),
             10: (0, -50), 11: (0, -90), 12: (0, -200), 13: (500, 0)}
    segs = [(1, 3), (3, 2), (5, 12), (12, 11), (11, 10), (10, 6), (6, 3), (2, 13)]
    node_frame, seg_frame = make_frames(nodes, segs)
    seg_frame.loc[[0, 1], "aeroway"] = "runway"  # the x axis to node 2 is a runway
    node_frame["kind"] = node_frame["node_id"].map({11: "holding_position", 13: "stand"}
                                                   ).fillna("junction")
    from pipeline.network import Network

    graph = StateGraph.build(Network.from_frames(node_frame, seg_frame))
    zones = ConflictZones.build(graph, SEP, strip_half_width_m=75.0)
    ok = dict(zip(graph.net.node_ids.tolist(), waiting_allowed(zones).tolist(), strict=True))
    assert ok[3] is False  # a junction of degree 3 (and on the runway)
    assert ok[2] is False  # on the runway (degree 2)
    assert ok[6] is False and ok[10] is False  # inside the 75 m strip (40 m, 50 m)
    assert ok[11] is True  # holding position 90 m from the centreline
    assert ok[12] is True  # degree 2, 200 m from anything else
    assert ok[13] is True  # stand (at the end of a taxiway from the runway end)
    assert ok[5] is True  # dead end, clear
    # in the strip: 1, 3, 2 on the centreline, 6 and 10 (40, 50 m); 13 is 200 m past its end
    assert zones.intersection.sum() == 1 and zones.node_in_strip.sum() == 5
    node_zone = zones.node_zones
    assert set(node_zone["node_id"]) == {3}
    # the stretch of segment 0 (u at x=-300, 30 pieces of 10 fx) within 60 m of the junction
    # at x = 0: 300 fx - 60 falls in the piece from 230 fx
    row = node_zone[node_zone["segment"] == 0].iloc[0]
    k = fx(graph)
    assert row["s0_m"] == pytest.approx(230 * k) and row["s1_m"] == pytest.approx(300 * k)


def test_no_encounter_between_aircraft_of_different_samples_or_one_aircraft():
    graph = graph_of({1: (0, 0), 2: (0, 500)}, [(1, 2)])
    traj = build_trajectories(graph, [[0], [1]], [0.0, 0.0], sample=[0, 1])
    assert detect_encounters(ConflictZones.build(graph, SEP), traj).empty


def test_zones_are_cached_per_geometry_not_per_object():
    a, b = parallel(40), parallel(40)  # two StateGraph objects, one geometry
    za, zb = zones_for(a), zones_for(b)
    assert za.zones is zb.zones and zb.graph is b
    zc = zones_for(parallel(80))
    assert zc.zones is not za.zones and len(zc.zones) == 2


# --- the real LFPO graph ----------------------------------------------------------------

@pytest.mark.airports
def test_lfpo_zones_find_the_six_taxiway_crossings_without_a_node(lfpo_graph):
    zones = ConflictZones.build(lfpo_graph, SEP)
    z, net = zones.zones, lfpo_graph.net
    aeroway = net.segments["aeroway"].astype(str).to_numpy()
    cross = z[(z["kind"] == "crossing")
              & (aeroway[z["segment_a"]] == "taxiway") & (aeroway[z["segment_b"]] == "taxiway")]
    assert len(cross) == 6  # issue 10: LFPO has 6 taxiway-taxiway crossings without a node
    assert (cross["min_distance_m"] == 0).all()
    shared = ((net.seg_u[cross["segment_a"]] == net.seg_u[cross["segment_b"]])
              | (net.seg_u[cross["segment_a"]] == net.seg_v[cross["segment_b"]])
              | (net.seg_v[cross["segment_a"]] == net.seg_u[cross["segment_b"]])
              | (net.seg_v[cross["segment_a"]] == net.seg_v[cross["segment_b"]]))
    assert not shared.any()
    # every segment is in conflict with itself; waiting never at a junction or on a runway
    assert (z["kind"] == "same").sum() == net.n_segments
    allowed = waiting_allowed(zones)
    assert not allowed[net.degree() >= 3].any()
    assert not allowed[zones.node_on_runway].any()
    kind = net.nodes["kind"].astype(str).to_numpy()
    stand = np.isin(kind, ["stand", "gate"])
    # a stand or gate passed on the way is waited at only if clear of other segments
    # (before pushback an aircraft waits there as a gate delay, whatever the node)
    assert not allowed[stand & ~zones.node_clear].any()
    assert allowed[stand & zones.node_clear & (net.degree() <= 2) & ~zones.node_in_strip].all()
    assert stand.sum() > 200 and (stand & ~zones.node_clear).sum() > 0

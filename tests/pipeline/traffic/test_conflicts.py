"""Trajectories and conflicts on hand-made graphs, with hand-checked times.

Speeds: 30 kt = 15.4333 m/s, 10 kt = 5.1444 m/s; 60 m of separation is
3.888 s at 30 kt and 11.663 s at 10 kt.
"""

from __future__ import annotations

import pytest

from pipeline.config import SimulateConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.traffic.conflicts import detect_conflicts, node_holds, summarize_conflicts
from pipeline.traffic.trajectory import Polylines, build_trajectories, positions_at
from tests.graphs import make_network
from tests.pipeline.traffic.layouts import cross, line, merge

V30, V10 = 30 * KNOT_M_S, 10 * KNOT_M_S


def test_times_follow_the_cost_model_speeds():
    g = merge()
    traj = build_trajectories(g, [[4, 2], [0, 2]], [0.0, 10.0])
    side = 300 * 2 ** 0.5
    assert traj.t_exit[0] == pytest.approx(side / V30)  # first leg: theta 0, straight
    assert traj.theta_deg[1] == pytest.approx(45.0)
    assert traj.t_exit[1] - traj.t_enter[1] == pytest.approx(600 / V10)
    assert traj.arrival_s[1] == pytest.approx(10 + 900 / V30)
    assert traj.taxi_time_s.tolist() == pytest.approx([side / V30 + 600 / V10, 900 / V30])


def test_turn_delay_adds_seconds_before_turns_only():
    g = merge()
    plain = build_trajectories(g, [[4, 2], [0, 2]])
    delayed = build_trajectories(g, [[4, 2], [0, 2]], sim=SimulateConfig(turn_delay_s=5.0))
    assert (delayed.arrival_s - plain.arrival_s).tolist() == pytest.approx([5.0, 0.0])
    assert delayed.delay_s.tolist() == pytest.approx([5.0, 0.0])


def test_node_conflict_when_crossing_within_the_separation_time():
    g = cross()
    # A passes C at 300 / V30 = 19.438 s and holds it until 60 m beyond: + 3.888 s.
    hit = detect_conflicts(g, build_trajectories(g, [[0, 2], [4, 6]], [0.0, 2.0]))
    assert hit["type"].tolist() == ["node"]
    row = hit.iloc[0]
    assert row.time_s == pytest.approx(2.0 + 300 / V30)  # when B reaches C
    assert (row.aircraft_a, row.aircraft_b, row.node_id) == (0, 1, 2)
    assert (row.x_m, row.y_m) == pytest.approx((0.0, 0.0), abs=0.5)
    clear = detect_conflicts(g, build_trajectories(g, [[0, 2], [4, 6]], [0.0, 4.0]))
    assert clear.empty  # B reaches C at 23.438 s > 23.326 s


def test_head_on_conflict_meets_where_hand_computed():
    g = line()
    hit = detect_conflicts(g, build_trajectories(g, [[0], [1]], [0.0, 10.0]))
    assert hit["type"].tolist() == ["head_on"]
    row = hit.iloc[0]
    # v t + v (t - 10) = 600  ->  t = 600 / (2 v) + 5 = 24.438 s, at v t = 377.2 m from node 1
    assert row.time_s == pytest.approx(600 / (2 * V30) + 5.0)
    assert row.fraction == pytest.approx(V30 * row.time_s / 600)
    assert row.y_m - (-300) == pytest.approx(V30 * row.time_s, abs=1.0)
    assert detect_conflicts(g, build_trajectories(g, [[0], [1]], [0.0, 600 / V30 + 5])).empty


def test_closing_conflict_when_a_faster_follower_catches_up():
    g = merge()
    t_lead_in = 300 * 2 ** 0.5 / V30  # leader enters C->N at 27.49 s, at 10 kt
    start_b = t_lead_in + 20.0 - 300 / V30  # follower enters C->N 20 s later, at 30 kt
    hit = detect_conflicts(g, build_trajectories(g, [[4, 2], [0, 2]], [0.0, start_b]))
    assert hit["type"].tolist() == ["closing"]
    row = hit.iloc[0]
    # gap 20 s * V10 = 102.9 m shrinks at V30 - V10: reaches 60 m after 4.17 s
    dt = (20.0 * V10 - 60.0) / (V30 - V10)
    assert row.time_s == pytest.approx(t_lead_in + 20.0 + dt)
    assert row.fraction == pytest.approx(V30 * dt / 600)
    assert (row.aircraft_a, row.aircraft_b, row.segment_id) == (0, 1, 1)


def test_no_closing_when_the_leader_leaves_first():
    g = merge()
    t_lead_in = 300 * 2 ** 0.5 / V30
    # follower enters when the leader has 70 m left: it cannot close to 60 m first
    t_f = t_lead_in + 600 / V10 - 70 / V10
    traj = build_trajectories(g, [[4, 2], [0, 2]], [0.0, t_f - 300 / V30])
    found = detect_conflicts(g, traj)
    assert "closing" not in set(found["type"])


def test_too_close_at_entry_is_a_node_conflict_not_closing():
    g = merge()
    t_lead_in = 300 * 2 ** 0.5 / V30
    start_b = t_lead_in + 5.0 - 300 / V30  # enters C 5 s after the leader: 25.7 m behind
    found = detect_conflicts(g, build_trajectories(g, [[4, 2], [0, 2]], [0.0, start_b]))
    assert set(found["type"]) == {"node"}


def test_arrived_aircraft_that_stays_blocks_its_destination():
    g = cross()
    # A ends at C (W->C), B passes C a minute later.
    traj = build_trajectories(g, [[0], [4, 6]], [0.0, 60.0])
    assert detect_conflicts(g, traj).empty
    stay = SimulateConfig(after_arrival="stay")
    found = detect_conflicts(g, traj, stay)
    assert found["type"].tolist() == ["node"]
    assert found.iloc[0].time_s == pytest.approx(60 + 300 / V30)


def test_conflicts_only_within_a_sample():
    g = line()
    traj = build_trajectories(g, [[0], [1]], [0.0, 10.0], sample=[0, 1])
    assert detect_conflicts(g, traj).empty


def test_holds_span_arrival_to_separation_beyond():
    g = cross()
    holds = node_holds(build_trajectories(g, [[0, 2]]), SimulateConfig())
    assert holds.node.tolist() == [0, 1, 2]  # W, C, then the destination E
    assert holds.t1.tolist() == pytest.approx([60 / V30, 300 / V30 + 60 / V30,
                                               600 / V30 + 60 / V30])


def test_summary_counts_per_100_movements():
    g = cross()
    found = detect_conflicts(g, build_trajectories(g, [[0, 2], [4, 6]], [0.0, 2.0]))
    summary = summarize_conflicts(found, 2)
    assert summary["node_per_100"] == 50.0
    assert summary["conflicting_pairs"] == 1


def test_positions_interpolate_the_polyline():
    g = line()
    traj = build_trajectories(g, [[0]], [0.0])
    at = positions_at(traj, Polylines.of(g), 300 / V30)
    assert float(at.y[0]) == pytest.approx(0.0, abs=0.5)  # halfway, the mean latitude
    assert bool(at.moving[0])


def test_negative_node_ids_are_located_at_their_node():
    # build-graph gives made-up nodes (stand snaps) negative ids
    nodes = {-1: (-300, 0), -2: (0, 0), -3: (300, 0), -4: (0, -300), -5: (0, 300)}
    g = StateGraph.build(make_network(nodes, [(-1, -2), (-2, -3), (-4, -2), (-2, -5)]))
    hit = detect_conflicts(g, build_trajectories(g, [[0, 2], [4, 6]], [0.0, 2.0]))
    assert hit["type"].tolist() == ["node"]
    assert int(hit.iloc[0].node_id) == -2
    assert (hit.iloc[0].x_m, hit.iloc[0].y_m) == pytest.approx((0.0, 0.0), abs=0.5)
    on_segment = detect_conflicts(g, build_trajectories(g, [[0], [1]], [0.0, 5.0]))
    assert on_segment["type"].tolist() == ["head_on"] and on_segment["node_id"].isna().all()

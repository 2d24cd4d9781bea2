"""RL candidate slots (pipeline.rl.slots) on hand-made graphs with hand-checked orders."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.cost_model import StateGraph
from pipeline.errors import GraphError
from pipeline.rl.slots import arrival_ok, candidates, departure_candidates, departure_ok
from tests.graphs import make_network

# A cross at node 2: 1 south of it, 3 north, 4 east, 5 west, 6 north-east (45 deg).
CROSS = {1: (0, -100), 2: (0, 0), 3: (0, 100), 4: (100, 0), 5: (-100, 0), 6: (100, 100)}
CROSS_SEGS = [(1, 2), (2, 3), (2, 4), (2, 5), (2, 6)]


def test_candidate_slots_are_ordered_by_heading_change_then_bearing() -> None:
    graph = StateGraph.build(make_network(CROSS, CROSS_SEGS))
    slot_state, slot_cost = candidates(graph, n_max=5)
    targets = [int(graph.net.node_ids[graph.head[s]]) for s in slot_state[0]]
    # straight (0), north-east (45), east (90, bearing 90), west (90, bearing 270), back (180)
    assert targets == [3, 6, 4, 5, 1]
    assert np.isinf(slot_cost[0, 4]) and np.isfinite(slot_cost[0, :4]).all()


def test_too_small_n_max_is_reported_with_the_fix() -> None:
    graph = StateGraph.build(make_network(CROSS, CROSS_SEGS))
    with pytest.raises(GraphError, match=r"set env\.n_max to at least 4"):
        candidates(graph, n_max=3)


def test_departure_candidates_flag_nodes_that_do_not_fit() -> None:
    graph = StateGraph.build(make_network(CROSS, CROSS_SEGS))
    slot_state, _, fits = departure_candidates(graph, n_max=4)
    centre = graph.net.node_index(2)
    assert not fits[centre] and fits.sum() == 5
    assert (slot_state[centre] >= 0).all()


def test_a_oneway_segment_into_a_node_takes_no_departure_slot() -> None:
    # Six spokes at node 0; the spoke from 6 is one-way into 0, so 5 departures remain.
    spokes = {k: (100 * np.sin(np.radians(60 * k)), 100 * np.cos(np.radians(60 * k)))
              for k in range(1, 7)}
    nodes = {0: (0, 0), **spokes}
    graph = StateGraph.build(make_network(nodes, [(k, 0) for k in range(1, 7)], oneway=[5]))
    slot_state, slot_cost, fits = departure_candidates(graph, n_max=5)
    centre = graph.net.node_index(0)
    departures = graph.departure_costs(centre)[0]
    assert fits[centre] and len(departures) == 5
    assert sorted(slot_state[centre].tolist()) == sorted(departures.tolist())
    assert np.isfinite(slot_cost[centre]).all()


def test_departure_and_arrival_rules_follow_the_slots_and_one_way_flags() -> None:
    # 1 -> 2 one-way north, 2 - 3 two-way: nobody departs from 2 towards 1 or arrives at 1.
    nodes = {1: (0, 0), 2: (0, 100), 3: (0, 200)}
    graph = StateGraph.build(make_network(nodes, [(1, 2), (2, 3)], oneway=[0]))
    assert departure_ok(graph).tolist() == [True, True, True]
    assert arrival_ok(graph).tolist() == [False, True, True]
    cross = StateGraph.build(make_network(CROSS, CROSS_SEGS))
    centre = cross.net.node_index(2)
    assert departure_ok(cross)[centre] and not departure_ok(cross, 4)[centre]

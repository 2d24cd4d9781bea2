"""The router on hand-made graphs with hand-checked routes and costs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.config import RouteConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import RoutingError
from pipeline.router import (
    astar,
    cached_cost_to_go_table,
    cost_to_go,
    cost_to_go_table,
    destination_of,
    route_from_cost_to_go,
)
from tests.graphs import DETOUR, DETOUR_SEGS, make_network

STRAIGHT = 30 * KNOT_M_S
TURN = 10 * KNOT_M_S


def build(nodes: dict, segments: list, **kwargs: object) -> StateGraph:
    return StateGraph.build(make_network(nodes, segments, **kwargs))


def idx(graph: StateGraph, node_id: int) -> int:
    return graph.net.node_index(node_id)


def all_three(graph: StateGraph, origin_id: int, dest_id: int):
    """A*, the single cost-to-go and a table row: the same route and cost."""
    o, d = idx(graph, origin_id), idx(graph, dest_id)
    by_astar = astar(graph, o, d)
    ctg = cost_to_go(graph, d)
    by_ctg = route_from_cost_to_go(graph, ctg, o)
    row = cost_to_go_table(graph, np.array([d]))[0]
    by_row = route_from_cost_to_go(graph, row, o, destination=d)
    assert by_astar.cost_s == pytest.approx(by_ctg.cost_s, abs=1e-9)
    assert by_row.cost_s == pytest.approx(by_astar.cost_s, rel=1e-6)
    assert list(by_astar.states) == list(by_ctg.states)
    assert by_astar.cost_s == pytest.approx(graph.route_cost(by_astar.states), abs=1e-9)
    return by_astar


def test_sharp_turn_makes_the_router_take_the_longer_legal_way() -> None:
    graph = build(DETOUR, DETOUR_SEGS)
    route = all_three(graph, 1, 3)
    assert list(route.node_ids) == [1, 2, 4, 5, 3]
    assert route.cost_s == pytest.approx(100 / STRAIGHT + (100 + 60 + 40) / TURN + 27.0)
    assert route.taxi_time_s == pytest.approx(100 / STRAIGHT + 200 / TURN)
    assert route.length_m == pytest.approx(300.0)
    assert route.n_nodes == 5
    assert route.max_turn_deg == pytest.approx(90.0)
    assert list(route.theta_deg) == pytest.approx([0, 90, 90, 90])
    assert list(route.speed_kt) == [30, 10, 10, 10]
    assert list(route.segment_ids) == [0, 2, 3, 4] and route.forward.all()


def test_route_json_has_the_documented_fields() -> None:
    route = astar(build(DETOUR, DETOUR_SEGS), 0, 2)
    data = json.loads(json.dumps(route.to_dict()))
    assert data["nodes"] == [1, 2, 4, 5, 3]
    assert data["segments"][0] == {"segment_id": 0, "forward": True}
    assert set(data) == {"nodes", "segments", "cost_s", "taxi_time_s", "length_m", "n_nodes",
                         "max_turn_deg", "end_cost_s"}


def test_wider_max_turn_allows_the_short_way() -> None:
    net = make_network(DETOUR, DETOUR_SEGS)
    graph = StateGraph.build(net, RouteConfig(max_turn_deg=150))
    route = astar(graph, 0, 2)
    assert list(route.node_ids) == [1, 2, 3]
    assert route.max_turn_deg == pytest.approx(135.0)


# T can only be reached by driving north past J, round the teardrop loop at N, and back.
LOOP = {1: (0, -100), 2: (0, 0), 3: (0, 100), 4: (30, -100)}
LOOP_SEGS = [(1, 2), (2, 3), (3, 3, [(40, 180), (-40, 180)]), (2, 4)]


def test_destination_only_reachable_through_a_loop() -> None:
    graph = build(LOOP, LOOP_SEGS)
    route = all_three(graph, 1, 4)
    assert list(route.node_ids) == [1, 2, 3, 3, 2, 4]
    assert route.max_turn_deg <= 90.0
    assert route.segment_ids[2] == 2  # the loop


def test_without_the_loop_the_destination_is_unreachable_and_says_why() -> None:
    graph = build(LOOP, [s for s in LOOP_SEGS if s[0] != s[1]])
    with pytest.raises(RoutingError, match=r"respects max_turn_deg=90 and no U-turns"):
        astar(graph, idx(graph, 1), idx(graph, 4))
    with pytest.raises(RoutingError, match=r"respects max_turn_deg"):
        route_from_cost_to_go(graph, cost_to_go(graph, idx(graph, 4)), idx(graph, 1),
                              destination=idx(graph, 4))


def test_a_dead_end_is_never_entered_unless_it_is_the_destination() -> None:
    # a cross at J: O south, T north, dead end D east; a spur E west
    nodes = {1: (0, -100), 2: (0, 0), 3: (0, 100), 4: (100, 0), 5: (-100, 0)}
    graph = build(nodes, [(1, 2), (2, 3), (2, 4), (2, 5)])
    ctg = cost_to_go(graph, idx(graph, 3))
    into_dead_end = 2 * 2  # segment 2 driven J -> D
    assert np.isinf(ctg[into_dead_end])
    assert ctg[0] == pytest.approx(100 / STRAIGHT)  # O -> J, then straight on
    route = all_three(graph, 1, 3)
    assert 4 not in route.node_ids
    assert list(all_three(graph, 1, 4).node_ids) == [1, 2, 4]


def test_parallel_segments_the_curved_one_allows_the_next_turn() -> None:
    # A-B straight north and A-B bending east; B -> T needs to arrive heading north-west.
    nodes = {1: (0, 0), 2: (0, 100), 3: (-100, 60)}
    graph = build(nodes, [(1, 2), (1, 2, [(60, 50)]), (2, 3)])
    route = all_three(graph, 1, 3)
    assert list(route.segment_ids) == [1, 2]
    assert route.max_turn_deg == pytest.approx(61.6, abs=0.1)
    # to B itself the straight one wins
    assert list(all_three(graph, 1, 2).segment_ids) == [0]


def test_one_way_segment_forces_the_long_way() -> None:
    # a square 1-2-3-4 with a diagonal; 1 -> 3 diagonal is one-way 3 -> 1
    nodes = {1: (0, 0), 2: (100, 0), 3: (100, 100)}
    graph = build(nodes, [(3, 1), (1, 2), (2, 3)], oneway=[0])
    route = all_three(graph, 1, 3)
    assert list(route.node_ids) == [1, 2, 3]


def test_zero_length_segment_is_an_edge_for_csgraph() -> None:
    # scipy's csgraph must keep explicit zero weights: A-B has length 0 and costs 0.
    nodes = {1: (0, 0), 2: (0, 100), 3: (0, 100), 4: (0, 200)}
    graph = build(nodes, [(1, 2), (2, 3), (3, 4)])
    assert graph.transition_cost(0, 2) == 0.0
    ctg = cost_to_go(graph, idx(graph, 4))
    assert ctg[0] == pytest.approx(100 / STRAIGHT)
    assert cost_to_go_table(graph, np.array([idx(graph, 4)]))[0, 0] == pytest.approx(
        100 / STRAIGHT)
    assert list(all_three(graph, 1, 4).node_ids) == [1, 2, 3, 4]


def test_departure_heading_limits_the_first_move() -> None:
    graph = build(DETOUR, DETOUR_SEGS)
    j, t = idx(graph, 2), idx(graph, 3)
    route = astar(graph, j, t)  # theta 0: straight to T
    assert list(route.node_ids) == [2, 3]
    with pytest.raises(RoutingError, match="departure heading 0"):
        astar(graph, j, idx(graph, 1), heading_deg=0.0)  # 1 is behind
    headed = astar(graph, j, t, heading_deg=90.0)
    assert headed.theta_deg[0] == pytest.approx(45.0)
    assert headed.cost_s == pytest.approx(graph.route_cost(headed.states, heading_deg=90.0))
    assert route_from_cost_to_go(graph, cost_to_go(graph, t), j, 90.0).cost_s == pytest.approx(
        headed.cost_s)


def test_unreachable_components_and_same_node_are_clear_errors() -> None:
    nodes = {1: (0, 0), 2: (0, 100), 3: (500, 0), 4: (500, 100)}
    graph = build(nodes, [(1, 2), (3, 4)])
    with pytest.raises(RoutingError, match="different connected components"):
        astar(graph, 0, 3)
    with pytest.raises(RoutingError, match="different connected components"):
        route_from_cost_to_go(graph, cost_to_go(graph, 3), 0, destination=3)
    with pytest.raises(RoutingError, match="same node 1"):
        astar(graph, 0, 0)
    with pytest.raises(RoutingError, match="outside the graph"):
        astar(graph, 0, 9)


def test_cost_to_go_is_zero_at_the_destination_and_inf_when_unreachable() -> None:
    graph = build(DETOUR, DETOUR_SEGS)
    t = idx(graph, 3)
    ctg = cost_to_go(graph, t)
    assert (ctg[graph.head == t] == 0).all()
    assert destination_of(graph, ctg) == t
    table = cost_to_go_table(graph, np.arange(graph.net.n_nodes))
    assert table.dtype == np.float32 and table.shape == (5, graph.n_states)
    for d in range(graph.net.n_nodes):
        np.testing.assert_allclose(table[d], cost_to_go(graph, d), rtol=1e-6)
    exact = cost_to_go_table(graph, np.arange(graph.net.n_nodes), np.float64)
    assert exact.dtype == np.float64
    for d in range(graph.net.n_nodes):
        np.testing.assert_array_equal(exact[d], cost_to_go(graph, d))


def test_table_cache_is_reused_and_rebuilt_when_corrupt(tmp_path) -> None:
    graph = build(DETOUR, DETOUR_SEGS)
    dest = np.arange(graph.net.n_nodes)
    first = cached_cost_to_go_table(graph, dest, tmp_path, "fp-1")
    (npy,) = tmp_path.glob("route-table-*.npy")
    meta = json.loads(npy.with_suffix(".json").read_text())
    assert meta["key"]["graph_fingerprint"] == "fp-1"
    assert meta["key"]["route"]["max_turn_deg"] == 90.0
    again = cached_cost_to_go_table(graph, dest, tmp_path, "fp-1")
    np.testing.assert_array_equal(first, again)
    np.save(npy, np.zeros_like(first))  # tampered: sha256 no longer matches
    np.testing.assert_array_equal(cached_cost_to_go_table(graph, dest, tmp_path, "fp-1"), first)
    cached_cost_to_go_table(graph, dest, tmp_path, "fp-2")  # another graph: another file
    assert len(list(tmp_path.glob("route-table-*.npy"))) == 2


def test_table_cache_tells_apart_graphs_with_the_same_states_count(tmp_path) -> None:
    # Same artifact fingerprint, route config and number of states, but J-T turns 135 deg
    # in one graph and 45 deg in the other: its transitions differ, so must its cache entry
    # (training builds such a modified graph with fit_graph(oversize="drop")).
    sharp = build(DETOUR, DETOUR_SEGS)
    mild = build({**DETOUR, 3: (-60, 160)}, DETOUR_SEGS)
    assert sharp.n_states == mild.n_states
    assert not np.array_equal(sharp.trans_dst, mild.trans_dst)
    dest = np.arange(sharp.net.n_nodes)
    first = cached_cost_to_go_table(sharp, dest, tmp_path, "fp-1")
    second = cached_cost_to_go_table(mild, dest, tmp_path, "fp-1")
    assert len(list(tmp_path.glob("route-table-*.npy"))) == 2
    np.testing.assert_array_equal(second, cost_to_go_table(mild, dest))
    assert not np.array_equal(first, second, equal_nan=True)
    np.testing.assert_array_equal(cached_cost_to_go_table(sharp, dest, tmp_path, "fp-1"), first)

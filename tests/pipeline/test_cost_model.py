"""The DESIGN §4 cost model on hand-made graphs with hand-checked numbers."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import RouteConfig
from pipeline.cost_model import KNOT_M_S, StateGraph, heading_change
from pipeline.network import Network
from tests.graphs import make_network

STRAIGHT = 30 * KNOT_M_S  # m/s
TURN = 10 * KNOT_M_S

# A cross at node 2: 1 south of it, 3 north, 4 east, 5 west, 6 north-east (45 deg).
CROSS = {1: (0, -100), 2: (0, 0), 3: (0, 100), 4: (100, 0), 5: (-100, 0), 6: (100, 100)}
CROSS_SEGS = [(1, 2), (2, 3), (2, 4), (2, 5), (2, 6)]


def test_heading_change_wraps_and_is_symmetric() -> None:
    assert heading_change(10.0, 350.0) == pytest.approx(20.0)
    assert heading_change(0.0, 180.0) == pytest.approx(180.0)
    assert heading_change(270.0, 90.0) == pytest.approx(180.0)


def test_transitions_at_a_cross_are_priced_by_hand() -> None:
    graph = StateGraph.build(make_network(CROSS, CROSS_SEGS))
    north_from_1 = 0  # state 2*0: segment (1, 2) driven 1 -> 2, heading north
    dst, cost = graph.successors(north_from_1)
    by_target = {int(graph.net.node_ids[graph.head[b]]): c for b, c in zip(dst, cost, strict=True)}
    # straight on to 3: 100 m at 30 kt, no turn
    assert by_target[3] == pytest.approx(100 / STRAIGHT)
    # right turn to 4: 90 deg > 30 -> turn speed, plus 9 s of penalty
    assert by_target[4] == pytest.approx(100 / TURN + 9.0)
    assert by_target[5] == pytest.approx(100 / TURN + 9.0)
    # 45 deg to 6: 141.42 m at turn speed + 4.5 s
    assert by_target[6] == pytest.approx(np.hypot(100, 100) / TURN + 4.5)
    # no U-turn back to 1
    assert 1 not in by_target


def test_sharp_turn_is_forbidden_and_max_turn_is_configurable() -> None:
    nodes = {1: (0, 0), 2: (0, 100), 3: (50, 20)}  # 2 -> 3 turns by about 148 deg
    net = make_network(nodes, [(1, 2), (2, 3)])
    assert len(StateGraph.build(net).successors(0)[0]) == 0
    wide = StateGraph.build(net, RouteConfig(max_turn_deg=180))
    assert len(wide.successors(0)[0]) == 1


def test_curved_segment_is_driven_at_turn_speed() -> None:
    # 2 -> 3 leaves straight north but bends east through a via point: curvature 45 deg.
    nodes = {1: (0, -100), 2: (0, 0), 3: (100, 200)}
    net = make_network(nodes, [(1, 2), (2, 3, [(0, 100)])])
    assert net.curvature_deg[1] == pytest.approx(45.0)
    graph = StateGraph.build(net)
    _, (c,) = graph.successors(0)
    assert c == pytest.approx(net.length_m[1] / TURN)  # theta 0, but curvature 45 > 30


def test_oneway_segment_cannot_be_driven_backwards() -> None:
    nodes = {1: (0, 0), 2: (0, 100), 3: (0, 200)}
    graph = StateGraph.build(make_network(nodes, [(1, 2), (2, 3)], oneway=[1]))
    assert len(graph.successors(0)[0]) == 1  # north on is fine
    assert not graph.enabled[3]  # state 3 drives the one-way segment 3 -> 2
    assert 3 not in graph.trans_dst
    assert 3 not in graph.departure_costs(graph.net.node_index(3))[0]


def test_segment_speed_limit_caps_the_straight_and_turn_speeds() -> None:
    # 1 -> 2 -> 3 straight north, 2 -> 4 east; segment 2 -> 3 is a 5 kt stand link and
    # 2 -> 4 a 15 kt taxilane (annotate-segments' speed_limit_kt column).
    nodes = {1: (0, -100), 2: (0, 0), 3: (0, 100), 4: (100, 0)}
    net = make_network(nodes, [(1, 2), (2, 3), (2, 4)])
    net.segments["speed_limit_kt"] = [30.0, 5.0, 15.0]
    graph = StateGraph.build(Network.from_frames(net.nodes, net.segments))
    dst, cost = graph.successors(0)
    by_target = {int(graph.net.node_ids[graph.head[b]]): c for b, c in zip(dst, cost, strict=True)}
    assert by_target[3] == pytest.approx(100 / (5 * KNOT_M_S))  # straight, but at 5 kt
    assert by_target[4] == pytest.approx(100 / TURN + 9.0)  # the turn speed is already lower
    fast = RouteConfig(turn_speed_kt=25.0)
    faster = StateGraph.build(Network.from_frames(net.nodes, net.segments), fast)
    _, cost = faster.successors(0)
    assert sorted(cost) == pytest.approx(sorted([100 / (5 * KNOT_M_S), 100 / (15 * KNOT_M_S) + 9]))
    assert graph.start_speed_kt[2] == 5.0 and graph.start_cost[2] == pytest.approx(
        100 / (5 * KNOT_M_S))


def test_route_cost_sums_departure_and_transitions() -> None:
    graph = StateGraph.build(make_network(CROSS, CROSS_SEGS))
    assert graph.route_cost([0, 2]) == pytest.approx(100 / STRAIGHT + 100 / STRAIGHT)
    assert graph.route_cost([0, 1]) == float("inf")  # the U-turn


def _stand_graph(free: bool) -> StateGraph:
    """A taxilane 1 - 2 - 3 (west to east), a stand 9 north of 2 on a link 2 - 9.

    The link leaves the lane at 91 degrees from one side and 89 from the other,
    as snapped stand links do.
    """
    x_stand = 100 * np.tan(np.radians(1.0))
    nodes = {1: (-100, 0), 2: (0, 0), 3: (100, 0), 9: (x_stand, 100)}
    net = make_network(nodes, [(1, 2), (2, 3), (2, 9)])
    net.nodes.loc[net.nodes["node_id"] == 9, "kind"] = "stand"
    return StateGraph.build(net, RouteConfig(free_turns_at_stands=free))


def test_stand_manoeuvres_ignore_max_turn_but_are_priced() -> None:
    strict, free = _stand_graph(False), _stand_graph(True)
    east_into_2, west_into_2 = 0, 3  # 1 -> 2 heading east; 3 -> 2 heading west
    east_from_2, west_from_2 = 2, 1  # 2 -> 3 and 2 -> 1
    onto_stand, off_stand = 4, 5  # 2 -> 9 (bearing 1 deg) and 9 -> 2 (bearing 181 deg)
    # strict DESIGN rule: the 91-degree sides cannot reach or leave the stand
    assert np.isfinite(strict.transition_cost(east_into_2, onto_stand))  # 89 deg
    assert strict.transition_cost(west_into_2, onto_stand) == float("inf")  # 91 deg
    assert np.isfinite(strict.transition_cost(off_stand, west_from_2))  # 89 deg
    assert strict.transition_cost(off_stand, east_from_2) == float("inf")  # 91 deg
    # apron manoeuvres: both sides, the heading change still priced
    cost = free.transition_cost(west_into_2, onto_stand)
    theta = heading_change(free.bearing_end[west_into_2], free.bearing_start[onto_stand])
    assert theta == pytest.approx(91.0, abs=0.01)
    assert cost == pytest.approx(free.length_m[onto_stand] / TURN + 0.1 * theta)
    assert np.isfinite(free.transition_cost(off_stand, east_from_2))  # pushback, then east
    assert free.transition_cost(onto_stand, off_stand) == float("inf")  # still no U-turn
    # elsewhere the limit holds: 1 -> 2 -> 1 is a U-turn, taxilane turns unchanged
    assert free.transition_cost(east_into_2, west_from_2) == float("inf")


def test_a_stand_on_a_through_route_is_an_ordinary_node() -> None:
    # Stand 2 sits between 1 and 3 (degree 2): the turn rule applies around it.
    nodes = {1: (0, 0), 2: (0, 100), 3: (50, 20)}
    net = make_network(nodes, [(1, 2), (2, 3)])
    net.nodes.loc[net.nodes["node_id"] == 2, "kind"] = "stand"
    graph = StateGraph.build(net)
    assert not graph.off_stand.any() and not graph.onto_stand.any()
    assert graph.transition_cost(0, 2) == float("inf")  # the 148-degree turn stays forbidden

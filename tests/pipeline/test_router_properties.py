"""Property tests: A*, cost-to-go and brute force agree on random small graphs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pipeline.config import RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError
from pipeline.router import astar, cost_to_go, cost_to_go_table, route_from_cost_to_go
from tests.graphs import make_network


@st.composite
def small_graphs(draw: st.DrawFn) -> tuple[StateGraph, int, int]:
    """A random connected multigraph of 4-7 nodes: a path-like tree plus up to 4 more
    segments (some curved through via points, so parallels and loops occur)."""
    n = draw(st.integers(4, 7))
    points = draw(st.lists(st.tuples(st.integers(-30, 30), st.integers(-30, 30)),
                           min_size=n, max_size=n, unique=True))
    nodes = {i + 1: (10.0 * x, 10.0 * y) for i, (x, y) in enumerate(points)}
    pairs = [(draw(st.integers(max(1, i - 1), i)), i + 1) for i in range(1, n)]  # path-like
    pairs += draw(st.lists(st.tuples(st.integers(1, n), st.integers(1, n)), max_size=4))
    segments = []
    for u, v in pairs:
        via = draw(st.lists(st.tuples(st.integers(-30, 30), st.integers(-30, 30)),
                            min_size=2 if u == v else 0, max_size=2))
        via = [(10.0 * x + 3.0, 10.0 * y + 7.0) for x, y in via]  # off the node grid
        segments.append((u, v, via) if via else (u, v))
    oneway = draw(st.lists(st.integers(0, len(segments) - 1), max_size=2, unique=True))
    params = RouteConfig(
        max_turn_deg=draw(st.sampled_from([60.0, 90.0, 90.0, 120.0, 180.0])),
        turn_penalty_s_per_deg=draw(st.sampled_from([0.0, 0.1, 1.0])),
        turn_speed_kt=draw(st.sampled_from([10.0, 10.0, 40.0])),  # faster than straight too
    )
    graph = StateGraph.build(make_network(nodes, segments, oneway=oneway), params)
    if draw(st.booleans()):  # the two ends of the path: long routes
        return graph, 0, n - 1
    origin = draw(st.integers(0, n - 1))
    other = draw(st.integers(0, n - 2))
    return graph, origin, other + (other >= origin)


def brute_force(graph: StateGraph, origin: int, destination: int,
                heading_deg: float | None = None) -> float:
    """Cheapest legal route by enumerating every route that repeats no state."""
    best = math.inf
    first, first_cost = graph.departure_costs(origin, heading_deg)
    stack = [(int(s), float(c), frozenset([int(s)])) for s, c in
             zip(first, first_cost, strict=True)]
    while stack:
        s, cost, seen = stack.pop()
        if graph.head[s] == destination:
            best = min(best, cost)
            continue
        for b, c in zip(*graph.successors(s), strict=True):
            if int(b) not in seen:
                stack.append((int(b), cost + float(c), seen | {int(b)}))
    return best


def check_route(graph: StateGraph, route, origin: int, destination: int,
                heading_deg: float | None = None) -> None:
    assert route.nodes[0] == origin and route.nodes[-1] == destination
    assert (graph.head[route.states[:-1]] == graph.tail[route.states[1:]]).all()
    assert not (route.states[1:] == np.bitwise_xor(route.states[:-1], 1)).any()  # no U-turn
    assert (route.theta_deg[route.turn_limited] <= graph.params.max_turn_deg + 1e-9).all()
    assert graph.enabled[route.states].all()
    assert route.cost_s == pytest.approx(graph.route_cost(route.states, heading_deg), abs=1e-9)
    assert route.cost_s == pytest.approx(float(route.seconds.sum()), abs=1e-9)
    assert route.n_nodes == len(route.states) + 1


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_graphs())
def test_astar_cost_to_go_and_brute_force_agree(case: tuple[StateGraph, int, int]) -> None:
    graph, origin, destination = case
    expected = brute_force(graph, origin, destination)
    ctg = cost_to_go(graph, destination)
    first, first_cost = graph.departure_costs(origin)
    via_ctg = float(np.min(first_cost + ctg[first], initial=math.inf))
    row = cost_to_go_table(graph, np.array([destination, origin]))[0]
    np.testing.assert_allclose(row, ctg, rtol=1e-6)
    event("unreachable" if math.isinf(expected) else "reachable")
    if math.isinf(expected):
        assert math.isinf(via_ctg)
        with pytest.raises(RoutingError, match="no route"):
            astar(graph, origin, destination)
        return
    assert via_ctg == pytest.approx(expected, rel=1e-9)
    by_astar = astar(graph, origin, destination)
    assert by_astar.cost_s == pytest.approx(expected, rel=1e-9)
    check_route(graph, by_astar, origin, destination)
    event(f"route of {min(len(by_astar.states), 4)}+ segments")
    by_ctg = route_from_cost_to_go(graph, ctg, origin, destination=destination)
    assert by_ctg.cost_s == pytest.approx(expected, rel=1e-9)
    check_route(graph, by_ctg, origin, destination)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_graphs(), st.floats(0.0, 359.0))
def test_with_a_departure_heading_the_three_still_agree(case: tuple[StateGraph, int, int],
                                                         heading: float) -> None:
    graph, origin, destination = case
    expected = brute_force(graph, origin, destination, heading)
    ctg = cost_to_go(graph, destination)
    if math.isinf(expected):
        with pytest.raises(RoutingError, match="no route"):
            astar(graph, origin, destination, heading)
        with pytest.raises(RoutingError, match="no route"):
            route_from_cost_to_go(graph, ctg, origin, heading, destination=destination)
        return
    for route in (astar(graph, origin, destination, heading),
                  route_from_cost_to_go(graph, ctg, origin, heading, destination=destination)):
        assert route.cost_s == pytest.approx(expected, rel=1e-9)
        check_route(graph, route, origin, destination, heading)

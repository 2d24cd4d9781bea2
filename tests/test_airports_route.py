"""The router on every shared airport: 200 random pairs each, the invariants of DESIGN §4.

Graphs are built in memory from the OSM mirror with the build-graph and
annotate-segments library functions (default config), once per airport.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from pipeline.annotate_segments import annotate
from pipeline.build_graph import build_graph
from pipeline.cost_model import StateGraph
from pipeline.network import Network
from pipeline.osm_reader import read_osm
from pipeline.plain_route import plain_routes, sharp_turns, wrong_way
from pipeline.router import astar, cost_to_go_table, heuristic, route_from_cost_to_go
from tests.conftest import airport_params

PAIRS = 200
SEED = 20240611
ASTAR_CHECKS = 10

pytestmark = pytest.mark.airports


@functools.cache
def airport_graph(mirror: Path, icao: str) -> StateGraph:
    built = build_graph(read_osm(mirror / f"{icao}.osm"))
    nodes, segments = annotate(built.nodes, built.segments)
    return StateGraph.build(Network.from_frames(nodes, segments.to_pandas()))


def random_pairs(n_nodes: int, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    origins = rng.integers(0, n_nodes, PAIRS)
    shift = rng.integers(1, n_nodes, PAIRS)
    return origins, (origins + shift) % n_nodes  # never the origin itself


def check_legal(graph: StateGraph, route, origin: int, destination: int) -> None:
    states = route.states
    assert route.nodes[0] == origin and route.nodes[-1] == destination
    assert (graph.head[states[:-1]] == graph.tail[states[1:]]).all()
    assert not (states[1:] == np.bitwise_xor(states[:-1], 1)).any()
    assert (route.theta_deg[route.turn_limited] <= graph.params.max_turn_deg + 1e-9).all()
    assert graph.enabled[states].all()
    assert route.cost_s == pytest.approx(graph.route_cost(states), rel=1e-12)


@pytest.mark.parametrize("icao", airport_params())
def test_random_pairs_respect_the_rules_and_agree(osm_mirror: Path, icao: str,
                                                  record_property) -> None:
    graph = airport_graph(osm_mirror, icao)
    origins, destinations = random_pairs(graph.net.n_nodes)
    unique = np.unique(destinations)
    table = cost_to_go_table(graph, unique)
    row_of = {int(d): i for i, d in enumerate(unique)}
    plain = plain_routes(graph, origins, destinations)
    reachable, plain_sharp, plain_paths, astar_done = 0, 0, 0, 0
    for o, d, p in zip(origins.tolist(), destinations.tolist(), plain, strict=True):
        row = table[row_of[d]]
        first, first_cost = graph.departure_costs(o)
        best = float(np.min(first_cost + row[first], initial=np.inf))
        if p is not None:
            plain_paths += 1
            plain_sharp += sharp_turns(p, graph.params.max_turn_deg) > 0
            if np.isfinite(best) and sharp_turns(p, graph.params.max_turn_deg) == 0 and \
                    wrong_way(graph, p) == 0:
                assert best <= p.cost_s * (1 + 1e-6)  # a legal plain route is no cheaper
        if not np.isfinite(best):
            continue
        reachable += 1
        route = route_from_cost_to_go(graph, row, o, destination=d)
        check_legal(graph, route, o, d)
        assert route.cost_s == pytest.approx(best, rel=1e-5)
        if astar_done < ASTAR_CHECKS:
            by_astar = astar(graph, o, d)
            check_legal(graph, by_astar, o, d)
            assert by_astar.cost_s == pytest.approx(best, rel=1e-5)
            astar_done += 1
    for d in unique[:5].tolist():  # the A* heuristic never overestimates (admissible)
        row = table[row_of[d]].astype(float)
        finite = np.isfinite(row)
        assert (heuristic(graph, d)[finite] <= row[finite] * (1 + 1e-6) + 1e-6).all()
    rate = plain_sharp / max(plain_paths, 1)
    record_property("reachable_pairs", reachable)
    record_property("plain_over_max_turn_rate", round(rate, 3))
    assert reachable >= PAIRS // 4, f"{icao}: only {reachable} of {PAIRS} pairs reachable"
    assert 0.05 <= rate <= 0.9, f"{icao}: plain shortest paths break the turn rule at {rate:.0%}"

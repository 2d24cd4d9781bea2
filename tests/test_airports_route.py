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
from tests.mirror import airport_params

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


# Reachable share of the 200 seeded pairs, measured 2026-12-13 (default route config, degree-1
# stand rule): 97-100 % at CYHZ, EDDF, EHAM, EHLE, KATL, KCLT, KDFW, KIAH, KJFK, KLAS, KLAX,
# KPHL, KPHX, LFPG, LFPO; 95 % LFBO, 94.5 % LIRF, 91.5 % LLBG. Every graph is one connected
# component, so a pair is lost only to the turn rules: below 90 % the router or the cost
# model has lost legal routes. EGCC reaches only 61 % (122): many of its junctions meet at
# 90 deg plus a fraction (max_turn_deg=90.5 reaches 184 pairs, 95 all 200), a property of
# its graph's bearings, not of the search; its own bound keeps it from getting worse.
MIN_REACHABLE = 0.90
MIN_REACHABLE_AT = {"EGCC": 0.55}
# Plain shortest paths with a turn over max_turn_deg (not at a stand), measured the same day:
# 7 % LFPO, 13-24 % at 11 airports (DESIGN §4: "roughly one route in five"), 26.5-44 % at
# KPHL, LFBO, KLAS, LLBG, KJFK, 61.5 % KDFW, 80 % EGCC (see above). The lower bound says the
# baseline does break the rule; the upper one that sharp_turns is not counting every turn.
PLAIN_SHARP_RATE = (0.05, 0.70)
PLAIN_SHARP_RATE_AT = {"EGCC": (0.05, 0.85)}


@pytest.mark.parametrize("icao", airport_params())
def test_random_pairs_respect_the_rules_and_agree(osm_mirror: Path, icao: str,
                                                  record_property) -> None:
    graph = airport_graph(osm_mirror, icao)
    origins, destinations = random_pairs(graph.net.n_nodes)
    unique = np.unique(destinations)
    exact = cost_to_go_table(graph, unique, np.float64)
    table = exact.astype(np.float32)  # what cost_to_go_table returns by default
    row_of = {int(d): i for i, d in enumerate(unique)}
    plain = plain_routes(graph, origins, destinations)
    reachable, plain_sharp, plain_paths, astar_done = 0, 0, 0, 0
    for o, d, p in zip(origins.tolist(), destinations.tolist(), plain, strict=True):
        first, first_cost = graph.departure_costs(o)
        best = float(np.min(first_cost + exact[row_of[d]][first], initial=np.inf))
        if p is not None:
            plain_paths += 1
            plain_sharp += sharp_turns(p, graph.params.max_turn_deg) > 0
            if np.isfinite(best) and sharp_turns(p, graph.params.max_turn_deg) == 0 and \
                    wrong_way(graph, p) == 0:
                assert best <= p.cost_s * (1 + 1e-9)  # a legal plain route is no cheaper
        if not np.isfinite(best):
            continue
        reachable += 1
        route = route_from_cost_to_go(graph, exact[row_of[d]], o, destination=d)
        check_legal(graph, route, o, d)
        assert route.cost_s == pytest.approx(best, rel=1e-9)
        rounded = route_from_cost_to_go(graph, table[row_of[d]], o, destination=d)
        check_legal(graph, rounded, o, d)
        assert rounded.cost_s == pytest.approx(best, rel=1e-5)  # optimal up to float32
        if astar_done < ASTAR_CHECKS:
            by_astar = astar(graph, o, d)
            check_legal(graph, by_astar, o, d)
            assert by_astar.cost_s == pytest.approx(best, rel=1e-9)  # both exact
            astar_done += 1
    for d in unique[:5].tolist():  # the A* heuristic never overestimates (admissible)
        row = exact[row_of[d]]
        finite = np.isfinite(row)
        assert (heuristic(graph, d)[finite] <= row[finite] * (1 + 1e-9) + 1e-9).all()
    rate = plain_sharp / max(plain_paths, 1)
    record_property("reachable_pairs", reachable)
    record_property("plain_over_max_turn_rate", round(rate, 3))
    least = MIN_REACHABLE_AT.get(icao, MIN_REACHABLE)
    assert reachable >= least * PAIRS, f"{icao}: only {reachable} of {PAIRS} pairs reachable"
    low, high = PLAIN_SHARP_RATE_AT.get(icao, PLAIN_SHARP_RATE)
    assert low <= rate <= high, f"{icao}: plain shortest paths break the turn rule at {rate:.0%}"

"""The router on every shared airport: 200 random pairs each, the invariants of DESIGN §4.

Graphs are built in memory from the OSM mirror with the build-graph and
annotate-segments library functions (default config), once per airport.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from pipeline.annotate_segments import graph_from_osm
from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError
from pipeline.plain_route import plain_routes, runway_taxiing, sharp_turns, wrong_way
from pipeline.router import astar, cost_to_go_table, heuristic, route_from_cost_to_go
from tests.mirror import airport_params

PAIRS = 200
SEED = 20240611
ASTAR_CHECKS = 10

pytestmark = pytest.mark.airports


@functools.cache
def airport_graph(mirror: Path, icao: str) -> StateGraph:
    return StateGraph.build(graph_from_osm(mirror / f"{icao}.osm"))


def random_pairs(graph: StateGraph, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """Seeded pairs of distinct nodes that a taxiway touches (runway-only nodes, e.g. the
    runway ends, are no taxi endpoints: runways are not taxied along by default)."""
    net = graph.net
    taxi = np.zeros(net.n_nodes, bool)
    off = net.segments["aeroway"].to_numpy() != "runway"
    taxi[net.seg_u[off]] = taxi[net.seg_v[off]] = True
    pool = np.flatnonzero(taxi)
    rng = np.random.default_rng(seed)
    origins = rng.integers(0, len(pool), PAIRS)
    shift = rng.integers(1, len(pool), PAIRS)
    return pool[origins], pool[(origins + shift) % len(pool)]  # never the origin itself


def check_legal(graph: StateGraph, route, origin: int, destination: int) -> None:
    states = route.states
    assert route.nodes[0] == origin and route.nodes[-1] == destination
    assert (graph.head[states[:-1]] == graph.tail[states[1:]]).all()
    assert not (states[1:] == np.bitwise_xor(states[:-1], 1)).any()
    assert (route.theta_deg[route.turn_limited] <= graph.params.max_turn_deg + 1e-9).all()
    assert graph.enabled[states].all()
    assert runway_taxiing(graph, route) == 0  # route.runway_backtrack: forbid (the default)
    assert route.cost_s == pytest.approx(graph.route_cost(states), rel=1e-12)


# Reachable share of the 200 seeded pairs, measured 2026-12-13 (default route config, degree-1
# stand rule): 97-100 % at CYHZ, EDDF, EHAM, EHLE, KATL, KCLT, KDFW, KIAH, KJFK, KLAS, KLAX,
# KPHL, KPHX, LFPG, LFPO; 95 % LFBO, 94.5 % LIRF, 91.5 % LLBG. Every graph is one connected
# component, so a pair is lost only to the turn rules: below 90 % the router or the cost
# model has lost legal routes. EGCC reaches only 61 % (122): many of its junctions meet at
# 90 deg plus a fraction (max_turn_deg=90.5 reaches 184 pairs, 95 all 200), a property of
# its graph's bearings, not of the search; its own bound keeps it from getting worse.
#
# With route.runway_backtrack: forbid (the default since 2026-12-15) and pairs among nodes a
# taxiway touches, measured again: 90-100 % at 14 airports, LLBG 89.5 %, and with another
# draw of pairs KJFK 89.4 %, CYHZ 86.9 %, EGCC 55.8 %. The pairs lost are those whose
# only legal route taxis along a runway (no parallel taxiway); `runway_backtrack: allow`
# reaches 98.5 % (KJFK) and 100 % (CYHZ). Their own bounds keep them from getting worse.
MIN_REACHABLE = 0.90
MIN_REACHABLE_AT = {"EGCC": 0.53, "CYHZ": 0.85, "KJFK": 0.87, "LLBG": 0.87}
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
    origins, destinations = random_pairs(graph)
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
                    wrong_way(graph, p) == 0 and runway_taxiing(graph, p) == 0:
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


@pytest.mark.parametrize("icao", ["LFPO", "EDDF", "KATL"])
def test_stand_to_runway_routes_never_taxi_along_a_runway(osm_mirror: Path, icao: str,
                                                          record_property) -> None:
    """300 seeded (stand or gate, runway designator) departures: each one lines up from a
    taxiway, drives no runway segment after another and none longer than a crossing link."""
    from pipeline.endpoints import EndpointIndex
    from pipeline.router import route_between
    from pipeline.runways import lineup_ends

    graph = airport_graph(osm_mirror, icao)
    index = EndpointIndex(graph.net)
    stands = np.flatnonzero(graph.net.nodes["kind"].isin(["stand", "gate"]).to_numpy())
    ends = {}
    for name in sorted(index.runways):  # a designator no taxiway reaches near its threshold
        try:                             # (EDDF 25R) is refused with the reason, not routed
            ends[name] = lineup_ends(graph, index.runways[name])
        except RoutingError:
            continue
    names = sorted(ends)
    rng = np.random.default_rng(SEED)
    routed = 0
    for stand, name in zip(rng.choice(stands, 300), rng.choice(names, 300), strict=True):
        try:
            route = route_between(graph, [(int(stand), None)], ends[name], name)
        except RoutingError:
            continue
        routed += 1
        on = graph.runway[route.states]
        assert not (on[1:] & on[:-1]).any()  # never two runway segments in a row
        assert runway_taxiing(graph, route) == 0
        assert not on[-1]  # it lines up from a taxiway
        assert route.end_cost_s <= graph.params.turn_penalty_s_per_deg * 90 + 1e-9
    record_property("stand_to_runway_routed", routed)
    assert routed >= 0.8 * 300, f"{icao}: only {routed} of 300 stand-to-runway pairs routed"

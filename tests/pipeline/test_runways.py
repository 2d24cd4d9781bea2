"""Runway rules on hand-made airports: no taxiing along a runway, line-up, exits, crossings.

The brute force here prices every route itself from the Network's tables and the
RouteConfig (deliberately independent of pipeline.cost_model and pipeline.runways):
it enumerates every route that repeats no directed segment, ends it at an entry
near the threshold with the line-up turn, and keeps the cheapest.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.endpoints import EndpointIndex
from pipeline.errors import RoutingError
from pipeline.instructions import describe
from pipeline.network import Network
from pipeline.plain_route import runway_taxiing
from pipeline.router import node_ends, route_between
from pipeline.runways import crossed_runways, exit_starts, lineup_ends
from tests.graphs import make_frames

KNOT = 1852.0 / 3600.0
# Runway 09/27 from R0 (west, the 09 threshold) to R3, 400 m segments; taxiway T0-T3 150 m
# south of it with links Ti-Ri; stand S south of T2; a taxiway X north of the runway joined
# at R2 (crossing the runway from T2 to X is straight north).
NODES = {"R0": (0, 0), "R1": (400, 0), "R2": (800, 0), "R3": (1200, 0),
         "T0": (0, -150), "T1": (400, -150), "T2": (800, -150), "T3": (1200, -150),
         "S": (800, -300), "X": (800, 150)}
IDS = {name: k + 1 for k, name in enumerate(NODES)}
RUNWAY = [("R0", "R1"), ("R1", "R2"), ("R2", "R3")]
PARALLEL = [("T0", "T1"), ("T1", "T2"), ("T2", "T3")]
LINKS = [("T0", "R0"), ("T1", "R1"), ("T2", "R2"), ("T3", "R3")]


def airport(parallel: bool, params: RouteConfig | None = None) -> StateGraph:
    segs = RUNWAY + (PARALLEL + LINKS if parallel else [("T2", "R2")]) + [("S", "T2"),
                                                                         ("R2", "X")]
    nodes = {IDS[n]: xy for n, xy in NODES.items()}
    node_frame, seg_frame = make_frames(nodes, [(IDS[a], IDS[b]) for a, b in segs])
    seg_frame["aeroway"] = ["runway"] * len(RUNWAY) + ["taxiway"] * (len(segs) - len(RUNWAY))
    seg_frame["ref"] = ["09/27"] * len(RUNWAY) + [f"T{k}" for k in range(len(segs) - 3)]
    node_frame.loc[node_frame["node_id"] == IDS["S"], ["kind", "ref"]] = ["stand", "S1"]
    return StateGraph.build(Network.from_frames(node_frame, seg_frame), params or RouteConfig())


def node(graph: StateGraph, name: str) -> int:
    return graph.net.node_index(IDS[name])


# ------------------------------------------------------------- brute force, priced on its own

def _turn(a: float, b: float) -> float:
    d = (b - a) % 360.0
    return min(d, 360.0 - d)


def brute_lineup(graph: StateGraph, origin: int, threshold: int, takeoff_deg: float,
                 entries: set[int]) -> float:
    """Cheapest route from ``origin`` ending at an entry, plus its line-up turn."""
    net, p = graph.net, graph.params
    seg = net.segments
    moves = []
    for k in range(net.n_segments):
        u, v = int(net.seg_u[k]), int(net.seg_v[k])
        b0, b1 = float(net.bearing_start_deg[k]), float(net.bearing_end_deg[k])
        moves.append((2 * k, k, u, v, b0, b1))
        moves.append((2 * k + 1, k, v, u, (b1 + 180) % 360, (b0 + 180) % 360))
    runway = seg["aeroway"].to_numpy() == "runway"

    def price(k: int, theta: float, prev: int | None) -> float:
        turning = theta > p.turn_threshold_deg or net.curvature_deg[k] > p.turn_threshold_deg
        speed = min(p.turn_speed_kt if turning else p.straight_speed_kt,
                    float(seg["speed_limit_kt"].iloc[k]))
        along = (runway[k] and net.length_m[k] > p.runway_crossing_max_m) or (
            prev is not None and runway[prev] and runway[k])
        extra = 0.0
        if along and p.runway_backtrack == "forbid":
            return math.inf
        if along and p.runway_backtrack == "penalize":
            extra = p.runway_backtrack_s_per_m * float(net.length_m[k])
        return float(net.length_m[k]) / (speed * KNOT) + p.turn_penalty_s_per_deg * theta + extra

    best = math.inf
    stack = [(s, k, v, b1, price(k, 0.0, None), {s}) for s, k, u, v, b0, b1 in moves
             if u == origin]
    while stack:
        _s, k, at, bearing, cost, seen = stack.pop()
        if not math.isfinite(cost):
            continue
        if at in entries and (not runway[k] or p.runway_backtrack != "forbid"):
            theta = _turn(bearing, takeoff_deg)
            if theta <= p.max_turn_deg + 1e-9 or (runway[k] and at == threshold):
                best = min(best, cost + p.turn_penalty_s_per_deg * theta)
        for s2, k2, u2, v2, b02, b12 in moves:
            if u2 != at or s2 in seen or k2 == k:
                continue
            theta = _turn(bearing, b02)
            if theta > p.max_turn_deg + 1e-9:
                continue
            stack.append((s2, k2, v2, b12, cost + price(k2, theta, k), seen | {s2}))
    return best


# --------------------------------------------------------------------------------- the tests

def test_with_a_parallel_taxiway_the_departure_lines_up_without_taxiing_on_the_runway() -> None:
    graph = airport(parallel=True)
    rwy = EndpointIndex(graph.net).runways["9"]
    assert graph.net.node_ids[rwy.threshold] == IDS["R0"]
    assert rwy.bearing_deg == pytest.approx(90, abs=0.1)
    states, cost = lineup_ends(graph, rwy)
    route = route_between(graph, [(node(graph, "S"), None)], (states, cost), "runway 09")
    assert not graph.runway[route.states].any()
    assert graph.net.node_ids[route.nodes[-1]] in (IDS["R0"], IDS["R1"])
    entries = {node(graph, "R0"), node(graph, "R1")}  # within 600 m of the threshold
    expected = brute_lineup(graph, node(graph, "S"), rwy.threshold, 90.0, entries)
    assert route.cost_s == pytest.approx(expected, rel=1e-9)
    assert route.end_cost_s == pytest.approx(0.1 * 90)  # north onto a runway heading 090
    said = describe(graph, route, line_up="09")
    assert said.steps[-1]["kind"] == "line_up" and said.text.endswith("line up 09")


@pytest.mark.parametrize("mode", ["forbid", "penalize", "allow"])
def test_without_a_parallel_taxiway_backtracking_is_forbidden_priced_or_allowed(mode) -> None:
    graph = airport(parallel=False, params=RouteConfig(runway_backtrack=mode))
    rwy = EndpointIndex(graph.net).runways["9"]
    origin = node(graph, "S")
    if mode == "forbid":
        with pytest.raises(RoutingError, match="runway 09"):
            route_between(graph, [(origin, None)], lineup_ends(graph, rwy), "runway 09")
        return
    route = route_between(graph, [(origin, None)], lineup_ends(graph, rwy), "runway 09")
    # backtracks R2 -> R1 -> R0 and turns round at the threshold
    assert [int(graph.net.node_ids[n]) for n in route.nodes[-3:]] == [IDS["R2"], IDS["R1"],
                                                                    IDS["R0"]]
    assert runway_taxiing(graph, route) == 2
    entries = {node(graph, "R0"), node(graph, "R1")}
    expected = brute_lineup(graph, origin, rwy.threshold, 90.0, entries)
    assert route.cost_s == pytest.approx(expected, rel=1e-9)
    free = route_between(airport(False, RouteConfig(runway_backtrack="allow")),
                         [(origin, None)], lineup_ends(graph, rwy), "runway 09")
    extra = route.cost_s - free.cost_s
    assert extra == pytest.approx(0.5 * 800 if mode == "penalize" else 0.0)  # 0.5 s/m x 800 m


def test_an_arrival_starts_at_an_exit_heading_off_the_runway() -> None:
    graph = airport(parallel=True)
    rwy = EndpointIndex(graph.net).runways["27"]  # lands towards 270 from R3
    starts = exit_starts(graph, rwy)
    assert {int(graph.net.node_ids[n]) for n, _ in starts} == {IDS["R0"], IDS["R1"], IDS["R2"]}
    assert all(h == pytest.approx(270) for _, h in starts)  # the runway segments' bearing
    route = route_between(graph, starts, node_ends(graph, node(graph, "S")), "stand S1")
    assert not graph.runway[route.states].any()
    assert route.theta_deg[0] == pytest.approx(90)  # off the runway (270) onto a link (180)
    assert route.turn_limited[0]
    assert graph.net.node_ids[route.nodes[-1]] == IDS["S"]


def test_a_crossing_is_straight_over_and_counted() -> None:
    graph = airport(parallel=True)
    route = route_between(graph, [(node(graph, "S"), None)],
                          node_ends(graph, node(graph, "X")), "X")
    assert [int(graph.net.node_ids[n]) for n in route.nodes] == [IDS["S"], IDS["T2"], IDS["R2"],
                                                               IDS["X"]]
    assert crossed_runways(graph, route.states) == [(2, "09/27")]
    said = describe(graph, route)
    assert [s["kind"] for s in said.steps] == ["taxi", "taxi", "cross", "taxi"]
    assert said.runway_crossings[0]["ref"] == "09/27"
    assert np.isclose(said.runway_crossings[0]["distance_m"], 300.0)

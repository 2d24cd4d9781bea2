"""Property tests: A*, cost-to-go and brute force agree on random small graphs.

The brute force prices every move itself, straight from DESIGN §4 and the
documented apron rule of :mod:`pipeline.cost_model`, reading only the
Network's lengths, bearings, curvature, one-way flags and node kinds and the
RouteConfig; it never calls the StateGraph, so it checks the cost model as
well as the searches.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from pipeline.config import RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError
from pipeline.network import Network
from pipeline.router import (
    astar,
    cost_to_go,
    cost_to_go_table,
    node_ends,
    route_from_cost_to_go,
    route_via,
)
from tests.graphs import make_frames

KNOT = 1852.0 / 3600.0  # m/s
REFS = ["A", "B", "C", None, "A", "B"]  # segment refs drawn (None: an unnamed segment)
EPS_DEG = 1e-9  # bearings of exact right angles come out of atan2 a hair over 90


@st.composite
def small_graphs(draw: st.DrawFn) -> tuple[StateGraph, int, int]:
    """A random connected multigraph of 4-7 nodes: a path-like tree plus up to 4 more
    segments (some curved through via points, so parallels and loops occur). Some
    nodes are stands or gates: often the degree-1 ones (apron manoeuvres apply),
    sometimes others (the rule must ignore them)."""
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
    runway = draw(st.lists(st.integers(0, len(segments) - 1), max_size=3, unique=True))
    refs = [draw(st.sampled_from(REFS)) for _ in segments]
    used = sorted({r for r in refs if r is not None})
    constrain = used and draw(st.integers(0, 2)) == 0  # a third: closed refs, overrides
    closed = draw(st.lists(st.sampled_from(used), max_size=1, unique=True)) if constrain else []
    turned = draw(st.lists(st.sampled_from(used), max_size=2, unique=True)) if constrain else []
    overrides = {ref.lower(): draw(st.sampled_from(["forward", "backward"])) for ref in turned}
    params = RouteConfig(
        max_turn_deg=draw(st.sampled_from([60.0, 90.0, 90.0, 120.0, 180.0])),
        turn_penalty_s_per_deg=draw(st.sampled_from([0.0, 0.1, 1.0])),
        turn_speed_kt=draw(st.sampled_from([10.0, 10.0, 40.0])),  # faster than straight too
        free_turns_at_stands=draw(st.sampled_from([True, True, True, False])),
        runway_backtrack=draw(st.sampled_from(["forbid", "penalize", "allow"])),
        runway_crossing_max_m=draw(st.sampled_from([0.0, 100.0, 250.0])),
        closed=[f" {r.lower()}" for r in closed], oneway=overrides,  # matched as normalised
    )
    node_frame, segment_frame = make_frames(nodes, segments, oneway=oneway)
    # segment speed limits: none (the table's 30 kt), a stand link's 5 kt, a taxilane's 15 kt
    segment_frame["speed_limit_kt"] = [draw(st.sampled_from([30.0, 30.0, 5.0, 15.0, 50.0]))
                                       for _ in range(len(segment_frame))]
    segment_frame["aeroway"] = ["runway" if k in runway else "taxiway"
                                for k in range(len(segment_frame))]
    segment_frame["ref"] = refs
    segment_frame["way_forward"] = [draw(st.booleans()) for _ in refs]
    degree = Counter(end for seg in pairs for end in seg)  # a loop counts twice
    kinds = ["junction", "stand", "gate", "holding_position"]
    node_frame["kind"] = [
        draw(st.sampled_from(kinds if degree[i] == 1 else [*["junction"] * 6, *kinds]))
        for i in node_frame["node_id"]]
    graph = StateGraph.build(Network.from_frames(node_frame, segment_frame), params)
    if draw(st.booleans()):  # the two ends of the path: long routes
        return graph, 0, n - 1
    origin = draw(st.integers(0, n - 1))
    other = draw(st.integers(0, n - 2))
    return graph, origin, other + (other >= origin)


# ------------------------------------------------------------ brute force, priced on its own


def _turn(bearing_from: float, bearing_to: float) -> float:
    """|wrap(to - from)| in [0, 180]."""
    d = (bearing_to - bearing_from) % 360.0
    return min(d, 360.0 - d)


def _ref(net: Network, k: int) -> str | None:
    """Segment ``k``'s ref as the config matches it (upper case, no spaces)."""
    ref = net.segments["ref"].iloc[k] if "ref" in net.segments else None
    return ref.replace(" ", "").upper() if isinstance(ref, str) else None


def _directions(net: Network, params: RouteConfig, k: int) -> tuple[bool, bool]:
    """Whether segment ``k`` may be driven u -> v and v -> u.

    A closed ref (``route.closed``): neither way. A ``route.oneway`` override: only the
    way its OSM way is drawn (``forward``; ``way_forward`` says whether that is u -> v)
    or only against it (``backward``). Otherwise u -> v, and v -> u unless one-way.
    """
    ref = _ref(net, k)
    if ref in {c.replace(" ", "").upper() for c in params.closed}:
        return False, False
    override = {r.replace(" ", "").upper(): d for r, d in params.oneway.items()}.get(ref)
    if override is None:
        return True, not bool(net.oneway[k])
    drawn_uv = bool(net.segments["way_forward"].iloc[k])
    uv = drawn_uv == (override == "forward")
    return uv, not uv


def _moves(net: Network, params: RouteConfig) -> list[tuple[int, int, int, float, float]]:
    """Every drivable directed segment: (state, from node, to node, start, end bearing).

    The state number ``2k`` (u -> v) / ``2k + 1`` (v -> u) only names it; which
    directions are drivable is :func:`_directions`.
    """
    moves = []
    for k in range(net.n_segments):
        u, v = int(net.seg_u[k]), int(net.seg_v[k])
        b0, b1 = float(net.bearing_start_deg[k]), float(net.bearing_end_deg[k])
        uv, vu = _directions(net, params, k)
        if uv:
            moves.append((2 * k, u, v, b0, b1))
        if vu:
            moves.append((2 * k + 1, v, u, (b1 + 180.0) % 360.0, (b0 + 180.0) % 360.0))
    return moves


def _apron_nodes(net: Network, params: RouteConfig) -> set[int]:
    """Stands and gates with one segment end (free_turns_at_stands, cost_model docstring)."""
    if not params.free_turns_at_stands:
        return set()
    ends = Counter(int(x) for x in [*net.seg_u, *net.seg_v])
    kinds = net.nodes["kind"].tolist()
    return {i for i in range(net.n_nodes) if kinds[i] in ("stand", "gate") and ends[i] == 1}


def _runway(net: Network, k: int) -> bool:
    return net.segments["aeroway"].iloc[k] == "runway"


def _along_runway(net: Network, params: RouteConfig, k: int) -> bool:
    """A runway segment longer than a crossing link is taxiing along the runway."""
    return _runway(net, k) and float(net.length_m[k]) > params.runway_crossing_max_m


def _runway_price(net: Network, params: RouteConfig, prev: int | None, k: int) -> float:
    """Seconds added for taxiing along a runway (inf when forbidden)."""
    along = _along_runway(net, params, k) or (prev is not None and _runway(net, prev)
                                              and _runway(net, k))
    if not along or params.runway_backtrack == "allow":
        return 0.0
    if params.runway_backtrack == "forbid":
        return math.inf
    return params.runway_backtrack_s_per_m * float(net.length_m[k])


def _price(net: Network, params: RouteConfig, k: int, theta: float) -> float:
    """length / speed + penalty * theta; the speed is the turn speed over the threshold,
    else the straight one, never above the segment's ``speed_limit_kt`` (its table column)."""
    turning = theta > params.turn_threshold_deg or \
        float(net.curvature_deg[k]) > params.turn_threshold_deg
    speed_kt = params.turn_speed_kt if turning else params.straight_speed_kt
    speed_kt = min(speed_kt, float(net.segments["speed_limit_kt"].iloc[k]))
    return float(net.length_m[k]) / (speed_kt * KNOT) + params.turn_penalty_s_per_deg * theta


def brute_force(graph: StateGraph, origin: int, destination: int,
                heading_deg: float | None = None, via: tuple[str, ...] = ()) -> float:
    """Cheapest legal route by enumerating every route that repeats no directed segment
    (with ``via``: none at the same count of ``via`` refs driven so far).

    Reads ``graph.net`` and ``graph.params`` only. A move ``a -> b`` is forbidden
    when ``b`` drives ``a``'s segment back (U-turn) or turns more than
    ``max_turn_deg`` unless ``a`` leaves an apron node (pushback, then the next
    segment) or ``b`` ends at one; the first move turns 0 degrees, or from
    ``heading_deg``, limited unless it leaves an apron node. With ``via`` a route
    counts only if the refs it drives hold ``via`` in order (:func:`_driven`).
    """
    net, params = graph.net, graph.params
    moves = _moves(net, params)
    apron = _apron_nodes(net, params)
    limit = params.max_turn_deg + EPS_DEG
    best = math.inf
    stack = []
    for state, u, v, b0, b1 in moves:
        if u != origin:
            continue
        theta = 0.0 if heading_deg is None else _turn(heading_deg, b0)
        if heading_deg is not None and theta > limit and u not in apron:
            continue
        cost = _price(net, params, state // 2, theta) + _runway_price(net, params, None,
                                                                      state // 2)
        done = _driven(via, 0, _ref(net, state // 2))
        if math.isfinite(cost):
            stack.append((state, u, v, b1, cost, done, frozenset([(state, done)])))
    while stack:
        state, tail, node, bearing, cost, done, seen = stack.pop()
        if cost >= best:  # no move costs less than nothing: this route cannot win
            continue
        if node == destination and done == len(via):
            best = min(best, cost)
            continue
        for nxt, u, v, b0, b1 in moves:
            after = _driven(via, done, _ref(net, nxt // 2))
            if u != node or (nxt, after) in seen or (nxt // 2 == state // 2 and nxt != state):
                continue  # not from here, repeated, or the U-turn onto the same segment
            theta = _turn(bearing, b0)
            if theta > limit and tail not in apron and v not in apron:
                continue
            step = _price(net, params, nxt // 2, theta) + _runway_price(net, params, state // 2,
                                                                        nxt // 2)
            if math.isfinite(step):
                stack.append((nxt, u, v, b1, cost + step, after, seen | {(nxt, after)}))
    return best


def _driven(via: tuple[str, ...], done: int, ref: str | None) -> int:
    """How many refs of ``via`` the route has driven in order after a segment of ``ref``.

    ``via`` is a subsequence of the refs driven iff matching each ref at its first chance
    gets through the list (the textbook subsequence test), so a route's count after each
    segment is this one number.
    """
    wanted = [r.replace(" ", "").upper() for r in via]
    return done + 1 if done < len(wanted) and ref == wanted[done] else done


def event_apron(graph: StateGraph, route) -> None:
    """Label examples whose optimal route uses an apron manoeuvre over max_turn_deg."""
    free = route.theta_deg[~route.turn_limited] > graph.params.max_turn_deg + EPS_DEG
    event("route turns over max_turn_deg at a stand" if free.any() else
          "stand in the graph" if graph.off_stand.any() else "no apron node")


def reprice(graph: StateGraph, route, heading_deg: float | None = None) -> list[float]:
    """Seconds of each move of ``route``, priced by the brute force's rule (``_moves``,
    ``_turn``, ``_price``), not by the route's own figures; checks the moves chain up."""
    net, params = graph.net, graph.params
    move = {state: (u, v, b0, b1) for state, u, v, b0, b1 in _moves(net, params)}
    seconds, bearing, prev = [], heading_deg, None
    for i, state in enumerate(route.states.tolist()):
        u, v, b0, b1 = move[state]
        assert (u, v) == (route.nodes[i], route.nodes[i + 1])
        theta = 0.0 if bearing is None else _turn(bearing, b0)
        seconds.append(_price(net, params, state // 2, theta)
                       + _runway_price(net, params, prev, state // 2))
        bearing, prev = b1, state // 2
    return seconds


def check_route(graph: StateGraph, route, origin: int, destination: int,
                heading_deg: float | None = None) -> None:
    assert route.nodes[0] == origin and route.nodes[-1] == destination
    assert (graph.head[route.states[:-1]] == graph.tail[route.states[1:]]).all()
    assert not (route.states[1:] == np.bitwise_xor(route.states[:-1], 1)).any()  # no U-turn
    assert (route.theta_deg[route.turn_limited] <= graph.params.max_turn_deg + 1e-9).all()
    assert graph.enabled[route.states].all()
    assert route.cost_s == pytest.approx(graph.route_cost(route.states, heading_deg), abs=1e-9)
    priced = reprice(graph, route, heading_deg)
    np.testing.assert_allclose(route.seconds, priced, rtol=1e-9, atol=1e-9)
    assert route.cost_s == pytest.approx(math.fsum(priced), rel=1e-9, abs=1e-9)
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
    event_apron(graph, by_astar)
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
        event_apron(graph, route)


def _holds_in_order(via: list[str], driven: list[str | None]) -> bool:
    """Whether ``via`` is a subsequence of the refs driven (checked on the route found)."""
    rest = iter(driven)
    return all(any(ref == want for ref in rest) for want in via)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.filter_too_much])
@given(small_graphs(), st.data())
def test_via_routes_agree_with_brute_force(case: tuple[StateGraph, int, int],
                                           data: st.DataObject) -> None:
    """route_via (a layered Dijkstra) against the brute force with its own via count."""
    graph, origin, destination = case
    used = sorted({r for r in graph.net.segments["ref"] if isinstance(r, str)})
    assume(used)
    drawn = data.draw(st.lists(st.sampled_from(used), max_size=3))
    via = [r for i, r in enumerate(drawn) if i == 0 or r != drawn[i - 1]]
    heading = data.draw(st.none() | st.floats(0.0, 359.0))
    assume(math.isfinite(brute_force(graph, origin, destination, heading)))  # some route
    expected = brute_force(graph, origin, destination, heading, via=tuple(via))
    ends = node_ends(graph, destination)
    event(f"via {len(via)} refs, " + ("unreachable" if math.isinf(expected) else "reachable"))
    if math.isinf(expected):
        with pytest.raises(RoutingError, match=r"closed|no legal route"):
            route_via(graph, [(origin, heading)], ends, via)
        return
    route = route_via(graph, [(origin, heading)], ends, via)
    assert route.cost_s == pytest.approx(expected, rel=1e-9)
    check_route(graph, route, origin, destination, heading)
    driven = [_ref(graph.net, int(k)) for k in route.segment_ids]
    assert _holds_in_order(via, driven), (via, driven)
    if not via:  # no constraint: the same optimum as A*
        assert route.cost_s == pytest.approx(astar(graph, origin, destination, heading).cost_s,
                                             rel=1e-9)

"""Exact turn-constrained routing over directed-segment states (docs/design.md §4).

Three ways to the same optimum, checked against each other and against brute
force in the property tests:

- :func:`astar`: A* from a departure node to a destination node, with the
  admissible heuristic "great-circle distance to the destination / the fastest
  speed of the model";
- :func:`cost_to_go`: a reverse Dijkstra giving, for every state ``s`` (the
  aircraft has just driven ``s`` and stands at ``head(s)``), the optimal
  remaining cost to the destination; :func:`route_from_cost_to_go` follows it;
- :func:`cost_to_go_table`: the same for many destinations at once (scipy's
  csgraph Dijkstra on the reversed line graph, one virtual sink per node).

The reversed line graph has one vertex per state (``0..2S-1``) and one sink
vertex per node (``2S + node``). A transition ``a -> b`` of cost ``c`` becomes
the edge ``b -> a`` of weight ``c``; the sink of node ``d`` has an edge of
weight 0 to every state whose head is ``d``. A Dijkstra from the sink of ``d``
gives the cost-to-go of every state to ``d``. scipy's csgraph keeps explicit
zeros of a sparse matrix as edges (checked in the tests: zero-length segments
and the sink edges rely on it), but sums duplicate entries, so every
``(row, col)`` pair is built once.

Tables are cached on disk by :func:`cached_cost_to_go_table`: the file
``<cache_dir>/route-table-<key>.npy`` (float32 ``[D, 2S]``) with a sidecar
``.json`` holding its sha256, the key's ingredients (graph artifact
fingerprint, route config, a hash of the state graph's arrays, destinations'
sha256, table format version) and its shape; a file whose sha256 does not
match is rebuilt.
"""

from __future__ import annotations

import dataclasses
import hashlib
import heapq
import json
import logging
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import DTypeLike
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from pipeline.artifacts import sha256_file
from pipeline.config import section_dict
from pipeline.cost_model import (
    KNOT_M_S,
    StateGraph,
    check_refs,
    heading_change,
    normalise,
    segment_refs,
)
from pipeline.errors import RoutingError
from pipeline.geo import haversine_m

log = logging.getLogger(__name__)

# The heuristic is scaled down by 1 % so that it stays admissible even when the
# graph's lengths were measured with a slightly different earth model or projection.
HEURISTIC_SCALE = 0.99
TABLE_VERSION = 1
_CHUNK = 256  # destinations per csgraph call (bounds the float64 scratch memory)


@dataclass(frozen=True)
class Route:
    """One route: the states driven, in order, with per-transition figures.

    Attributes
    ----------
    states : int64 [K]
        Directed-segment states driven (the first from the departure node).
    nodes : int64 [K + 1]
        Dense node indices visited, departure first, destination last.
    node_ids : int64 [K + 1]
        The same as OSM node ids.
    segment_ids : int64 [K]; forward : bool [K]
        Segment of each state and whether it is driven u -> v.
    theta_deg, speed_kt, drive_s, seconds : float64 [K]
        Heading change into each state (the first one: 0, or from the departure
        heading), the speed it is driven at, the travel time ``length / speed``
        and the transition cost (travel time + turn penalty).
    cost_s : float
        Sum of ``seconds``; the quantity the router minimises.
    taxi_time_s : float
        Sum of ``drive_s`` (the cost without the turn penalty).
    length_m : float
    n_nodes : int
        Nodes of the route including departure and destination (``K + 1``).
    max_turn_deg : float
        Largest heading change along the route.
    turn_limited : bool [K]
        Whether ``max_turn_deg`` applies to the move into each state (False for the
        first move and for apron manoeuvres off or onto a stand).
    end_cost_s : float
        Cost of how the route ends beyond its last state (the line-up turn onto a
        runway, :mod:`pipeline.runways`), included in ``cost_s``.
    """

    states: np.ndarray
    nodes: np.ndarray
    node_ids: np.ndarray
    segment_ids: np.ndarray
    forward: np.ndarray
    theta_deg: np.ndarray
    speed_kt: np.ndarray
    drive_s: np.ndarray
    seconds: np.ndarray
    cost_s: float
    taxi_time_s: float
    length_m: float
    n_nodes: int
    max_turn_deg: float
    turn_limited: np.ndarray
    end_cost_s: float = 0.0

    def to_dict(self) -> dict:
        """The JSON form printed by ``airground route --json``."""
        return {
            "nodes": [int(n) for n in self.node_ids],
            "segments": [{"segment_id": int(k), "forward": bool(f)}
                         for k, f in zip(self.segment_ids, self.forward, strict=True)],
            "cost_s": float(self.cost_s), "taxi_time_s": float(self.taxi_time_s),
            "length_m": float(self.length_m), "n_nodes": int(self.n_nodes),
            "max_turn_deg": float(self.max_turn_deg), "end_cost_s": float(self.end_cost_s),
        }


def make_route(graph: StateGraph, states: list[int] | np.ndarray,
               heading_deg: float | None = None, *, allow_forbidden: bool = False) -> Route:
    """A :class:`Route` from its states, every figure recomputed from the cost model.

    Parameters
    ----------
    graph
        The state graph the states belong to.
    states
        Consecutive states (``head(s[i]) == tail(s[i + 1])``), at least one.
    heading_deg
        Departure heading; the first heading change is 0 without one.
    allow_forbidden
        Price U-turns and turns over ``max_turn_deg`` too (for the plain baseline)
        instead of refusing them.

    Raises
    ------
    RoutingError
        States that do not chain, or a forbidden move when ``allow_forbidden`` is False.
    """
    states = np.asarray(states, np.int64)
    if len(states) == 0:
        raise RoutingError("a route needs at least one segment.")
    first = np.zeros(len(states), bool)
    first[0] = True
    moves = _price_moves(graph, states, first, heading_deg, allow_forbidden)
    theta, seconds, drive_s = moves["theta_deg"], moves["seconds"], moves["drive_s"]
    nodes = np.concatenate([[graph.tail[states[0]]], graph.head[states]]).astype(np.int64)
    return Route(
        states=states, nodes=nodes, node_ids=graph.net.node_ids[nodes],
        segment_ids=states // 2, forward=states % 2 == 0, theta_deg=theta,
        speed_kt=moves["speed_kt"], drive_s=drive_s, seconds=seconds, cost_s=float(seconds.sum()),
        taxi_time_s=float(drive_s.sum()), length_m=float(graph.length_m[states].sum()),
        n_nodes=len(nodes), max_turn_deg=float(theta.max()), turn_limited=moves["turn_limited"],
    )


@dataclass(frozen=True)
class RouteBatch:
    """Many routes priced at once: :func:`make_route`'s figures, per move and per route.

    The moves of all routes lie one route after the other; route ``r`` is
    ``states[start[r]:start[r + 1]]``. Every figure equals (bit for bit) the one
    :func:`make_route` gives for that route alone: the same per-move rule, and each
    route's sums taken over its own contiguous moves (numpy's pairwise sum of a row).

    Attributes
    ----------
    states, theta_deg, turn_limited, seconds, drive_s, first : [M]
        Per move, as in :class:`Route`; ``first`` marks each route's first move.
    start : int64 [R + 1]
    cost_s, taxi_time_s, length_m, max_turn_deg : float64 [R]; n_nodes : int64 [R]
    """

    states: np.ndarray
    start: np.ndarray
    first: np.ndarray
    theta_deg: np.ndarray
    turn_limited: np.ndarray
    seconds: np.ndarray
    drive_s: np.ndarray
    cost_s: np.ndarray
    taxi_time_s: np.ndarray
    length_m: np.ndarray
    n_nodes: np.ndarray
    max_turn_deg: np.ndarray
    nodes: np.ndarray  # int64 [M + R]: each route's nodes, departure first

    def __len__(self) -> int:
        return len(self.start) - 1

    def state_lists(self) -> list[list[int]]:
        """Each route's states as a list of ints."""
        return [a.tolist() for a in np.split(self.states, self.start[1:-1])]

    def node_lists(self) -> list[list[int]]:
        """Each route's dense node indices (departure first) as a list of ints."""
        bounds = self.start[1:-1] + np.arange(1, len(self))
        return [a.tolist() for a in np.split(self.nodes, bounds)]

    def per_route_sum(self, *values: np.ndarray) -> np.ndarray:
        """Sums of per-move arrays over each route, ``[len(values), R]``.

        Each is what ``values[i][route].sum()`` gives: the routes of one length are
        gathered into the rows of a C-contiguous ``[routes, length]`` array, and numpy sums
        each row as it sums that route alone (its pairwise sum along a contiguous axis;
        tested bit for bit against ``make_route``).
        """
        lengths = np.diff(self.start)
        out = np.empty((len(values), len(lengths)))
        for n in np.unique(lengths).tolist():
            rows = np.flatnonzero(lengths == n)
            moves = self.start[rows][:, None] + np.arange(n)
            for i, v in enumerate(values):
                out[i, rows] = np.ascontiguousarray(np.asarray(v, np.float64)[moves]).sum(axis=1)
        return out


def price_routes(graph: StateGraph, routes: list[np.ndarray] | list[list[int]], *,
                 allow_forbidden: bool = False) -> RouteBatch:
    """:func:`make_route` for many routes at once (no departure heading).

    Raises
    ------
    RoutingError
        An empty route, states that do not chain, or a forbidden move (unless
        ``allow_forbidden``), as :func:`make_route`.
    """
    lengths = np.fromiter((len(r) for r in routes), np.int64, len(routes))
    if (lengths == 0).any():
        raise RoutingError("a route needs at least one segment.")
    start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    states = (np.concatenate([np.asarray(r, np.int64) for r in routes]) if len(routes)
              else np.zeros(0, np.int64))
    first = np.zeros(len(states), bool)
    first[start[:-1]] = True
    moves = _price_moves(graph, states, first, None, allow_forbidden)
    theta = moves["theta_deg"]
    n = len(routes)
    nodes = np.insert(graph.head[states], start[:-1], graph.tail[states[start[:-1]]])
    batch = RouteBatch(
        states=states, start=start, first=first, theta_deg=theta,
        turn_limited=moves["turn_limited"], seconds=moves["seconds"], drive_s=moves["drive_s"],
        cost_s=np.zeros(n), taxi_time_s=np.zeros(n), length_m=np.zeros(n), n_nodes=lengths + 1,
        max_turn_deg=(np.maximum.reduceat(theta, start[:-1]) if n else np.zeros(0)),
        nodes=nodes.astype(np.int64))
    batch.cost_s[:], batch.taxi_time_s[:], batch.length_m[:] = batch.per_route_sum(
        batch.seconds, batch.drive_s, graph.length_m[states])
    return batch


def _price_moves(graph: StateGraph, states: np.ndarray, first: np.ndarray,
                 heading_deg: float | None, allow_forbidden: bool) -> dict[str, np.ndarray]:
    """The per-move figures of routes laid one after the other (``first``: a route's first move).

    The one pricing rule of :func:`make_route` and :func:`price_routes`: heading change
    from the previous move (the first: 0, or from ``heading_deg``), speed, drive time and
    transition cost (the runway taxiing cost only after a move). Checks that the states
    chain and, unless ``allow_forbidden``, that no move is forbidden.
    """
    prev = np.concatenate([[0], states[:-1]])
    prev = np.where(first, states, prev)  # a first move has no previous state (masked below)
    later = ~first
    if (graph.head[prev[later]] != graph.tail[states[later]]).any():
        raise RoutingError("route states do not chain head to tail.")
    theta = np.where(first, 0.0,
                     heading_change(graph.bearing_end[prev], graph.bearing_start[states]))
    limited = later & graph.turn_limited(prev, states)
    if heading_deg is not None:  # one route (make_route)
        theta[0] = heading_change(heading_deg, graph.bearing_start[states[0]])
        limited[0] = not graph.off_stand[states[0]]
    if not allow_forbidden:
        uturn = later & (states == np.bitwise_xor(prev, 1))
        if ((theta > graph.params.max_turn_deg + 1e-9) & limited).any() or uturn.any():
            raise RoutingError("route has a U-turn or a turn over max_turn_deg.")
        along = later & graph.runway[states] & graph.runway[prev]
        if not graph.enabled[states].all() or (
                graph.params.runway_backtrack == "forbid" and along.any()):
            raise RoutingError("route drives a one-way segment backwards or taxis along a "
                               "runway (route.runway_backtrack: forbid).")
    speed_kt = graph.speed_kt(states, theta)
    drive_s = graph.length_m[states] / (speed_kt * KNOT_M_S)
    seconds = np.where(first, graph.drive_cost(states, theta),
                       graph.drive_cost(states, theta, prev))  # moves after a move
    return {"theta_deg": theta, "turn_limited": limited, "speed_kt": speed_kt,
            "drive_s": drive_s, "seconds": seconds}


def heuristic(graph: StateGraph, destination: int) -> np.ndarray:
    """Admissible lower bound of the cost-to-go of every state, float64 [2S].

    Great-circle distance from ``head(s)`` to the destination, divided by the
    fastest speed of the model, scaled by :data:`HEURISTIC_SCALE`.
    """
    net = graph.net
    dist = haversine_m(net.lat, net.lon, net.lat[destination], net.lon[destination])
    v_max = max(graph.params.straight_speed_kt, graph.params.turn_speed_kt) * KNOT_M_S
    per_node = HEURISTIC_SCALE * dist / v_max
    per_node[destination] = 0.0
    return per_node[graph.head]


def astar(graph: StateGraph, origin: int, destination: int,
          heading_deg: float | None = None) -> Route:
    """The optimal route from dense node ``origin`` to dense node ``destination``.

    Exact A* over directed-segment states (a state is re-opened when a cheaper
    way to it is found, so the result is optimal for any admissible heuristic).
    Ties are broken by the lower estimate, then the lower state index.

    Raises
    ------
    RoutingError
        Origin equal to destination, indices out of range, or no legal route.
    """
    _check_pair(graph, origin, destination)
    h = heuristic(graph, destination)
    first, first_cost = graph.departure_costs(origin, heading_deg)
    best = np.full(graph.n_states, np.inf)
    parent = np.full(graph.n_states, -1, np.int64)
    heap: list[tuple[float, int]] = []
    for s, c in zip(first.tolist(), first_cost.tolist(), strict=True):
        if c < best[s]:
            best[s] = c
            heapq.heappush(heap, (c + h[s], s))
    head, ptr, dst, cost = graph.head, graph.trans_ptr, graph.trans_dst, graph.trans_cost
    while heap:
        f, s = heapq.heappop(heap)
        g = best[s]
        if f > g + h[s]:  # a stale entry: s was reached more cheaply since
            continue
        if head[s] == destination:
            return make_route(graph, _walk_back(parent, s), heading_deg)
        for k in range(ptr[s], ptr[s + 1]):
            b = int(dst[k])
            gb = g + cost[k]
            if gb < best[b]:
                best[b] = gb
                parent[b] = s
                heapq.heappush(heap, (gb + h[b], b))
    raise RoutingError(_unreachable_reason(graph, origin, destination, heading_deg))


def _walk_back(parent: np.ndarray, state: int) -> list[int]:
    path = [state]
    while parent[path[-1]] >= 0:
        path.append(int(parent[path[-1]]))
    return path[::-1]


def reverse_line_graph(graph: StateGraph) -> csr_matrix:
    """The reversed line graph with node sinks, ``(2S + N) x (2S + N)`` CSR (see module doc)."""
    n_states, n_nodes = graph.n_states, graph.net.n_nodes
    src = np.repeat(np.arange(n_states), np.diff(graph.trans_ptr))
    rows = np.concatenate([graph.trans_dst, n_states + graph.head])
    cols = np.concatenate([src, np.arange(n_states)])
    data = np.concatenate([graph.trans_cost, np.zeros(n_states)])
    size = n_states + n_nodes
    return csr_matrix((data, (rows, cols)), shape=(size, size))


def cost_to_go(graph: StateGraph, destination: int) -> np.ndarray:
    """Optimal remaining cost from every state to dense node ``destination``, float64 [2S].

    0 where ``head(s) == destination``, inf where the destination cannot be
    reached legally from ``s``.
    """
    _check_node(graph, destination, "destination")
    return _dijkstra_rows(graph, reverse_line_graph(graph), np.array([destination]))[0]


def cost_to_go_table(graph: StateGraph, destinations: np.ndarray,
                     dtype: DTypeLike = np.float32) -> np.ndarray:
    """Cost-to-go to each destination from every state, ``[D, 2S]`` (inf: unreachable).

    Parameters
    ----------
    dtype
        Of the table: float32 (the default, half the memory; what the cache and the
        env store) or float64 (exact, as :func:`cost_to_go`; what validation uses).
    """
    destinations = np.asarray(destinations, np.int64).reshape(-1)
    for d in np.unique(destinations):
        _check_node(graph, int(d), "destination")
    matrix = reverse_line_graph(graph)
    table = np.empty((len(destinations), graph.n_states), dtype)
    for lo in range(0, len(destinations), _CHUNK):
        chunk = destinations[lo:lo + _CHUNK]
        table[lo:lo + len(chunk)] = _dijkstra_rows(graph, matrix, chunk)
    log.info("Built a cost-to-go table of %s destinations x %s states (%.1f MiB)",
             f"{len(destinations):,}", f"{graph.n_states:,}", table.nbytes / 2**20)
    return table


def _dijkstra_rows(graph: StateGraph, matrix: csr_matrix, destinations: np.ndarray
                   ) -> np.ndarray:
    dist = dijkstra(matrix, directed=True, indices=graph.n_states + destinations)
    return np.atleast_2d(dist)[:, :graph.n_states]


def route_from_cost_to_go(graph: StateGraph, ctg: np.ndarray, origin: int,
                          heading_deg: float | None = None, *,
                          destination: int | None = None) -> Route:
    """Follow a cost-to-go vector (one row of a table) greedily from ``origin``.

    At each step takes the move minimising ``cost + ctg[next]`` (ties: the lower
    state index) until it reaches the destination. With a float64 vector from
    :func:`cost_to_go` the route is optimal; with a float32 table row it is
    optimal up to float32 rounding (its ``cost_s`` is recomputed exactly).

    Parameters
    ----------
    destination
        Dense node index the vector leads to; inferred when omitted (the node
        all of whose incoming states have cost-to-go 0).

    Raises
    ------
    RoutingError
        ``origin`` is the destination, or the destination is unreachable from it.
    """
    ctg = np.asarray(ctg, np.float64)
    if destination is None:
        destination = destination_of(graph, ctg)
    _check_pair(graph, origin, destination)
    first, first_cost = graph.departure_costs(origin, heading_deg)
    if len(first) == 0 or not np.isfinite(first_cost + ctg[first]).any():
        raise RoutingError(_unreachable_reason(graph, origin, destination, heading_deg))
    states = [_pick(first, first_cost, ctg)]
    while graph.head[states[-1]] != destination:
        if len(states) > graph.n_states:
            raise RoutingError("following the cost-to-go table loops; rebuild the table.")
        nxt, cost = graph.successors(states[-1])
        states.append(_pick(nxt, cost, ctg))
    return make_route(graph, states, heading_deg)


def follow_table(graph: StateGraph, table: np.ndarray, rows: np.ndarray, origins: np.ndarray,
                 destinations: np.ndarray) -> list[np.ndarray]:
    """Optimal routes of many pairs at once, following rows of a cost-to-go table.

    The one batch router: route batches, validation's optimal routes and the traffic
    layer all call it. The rule is :func:`route_from_cost_to_go`'s (the first cheapest
    move, ties to the lower state index), applied to every pair together (vectorised:
    10-16x faster than one pair at a time, measured on LFPO with 20,000 pairs).

    Parameters
    ----------
    table
        ``[D, 2S]`` cost-to-go rows (float32 or float64).
    rows
        Row of ``table`` for each pair (the row of its destination).
    origins, destinations
        Dense node indices per pair.

    Returns
    -------
    list of int64 arrays
        The states of each pair's route; empty when the pair has no legal route (or
        origin == destination).

    Raises
    ------
    RoutingError
        Following the table loops (the table is not this graph's).
    """
    origins = np.asarray(origins, np.int64).ravel()
    destinations = np.asarray(destinations, np.int64).ravel()
    rows = np.asarray(rows, np.int64).ravel()
    moves = _padded_moves(graph)
    dep_state, dep_cost = moves["dep_state"], moves["dep_cost"]
    total = dep_cost[origins] + np.where(dep_state[origins] >= 0,
                                         table[rows[:, None], np.maximum(dep_state[origins], 0)],
                                         np.inf)
    pick = np.argmin(total, axis=1)
    ok = np.isfinite(total[np.arange(len(origins)), pick]) & (origins != destinations)
    state = np.where(ok, dep_state[origins, pick], -1)
    steps = [state.copy()]
    live = np.flatnonzero(ok & (graph.head[np.maximum(state, 0)] != destinations))
    next_state, next_cost = moves["next_state"], moves["next_cost"]
    guard = 0
    while len(live):
        guard += 1
        if guard > graph.n_states:
            raise RoutingError("following the cost-to-go table loops; rebuild the table.")
        s = state[live]
        nxt = next_state[s]
        cost = next_cost[s] + np.where(nxt >= 0, table[rows[live][:, None], np.maximum(nxt, 0)],
                                       np.inf)
        state = state.copy()
        state[live] = nxt[np.arange(len(live)), np.argmin(cost, axis=1)]
        step = np.full(len(origins), -1, np.int64)
        step[live] = state[live]
        steps.append(step)
        live = live[graph.head[state[live]] != destinations[live]]
    matrix = np.stack(steps, axis=1)
    return [row[row >= 0] for row in matrix]


def _padded_moves(graph: StateGraph) -> dict[str, np.ndarray]:
    """First moves per node and transitions per state as padded arrays (cached per graph).

    ``dep_state/dep_cost [N, w]`` and ``next_state/next_cost [2S, w]``, -1 / inf padded,
    each row in ascending state order (so an arg-min breaks ties like :func:`_pick`).
    """
    cached = graph.__dict__.get("_padded_moves")
    if cached is not None:
        return cached
    counts = np.diff(graph.trans_ptr)
    width = max(int(counts.max(initial=1)), 1)
    next_state = np.full((graph.n_states, width), -1, np.int64)
    next_cost = np.full((graph.n_states, width), np.inf)
    rank = np.arange(len(graph.trans_dst)) - np.repeat(graph.trans_ptr[:-1], counts)
    src = np.repeat(np.arange(graph.n_states), counts)
    next_state[src, rank] = graph.trans_dst
    next_cost[src, rank] = graph.trans_cost
    firsts = graph.out_states[graph.enabled[graph.out_states]]
    node = graph.tail[firsts]
    n_first = np.bincount(node, minlength=graph.net.n_nodes)
    order = np.lexsort((firsts, node))
    firsts, node = firsts[order], node[order]
    rank = np.arange(len(firsts)) - np.repeat(np.cumsum(n_first) - n_first, n_first)
    dep_width = max(int(n_first.max(initial=1)), 1)
    dep_state = np.full((graph.net.n_nodes, dep_width), -1, np.int64)
    dep_cost = np.full((graph.net.n_nodes, dep_width), np.inf)
    dep_state[node, rank] = firsts
    dep_cost[node, rank] = graph.start_cost[firsts]
    moves = {"next_state": next_state, "next_cost": next_cost, "dep_state": dep_state,
             "dep_cost": dep_cost}
    graph.__dict__["_padded_moves"] = moves  # frozen dataclass: a cache beside the fields
    return moves


class RouteTable:
    """Optimal routes between every pair of nodes, from a cost-to-go table of every node.

    For the traffic layer, which draws and flies tens of thousands of pairs:
    ``reach_cost [origin, destination]`` (inf: unreachable or the same node) and
    :meth:`routes` (:func:`follow_table` on the all-nodes table).
    """

    def __init__(self, graph: StateGraph):
        self.graph = graph
        self.table = cost_to_go_table(graph, np.arange(graph.net.n_nodes))
        moves = _padded_moves(graph)
        dep_state, dep_cost = moves["dep_state"], moves["dep_cost"]
        n = graph.net.n_nodes
        self.reach_cost = np.full((n, n), np.inf)  # [origin, destination]
        safe = np.maximum(dep_state, 0)
        for lo in range(0, n, 256):
            total = dep_cost[None, :, :] + np.where(dep_state[None] >= 0,
                                                    self.table[lo:lo + 256][:, safe], np.inf)
            self.reach_cost[:, lo:lo + 256] = np.min(total, axis=2).T
        np.fill_diagonal(self.reach_cost, np.inf)

    def ctg(self, destination: int) -> np.ndarray:
        """Cost-to-go vector to one destination (float64)."""
        return self.table[destination].astype(np.float64)

    def routes(self, origins: np.ndarray, destinations: np.ndarray) -> list[np.ndarray]:
        """Optimal state lists of many pairs (:func:`follow_table`).

        Raises
        ------
        RoutingError
            A pair is unreachable.
        """
        origins = np.asarray(origins, np.int64).ravel()
        destinations = np.asarray(destinations, np.int64).ravel()
        if not np.isfinite(self.reach_cost[origins, destinations]).all():
            raise RoutingError("a pair is unreachable; draw pairs with draw_traffic.")
        return follow_table(self.graph, self.table, destinations, origins, destinations)


def cost_to_go_ends(graph: StateGraph, end_states: np.ndarray, end_cost: np.ndarray
                    ) -> np.ndarray:
    """Optimal remaining cost from every state to a set of ends, float64 [2S].

    A route may stop after driving any ``end_states[i]``, paying ``end_cost[i]`` more
    (a runway line-up turn; 0 for "standing at node d"). One Dijkstra from a
    virtual source linked to the ends with those costs.
    """
    end_states = np.asarray(end_states, np.int64)
    base = reverse_line_graph(graph).tocoo()
    size = base.shape[0] + 1
    source = size - 1
    rows = np.concatenate([base.row, np.full(len(end_states), source)])
    cols = np.concatenate([base.col, end_states])
    data = np.concatenate([base.data, np.asarray(end_cost, float)])
    matrix = csr_matrix((data, (rows, cols)), shape=(size, size))
    return dijkstra(matrix, directed=True, indices=source)[:graph.n_states]


def route_between(graph: StateGraph, origins: list[tuple[int, float | None]],
                  ends: tuple[np.ndarray, np.ndarray], what: str = "the destination") -> Route:
    """The optimal route from any origin to any end (sets of both; exact).

    Parameters
    ----------
    origins
        ``(dense node, departure heading or None)`` pairs: where the route may start
        (one node, or every exit of a runway with the landing heading).
    ends
        ``(states, extra costs)`` the route may end with (:func:`cost_to_go_ends`).

    Raises
    ------
    RoutingError
        No origin reaches an end.
    """
    ctg = cost_to_go_ends(graph, *ends)
    end_of = dict(zip(np.asarray(ends[0]).tolist(), np.asarray(ends[1], float).tolist(),
                      strict=True))
    best: tuple[float, int, float | None] | None = None
    for node, heading in origins:
        first, cost = graph.departure_costs(node, heading)
        if len(first) == 0:
            continue
        state = _pick(first, cost, ctg)
        total = float(cost[first == state][0] + ctg[state])
        if np.isfinite(total) and (best is None or total < best[0]):
            best = (total, state, heading)
    if best is None:
        node = origins[0][0] if origins else -1
        raise RoutingError(f"no legal route from node {int(graph.net.node_ids[node])} to "
                           f"{what} under the turn, one-way and runway rules{_closed(graph)}; "
                           "pick other endpoints or relax route.runway_backtrack / "
                           "route.max_turn_deg.")
    _, state, heading = best
    states = [state]
    while not end_of.get(states[-1], np.inf) <= ctg[states[-1]]:
        if len(states) > graph.n_states:
            raise RoutingError("following the cost-to-go loops; rebuild the table.")
        nxt, cost = graph.successors(states[-1])
        states.append(_pick(nxt, cost, ctg))
    route = make_route(graph, states, heading)
    extra = end_of[states[-1]]
    return dataclasses.replace(route, cost_s=route.cost_s + extra, end_cost_s=extra)


def route_via(graph: StateGraph, origins: list[tuple[int, float | None]],
              ends: tuple[np.ndarray, np.ndarray], via: list[str],
              what: str = "the destination") -> Route:
    """The optimal route from any origin to any end that drives the refs ``via`` in order.

    Exact: a Dijkstra over layered states ``(state, k)``, ``k`` the number of refs of
    ``via`` already driven; a move onto a segment whose ref is ``via[k]`` goes up one
    layer (the first match of the rest of the list, so every route has one layer at
    each step and the layers hold every route). The route ends in layer ``len(via)``
    with one of ``ends`` (:func:`route_between`'s ends and origins). Consecutive
    duplicates of ``via`` are merged first (``W2,W2`` = ``W2``).

    Raises
    ------
    ConfigError
        A ref of ``via`` is not a segment ref of the graph.
    RoutingError
        A ref of ``via`` is closed, or no route drives them in that order.
    """
    pairs = [(ref, key) for i, (ref, key) in enumerate(zip(
        via, check_refs(graph.net, via, "--via"), strict=True)) if i == 0 or key != normalise(
        via[i - 1])]
    keys = [key for _, key in pairs]
    refs = np.repeat(segment_refs(graph.net), 2)
    for ref, key in pairs:
        if not graph.enabled[refs == key].any():
            raise RoutingError(f"--via {ref}: every segment of {ref} is closed or one-way "
                               "the other way (route.closed, --avoid, route.oneway); drop it "
                               "from --via or reopen it.")
    n, m = graph.n_states, len(keys)
    src = np.repeat(np.arange(n), np.diff(graph.trans_ptr))
    rows, cols, data = [], [], []
    for k in range(m + 1):  # layer k -> k (or k + 1 onto a segment of via[k])
        up = (refs[graph.trans_dst] == keys[k]) if k < m else np.zeros(len(src), bool)
        rows.append(k * n + src)
        cols.append((k + up) * n + graph.trans_dst)
        data.append(graph.trans_cost)
    source = (m + 1) * n
    heading_of: dict[int, float | None] = {}
    for node, heading in origins:
        first, cost = graph.departure_costs(node, heading)
        up = (refs[first] == keys[0]) if m else np.zeros(len(first), bool)
        rows.append(np.full(len(first), source))
        cols.append(up * n + first)
        data.append(cost)
        heading_of[int(node)] = heading
    matrix = csr_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(source + 1, source + 1))
    dist, pred = dijkstra(matrix, directed=True, indices=source, return_predecessors=True)
    end_states, end_cost = np.asarray(ends[0], np.int64), np.asarray(ends[1], float)
    total = dist[m * n + end_states] + end_cost
    if len(total) == 0 or not np.isfinite(total).any():
        said = " then ".join(via)
        raise RoutingError(f"no legal route from node {int(graph.net.node_ids[origins[0][0]])} "
                           f"to {what} via {said} in that order under the turn, one-way and "
                           "runway rules; change the order of --via, drop a ref, or check "
                           "that the pair has a route without --via.")
    best = int(np.lexsort((end_states, total))[0])
    vertex, states = m * n + int(end_states[best]), []
    while vertex != source:
        states.append(vertex % n)
        vertex = int(pred[vertex])
    states = states[::-1]
    route = make_route(graph, states, heading_of[int(graph.tail[states[0]])])
    extra = float(end_cost[best])
    return dataclasses.replace(route, cost_s=route.cost_s + extra, end_cost_s=extra)


def node_ends(graph: StateGraph, node: int) -> tuple[np.ndarray, np.ndarray]:
    """The ends of "standing at node": every drivable state into it, at no extra cost."""
    states = np.flatnonzero((graph.head == node) & graph.enabled)
    return states, np.zeros(len(states))


def destination_of(graph: StateGraph, ctg: np.ndarray) -> int:
    """The node a cost-to-go vector leads to (all states into it have cost-to-go 0)."""
    zero = np.zeros(graph.net.n_nodes, np.int64)
    total = np.bincount(graph.head, minlength=graph.net.n_nodes)
    np.add.at(zero, graph.head[ctg == 0], 1)
    hits = np.flatnonzero((zero == total) & (total > 0))
    if len(hits) == 0:
        raise RoutingError("the cost-to-go vector leads to no node; is it of this graph?")
    return int(hits[0])


def _pick(candidates: np.ndarray, cost: np.ndarray, ctg: np.ndarray) -> int:
    total = cost + ctg[candidates]
    order = np.lexsort((candidates, total))
    return int(candidates[order[0]])


def _check_node(graph: StateGraph, node: int, what: str) -> None:
    if not 0 <= node < graph.net.n_nodes:
        raise RoutingError(f"{what} index {node} is outside the graph's nodes "
                           f"0..{graph.net.n_nodes - 1}.")


def _check_pair(graph: StateGraph, origin: int, destination: int) -> None:
    _check_node(graph, origin, "origin")
    _check_node(graph, destination, "destination")
    if origin == destination:
        raise RoutingError(no_route_reason(graph, origin, destination))


def no_route_reason(graph: StateGraph, origin: int, destination: int,
                    heading_deg: float | None = None) -> str:
    """Why a pair has no route: the same node, different components, or the turn rules."""
    if origin == destination:
        return (f"departure and destination are the same node "
                f"{int(graph.net.node_ids[origin])}; pick two different ends.")
    return _unreachable_reason(graph, origin, destination, heading_deg)


def _unreachable_reason(graph: StateGraph, origin: int, destination: int,
                        heading_deg: float | None) -> str:
    """Why no legal route exists: different components, or the turn rules."""
    net = graph.net
    a, b = int(net.node_ids[origin]), int(net.node_ids[destination])
    if not _undirected_reachable(graph, origin, destination):
        return (f"no route from node {a} to node {b}: they are in different connected "
                "components of the graph; pick endpoints on the same network.")
    heading = "" if heading_deg is None else f" from departure heading {heading_deg:g}°"
    return (f"no route from node {a} to node {b}{heading} that respects max_turn_deg="
            f"{graph.params.max_turn_deg:g} and no U-turns (or one-way segments)"
            f"{_closed(graph)}; pick other endpoints or raise route.max_turn_deg.")


def _closed(graph: StateGraph) -> str:
    """`` with W2, W3 closed (...)`` / `` with W1 one-way (route.oneway)``: the config's
    closed refs and one-way overrides, when there are some."""
    closed, oneway = graph.params.closed, graph.params.oneway
    parts = [f"{', '.join(closed)} closed (route.closed / --avoid)"] if closed else []
    parts += [f"{', '.join(oneway)} one-way (route.oneway)"] if oneway else []
    return f" with {' and '.join(parts)}" if parts else ""


def _undirected_reachable(graph: StateGraph, origin: int, destination: int) -> bool:
    n = graph.net.n_nodes
    adj = csr_matrix((np.ones(len(graph.net.seg_u)), (graph.net.seg_u, graph.net.seg_v)),
                     shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    return bool(labels[origin] == labels[destination])


# ---------------------------------------------------------------------------- cache on disk


def state_graph_sha256(graph: StateGraph) -> str:
    """Hash of the arrays a cost-to-go table is computed from.

    Covers ``tail``, ``head``, ``enabled`` and the transitions (``trans_ptr``,
    ``trans_dst``, ``trans_cost``), each with its dtype and shape, so two state
    graphs built from the same artifact but modified differently (e.g. training's
    ``fit_graph`` dropping oversize nodes) never share a cached table.
    """
    digest = hashlib.sha256()
    for name in _GRAPH_ARRAYS:
        array = np.ascontiguousarray(getattr(graph, name))
        digest.update(f"{name}:{array.dtype.str}:{array.shape};".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


_GRAPH_ARRAYS = ("tail", "head", "enabled", "trans_ptr", "trans_dst", "trans_cost")


def table_key(graph_fingerprint: str, graph: StateGraph, destinations: np.ndarray) -> dict:
    """What a cached table depends on (hashed into its file name).

    The graph artifact's fingerprint and the route config say where the graph
    came from; :func:`state_graph_sha256` pins the state graph itself.
    """
    dest = np.ascontiguousarray(np.asarray(destinations, np.int64))
    return {"graph_fingerprint": graph_fingerprint, "route": section_dict(graph.params),
            "state_graph_sha256": state_graph_sha256(graph),
            "destinations_sha256": hashlib.sha256(dest.tobytes()).hexdigest(),
            "n_destinations": len(dest), "n_states": graph.n_states,
            "table_version": TABLE_VERSION}


def cached_cost_to_go_table(graph: StateGraph, destinations: np.ndarray, cache_dir: Path,
                            graph_fingerprint: str) -> np.ndarray:
    """:func:`cost_to_go_table`, read from ``cache_dir`` when an intact copy exists.

    The file is ``route-table-<sha256(key)[:16]>.npy`` with a ``.json`` sidecar
    (the key of :func:`table_key`, the file's sha256 and shape). Both are
    written atomically; a file whose sha256 no longer matches is rebuilt.
    """
    key = table_key(graph_fingerprint, graph, destinations)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    npy = Path(cache_dir) / f"route-table-{digest}.npy"
    meta = npy.with_suffix(".json")
    table = _read_cached(npy, meta, key)
    if table is not None:
        log.info("Read cached cost-to-go table %s", npy.name)
        return table
    table = cost_to_go_table(graph, destinations)
    npy.parent.mkdir(parents=True, exist_ok=True)
    tmp = npy.with_name(f".{npy.stem}-{uuid.uuid4().hex[:8]}.npy")
    np.save(tmp, table)
    sha = sha256_file(tmp)
    os.replace(tmp, npy)
    tmp_meta = meta.with_name(f".{meta.stem}-{uuid.uuid4().hex[:8]}.json")
    tmp_meta.write_text(json.dumps({"key": key, "sha256": sha, "shape": list(table.shape)},
                                   indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp_meta, meta)
    return table


def _read_cached(npy: Path, meta: Path, key: dict) -> np.ndarray | None:
    if not (npy.is_file() and meta.is_file()):
        return None
    try:
        info = json.loads(meta.read_text(encoding="utf-8"))
    except ValueError:
        return None
    if info.get("key") != key or info.get("sha256") != sha256_file(npy):
        log.warning("Cached table %s does not match its record; rebuilding it", npy.name)
        return None
    return np.load(npy)


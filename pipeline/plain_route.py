"""The plain baseline: shortest path by length on the undirected graph, turns ignored.

The undirected simple graph is built with networkx (:func:`plain_graph`), the
shortest paths come from scipy's csgraph Dijkstra rooted at each destination
(:func:`plain_paths`), for one pair and for a batch alike, so all callers break
ties between equally long paths the same way.

Priced with the same cost model (:func:`pipeline.router.make_route` with
``allow_forbidden=True``), so its heading changes, cost and taxi time compare
directly with the optimal route; :func:`sharp_turns` counts its turns over
``max_turn_deg`` and :func:`wrong_way` its one-way segments driven backwards
(the undirected graph ignores one-way restrictions).
Between two nodes joined by parallel segments the shortest one is driven.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError
from pipeline.network import Network
from pipeline.router import Route, RouteBatch, make_route


def plain_graph(graph: StateGraph) -> nx.Graph:
    """Undirected simple graph, each edge the shortest of its parallel segments.

    Edge attributes: ``length_m`` and ``segment`` (its segment id). Loops are left out.
    The edges are :func:`plain_edges`'s, in its order.
    """
    net = graph.net
    u, v, seg = plain_edges(net)
    g = nx.Graph()
    g.add_nodes_from(range(net.n_nodes))
    g.add_edges_from((a, b, {"length_m": float(net.length_m[k]), "segment": k})
                     for a, b, k in zip(u.tolist(), v.tolist(), seg.tolist(), strict=True))
    return g


def plain_edges(net: Network) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plain graph's edges ``(u, v, segment)``, ``u < v``, int64 each (loops left out).

    Between two nodes joined by parallel segments the shortest one (of equal ones, the
    highest id). The order is the one networkx gave when this graph was built by adding
    the segments longest first (the shortest last, so it won): by ``u``, then by when
    the pair was first met in that order. The csgraph matrix is built in this order,
    which is how scipy's Dijkstra breaks ties between equally long paths.
    """
    order = np.argsort(-net.length_m, kind="stable")  # longest first
    su, sv = net.seg_u[order].astype(np.int64), net.seg_v[order].astype(np.int64)
    keep = su != sv
    order, su, sv = order[keep], su[keep], sv[keep]
    lo, hi = np.minimum(su, sv), np.maximum(su, sv)
    key = lo * net.n_nodes + hi
    pos = np.arange(len(key))
    by_key = np.lexsort((pos, key))  # each pair's segments in the order they were added
    key_sorted = key[by_key]
    head = np.flatnonzero(np.r_[True, key_sorted[1:] != key_sorted[:-1]])
    tail = np.r_[head[1:], len(key_sorted)] - 1
    first_pos, last = pos[by_key[head]], by_key[tail]  # first met; added last (it wins)
    edges = np.lexsort((first_pos, lo[last]))
    return lo[last][edges], hi[last][edges], order[last][edges].astype(np.int64)


def plain_route(graph: StateGraph, origin: int, destination: int) -> Route:
    """Shortest path by length, priced by the cost model.

    The one-pair case of :func:`plain_routes` (same Dijkstra, same tie-breaking),
    so ``route --plain`` gives exactly the path the batch and the validation
    baseline give for that pair.

    Raises
    ------
    RoutingError
        Same node, or no path at all (different components).
    """
    if origin == destination:
        raise RoutingError(f"departure and destination are the same node "
                           f"{int(graph.net.node_ids[origin])}; pick two different ends.")
    (route,) = plain_routes(graph, np.array([origin]), np.array([destination]))
    if route is None:
        a, b = graph.net.node_ids[origin], graph.net.node_ids[destination]
        raise RoutingError(f"no path at all from node {a} to node {b}: they are in different "
                           "connected components of the graph.")
    return route


def plain_routes(graph: StateGraph, origins: np.ndarray, destinations: np.ndarray
                 ) -> list[Route | None]:
    """Plain routes for many pairs at once (:func:`plain_paths`, each priced by make_route).

    ``None`` for a pair with no path or origin == destination.
    """
    return [make_route(graph, states, allow_forbidden=True) if len(states) else None
            for states in plain_paths(graph, origins, destinations)]


def plain_paths(graph: StateGraph, origins: np.ndarray, destinations: np.ndarray
                ) -> list[np.ndarray]:
    """The states of the plain route of every pair (scipy's Dijkstra, one run per destination).

    The graph is undirected, so the shortest-path tree rooted at the destination
    holds a shortest path from every origin: each origin follows its predecessors
    there. Between equally long paths the choice is scipy's, and it depends only on
    the graph and the destination (each destination is a separate run), so a pair
    gets the same path alone (:func:`plain_route`) or in any batch. An empty array
    for a pair with no path or origin == destination.
    """
    net = graph.net
    u, v, seg = plain_edges(net)
    n = net.n_nodes
    # explicit zeros are edges for csgraph (see pipeline.router); each pair appears once
    adj = csr_matrix((np.concatenate([net.length_m[seg], net.length_m[seg]]),
                      (np.concatenate([u, v]), np.concatenate([v, u]))), shape=(n, n))
    origins = np.asarray(origins, np.int64).reshape(-1)
    destinations = np.asarray(destinations, np.int64).reshape(-1)
    if len(origins) == 0:
        return []
    unique, row = np.unique(destinations, return_inverse=True)
    _, pred = dijkstra(adj, directed=False, indices=unique, return_predecessors=True)
    pred = np.atleast_2d(pred)
    row = row.reshape(-1)
    ok = (origins != destinations) & (pred[row, origins] >= 0)
    # walk every origin towards its destination together, one node a step
    steps = [np.where(ok, origins, -1)]
    cur = steps[0].copy()
    live = np.flatnonzero(ok)
    while len(live):
        cur[live] = pred[row[live], cur[live]]
        step = np.full(len(origins), -1, np.int64)
        step[live] = cur[live]
        steps.append(step)
        live = live[cur[live] != destinations[live]]
    path = np.stack(steps, axis=1)
    a, b = path[:, :-1], path[:, 1:]
    moved = b >= 0
    # the segment joining each (a, b): edges sorted by their (u, v) node key, u < v
    key = u * n + v
    order = np.argsort(key)
    pos = order[np.searchsorted(key[order],
                                np.minimum(a, b)[moved] * n + np.maximum(a, b)[moved])]
    k = seg[pos]
    state = 2 * k + (net.seg_u[k] != a[moved])  # forward when driven from seg_u
    counts = moved.sum(axis=1)
    return np.split(state.astype(np.int64), np.cumsum(counts)[:-1])


def sharp_turns(route: Route, max_turn_deg: float) -> int:
    """Number of heading changes over ``max_turn_deg`` where the limit applies (not at stands)."""
    return int(np.sum(_sharp(route.theta_deg[1:], route.turn_limited[1:], max_turn_deg)))


def sharp_turns_batch(batch: RouteBatch, max_turn_deg: float) -> np.ndarray:
    """:func:`sharp_turns` of every route of a :class:`~pipeline.router.RouteBatch`, int64 [R]."""
    sharp = _sharp(batch.theta_deg, batch.turn_limited, max_turn_deg) & ~batch.first
    if len(batch) == 0:
        return np.zeros(0, np.int64)
    return np.add.reduceat(sharp.astype(np.int64), batch.start[:-1])


def _sharp(theta_deg: np.ndarray, turn_limited: np.ndarray, max_turn_deg: float) -> np.ndarray:
    return (theta_deg > max_turn_deg + 1e-9) & turn_limited


def wrong_way(graph: StateGraph, route: Route) -> int:
    """Number of one-way segments a route drives against their direction."""
    states = route.states
    return int(np.sum((states % 2 == 1) & graph.net.oneway[states // 2]))


def runway_taxiing(graph: StateGraph, route: Route) -> int:
    """Number of moves that taxi along a runway (see :func:`pipeline.cost_model.runway_rules`).

    A runway segment longer than ``route.runway_crossing_max_m``, or a runway segment right
    after another: what ``route.runway_backtrack: forbid`` refuses.
    """
    states = route.states
    long = graph.runway[states] & (graph.length_m[states] > graph.params.runway_crossing_max_m)
    after = np.concatenate([[False], graph.runway[states[1:]] & graph.runway[states[:-1]]])
    return int(np.sum(long | after))

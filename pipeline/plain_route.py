"""The plain baseline: shortest path by length on the undirected graph, turns ignored.

The undirected simple graph is built with networkx (:func:`plain_graph`), the
shortest paths come from scipy's csgraph Dijkstra, for one pair and for a
batch alike, so all callers break ties between equally long paths the same way.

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
from pipeline.router import Route, make_route


def plain_graph(graph: StateGraph) -> nx.Graph:
    """Undirected simple graph, each edge the shortest of its parallel segments.

    Edge attributes: ``length_m`` and ``segment`` (its segment id). Loops are left out.
    """
    net = graph.net
    g = nx.Graph()
    g.add_nodes_from(range(net.n_nodes))
    for k in np.argsort(-net.length_m, kind="stable"):  # longest first: the shortest wins
        u, v = int(net.seg_u[k]), int(net.seg_v[k])
        if u != v:
            g.add_edge(u, v, length_m=float(net.length_m[k]), segment=int(k))
    return g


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
    """Plain routes for many pairs at once (scipy's Dijkstra, one run per origin).

    Between equally long paths the choice is scipy's, and it depends only on
    the graph and the origin (each origin is a separate run), so a pair gets
    the same path alone (:func:`plain_route`) or in any batch. ``None`` for a
    pair with no path or origin == destination.
    """
    net = graph.net
    g = plain_graph(graph)
    edges = list(g.edges(data="segment"))
    u = np.array([e[0] for e in edges], np.int64)
    v = np.array([e[1] for e in edges], np.int64)
    seg = np.array([e[2] for e in edges], np.int64)
    n = net.n_nodes
    # explicit zeros are edges for csgraph (see pipeline.router); each pair appears once
    adj = csr_matrix((np.concatenate([net.length_m[seg], net.length_m[seg]]),
                      (np.concatenate([u, v]), np.concatenate([v, u]))), shape=(n, n))
    seg_of = dict(zip(zip(u.tolist(), v.tolist(), strict=True), seg.tolist(), strict=True))
    seg_of.update(zip(zip(v.tolist(), u.tolist(), strict=True), seg.tolist(), strict=True))
    origins = np.asarray(origins, np.int64).reshape(-1)
    destinations = np.asarray(destinations, np.int64).reshape(-1)
    unique = np.unique(origins)
    _, pred = dijkstra(adj, directed=False, indices=unique, return_predecessors=True)
    pred = np.atleast_2d(pred)
    row_of = {int(o): i for i, o in enumerate(unique)}
    routes: list[Route | None] = []
    for o, d in zip(origins.tolist(), destinations.tolist(), strict=True):
        path = _path(pred[row_of[o]], o, d)
        if path is None:
            routes.append(None)
            continue
        segments = [seg_of[(a, b)] for a, b in zip(path, path[1:], strict=False)]
        routes.append(make_route(graph, _states(graph, path, segments), allow_forbidden=True))
    return routes


def sharp_turns(route: Route, max_turn_deg: float) -> int:
    """Number of heading changes over ``max_turn_deg`` where the limit applies (not at stands)."""
    return int(np.sum((route.theta_deg[1:] > max_turn_deg + 1e-9) & route.turn_limited[1:]))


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


def _path(pred: np.ndarray, origin: int, destination: int) -> list[int] | None:
    if origin == destination or pred[destination] < 0:
        return None
    path = [destination]
    while path[-1] != origin:
        path.append(int(pred[path[-1]]))
    return path[::-1]


def _states(graph: StateGraph, path: list[int], segments: list[int]) -> list[int]:
    net = graph.net
    return [2 * k + (0 if net.seg_u[k] == a else 1)
            for a, k in zip(path, segments, strict=False)]

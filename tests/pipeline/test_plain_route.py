"""The plain baseline (shortest path by length, turns ignored) on hand-made graphs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError
from pipeline.plain_route import plain_route, plain_routes, sharp_turns
from tests.graphs import make_network

# A 100 m square: between opposite corners two paths of exactly 200 m.
SQUARE = {1: (0, 0), 2: (0, 100), 3: (100, 0), 4: (100, 100)}
SQUARE_SEGS = [(1, 2), (1, 3), (2, 4), (3, 4)]


@pytest.mark.parametrize("order", list(itertools.permutations(range(4)))[::5])
def test_one_pair_and_batches_break_ties_the_same_way(order: tuple[int, ...]) -> None:
    graph = StateGraph.build(make_network(SQUARE, [SQUARE_SEGS[i] for i in order]))
    n = graph.net.n_nodes
    pairs = [(o, d) for o in range(n) for d in range(n) if o != d]
    batch = plain_routes(graph, np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))
    for (o, d), in_batch in zip(pairs, batch, strict=True):
        alone = plain_route(graph, o, d)
        (in_small_batch,) = plain_routes(graph, np.array([o]), np.array([d]))
        assert list(alone.states) == list(in_batch.states) == list(in_small_batch.states)
        assert alone.cost_s == in_batch.cost_s
    a, b = graph.net.node_index(1), graph.net.node_index(4)
    route = plain_route(graph, a, b)
    assert route.length_m == pytest.approx(200.0)
    assert list(route.node_ids) in ([1, 2, 4], [1, 3, 4])
    assert sharp_turns(route, graph.params.max_turn_deg) == 0  # a 90 deg turn is allowed


def test_same_node_or_no_path() -> None:
    graph = StateGraph.build(make_network({**SQUARE, 5: (500, 500), 6: (600, 500)},
                                          [*SQUARE_SEGS, (5, 6)]))
    with pytest.raises(RoutingError, match="same node 1"):
        plain_route(graph, 0, 0)
    with pytest.raises(RoutingError, match="different connected components"):
        plain_route(graph, 0, graph.net.node_index(5))
    assert plain_routes(graph, np.array([0, 0]), np.array([0, 4])) == [None, None]


def test_plain_edges_are_the_networkx_construction() -> None:
    """The shortest of parallel segments (of equal ones the highest id), in networkx's order.

    Checked against the graph built as the baseline first was: ``add_edge`` in longest-first
    order (the last one added, the shortest, wins), edges read back from networkx.
    """
    import networkx as nx

    from pipeline.plain_route import plain_edges

    nodes = {**SQUARE, 5: (50, 150), 6: (200, 0)}
    segments = [(4, 2), (1, 3), (2, 1), (3, 4), (2, 4, [(50, 150)]),  # a longer 2-4 via a bend
                (1, 2), (2, 1), (4, 6), (6, 3), (3, 6), (5, 4)]       # equal parallels 1-2, 3-6
    net = make_network(nodes, segments)
    g = nx.Graph()
    g.add_nodes_from(range(net.n_nodes))
    for k in np.argsort(-net.length_m, kind="stable"):
        g.add_edge(int(net.seg_u[k]), int(net.seg_v[k]), segment=int(k))
    u, v, seg = plain_edges(net)
    assert list(zip(u.tolist(), v.tolist(), seg.tolist(), strict=True)) == list(
        g.edges(data="segment"))
    assert len(seg) == 7 and 4 not in seg.tolist()  # the bent 2-4 loses to the straight one

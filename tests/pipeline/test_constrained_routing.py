"""``route.closed``, ``route.oneway`` and ``route_via`` on the hand-made DETOUR graph.

DETOUR (tests/graphs.py): from node 1 the only legal way to node 3 is T0 T2 T3 T4 (1-2-4-5-3;
the direct T1 turns 135 degrees at node 2). Exactness on random graphs is in
test_router_properties.py.
"""

from __future__ import annotations

import pytest

from pipeline.config import RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import ConfigError, RoutingError
from pipeline.network import Network
from pipeline.router import astar, node_ends, route_via
from tests.graphs import DETOUR, DETOUR_SEGS, make_frames


def detour(way_forward: list[bool] | None = None, **route: object) -> StateGraph:
    nodes, segments = make_frames(DETOUR, DETOUR_SEGS)
    if way_forward is not None:
        segments["way_forward"] = way_forward
    return StateGraph.build(Network.from_frames(nodes, segments), RouteConfig(**route))


def refs(graph: StateGraph, route) -> list[str]:
    return graph.net.segments["ref"].iloc[route.segment_ids].tolist()


def test_the_detour_is_the_only_route() -> None:
    graph = detour()
    assert refs(graph, astar(graph, 0, 2)) == ["T0", "T2", "T3", "T4"]


def test_a_closed_ref_is_never_driven() -> None:
    graph = detour(closed=[" t3"])  # matched case- and space-insensitively
    assert not graph.enabled[[6, 7]].any() and graph.enabled[[0, 1, 4, 5]].all()
    with pytest.raises(RoutingError, match=r"no route .* t3 closed \(route.closed"):
        astar(graph, 0, 2)


def test_an_unknown_closed_ref_names_the_refs_that_exist() -> None:
    with pytest.raises(ConfigError, match=r"route.closed: 'T7' is not .* its refs: T0, T1"):
        detour(closed=["T7"])


def test_oneway_override_follows_the_drawn_way_direction() -> None:
    drawn = [True] * 5
    forward = detour(drawn, oneway={"T2": "forward"})
    assert forward.enabled[4] and not forward.enabled[5]  # T2 is drawn 2 -> 4
    assert refs(forward, astar(forward, 0, 2)) == ["T0", "T2", "T3", "T4"]
    with pytest.raises(RoutingError, match="no route"):
        astar(detour(drawn, oneway={"T2": "backward"}), 0, 2)
    flipped = detour([True, True, False, True, True], oneway={"T2": "backward"})  # 4 -> 2
    assert flipped.enabled[4] and not flipped.enabled[5]


def test_oneway_override_on_a_graph_without_way_directions() -> None:
    with pytest.raises(ConfigError, match="build-graph --force"):
        detour(oneway={"T2": "forward"})


def test_oneway_override_replaces_the_osm_tag() -> None:
    nodes, segments = make_frames(DETOUR, DETOUR_SEGS, oneway=[2])  # OSM: T2 only 2 -> 4
    segments["way_forward"] = True
    graph = StateGraph.build(Network.from_frames(nodes, segments),
                             RouteConfig(oneway={"T2": "backward"}))
    assert graph.enabled[5] and not graph.enabled[4]


def test_via_in_order_and_out_of_order() -> None:
    graph = detour()
    ends = node_ends(graph, 2)
    route = route_via(graph, [(0, None)], ends, ["t2", "T3", "T3"])
    assert refs(graph, route) == ["T0", "T2", "T3", "T4"]
    assert route.cost_s == pytest.approx(astar(graph, 0, 2).cost_s)
    with pytest.raises(RoutingError, match="via T3 then T2 in that order"):
        route_via(graph, [(0, None)], ends, ["T3", "T2"])
    with pytest.raises(RoutingError, match="every segment of T1 is closed"):
        route_via(detour(closed=["T1"]), [(0, None)], ends, ["T1"])
    with pytest.raises(ConfigError, match="--via: 'W2' is not"):
        route_via(graph, [(0, None)], ends, ["W2"])


def test_recorded_route_config_omits_empty_overrides() -> None:
    """Records made before closed/oneway existed keep matching (fingerprints, signatures)."""
    from pipeline.config import section_dict

    assert "closed" not in section_dict(RouteConfig())
    assert "oneway" not in section_dict(RouteConfig())
    assert section_dict(RouteConfig(closed=["T3"]))["closed"] == ["T3"]
    assert section_dict(RouteConfig(oneway={"T2": "backward"}))["oneway"] == {"T2": "backward"}

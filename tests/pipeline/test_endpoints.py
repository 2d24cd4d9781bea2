"""Endpoint names on a hand-made airport: node ids, stands, gates, holds, runway thresholds."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from pipeline.endpoints import EndpointIndex, resolve_endpoint
from pipeline.errors import RoutingError
from pipeline.network import Network
from tests.graphs import make_frames

S60, C60 = math.sin(math.radians(60)), math.cos(math.radians(60))
# Runway 06/24 from 101 (south-west) through 102 to 103, heading 060; a taxiway
# 102-109-104-105 north-west of it with stand K30 (106), gate A12 (107), stand A12 (108) and
# holding position W37@06/24 (109).
NODES = {101: (0, 0), 102: (1000 * S60, 1000 * C60), 103: (2000 * S60, 2000 * C60),
         104: (500, 900), 105: (200, 1000), 106: (500, 1000), 107: (200, 1100),
         108: (300, 1100), 109: (700, 700)}
SEGMENTS = [(101, 102), (102, 103), (102, 109), (109, 104), (104, 105), (104, 106),
            (105, 107), (105, 108)]


def airport(runway_ref: str = "06/24") -> Network:
    nodes, segments = make_frames(NODES, SEGMENTS)
    refs = {106: ("stand", "K30"), 107: ("gate", "A12"), 108: ("stand", "A12"),
            109: ("holding_position", "W37@06/24")}
    for node_id, (kind, ref) in refs.items():
        row = nodes["node_id"] == node_id
        nodes.loc[row, "kind"] = kind
        nodes.loc[row, "ref"] = ref
    nodes.loc[nodes["node_id"] == 105, "name"] = "Apron North"
    segments.loc[:1, "aeroway"] = "runway"
    segments.loc[:1, "ref"] = runway_ref
    return Network.from_frames(nodes, pd.DataFrame(segments))


@pytest.fixture(scope="module")
def index() -> EndpointIndex:
    return EndpointIndex(airport())


def node_id_of(index: EndpointIndex, name: str) -> int:
    return index.resolve(name).node_id


def test_node_ids_with_or_without_prefix(index: EndpointIndex) -> None:
    assert node_id_of(index, "104") == 104
    assert node_id_of(index, "node:104") == 104
    assert index.resolve(104).label == "node 104"
    with pytest.raises(RoutingError, match="node 99 is not in the graph"):
        index.resolve("node:99")


def test_stand_gate_and_hold_refs_ignore_case_and_spaces(index: EndpointIndex) -> None:
    assert node_id_of(index, "k30") == 106
    assert node_id_of(index, " stand:K30 ") == 106
    assert node_id_of(index, "hold:w37@06/24") == 109
    assert node_id_of(index, "W37 @ 06/24") == 109
    assert node_id_of(index, "name:apron north") == 105


def test_runway_designator_is_the_threshold_where_departures_enter(index: EndpointIndex) -> None:
    # departing on 06 rolls towards 060: it starts at the south-west end, node 101
    assert node_id_of(index, "06") == 101
    assert node_id_of(index, "6") == 101
    assert node_id_of(index, "runway:24") == 103
    assert index.resolve("24").label == "runway 24"
    assert index.resolve("6").label == "runway 06"  # as in the runway's ref


def test_parallel_runway_designators_with_spaces_in_the_ref() -> None:
    index = EndpointIndex(airport("05L / 23R"))
    assert index.resolve("05L").node_id == 101
    assert index.resolve("23r").node_id == 103
    with pytest.raises(RoutingError, match=r"close matches: .*5L"):
        index.resolve("5R")


def test_ambiguous_name_lists_the_prefixed_choices(index: EndpointIndex) -> None:
    with pytest.raises(RoutingError, match=r"'A12' is ambiguous: gate:A12 \(node 107\), "
                                           r"stand:A12 \(node 108\)"):
        index.resolve("A12")
    assert node_id_of(index, "gate:A12") == 107
    assert node_id_of(index, "stand:A12") == 108


def test_unknown_name_lists_close_matches(index: EndpointIndex) -> None:
    with pytest.raises(RoutingError, match=r"departure 'K3' is not .*close matches: K30"):
        index.resolve("K3", "departure")
    with pytest.raises(RoutingError, match="no close match"):
        index.resolve("zzzz")
    with pytest.raises(RoutingError, match="among stand names"):
        index.resolve("stand:W37@06/24")


def test_resolve_endpoint_shortcut() -> None:
    assert resolve_endpoint(airport(), "K30").node_id == 106


def test_a_name_that_is_also_a_node_id_is_ambiguous() -> None:
    net = airport()
    net.nodes.loc[net.nodes["node_id"] == 106, "ref"] = "104"  # stand "104" vs node 104
    with pytest.raises(RoutingError, match=r"ambiguous: node:104 \(node 104\), stand:104"):
        EndpointIndex(net).resolve("104")

"""Operational scenarios: departures from a stand or gate to a runway, arrivals the other way.

Random node pairs (:func:`pipeline.validate.draw_scenarios`) mostly join two taxiway
junctions; the traffic an airport sees joins stands and gates to runways. An
operational scenario is one of

- a **departure**: a stand or gate to a runway designator; the route ends at the
  entry the cost model prefers (:func:`pipeline.runways.lineup_ends`, the optimal
  :func:`pipeline.router.route_between` from the stand), so the scenario's
  destination node is that entry;
- an **arrival**: a runway designator to a stand or gate; the route starts at the
  exit the cost model prefers (:func:`pipeline.runways.exit_starts`, landing
  heading), so the scenario's departure node is that exit.

Both are then plain node pairs, routed and scored like any other: the agent and
the exact router share the endpoints (the arrival's first move is priced from a
standstill, as every scenario's, not from the landing heading). The share of
departures is ``validate.departure_share``; stands, gates and designators are
drawn uniformly, seeded.
"""

from __future__ import annotations

import logging

import numpy as np

from pipeline.cost_model import STAND_KINDS, StateGraph
from pipeline.errors import GraphError, RoutingError
from pipeline.router import node_ends, route_between
from pipeline.runways import Designator, designators, exit_starts, lineup_ends

log = logging.getLogger(__name__)

MAX_ROUNDS = 20  # draws of n candidates before giving up on filling n scenarios


def operational_pairs(graph: StateGraph, label: str, n: int, seed: int,
                      departure_share: float = 0.5,
                      departure_ok: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` operational (departure, destination) node pairs and whether each is a departure.

    Parameters
    ----------
    departure_ok
        Nodes a scenario may start from (bool [N], e.g. the policy's slots fit); all
        when omitted.

    Returns
    -------
    pairs : int64 [K, 2]
        Dense node indices, ``K <= n`` (fewer, with a warning, when the airport has
        too few routable stand-runway pairs).
    is_departure : bool [K]

    Raises
    ------
    GraphError
        The graph has no stand/gate or no runway designator, or no pair can be routed.
    """
    net = graph.net
    kinds = net.nodes["kind"].astype(str).to_numpy() if "kind" in net.nodes else np.array([])
    stands = np.flatnonzero(np.isin(kinds, STAND_KINDS))
    runways = [designators(net)[k] for k in sorted(designators(net))]
    if len(stands) == 0 or not runways:
        raise GraphError(f"{label}: operational scenarios need stands or gates and runways "
                         f"(found {len(stands)} stands/gates, {len(runways)} runway "
                         "designators); use validate.pairs: random.")
    ok = np.ones(net.n_nodes, bool) if departure_ok is None else departure_ok
    rng = np.random.default_rng(seed)
    ends: dict[str, tuple[np.ndarray, np.ndarray] | None] = {}  # designator: line-up ends
    pairs: list[tuple[int, int]] = []
    kind: list[bool] = []
    for _ in range(MAX_ROUNDS):
        for _ in range(n - len(pairs)):
            stand = int(rng.choice(stands))
            runway = runways[int(rng.integers(len(runways)))]
            departure = bool(rng.random() < departure_share)
            pair = _pair(graph, stand, runway, departure, ends)
            if pair is not None and ok[pair[0]] and pair[0] != pair[1]:
                pairs.append(pair)
                kind.append(departure)
        if len(pairs) >= n:
            break
    if not pairs:
        raise GraphError(f"{label}: no stand-runway pair has a legal route; check the graph "
                         "(`airground endpoints --kind exit`) or use validate.pairs: random.")
    if len(pairs) < n:
        log.warning("%s: only %d of %d operational scenarios could be drawn", label,
                    len(pairs), n)
    return np.array(pairs, np.int64).reshape(-1, 2), np.array(kind, bool)


def _pair(graph: StateGraph, stand: int, runway: Designator, departure: bool,
          ends: dict[str, tuple[np.ndarray, np.ndarray] | None]) -> tuple[int, int] | None:
    """The node pair of one operational movement (None: it has no legal route)."""
    try:
        if departure:
            if runway.name not in ends:
                ends[runway.name] = _lineup(graph, runway)
            lineup = ends[runway.name]
            if lineup is None:
                return None
            route = route_between(graph, [(stand, None)], lineup, runway.name)
            return stand, int(route.nodes[-1])
        route = route_between(graph, list(exit_starts(graph, runway)), node_ends(graph, stand))
        return int(route.nodes[0]), stand
    except RoutingError:
        return None


def _lineup(graph: StateGraph, runway: Designator) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        return lineup_ends(graph, runway)
    except RoutingError:
        return None

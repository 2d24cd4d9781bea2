"""Runways of a graph: designators, thresholds, line-up entries and exits (docs/design.md §4).

A runway is the set of segments with ``aeroway=runway`` and one ``ref``
(``"06/24"``, ``"05L / 23R"``); its two ends are the two of their nodes farthest
apart. The threshold of designator ``NN`` is the end from which the runway runs
closest to heading ``NN x 10`` degrees (``06`` is the south-west end of
``06/24``: departing on 06 rolls towards 060); magnetic variation never flips
this choice. The take-off (and landing) bearing of a designator is the bearing
from its threshold to the far end.

Operations on a designator (the router's ends and starts, see
:func:`pipeline.router.route_between`):

- a departure **lines up** at an entry: a runway node at most
  ``route.lineup_max_from_threshold_m`` from the threshold that a taxiway
  reaches; the route ends with a taxiway state into the entry, and the line-up
  turn onto the runway (heading change to the take-off bearing, at most
  ``route.max_turn_deg``) is priced like any turn (``turn_penalty_s_per_deg``
  per degree; the runway itself is not driven);
- an arrival **exits**: it starts at any runway node a taxiway leaves (the
  threshold excepted), heading the landing bearing, and its first move is
  priced and limited like a move after the runway segment.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.cost_model import StateGraph, heading_change, normalise
from pipeline.errors import RoutingError
from pipeline.geo import haversine_m
from pipeline.network import Network


def normalise_designator(text: str) -> str:
    """A runway designator without leading zeros.

    >>> normalise_designator("09l"), normalise_designator("27")
    ('9L', '27')
    """
    text = normalise(text)
    return text.lstrip("0") or "0"


@dataclass(frozen=True)
class Designator:
    """One runway direction: its name, threshold node and take-off bearing."""

    name: str          # as in the data ("06", "09L")
    ref: str           # the runway's ref ("06/24")
    threshold: int     # dense node index
    far_end: int       # dense node index of the other end
    bearing_deg: float  # from the threshold to the far end: the take-off / landing heading
    nodes: np.ndarray  # dense node indices of the runway (its segments' ends)


def designators(net: Network) -> dict[str, Designator]:
    """Every runway designator of the graph, by :func:`normalise_designator` key."""
    segments = net.segments
    if "aeroway" not in segments or "ref" not in segments:
        return {}
    by_ref: dict[str, list[int]] = defaultdict(list)
    for k in np.flatnonzero(segments["aeroway"].to_numpy() == "runway"):
        ref = segments["ref"].iloc[k]
        if isinstance(ref, str) and ref.strip():
            by_ref[normalise(ref)].append(int(k))
    found: dict[str, Designator] = {}
    for ref, seg in sorted(by_ref.items()):
        nodes = np.unique(np.concatenate([net.seg_u[seg], net.seg_v[seg]]))
        a, b = _ends(net, nodes)
        for part in ref.split("/"):
            match = re.match(r"^0*(\d{1,2})[LRCG]?$", part)
            if match is None or a == b:
                continue
            heading = int(match.group(1)) * 10.0
            ab, ba = _bearing(net, a, b), _bearing(net, b, a)
            threshold, far, bearing = ((a, b, ab) if heading_change(heading, ab)
                                       <= heading_change(heading, ba) else (b, a, ba))
            found.setdefault(normalise_designator(part),
                             Designator(part, ref, threshold, far, bearing, nodes))
    return found


def lineup_ends(graph: StateGraph, runway: Designator) -> tuple[np.ndarray, np.ndarray]:
    """States a departure to ``runway`` may end with, and the cost of its line-up turn.

    Taxiway (non-runway) states into an entry node within
    ``route.lineup_max_from_threshold_m`` of the threshold whose heading change to
    the take-off bearing is at most ``max_turn_deg``; the cost is
    ``turn_penalty_s_per_deg * theta``. Unless backtracking is forbidden, a runway
    state into an entry counts too, and one that reaches the threshold turns round
    there (a turn pad) whatever its heading change.

    Raises
    ------
    RoutingError
        No taxiway reaches the runway near its threshold.
    """
    params, net = graph.params, graph.net
    near = haversine_m(net.lat[runway.nodes], net.lon[runway.nodes],
                       net.lat[runway.threshold], net.lon[runway.threshold])
    entries = runway.nodes[near <= params.lineup_max_from_threshold_m]
    into = np.flatnonzero(np.isin(graph.head, entries) & graph.enabled)
    backtrack = graph.runway[into]
    if params.runway_backtrack == "forbid":
        into, backtrack = into[~backtrack], backtrack[~backtrack]
    heading = np.array([_local_heading(graph, runway, int(v), leaving=True)
                        for v in graph.head[into]])
    theta = heading_change(graph.bearing_end[into], heading)
    # after a backtrack the aircraft turns round at the threshold (a turn pad): not limited
    at_end = backtrack & (graph.head[into] == runway.threshold)
    ok = (theta <= params.max_turn_deg + 1e-9) | at_end
    if not ok.any():
        raise RoutingError(
            f"runway {runway.name}: no taxiway reaches the runway within "
            f"{params.lineup_max_from_threshold_m:g} m of its threshold (node "
            f"{int(net.node_ids[runway.threshold])}) to line up; raise "
            "route.lineup_max_from_threshold_m or use route.runway_backtrack: allow.")
    return into[ok], params.turn_penalty_s_per_deg * theta[ok]


def exit_starts(graph: StateGraph, runway: Designator) -> list[tuple[int, float]]:
    """``(exit node, landing bearing)`` pairs an arrival on ``runway`` may start from.

    Every runway node but the threshold with a taxiway (non-runway, drivable) state
    leaving it; the first move is limited and priced from the landing bearing
    (:meth:`~pipeline.cost_model.StateGraph.departure_costs` with that heading).
    """
    starts = []
    for node in runway.nodes.tolist():
        if node == runway.threshold:
            continue
        leaving = graph.leaving(node)
        if (graph.enabled[leaving] & ~graph.runway[leaving]).any():
            starts.append((int(node), _local_heading(graph, runway, int(node), leaving=False)))
    return starts


def _local_heading(graph: StateGraph, runway: Designator, node: int, *, leaving: bool) -> float:
    """The runway's heading at ``node`` in the designator's direction.

    The bearing of the runway segment leaving (take-off) or reaching (landing) the node
    in that direction, so a turn onto or off it is measured like any other move; the
    threshold-to-far-end bearing where no such segment exists.
    """
    states = graph.leaving(node) if leaving else np.flatnonzero(graph.head == node)
    states = states[graph.runway[states]]
    bearing = graph.bearing_start[states] if leaving else graph.bearing_end[states]
    close = heading_change(bearing, runway.bearing_deg) <= 45.0
    return float(bearing[close][0]) if close.any() else runway.bearing_deg


def departure_entry(graph: StateGraph, runway: Designator) -> int:
    """The entry a departure to ``runway`` lines up at: the one nearest its threshold.

    Raises
    ------
    RoutingError
        No taxiway reaches the runway near its threshold (:func:`lineup_ends`).
    """
    states, _ = lineup_ends(graph, runway)
    nodes = np.unique(graph.head[states])
    return int(nodes[np.argmin(_from_threshold(graph, runway, nodes))])


def arrival_exits(graph: StateGraph, runway: Designator, min_from_threshold_m: float = 0.0
                  ) -> np.ndarray:
    """Exits an arrival on ``runway`` may vacate at, nearest the threshold first.

    The nodes of :func:`exit_starts` at least ``min_from_threshold_m`` from the
    threshold (an aircraft that has just touched down cannot turn off); the
    farthest exit alone when none is that far.

    Raises
    ------
    RoutingError
        No taxiway leaves the runway.
    """
    nodes = np.array([n for n, _ in exit_starts(graph, runway)], np.int64)
    if len(nodes) == 0:
        raise RoutingError(f"runway {runway.name}: no taxiway leaves the runway; "
                           "pick another arrival runway.")
    dist = _from_threshold(graph, runway, nodes)
    order = np.argsort(dist, kind="stable")
    nodes, dist = nodes[order], dist[order]
    far = dist >= min_from_threshold_m
    return nodes[far] if far.any() else nodes[-1:]


def _from_threshold(graph: StateGraph, runway: Designator, nodes: np.ndarray) -> np.ndarray:
    net = graph.net
    return haversine_m(net.lat[nodes], net.lon[nodes], net.lat[runway.threshold],
                       net.lon[runway.threshold])


def schedule_node(graph: StateGraph, end: Any, role: str) -> int:
    """The node a traffic schedule's endpoint stands for (simulate routes node to node).

    A runway designator as a destination is the entry a departure lines up at nearest
    to its threshold (:func:`departure_entry`); as a departure (an arrival on that
    runway) the exit farthest from the threshold (the aircraft rolled out and vacates
    at the last exit). Any other endpoint is its node.
    """
    runway = getattr(end, "runway", None)
    if runway is None:
        return int(end.node)
    if role == "destination":
        return departure_entry(graph, runway)
    return int(arrival_exits(graph, runway)[-1])


def crossed_runways(graph: StateGraph, states: np.ndarray) -> list[tuple[int, str]]:
    """``(position in the route, runway ref)`` of each runway the route crosses.

    A crossing passes through a runway node from a taxiway to a taxiway (or drives
    one short crossing link of the runway between two taxiways).
    """
    refs = _runway_ref_of_nodes(graph.net)
    states = np.asarray(states, np.int64)
    out = []
    i = 0
    while i < len(states) - 1:
        a = states[i]
        if graph.runway[a]:
            i += 1
            continue
        j = i + 1
        while j < len(states) and graph.runway[states[j]]:
            j += 1  # a short crossing link of the runway
        if j < len(states):
            node = int(graph.head[a])
            ref = refs.get(node) or (graph.net.segments["ref"].iloc[int(states[i + 1]) // 2]
                                     if j > i + 1 else None)
            if ref:
                out.append((i + 1, str(ref)))
        i = j
    return out


def _runway_ref_of_nodes(net: Network) -> dict[int, str]:
    refs: dict[int, str] = {}
    if "aeroway" not in net.segments:
        return refs
    runway = net.segments["aeroway"].to_numpy() == "runway"
    ref = net.segments["ref"].to_numpy() if "ref" in net.segments else np.full(len(runway), None)
    for k in np.flatnonzero(runway):
        for node in (int(net.seg_u[k]), int(net.seg_v[k])):
            refs.setdefault(node, str(ref[k]) if ref[k] is not None else "runway")
    return refs


def _ends(net: Network, nodes: np.ndarray) -> tuple[int, int]:
    lat, lon = net.lat[nodes], net.lon[nodes]
    dist = haversine_m(lat[:, None], lon[:, None], lat[None, :], lon[None, :])
    i, j = np.unravel_index(np.argmax(dist), dist.shape)
    a, b = sorted((int(nodes[i]), int(nodes[j])))
    return a, b


def _bearing(net: Network, a: int, b: int) -> float:
    lat1, lon1, lat2, lon2 = np.radians([net.lat[a], net.lon[a], net.lat[b], net.lon[b]])
    dl = lon2 - lon1
    x = np.sin(dl) * np.cos(lat2)
    y = np.cos(lat1) * np.sin(lat2) - np.sin(lat1) * np.cos(lat2) * np.cos(dl)
    return float(np.degrees(np.arctan2(x, y)) % 360.0)

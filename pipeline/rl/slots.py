"""Candidate slots of the RL observation: which next segments an aircraft sees, in which order.

The cost model (:mod:`pipeline.cost_model`) says which moves are allowed and what
they cost; this module packs them into at most ``n_max`` slots per step, the
layout the policy's observation and action use (docs/design.md §5):

- after arriving by state ``a``: every state leaving ``head(a)`` (the reverse of
  ``a`` and forbidden turns included, at inf cost), ordered by heading change,
  then bearing, then state index (:func:`candidates`);
- at a departure node: the states allowed first (theta = 0), ordered by bearing
  (:func:`departure_candidates`).

:func:`departure_ok` and :func:`arrival_ok` are the one rule for "may an aircraft
depart from / arrive at this node", used by training, validation and the traffic draw.

``n_max`` belongs here and to the policy: the router and the traffic layer route
on the full graph.
"""

from __future__ import annotations

import logging

import numpy as np

from pipeline.config import RouteConfig
from pipeline.cost_model import KNOT_M_S, StateGraph, heading_change
from pipeline.errors import GraphError
from pipeline.network import Network

log = logging.getLogger(__name__)


def candidates(graph: StateGraph, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """Ordered candidate slots after each state.

    Returns
    -------
    slot_state : int64 [2S, n_max]
        Candidate state per slot, -1 for an empty slot.
    slot_cost : float64 [2S, n_max]
        Transition cost, inf for the reverse, a forbidden turn or an empty slot.

    Raises
    ------
    GraphError
        When an allowed transition would not fit in ``n_max`` slots.
    """
    src, dst = graph.adjacent_pairs()
    theta, cost = graph.price(src, dst)
    return _pack_slots(src, dst, cost, theta, graph.bearing_start[dst], graph.n_states, n_max,
                       np.isfinite(cost), graph, "after arriving by state")


def departure_candidates(graph: StateGraph, n_max: int
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate slots at each node for the first move (theta = 0), ordered by bearing.

    Only enabled states depart (a one-way segment driven backwards takes no slot).
    Returns ``(slot_state [N, n_max], slot_cost [N, n_max], fits [N])``; a node
    whose departures do not fit in ``n_max`` slots has ``fits`` False and its
    slots hold the first ``n_max`` only.
    """
    n_nodes = graph.net.n_nodes
    dst = graph.out_states[graph.enabled[graph.out_states]]  # one-way backwards never departs
    node = graph.tail[dst]
    fits = np.bincount(node, minlength=n_nodes) <= n_max
    slot_state, slot_cost = _pack_slots(node, dst, graph.start_cost[dst], np.zeros(len(dst)),
                                        graph.bearing_start[dst], n_nodes, n_max,
                                        np.ones(len(dst), bool), graph, None)
    return slot_state, slot_cost, fits


def departure_ok(graph: StateGraph, n_max: int | None = None) -> np.ndarray:
    """Nodes an aircraft may depart from: some state leaves them (and, with ``n_max``, fits).

    ``n_max=None`` (the router, the traffic of the router) asks only for a first move;
    a policy with ``n_max`` slots also needs every first move to fit.
    """
    slots, _, fits = departure_candidates(graph, n_max or max(1, _max_departures(graph)))
    return departures_fit(slots, fits)


def departures_fit(slot_state: np.ndarray, fits: np.ndarray) -> np.ndarray:
    """:func:`departure_ok` from :func:`departure_candidates`' slots and ``fits``."""
    return fits & (slot_state >= 0).any(axis=1)


def arrival_ok(graph: StateGraph) -> np.ndarray:
    """Nodes an aircraft may arrive at: the head of some drivable state, bool [N]."""
    ok = np.zeros(graph.net.n_nodes, bool)
    ok[graph.head[graph.enabled]] = True
    return ok


def _max_departures(graph: StateGraph) -> int:
    tails = graph.tail[graph.enabled]
    return int(np.bincount(tails, minlength=graph.net.n_nodes).max(initial=0))


def slot_drive_s(graph: StateGraph, slot_state: np.ndarray, after: np.ndarray | None = None
                 ) -> np.ndarray:
    """Seconds of driving of each slot's move (the episode clock), 0 for an empty slot.

    ``slot_state [R, n]`` as from :func:`candidates` (``after``: the state each row
    arrived by) or :func:`departure_candidates` (``after=None``: theta = 0). The speed
    is the cost model's (:meth:`pipeline.cost_model.StateGraph.speed_kt`).
    """
    b = np.maximum(slot_state, 0)
    if after is None:
        theta = np.zeros(b.shape)
    else:
        theta = heading_change(graph.bearing_end[np.asarray(after)][:, None],
                               graph.bearing_start[b])
    drive = graph.length_m[b] / (graph.speed_kt(b, theta) * KNOT_M_S)
    return np.where(slot_state >= 0, drive, 0.0)


def candidates_needed(graph: StateGraph) -> np.ndarray:
    """Slots each node needs: its departures, or after arriving, up to the last allowed slot.

    After arriving, forbidden candidates (a one-way segment driven backwards, a
    sharp turn) keep their place in the slot order, so the need is the rank of the
    last allowed one + 1, which can exceed the number of allowed transitions.
    """
    n_nodes = graph.net.n_nodes
    width = max(1, int(np.diff(graph.out_ptr).max(initial=1)))
    _, cost = candidates(graph, width)                         # every state leaving fits
    allowed = np.isfinite(cost)
    last = np.where(allowed.any(axis=1), width - np.argmax(allowed[:, ::-1], axis=1), 0)
    need = np.zeros(n_nodes, np.int64)
    np.maximum.at(need, graph.head, last)
    return np.maximum(need, np.bincount(graph.tail[graph.enabled], minlength=n_nodes))


def fit_graph(net: Network, params: RouteConfig, n_max: int, oversize: str = "error",
              label: str = "the graph") -> StateGraph:
    """The StateGraph the env uses for ``n_max`` slots.

    ``oversize="error"``: as built (``build_tables`` then names a node that does not fit).
    ``oversize="drop"``: every segment touching a node that needs more than ``n_max``
    slots is removed first (segment ids renumbered; ``orig_segment_id`` keeps the old
    one), so what hangs off such a node (stand fans) is not used. One pass suffices:
    removing segments never raises another node's need.
    """
    graph = StateGraph.build(net, params)
    if oversize != "drop":
        return graph
    big = np.flatnonzero(candidates_needed(graph) > n_max)
    if len(big) == 0:
        return graph
    keep = ~(np.isin(net.seg_u, big) | np.isin(net.seg_v, big))
    segments = net.segments.loc[keep].copy()
    if "orig_segment_id" not in segments:
        segments["orig_segment_id"] = segments["segment_id"]
    segments["segment_id"] = np.arange(len(segments))
    log.info("%s: dropped %d segments at %d nodes needing more than n_max=%d slots (node ids "
             "%s)", label, int((~keep).sum()), len(big), n_max,
             ", ".join(str(int(i)) for i in net.node_ids[big][:5]))
    return StateGraph.build(Network.from_frames(net.nodes, segments), params)


def _pack_slots(src: np.ndarray, dst: np.ndarray, cost: np.ndarray, theta: np.ndarray,
                bearing: np.ndarray, n_rows: int, n_max: int, allowed: np.ndarray,
                graph: StateGraph, what: str | None) -> tuple[np.ndarray, np.ndarray]:
    # Ordered by heading change, then bearing, then state (forbidden turns, with a large
    # theta, naturally fall to the end); allowed moves are not moved first.
    order = np.lexsort((dst, bearing, theta, src))
    src, dst, cost, allowed = src[order], dst[order], cost[order], allowed[order]
    starts = np.searchsorted(src, np.arange(n_rows))
    rank = np.arange(len(src)) - starts[src]
    if what is not None:
        lost = allowed & (rank >= n_max)
        if lost.any():
            i = int(np.flatnonzero(lost)[0])
            need = int(rank[allowed & (src == src[i])].max() + 1)
            node = int(graph.net.node_ids[graph.head[src[i]]])
            raise GraphError(
                f"node {node} has {need} candidate segments {what} {int(src[i])}, more than "
                f"n_max={n_max}; set env.n_max to at least {need}.")
    keep = rank < n_max
    slot_state = np.full((n_rows, n_max), -1, np.int64)
    slot_cost = np.full((n_rows, n_max), np.inf)
    slot_state[src[keep], rank[keep]] = dst[keep]
    slot_cost[src[keep], rank[keep]] = cost[keep]
    return slot_state, slot_cost

"""The turn-constrained cost model of docs/design.md §4 over directed-segment states.

A state is a directed segment: the aircraft has just driven it and stands at
its head node. State ``2k`` drives segment ``k`` from u to v, ``2k + 1`` from v
to u (see :mod:`pipeline.network`). A transition ``a -> b`` at node ``v``
turns by ``theta = |wrap(bearing_start(b) - bearing_end(a))|`` and is

- forbidden if ``theta > max_turn_deg`` or ``b`` is the reverse of ``a``
  (or ``b`` drives a one-way segment backwards);
- driven at ``turn_speed_kt`` if ``theta > turn_threshold_deg`` or
  ``curvature(b) > turn_threshold_deg``, else at ``straight_speed_kt``;
- priced ``length(b) / speed + turn_penalty_s_per_deg * theta`` seconds.

The first segment from a departure node has ``theta = 0`` unless a departure
heading is given.

Apron manoeuvres (``free_turns_at_stands``, on by default): a move off a stand
(the state leaving a ``stand``/``gate`` node of degree 1, i.e. the pushback,
then the next segment) and the turn onto such a stand's last segment are not
limited by
``max_turn_deg`` (the U-turn rule and the turn penalty still apply). A tug
pushes the aircraft back onto the taxilane facing either way, and stands meet
their taxilane at about 90 degrees, so without this a stand could be left or
entered from one side only. With ``free_turns_at_stands: false`` the cost
model is exactly docs/design.md §4 everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.config import RouteConfig
from pipeline.errors import GraphError
from pipeline.network import Network

KNOT_M_S = 1852.0 / 3600.0
STAND_KINDS = ("stand", "gate")


def heading_change(bearing_from: np.ndarray | float, bearing_to: np.ndarray | float) -> np.ndarray:
    """Absolute heading change in degrees, in [0, 180].

    >>> float(heading_change(350.0, 10.0)), float(heading_change(90.0, 270.0))
    (20.0, 180.0)
    """
    diff = (np.asarray(bearing_to, float) - np.asarray(bearing_from, float)) % 360.0
    return np.minimum(diff, 360.0 - diff)


def reverse_state(state: np.ndarray | int) -> np.ndarray | int:
    """The same segment driven the other way (``2k <-> 2k + 1``)."""
    return np.bitwise_xor(state, 1)


@dataclass(frozen=True)
class StateGraph:
    """States, allowed transitions (CSR by source state) and their costs.

    Attributes
    ----------
    tail, head : int64 [2S]
        Dense node index where each state starts and ends.
    bearing_start, bearing_end, length_m, curvature_deg : float64 [2S]
        In the state's driving direction.
    enabled : bool [2S]
        False for a one-way segment driven backwards.
    off_stand, onto_stand : bool [2S]
        The state leaves / reaches a stand or gate node of degree 1 (apron manoeuvres,
        see module doc); a stand that other segments pass through is an ordinary node.
    start_cost : float64 [2S]
        Cost of driving the state first from its tail node (theta = 0); inf if disabled.
    trans_ptr : int64 [2S + 1]; trans_dst : int64 [T]; trans_theta, trans_cost : float64 [T]
        Allowed transitions ``a -> trans_dst[trans_ptr[a]:trans_ptr[a + 1]]``.
    out_ptr : int64 [N + 1]; out_states : int64 [2S]
        Enabled-or-not states leaving each node, grouped by tail node.
    """

    net: Network
    params: RouteConfig
    tail: np.ndarray
    head: np.ndarray
    bearing_start: np.ndarray
    bearing_end: np.ndarray
    length_m: np.ndarray
    curvature_deg: np.ndarray
    enabled: np.ndarray
    off_stand: np.ndarray
    onto_stand: np.ndarray
    start_cost: np.ndarray
    trans_ptr: np.ndarray
    trans_dst: np.ndarray
    trans_theta: np.ndarray
    trans_cost: np.ndarray
    out_ptr: np.ndarray
    out_states: np.ndarray

    @classmethod
    def build(cls, net: Network, params: RouteConfig | None = None) -> StateGraph:
        """Expand a network into states and price every allowed transition."""
        params = params or RouteConfig()
        s = net.n_segments
        tail = np.empty(2 * s, np.int64)
        head = np.empty(2 * s, np.int64)
        tail[0::2], tail[1::2] = net.seg_u, net.seg_v
        head[0::2], head[1::2] = net.seg_v, net.seg_u
        b_start = np.empty(2 * s)
        b_end = np.empty(2 * s)
        b_start[0::2], b_end[0::2] = net.bearing_start_deg, net.bearing_end_deg
        b_start[1::2] = (net.bearing_end_deg + 180.0) % 360.0
        b_end[1::2] = (net.bearing_start_deg + 180.0) % 360.0
        length = np.repeat(net.length_m, 2)
        curvature = np.repeat(net.curvature_deg, 2)
        enabled = np.ones(2 * s, bool)
        enabled[1::2] = ~net.oneway
        stand = np.zeros(net.n_nodes, bool)
        if params.free_turns_at_stands and "kind" in net.nodes:
            stand = net.nodes["kind"].isin(STAND_KINDS).to_numpy() & (net.degree() == 1)
        off_stand, onto_stand = stand[tail], stand[head]

        out_states = np.argsort(tail, kind="stable").astype(np.int64)
        out_ptr = np.zeros(net.n_nodes + 1, np.int64)
        np.cumsum(np.bincount(tail, minlength=net.n_nodes), out=out_ptr[1:])

        # Every (a, b) with head(a) == tail(b): a repeated once per state leaving head(a).
        n_out = out_ptr[head + 1] - out_ptr[head]
        src = np.repeat(np.arange(2 * s), n_out)
        offsets = np.arange(len(src)) - np.repeat(np.cumsum(n_out) - n_out, n_out)
        dst = out_states[out_ptr[head[src]] + offsets]
        theta = heading_change(b_end[src], b_start[dst])
        limited = ~(off_stand[src] | onto_stand[dst])
        ok = _allowed(src, dst, theta, limited, enabled, params)
        src, dst, theta = src[ok], dst[ok], theta[ok]
        cost = _drive_cost(length[dst], curvature[dst], theta, params)

        trans_ptr = np.zeros(2 * s + 1, np.int64)
        np.cumsum(np.bincount(src, minlength=2 * s), out=trans_ptr[1:])
        start_cost = np.where(enabled, _drive_cost(length, curvature, np.zeros(2 * s), params),
                              np.inf)
        return cls(net, params, tail, head, b_start, b_end, length, curvature, enabled,
                   off_stand, onto_stand, start_cost, trans_ptr, dst.astype(np.int64), theta,
                   cost, out_ptr, out_states)

    @property
    def n_states(self) -> int:
        return len(self.tail)

    def turn_limited(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether ``max_turn_deg`` applies to ``a -> b`` (False for apron manoeuvres)."""
        return ~(self.off_stand[a] | self.onto_stand[b])

    def successors(self, state: int) -> tuple[np.ndarray, np.ndarray]:
        """Allowed next states of ``state`` and their transition costs."""
        lo, hi = self.trans_ptr[state], self.trans_ptr[state + 1]
        return self.trans_dst[lo:hi], self.trans_cost[lo:hi]

    def leaving(self, node: int) -> np.ndarray:
        """States that start at a dense node index (enabled or not)."""
        return self.out_states[self.out_ptr[node]:self.out_ptr[node + 1]]

    def departure_costs(self, node: int, heading_deg: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """States allowed first from ``node`` and their costs (theta = 0 without a heading)."""
        states = self.leaving(node)
        states = states[self.enabled[states]]
        if heading_deg is None:
            return states, self.start_cost[states]
        theta = heading_change(heading_deg, self.bearing_start[states])
        ok = (theta <= self.params.max_turn_deg + 1e-9) | self.off_stand[states]
        states, theta = states[ok], theta[ok]
        return states, _drive_cost(self.length_m[states], self.curvature_deg[states], theta,
                                   self.params)

    def transition_cost(self, a: int, b: int) -> float:
        """Cost of ``a -> b``; inf when forbidden or not adjacent."""
        dst, cost = self.successors(a)
        hit = np.flatnonzero(dst == b)
        return float(cost[hit[0]]) if len(hit) else float("inf")

    def route_cost(self, states: list[int] | np.ndarray, heading_deg: float | None = None
                   ) -> float:
        """Sum of transition costs of a route given as states (first from its tail node)."""
        states = [int(x) for x in states]
        if not states:
            return 0.0
        first, first_cost = self.departure_costs(int(self.tail[states[0]]), heading_deg)
        hit = np.flatnonzero(first == states[0])
        total = float(first_cost[hit[0]]) if len(hit) else float("inf")
        for a, b in zip(states, states[1:], strict=False):
            total += self.transition_cost(a, b)
        return total

    def candidates(self, n_max: int) -> tuple[np.ndarray, np.ndarray]:
        """Ordered candidate slots after each state, for the RL observation.

        All states leaving ``head(a)`` (the reverse of ``a`` and forbidden turns
        included), ordered by heading change then bearing, padded to ``n_max``.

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
        n = self.n_states
        n_out = self.out_ptr[self.head + 1] - self.out_ptr[self.head]
        src = np.repeat(np.arange(n), n_out)
        offsets = np.arange(len(src)) - np.repeat(np.cumsum(n_out) - n_out, n_out)
        dst = self.out_states[self.out_ptr[self.head[src]] + offsets]
        theta = heading_change(self.bearing_end[src], self.bearing_start[dst])
        allowed = _allowed(src, dst, theta, self.turn_limited(src, dst), self.enabled,
                           self.params)
        cost = np.where(allowed, _drive_cost(self.length_m[dst], self.curvature_deg[dst], theta,
                                             self.params), np.inf)
        return _pack_slots(src, dst, cost, theta, self.bearing_start[dst], n, n_max,
                           allowed, self, "after arriving by state")

    def departure_candidates(self, n_max: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidate slots at each node for the first move (theta = 0), ordered by bearing.

        Only enabled states depart (a one-way segment driven backwards takes no slot).
        Returns ``(slot_state [N, n_max], slot_cost [N, n_max], fits [N])``; a node
        whose departures do not fit in ``n_max`` slots has ``fits`` False and its
        slots hold the first ``n_max`` only.
        """
        n_nodes = self.net.n_nodes
        dst = self.out_states[self.enabled[self.out_states]]  # one-way backwards never departs
        node = self.tail[dst]
        allowed = np.ones(len(dst), bool)
        fits = np.bincount(node, minlength=n_nodes) <= n_max
        slot_state, slot_cost = _pack_slots(node, dst, self.start_cost[dst], np.zeros(len(dst)),
                                            self.bearing_start[dst], n_nodes, n_max, allowed,
                                            self, None)
        return slot_state, slot_cost, fits


def _allowed(src: np.ndarray, dst: np.ndarray, theta: np.ndarray, limited: np.ndarray,
             enabled: np.ndarray, params: RouteConfig) -> np.ndarray:
    """No U-turn, no one-way backwards, and ``theta <= max_turn_deg`` where limited."""
    within = theta <= params.max_turn_deg + 1e-9
    return (dst != reverse_state(src)) & enabled[dst] & (within | ~limited)


def drive_speed_kt(theta: np.ndarray | float, curvature: np.ndarray | float,
                   params: RouteConfig) -> np.ndarray:
    """Speed a segment is driven at: turn speed after a turn or on a curved segment.

    >>> cfg = RouteConfig()
    >>> float(drive_speed_kt(45.0, 0.0, cfg)), float(drive_speed_kt(0.0, 0.0, cfg))
    (10.0, 30.0)
    """
    turning = ((np.asarray(theta) > params.turn_threshold_deg)
               | (np.asarray(curvature) > params.turn_threshold_deg))
    return np.where(turning, params.turn_speed_kt, params.straight_speed_kt).astype(float)


def _drive_cost(length: np.ndarray, curvature: np.ndarray, theta: np.ndarray,
                params: RouteConfig) -> np.ndarray:
    speed = drive_speed_kt(theta, curvature, params) * KNOT_M_S
    return length / speed + params.turn_penalty_s_per_deg * theta


def _pack_slots(src: np.ndarray, dst: np.ndarray, cost: np.ndarray, theta: np.ndarray,
                bearing: np.ndarray, n_rows: int, n_max: int, allowed: np.ndarray,
                graph: StateGraph, what: str | None) -> tuple[np.ndarray, np.ndarray]:
    # Row order is not "allowed first": docs/design.md §5 orders by heading change,
    # then bearing, so forbidden turns (large theta) naturally fall to the end.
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

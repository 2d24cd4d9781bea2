"""The turn-constrained cost model of docs/design.md §4 over directed-segment states.

A state is a directed segment: the aircraft has just driven it and stands at
its head node. State ``2k`` drives segment ``k`` from u to v, ``2k + 1`` from v
to u (see :mod:`pipeline.network`). A transition ``a -> b`` at node ``v``
turns by ``theta = |wrap(bearing_start(b) - bearing_end(a))|`` and is

- forbidden if ``theta > max_turn_deg`` or ``b`` is the reverse of ``a``
  (or ``b`` drives a one-way segment backwards);
- driven at ``turn_speed_kt`` if ``theta > turn_threshold_deg`` or
  ``curvature(b) > turn_threshold_deg``, else at ``straight_speed_kt``, and never
  faster than ``b``'s own speed limit (``speed_limit_kt`` of annotate-segments:
  taxiway, taxilane, stand link, runway) -- :func:`drive_speed_kt`;
- priced ``length(b) / speed + turn_penalty_s_per_deg * theta`` seconds --
  :func:`transition_cost`.

These two functions are the cost rule: the state graph's transition table, the
router's :func:`~pipeline.router.make_route`, the reservation search and the
trajectory timing all call them (directly, or through the speed and cost arrays
of :class:`StateGraph`). Only the deliberately independent checks (the tests'
brute force, :mod:`pipeline.rl.reference_env`) keep their own copies.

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

import difflib
import re
from dataclasses import dataclass

import numpy as np

from pipeline.config import RouteConfig
from pipeline.errors import ConfigError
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
    speed_limit_kt : float64 [2S]
        The segment's own limit (inf: none).
    runway, runway_extra_s : bool / float64 [2S]
        The state drives a runway segment; the runway-backtrack cost of driving it
        (``penalize``: a segment longer than ``runway_crossing_max_m``), see
        :func:`runway_rules`.
    enabled : bool [2S]
        False for a one-way segment driven backwards (``route.oneway`` overrides the OSM
        tag), a segment of a closed ref (``route.closed``), or (``runway_backtrack:
        forbid``) a runway segment longer than ``runway_crossing_max_m``
        (:func:`ref_rules`).
    off_stand, onto_stand : bool [2S]
        The state leaves / reaches a stand or gate node of degree 1 (apron manoeuvres,
        see module doc); a stand that other segments pass through is an ordinary node.
    start_cost, start_speed_kt : float64 [2S]
        Cost of driving the state first from its tail node (theta = 0; inf if disabled)
        and the speed it is then driven at.
    trans_ptr : int64 [2S + 1]; trans_dst : int64 [T]
        Allowed transitions ``a -> trans_dst[trans_ptr[a]:trans_ptr[a + 1]]``.
    trans_theta, trans_speed_kt, trans_cost : float64 [T]
        Heading change, the speed the next state is driven at, and the transition cost.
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
    speed_limit_kt: np.ndarray
    runway: np.ndarray
    runway_extra_s: np.ndarray
    enabled: np.ndarray
    off_stand: np.ndarray
    onto_stand: np.ndarray
    start_cost: np.ndarray
    start_speed_kt: np.ndarray
    trans_ptr: np.ndarray
    trans_dst: np.ndarray
    trans_theta: np.ndarray
    trans_speed_kt: np.ndarray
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
        limit = np.repeat(net.speed_limit_kt, 2)
        enabled = np.ones(2 * s, bool)
        enabled[1::2] = ~net.oneway
        enabled = ref_rules(net, params, enabled)
        runway, runway_extra, long_runway = runway_rules(net, length, params)
        if params.runway_backtrack == "forbid":
            enabled &= ~long_runway
        stand = np.zeros(net.n_nodes, bool)
        if params.free_turns_at_stands and "kind" in net.nodes:
            stand = net.nodes["kind"].isin(STAND_KINDS).to_numpy() & (net.degree() == 1)
        off_stand, onto_stand = stand[tail], stand[head]

        out_states = np.argsort(tail, kind="stable").astype(np.int64)
        out_ptr = np.zeros(net.n_nodes + 1, np.int64)
        np.cumsum(np.bincount(tail, minlength=net.n_nodes), out=out_ptr[1:])

        src, dst = _adjacent_pairs(head, out_ptr, out_states)
        theta = heading_change(b_end[src], b_start[dst])
        limited = ~(off_stand[src] | onto_stand[dst])
        ok = _allowed(src, dst, theta, limited, enabled, runway, params)
        src, dst, theta = src[ok], dst[ok], theta[ok]
        speed = drive_speed_kt(theta, curvature[dst], params, limit[dst])
        cost = (transition_cost(length[dst], curvature[dst], theta, params, limit[dst])
                + runway_extra[dst] + _along_runway_s(src, dst, runway, length, params))

        trans_ptr = np.zeros(2 * s + 1, np.int64)
        np.cumsum(np.bincount(src, minlength=2 * s), out=trans_ptr[1:])
        zero = np.zeros(2 * s)
        start_speed = drive_speed_kt(zero, curvature, params, limit)
        start_cost = np.where(enabled, transition_cost(length, curvature, zero, params, limit)
                              + runway_extra, np.inf)
        return cls(net, params, tail, head, b_start, b_end, length, curvature, limit, runway,
                   runway_extra, enabled,
                   off_stand, onto_stand, start_cost, start_speed, trans_ptr,
                   dst.astype(np.int64), theta, speed, cost, out_ptr, out_states)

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
        return states, self.drive_cost(states, theta)

    def speed_kt(self, states: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Speed of each state driven after heading change ``theta`` (:func:`drive_speed_kt`)."""
        return drive_speed_kt(theta, self.curvature_deg[states], self.params,
                              self.speed_limit_kt[states])

    def drive_cost(self, states: np.ndarray, theta: np.ndarray,
                   after: np.ndarray | None = None) -> np.ndarray:
        """Cost of each state driven after heading change ``theta`` (:func:`transition_cost`).

        With the runway-backtrack cost of the state; ``after`` (the states driven just
        before, for moves that are not a first move) adds the cost of taxiing on along a
        runway (``penalize``).
        """
        cost = transition_cost(self.length_m[states], self.curvature_deg[states], theta,
                               self.params, self.speed_limit_kt[states])
        cost = cost + self.runway_extra_s[states]
        if after is not None:
            cost = cost + _along_runway_s(after, states, self.runway, self.length_m, self.params)
        return cost

    def price(self, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heading change and cost of moves ``src -> dst`` between adjacent states.

        The cost is inf for a forbidden move (U-turn, one-way backwards, a turn over
        ``max_turn_deg`` where it applies): callers that list every state leaving a node
        (the RL slots) apply the same rule as the transition table.
        """
        theta = heading_change(self.bearing_end[src], self.bearing_start[dst])
        allowed = _allowed(src, dst, theta, self.turn_limited(src, dst), self.enabled,
                           self.runway, self.params)
        return theta, np.where(allowed, self.drive_cost(dst, theta, src), np.inf)

    def adjacent_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every ``(a, b)`` with ``head(a) == tail(b)``, forbidden moves included, by ``a``."""
        return _adjacent_pairs(self.head, self.out_ptr, self.out_states)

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


def normalise(text: str) -> str:
    """Case- and space-insensitive form of a name or ref (how refs and names are matched).

    >>> normalise(" 05L / 23r ")
    '05L/23R'
    """
    return re.sub(r"\s+", "", str(text)).upper()


def segment_refs(net: Network) -> np.ndarray:
    """The ref of every segment, normalised (``""`` where it has none), object [S]."""
    if "ref" not in net.segments:
        return np.full(net.n_segments, "", object)
    return np.array([normalise(r) if isinstance(r, str) else "" for r in net.segments["ref"]],
                    object)


def check_refs(net: Network, refs: list[str], what: str) -> list[str]:
    """``refs`` by :func:`normalise`, each checked to be a segment ref of ``net``.

    Raises
    ------
    ConfigError
        A ref no segment has (with close matches and the refs that exist).
    """
    known = sorted(set(segment_refs(net)) - {""})
    keys = [normalise(r) for r in refs]
    unknown = [r for r, key in zip(refs, keys, strict=True) if key not in known]
    if unknown:
        close = sorted({m for r in unknown for m in difflib.get_close_matches(
            normalise(r), known, n=4, cutoff=0.5)})
        hint = f"close matches: {', '.join(close)}; " if close else ""
        shown = ", ".join(known[:30]) + (f" ... ({len(known)} in all)" if len(known) > 30 else "")
        raise ConfigError(f"{what}: {', '.join(map(repr, unknown))} is not a taxiway or runway "
                          f"ref of this graph ({hint}its refs: {shown or 'none'}); pass refs "
                          "as `airground export` or `route --segments` show them.")
    return keys


def ref_rules(net: Network, params: RouteConfig, enabled: np.ndarray) -> np.ndarray:
    """``enabled`` [2S] with ``route.oneway`` overrides and ``route.closed`` refs applied.

    A ref in ``oneway`` may be driven only in the direction its OSM way is drawn
    (``forward``, the segments table's ``way_forward``: whether u -> v follows the way)
    or only against it (``backward``), whatever its OSM ``oneway`` tag says; a ref in
    ``closed`` is not driven at all. Refs are matched by :func:`normalise`.

    Raises
    ------
    ConfigError
        An unknown ref, or ``oneway`` overrides on a graph built without ``way_forward``.
    """
    if not params.closed and not params.oneway:
        return enabled
    enabled = enabled.copy()
    refs = np.repeat(segment_refs(net), 2)
    if params.oneway:
        if "way_forward" not in net.segments:
            raise ConfigError("route.oneway needs the OSM way directions, which this graph "
                              "predates; re-run `airground build-graph --force` and "
                              "`airground annotate-segments --force`.")
        keys = check_refs(net, list(params.oneway), "route.oneway")
        way_forward = net.segments["way_forward"].fillna(True).to_numpy(bool)
        drawn = np.empty(len(enabled), bool)  # the state drives its way's drawn direction
        drawn[0::2], drawn[1::2] = way_forward, ~way_forward
        for key, direction in zip(keys, params.oneway.values(), strict=True):
            hit = refs == key
            enabled[hit] = drawn[hit] == (direction == "forward")
    if params.closed:
        enabled &= ~np.isin(refs, check_refs(net, params.closed, "route.closed"))
    return enabled


def _allowed(src: np.ndarray, dst: np.ndarray, theta: np.ndarray, limited: np.ndarray,
             enabled: np.ndarray, runway: np.ndarray, params: RouteConfig) -> np.ndarray:
    """No U-turn, no one-way backwards, ``theta <= max_turn_deg`` where limited, and
    (``runway_backtrack: forbid``) no runway segment after a runway segment."""
    within = theta <= params.max_turn_deg + 1e-9
    ok = (dst != reverse_state(src)) & enabled[dst] & (within | ~limited)
    if params.runway_backtrack == "forbid":
        ok &= ~(runway[src] & runway[dst])
    return ok


def runway_rules(net: Network, length_m: np.ndarray, params: RouteConfig
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per state: drives a runway, its backtrack cost, and whether it is taxiing along one.

    Runways are entered to line up or to cross and left at exits, not taxied along: a
    runway segment longer than ``route.runway_crossing_max_m`` (``long``), or a runway
    segment right after another (see :func:`_along_runway_s`), is taxiing along the
    runway. ``forbid`` disables both, ``penalize`` prices them
    ``runway_backtrack_s_per_m`` seconds per metre, ``allow`` leaves them as taxiways.

    Returns ``(runway [2S], extra_s [2S], long [2S])``.
    """
    aeroway = (net.segments["aeroway"].to_numpy() if "aeroway" in net.segments
               else np.full(net.n_segments, ""))
    runway = np.repeat(aeroway == "runway", 2)
    long = runway & (length_m > params.runway_crossing_max_m)
    extra = np.zeros(len(runway))
    if params.runway_backtrack == "penalize":
        extra = np.where(long, params.runway_backtrack_s_per_m * length_m, 0.0)
    return runway, extra, long


def _along_runway_s(src: np.ndarray, dst: np.ndarray, runway: np.ndarray, length_m: np.ndarray,
                    params: RouteConfig) -> np.ndarray:
    """``penalize``: the cost of a runway segment driven right after a runway segment (a
    long one is already priced by :func:`runway_rules`)."""
    if params.runway_backtrack != "penalize":
        return np.zeros(np.shape(dst))
    short = length_m[dst] <= params.runway_crossing_max_m
    along = runway[src] & runway[dst] & short
    return np.where(along, params.runway_backtrack_s_per_m * length_m[dst], 0.0)


def drive_speed_kt(theta: np.ndarray | float, curvature: np.ndarray | float,
                   params: RouteConfig, limit_kt: np.ndarray | float = np.inf) -> np.ndarray:
    """Speed a segment is driven at (the one speed rule).

    The turn speed after a heading change over ``turn_threshold_deg`` or on a segment
    curving more than that, else the straight speed; never above the segment's own
    limit ``limit_kt`` (inf: none).

    >>> cfg = RouteConfig()
    >>> float(drive_speed_kt(45.0, 0.0, cfg)), float(drive_speed_kt(0.0, 0.0, cfg))
    (10.0, 30.0)
    >>> float(drive_speed_kt(0.0, 0.0, cfg, limit_kt=5.0))  # a stand link
    5.0
    """
    turning = ((np.asarray(theta) > params.turn_threshold_deg)
               | (np.asarray(curvature) > params.turn_threshold_deg))
    speed = np.where(turning, params.turn_speed_kt, params.straight_speed_kt)
    return np.minimum(speed, limit_kt).astype(float)


def transition_cost(length_m: np.ndarray | float, curvature: np.ndarray | float,
                    theta: np.ndarray | float, params: RouteConfig,
                    limit_kt: np.ndarray | float = np.inf) -> np.ndarray:
    """Cost in seconds of driving a segment after heading change ``theta`` (the cost rule).

    ``length / drive_speed_kt(...) + turn_penalty_s_per_deg * theta``.

    >>> cfg = RouteConfig()
    >>> round(float(transition_cost(100.0, 0.0, 0.0, cfg)), 2)  # 100 m at 30 kt
    6.48
    >>> round(float(transition_cost(100.0, 0.0, 90.0, cfg)), 3)  # at 10 kt, plus 9 s
    28.438
    """
    speed = drive_speed_kt(theta, curvature, params, limit_kt) * KNOT_M_S
    return np.asarray(length_m) / speed + params.turn_penalty_s_per_deg * np.asarray(theta)


def _adjacent_pairs(head: np.ndarray, out_ptr: np.ndarray, out_states: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Every (a, b) with head(a) == tail(b): a repeated once per state leaving head(a)."""
    n_out = out_ptr[head + 1] - out_ptr[head]
    src = np.repeat(np.arange(len(head)), n_out)
    offsets = np.arange(len(src)) - np.repeat(np.cumsum(n_out) - n_out, n_out)
    return src, out_states[out_ptr[head[src]] + offsets]

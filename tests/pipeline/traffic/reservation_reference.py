"""The reference planner: reservation.py before issue 14 (tests compare the new plans with it).

Test-only copy, kept on purpose so the faster planner has an independent check; do not
import it from pipeline/. The original module doc follows.

A reservation-based, conflict-free baseline (in the spirit of Ravizza et al.'s QPPTW).

Aircraft are routed one after another in schedule order (ties: lower index).
Each routed aircraft *reserves* what the conflict detector would look at:
its node holds (:func:`pipeline.traffic.conflicts.node_holds`) and its
segment occupancies (enter, exit, direction, speed). The next aircraft is
routed by an A* over labels ``(state, free window of the state's head node)``
in continuous time:

- it may wait at a node (the whole wait is inside the node's hold, so the
  node must stay free for it) and, before appearing, at its gate (a gate
  delay, during which it holds nothing);
- it enters a segment only at a time that is not forbidden by a reservation
  on it: opposite direction overlapping in time, or same direction closer
  than ``separation_m`` at entry or closing below it before the leader
  leaves (the detector's three rules, solved for the entry time);
- the cost is the cost model's (drive time + turn penalty) plus waiting,
  the heuristic the exact cost-to-go without traffic (admissible: waits only
  add). Without reservations it returns the router's optimal route.

One label is kept per (state, window), as QPPTW does; with the turn penalty
in the cost this pruning can miss a cheaper plan in rare cases (an earlier
but costlier arrival), never conflict-freedom, which holds by construction
and is checked by the detector in the tests. Waiting is allowed at every
node, runway nodes included (not modelled: runway occupancy rules). Every
reserved interval is widened by :data:`EPS` seconds, so times recomputed by
:func:`~pipeline.traffic.trajectory.build_trajectories` cannot touch.
"""

from __future__ import annotations

import bisect
import heapq
import logging
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.config import SimulateConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import RoutingError
from pipeline.traffic.conflicts import FAR_S, node_holds
from pipeline.traffic.trajectory import (
    Trajectories,
    build_trajectories,
    leg_speeds,
    turn_delay_s,
)

log = logging.getLogger(__name__)

EPS = 1e-4
INF = float("inf")


@dataclass
class Reservations:
    """Node holds and segment occupancies of the aircraft routed so far (one sample)."""

    sim: SimulateConfig
    nodes: dict[int, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))
    segments: dict[int, list[tuple[float, float, bool, float]]] = field(
        default_factory=lambda: defaultdict(list))
    _windows: dict[int, tuple[list[float], list[float]]] = field(default_factory=dict)
    _moves: dict[str, np.ndarray] = field(default_factory=dict)

    def trans_speed_m_s(self, graph: StateGraph) -> np.ndarray:
        """Speed of every transition of the state graph in m/s (the cost model's, cached)."""
        if "speed" not in self._moves:
            self._moves["speed"] = graph.trans_speed_kt * KNOT_M_S
        return self._moves["speed"]

    def trans_delay_s(self, graph: StateGraph) -> np.ndarray:
        """Turn delay of every transition (:func:`~pipeline.traffic.trajectory.turn_delay_s`)."""
        if "delay" not in self._moves:
            self._moves["delay"] = turn_delay_s(graph, graph.trans_theta, self.sim)
        return self._moves["delay"]

    def add(self, traj: Trajectories) -> None:
        """Reserve everything one (or more) aircraft's trajectory uses."""
        holds = node_holds(traj, self.sim)
        for v, t0, t1 in zip(holds.node.tolist(), holds.t0.tolist(), holds.t1.tolist(),
                             strict=True):
            self.nodes[v].append((t0, t1))
            self._windows.pop(v, None)
        for k, t0, t1, fw, sp in zip(traj.segment.tolist(), traj.t_enter.tolist(),
                                     traj.t_exit.tolist(), traj.forward.tolist(),
                                     traj.speed_m_s.tolist(), strict=True):
            self.segments[k].append((t0, t1, fw, sp))

    def windows(self, node: int) -> tuple[list[float], list[float]]:
        """Free windows ``(starts, ends)`` of a node, sorted (complement of its holds)."""
        cached = self._windows.get(node)
        if cached is not None:
            return cached
        starts, ends = [-INF], []
        for t0, t1 in sorted(self.nodes.get(node, [])):
            lo, hi = t0 - EPS, (INF if t1 >= FAR_S else t1 + EPS)
            if lo <= starts[-1]:
                starts[-1] = max(starts[-1], hi)
                continue
            ends.append(lo)
            starts.append(hi)
        ends.append(INF)
        # drop windows that collapsed (a hold swallowed the next one's start)
        keep = [i for i in range(len(starts)) if starts[i] < ends[i]]
        out = ([starts[i] for i in keep], [ends[i] for i in keep])
        self._windows[node] = out
        return out

    def forbidden(self, segment: int, forward: bool, speed: float, length: float
                  ) -> list[tuple[float, float]]:
        """Open intervals of entry times forbidden on a segment, sorted by start."""
        d = self.sim.separation_m
        dur = length / speed
        out = []
        for r0, r1, fw, vr in self.segments.get(segment, []):
            if fw != forward:
                out.append((r0 - dur - EPS, r1 + EPS))
                continue
            late = max(r0 + d / vr, r1 - (length - d) / speed)
            early = min(r0 - d / speed, r0 - dur + (length - d) / vr)
            out.append((early - EPS, late + EPS))
        out.sort()
        return out


def earliest_entry(t_lo: float, forbidden: list[tuple[float, float]]) -> float:
    """Earliest time ``>= t_lo`` outside every open interval of ``forbidden`` (sorted).

    >>> earliest_entry(0.0, [(-1.0, 2.0), (1.5, 4.0), (6.0, 7.0)])
    4.0
    """
    t = t_lo
    for a, b in forbidden:
        if a < t < b:
            t = b
        elif a >= t:
            break
    return t


@dataclass(frozen=True)
class Plan:
    """One aircraft's reserved route: states and the wait before each (gate delay first)."""

    states: list[int]
    waits: list[float]
    cost: float


def plan_aircraft(graph: StateGraph, res: Reservations, origin: int, destination: int,
                  scheduled_s: float, ctg: np.ndarray) -> Plan:
    """The cheapest reservation-respecting plan of one aircraft (A* over time windows).

    Parameters
    ----------
    ctg
        Cost-to-go of every state to ``destination`` without traffic (router).

    Raises
    ------
    RoutingError
        No plan exists (the destination is unreachable, or blocked for ever in
        ``after_arrival="stay"`` mode).
    """
    search = _Search(graph, res, destination, ctg)
    first, first_cost = graph.departure_costs(origin)
    first_speed = graph.start_speed_kt[first] * KNOT_M_S
    starts, ends = res.windows(origin)
    for ws, we in zip(starts, ends, strict=True):
        if we > scheduled_s:  # every origin window after the schedule: a gate delay
            search.expand(-1, scheduled_s, max(ws, scheduled_s), we, 0.0, first, first_speed,
                          first_cost, np.zeros(len(first)))
    ptr, dst = graph.trans_ptr, graph.trans_dst
    speed, cost, delay = res.trans_speed_m_s(graph), graph.trans_cost, res.trans_delay_s(graph)
    while search.heap:
        _, _, lid = heapq.heappop(search.heap)
        state, t_arr, g, _, _, w = search.labels[lid]
        v = int(graph.head[state])
        if v == destination:
            return _unwind(search.labels, lid, scheduled_s, graph, res.sim)
        _, ends = res.windows(v)
        lo, hi = ptr[state], ptr[state + 1]
        search.expand(lid, t_arr, t_arr, ends[w], g, dst[lo:hi], speed[lo:hi], cost[lo:hi],
                      delay[lo:hi])
    raise RoutingError(f"no reservation-respecting route from node {graph.net.node_ids[origin]} "
                       f"to node {graph.net.node_ids[destination]}; check the pair is "
                       "reachable (and use simulate.after_arrival=vacate).")


class _Search:
    """Labels, heap and the expansion rule of one :func:`plan_aircraft` call."""

    def __init__(self, graph: StateGraph, res: Reservations, destination: int,
                 ctg: np.ndarray):
        self.graph, self.res, self.destination, self.ctg = graph, res, destination, ctg
        self.heap: list[tuple[float, int, int]] = []
        # label: state, arrival at its head, cost so far, parent label, departure time,
        # free window of the head it arrived in (kept: recomputing it by bisection can fall
        # a rounding error before the window's start)
        self.labels: list[tuple[int, float, float, int, float, int]] = []
        self.best: dict[tuple[int, int], float] = {}

    def expand(self, parent: int, t_arr: float, t_from: float, w_end: float, g: float,
               nxt: np.ndarray, speed_m_s: np.ndarray, cost: np.ndarray, delay: np.ndarray
               ) -> None:
        """Push one label per (next state, reachable free window of its head).

        ``t_arr`` is when the aircraft reached the node (its schedule at the
        gate), ``t_from`` the earliest it can hold the node, ``w_end`` the end
        of the node's free window its hold must fit in. ``speed_m_s``, ``cost`` and
        ``delay`` are each move's speed, transition cost (the cost model's arrays)
        and turn delay.
        """
        graph, res, sim = self.graph, self.res, self.res.sim
        for b, speed, c, turn_delay in zip(nxt.tolist(), speed_m_s.tolist(), cost.tolist(),
                                           delay.tolist(), strict=True):
            if not np.isfinite(self.ctg[b]):
                continue
            length = float(graph.length_m[b])
            dur = length / speed
            t_lo = t_from + turn_delay
            t_hi = w_end - sim.separation_m / speed  # the hold here ends inside the window
            if t_lo > t_hi:
                continue
            head = int(graph.head[b])
            margin = 0.0
            if head == self.destination:
                margin = INF if sim.after_arrival == "stay" else sim.separation_m / speed
            forbidden = res.forbidden(b // 2, b % 2 == 0, speed, length)
            windows = res.windows(head)
            for t_dep, w in _departures(t_lo, t_hi, dur, forbidden, windows, margin):
                key = (b, w)
                g_new = g + (t_dep - t_arr) + c
                if g_new >= self.best.get(key, INF):
                    continue
                self.best[key] = g_new
                arrive = max(t_dep + dur, windows[0][w])
                self.labels.append((b, arrive, g_new, parent, t_dep, w))
                lid = len(self.labels) - 1
                heapq.heappush(self.heap, (g_new + float(self.ctg[b]), lid, lid))


def _departures(t_lo: float, t_hi: float, dur: float, forbidden: list[tuple[float, float]],
                windows: tuple[list[float], list[float]], margin: float
                ) -> list[tuple[float, int]]:
    """Earliest allowed entry time into a segment per free window of its head node.

    ``margin``: seconds the head must stay free after arrival (the destination
    hold; ``inf`` for an aircraft that stays, which needs a window without end).
    """
    starts, ends = windows
    out = []
    w0 = max(bisect.bisect_right(starts, t_lo + dur) - 1, 0)
    for w in range(w0, len(starts)):
        t_dep = earliest_entry(max(t_lo, starts[w] - dur), forbidden)
        if t_dep > t_hi:
            break
        arrive = t_dep + dur
        if arrive >= ends[w] or (margin > 0 and not arrive + margin <= ends[w]
                                 and not (margin == INF and ends[w] == INF)):
            continue
        out.append((t_dep, w))
    return out


def _unwind(labels: list, lid: int, scheduled: float, graph: StateGraph, sim: SimulateConfig
            ) -> Plan:
    chain = []
    while lid >= 0:
        chain.append(labels[lid])
        lid = labels[lid][3]
    chain.reverse()
    states = [c[0] for c in chain]
    first = np.zeros(len(states), bool)
    first[0] = True
    theta, _ = leg_speeds(graph, np.asarray(states, np.int64), first)
    waits, t_prev = [], scheduled
    for (_, t_arr, _, _, t_dep, _), turn in zip(chain, turn_delay_s(graph, theta, sim).tolist(),
                                                strict=True):
        waits.append(max(t_dep - t_prev - turn, 0.0))
        t_prev = t_arr
    return Plan(states, waits, chain[-1][2])


def reserve_routes(graph: StateGraph, origins: Sequence[int], destinations: Sequence[int],
                   scheduled_s: Sequence[float], ctg_of: dict[int, np.ndarray] | None = None,
                   sim: SimulateConfig | None = None, *, sample: int = 0,
                   unrouted: dict[int, str] | None = None) -> Trajectories:
    """Route aircraft of one traffic sample one after another through reservations.

    Parameters
    ----------
    origins, destinations
        Dense node indices per aircraft.
    scheduled_s
        Earliest start of each aircraft (it may be held at its gate).
    ctg_of
        Cost-to-go vector per destination (computed with the router when missing).
    unrouted
        Filled with ``{aircraft: reason}`` for every aircraft no plan exists for
        (in ``after_arrival="stay"`` mode an aircraft parked earlier can block
        a later one's only way); such an aircraft is not routable: it gets no
        legs (it never enters the movement area) and the others go on.

    Returns
    -------
    Trajectories
        In the input order, with the waits each aircraft was given.
    """
    from pipeline.router import cost_to_go

    sim = sim or SimulateConfig()
    ctg_of = {} if ctg_of is None else ctg_of
    res = Reservations(sim)
    order = sorted(range(len(origins)), key=lambda i: (float(scheduled_s[i]), i))
    plans: dict[int, Plan] = {}
    blocked = {} if unrouted is None else unrouted
    for i in order:
        dest = int(destinations[i])
        if dest not in ctg_of:
            ctg_of[dest] = cost_to_go(graph, dest)
        try:
            plan = plan_aircraft(graph, res, int(origins[i]), dest, float(scheduled_s[i]),
                                 ctg_of[dest])
        except RoutingError as exc:
            blocked[i] = str(exc)
            plans[i] = Plan([], [], INF)
            continue
        plans[i] = plan
        res.add(build_trajectories(graph, [plan.states], [scheduled_s[i]], sim,
                                   waits=[np.asarray(plan.waits)]))
    if blocked:
        log.info("Reserved routes for %d of %d aircraft (%d not routable)",
                 len(origins) - len(blocked), len(origins), len(blocked))
    idx = range(len(origins))
    return build_trajectories(graph, [plans[i].states for i in idx], scheduled_s, sim,
                              waits=[np.asarray(plans[i].waits, float) for i in idx],
                              sample=np.full(len(origins), sample), origins=origins)

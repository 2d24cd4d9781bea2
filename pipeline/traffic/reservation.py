"""A reservation-based, conflict-free baseline (in the spirit of Ravizza et al.'s QPPTW).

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

Speed (issue 14): each state's moves are unpacked once per graph into Python
tuples (:class:`_Moves`), forbidden entry intervals are cached per segment
until a new reservation lands on it, and the common case (no reservation on
the segment, one endless free window at its head) skips the interval
arithmetic. The plans are those of the previous, array-per-label version
(kept as ``tests/pipeline/traffic/reservation_reference.py`` and compared
with this one on seeded schedules).
"""

from __future__ import annotations

import bisect
import heapq
import logging
import weakref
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
    turn_delay_s,
)

log = logging.getLogger(__name__)

EPS = 1e-4
INF = float("inf")
_FREE = ([-INF], [INF])  # the windows of a node nobody holds
_NONE: list[tuple[float, float]] = []  # the forbidden entries of a segment nobody uses

# one move: next state, speed (m/s), transition cost, turn delay (s), length (m),
# drive time (s), head node, segment, forward, separation time d / speed (s)
Move = tuple[int, float, float, float, float, float, int, int, bool, float]
# one booked leg: tail node, its hold (t0, t1), segment, enter, exit, forward, speed
Leg = tuple[int, float, float, int, float, float, bool, float]


@dataclass(frozen=True)
class _Moves:
    """Every state's moves as Python tuples, for one graph and one ``simulate`` section."""

    succ: list[list[Move]]
    first_turn_s: float  # the turn delay of a first leg (heading change 0)

    @classmethod
    def of(cls, graph: StateGraph, sim: SimulateConfig) -> _Moves:
        key = (id(graph), sim.separation_m, sim.turn_delay_s)
        hit = _MOVES.get(key)
        if hit is not None and hit[0]() is graph:
            return hit[1]
        speed = (graph.trans_speed_kt * KNOT_M_S).tolist()
        delay = turn_delay_s(graph, graph.trans_theta, sim).tolist()
        cost, dst = graph.trans_cost.tolist(), graph.trans_dst.tolist()
        ptr = graph.trans_ptr.tolist()
        moves = [_move(graph, b, v, c, t, sim) for b, v, c, t in zip(dst, speed, cost, delay,
                                                                     strict=True)]
        succ = [moves[ptr[a]:ptr[a + 1]] for a in range(len(ptr) - 1)]
        out = cls(succ, float(turn_delay_s(graph, np.zeros(1), sim)[0]))
        _MOVES.clear()  # one graph at a time is what the experiments use
        _MOVES[key] = (weakref.ref(graph), out)
        return out

    def first(self, graph: StateGraph, origin: int, sim: SimulateConfig) -> list[Move]:
        """The moves out of the gate: start cost and speed, no turn delay."""
        first, first_cost = graph.departure_costs(origin)
        speed = (graph.start_speed_kt[first] * KNOT_M_S).tolist()
        return [_move(graph, b, v, c, 0.0, sim)
                for b, v, c in zip(first.tolist(), speed, first_cost.tolist(), strict=True)]


_MOVES: dict[tuple, tuple[weakref.ref, _Moves]] = {}


def _move(graph: StateGraph, b: int, speed: float, cost: float, delay: float,
          sim: SimulateConfig) -> Move:
    length = float(graph.length_m[b])
    return (b, speed, cost, delay, length, length / speed, int(graph.head[b]), b // 2,
            b % 2 == 0, sim.separation_m / speed)


@dataclass
class Reservations:
    """Node holds and segment occupancies of the aircraft routed so far (one sample).

    The free windows of every held node and the forbidden entry intervals of
    every segment already asked about are kept up to date as holds and
    occupancies are added (not recomputed from all reservations).
    """

    sim: SimulateConfig
    nodes: dict[int, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))
    segments: dict[int, list[tuple[float, float, bool, float]]] = field(
        default_factory=lambda: defaultdict(list))
    _windows: dict[int, tuple[list[float], list[float]]] = field(default_factory=dict)
    _forbidden: dict[int, dict[tuple[bool, float, float], list[tuple[float, float]]]] = field(
        default_factory=dict)

    def add(self, traj: Trajectories) -> None:
        """Reserve everything one (or more) aircraft's trajectory uses."""
        holds = node_holds(traj, self.sim)
        for v, t0, t1 in zip(holds.node.tolist(), holds.t0.tolist(), holds.t1.tolist(),
                             strict=True):
            self.hold(v, t0, t1)
        for k, t0, t1, fw, sp in zip(traj.segment.tolist(), traj.t_enter.tolist(),
                                     traj.t_exit.tolist(), traj.forward.tolist(),
                                     traj.speed_m_s.tolist(), strict=True):
            self.occupy(k, t0, t1, fw, sp)

    def hold(self, node: int, t0: float, t1: float) -> None:
        """Reserve ``node`` over ``[t0, t1]`` widened by :data:`EPS` (``t1 >= FAR_S``: for ever)."""
        self.nodes[node].append((t0, t1))
        lo, hi = t0 - EPS, (INF if t1 >= FAR_S else t1 + EPS)
        windows = self._windows.get(node)
        if windows is None:  # the first hold: copy the shared endless window
            windows = self._windows[node] = ([-INF], [INF])
        starts, ends = windows
        i = bisect.bisect_right(ends, lo)  # the first window ending after lo
        j = bisect.bisect_left(starts, hi)  # past the last window starting before hi
        if i >= j:
            return
        new_s, new_e = [], []  # what is left of windows i..j-1 around [lo, hi]
        if starts[i] < lo:
            new_s.append(starts[i])
            new_e.append(lo)
        if ends[j - 1] > hi:
            new_s.append(hi)
            new_e.append(ends[j - 1])
        starts[i:j], ends[i:j] = new_s, new_e

    def occupy(self, segment: int, t0: float, t1: float, forward: bool, speed: float) -> None:
        """Reserve ``segment`` from ``t0`` to ``t1`` for a move at ``speed`` m/s."""
        self.segments[segment].append((t0, t1, forward, speed))
        for (fw, sp, length), out in self._forbidden.get(segment, {}).items():
            bisect.insort(out, self._interval(t0, t1, forward, speed, fw, sp, length))

    def book(self, legs: list[Leg], destination: int, t_hold: float, t_free: float) -> None:
        """Reserve one aircraft's legs and its destination hold ``[t_hold, t_free]``."""
        for tail, h0, h1, seg, t0, t1, fw, sp in legs:
            self.hold(tail, h0, h1)
            self.occupy(seg, t0, t1, fw, sp)
        self.hold(destination, t_hold, t_free)

    def windows(self, node: int) -> tuple[list[float], list[float]]:
        """Free windows ``(starts, ends)`` of a node, sorted (complement of its holds)."""
        return self._windows.get(node, _FREE)

    def forbidden(self, segment: int, forward: bool, speed: float, length: float
                  ) -> list[tuple[float, float]]:
        """Open intervals of entry times forbidden on a segment, sorted by start."""
        booked = self.segments.get(segment)
        if not booked:
            return _NONE
        per_move = self._forbidden.setdefault(segment, {})
        key = (forward, speed, length)
        cached = per_move.get(key)
        if cached is None:
            cached = sorted(self._interval(r0, r1, fw, vr, forward, speed, length)
                            for r0, r1, fw, vr in booked)
            per_move[key] = cached
        return cached

    def _interval(self, r0: float, r1: float, fw: float, vr: float, forward: bool,
                  speed: float, length: float) -> tuple[float, float]:
        """Entry times forbidden by one occupancy ``(r0, r1, fw, vr)`` to a move (open)."""
        dur = length / speed
        if fw != forward:
            return (r0 - dur - EPS, r1 + EPS)
        d = self.sim.separation_m
        late = max(r0 + d / vr, r1 - (length - d) / speed)
        early = min(r0 - d / speed, r0 - dur + (length - d) / vr)
        return (early - EPS, late + EPS)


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
                  scheduled_s: float, ctg: np.ndarray | list[float]) -> Plan:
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
    return _plan(graph, res, origin, destination, scheduled_s, ctg)[0]


def _plan(graph: StateGraph, res: Reservations, origin: int, destination: int,
          scheduled_s: float, ctg: np.ndarray | list[float]
          ) -> tuple[Plan, list[Leg], float, float]:
    """:func:`plan_aircraft` and what it books: legs and the destination hold."""
    moves = _Moves.of(graph, res.sim)
    search = _Search(res, destination, ctg.tolist() if isinstance(ctg, np.ndarray) else ctg)
    first = moves.first(graph, origin, res.sim)
    starts, ends = res.windows(origin)
    for ws, we in zip(starts, ends, strict=True):
        if we > scheduled_s:  # every origin window after the schedule: a gate delay
            search.expand(-1, scheduled_s, max(ws, scheduled_s), we, 0.0, first)
    succ, labels, heap = moves.succ, search.labels, search.heap
    while heap:
        _, _, lid = heapq.heappop(heap)
        move, t_arr, g, _, _, w = labels[lid]
        v = move[6]
        if v == destination:
            return _unwind(labels, lid, scheduled_s, origin, moves, res.sim)
        search.expand(lid, t_arr, t_arr, res.windows(v)[1][w], g, succ[move[0]])
    raise RoutingError(f"no reservation-respecting route from node {graph.net.node_ids[origin]} "
                       f"to node {graph.net.node_ids[destination]}; check the pair is "
                       "reachable (and use simulate.after_arrival=vacate).")


class _Search:
    """Labels, heap and the expansion rule of one :func:`plan_aircraft` call."""

    def __init__(self, res: Reservations, destination: int, ctg: list[float]):
        self.res, self.destination, self.ctg = res, destination, ctg
        self.stay = res.sim.after_arrival == "stay"
        self.heap: list[tuple[float, int, int]] = []
        # label: move, arrival at its head, cost so far, parent label, departure time,
        # free window of the head it arrived in (kept: recomputing it by bisection can fall
        # a rounding error before the window's start)
        self.labels: list[tuple[Move, float, float, int, float, int]] = []
        self.best: dict[tuple[int, int], float] = {}

    def expand(self, parent: int, t_arr: float, t_from: float, w_end: float, g: float,
               moves: list[Move]) -> None:
        """Push one label per (next state, reachable free window of its head).

        ``t_arr`` is when the aircraft reached the node (its schedule at the
        gate), ``t_from`` the earliest it can hold the node, ``w_end`` the end
        of the node's free window its hold must fit in; ``moves`` the node's
        moves (:data:`Move`).
        """
        res, ctg, best, labels, heap = self.res, self.ctg, self.best, self.labels, self.heap
        free, segments = res._windows, res.segments
        for move in moves:
            b, speed, c, turn_delay, length, dur, head, seg, fw, sep_dt = move
            h = ctg[b]
            if not h < INF:
                continue
            t_lo = t_from + turn_delay
            t_hi = w_end - sep_dt  # the hold here ends inside the window
            if t_lo > t_hi:
                continue
            windows = free.get(head, _FREE)
            if windows is _FREE and not segments.get(seg):  # nothing booked: go now
                found = [(t_lo, 0)]
            else:
                margin = 0.0
                if head == self.destination:
                    margin = INF if self.stay else sep_dt
                found = _departures(t_lo, t_hi, dur, res.forbidden(seg, fw, speed, length),
                                    windows, margin)
            for t_dep, w in found:
                key = (b, w)
                g_new = g + (t_dep - t_arr) + c
                if g_new >= best.get(key, INF):
                    continue
                best[key] = g_new
                arrive = max(t_dep + dur, windows[0][w])
                labels.append((move, arrive, g_new, parent, t_dep, w))
                lid = len(labels) - 1
                heapq.heappush(heap, (g_new + h, lid, lid))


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


def _unwind(labels: list, lid: int, scheduled: float, origin: int, moves: _Moves,
            sim: SimulateConfig) -> tuple[Plan, list[Leg], float, float]:
    """The plan ending at label ``lid`` and the reservations it makes.

    The times are :func:`~pipeline.traffic.trajectory.build_trajectories`'s for
    the plan, computed the same way (wait = turn delay + wait, cumulative sum of
    wait + length / speed), so they are the floats the detector later sees.
    """
    chain = []
    while lid >= 0:
        chain.append(labels[lid])
        lid = labels[lid][3]
    chain.reverse()
    waits, legs = [], []
    t_prev, done, tail, turn = scheduled, 0.0, origin, moves.first_turn_s
    t_hold = 0.0
    for k, (move, t_arr, _, _, t_dep, _) in enumerate(chain):
        if k:
            turn = move[3]
        wait = max(t_dep - t_prev - turn, 0.0)
        waits.append(wait)
        t_prev = t_arr
        dur = move[5]
        done += (turn + wait) + dur
        t_exit = scheduled + done
        t_enter = t_exit - dur
        legs.append((tail, t_enter if k == 0 else t_hold, t_enter + move[9], move[7],
                     t_enter, t_exit, move[8], move[1]))
        t_hold, tail = t_exit, move[6]
    last = chain[-1][0]
    t_free = FAR_S if sim.after_arrival == "stay" else t_hold + last[9]
    plan = Plan([c[0][0] for c in chain], waits, chain[-1][2])
    return plan, legs, t_hold, t_free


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
    ctg_lists: dict[int, list[float]] = {}
    blocked = {} if unrouted is None else unrouted
    for i in order:
        dest = int(destinations[i])
        if dest not in ctg_of:
            ctg_of[dest] = cost_to_go(graph, dest)
        if dest not in ctg_lists:
            ctg_lists[dest] = np.asarray(ctg_of[dest]).tolist()
        try:
            plan, legs, t_hold, t_free = _plan(graph, res, int(origins[i]), dest,
                                               float(scheduled_s[i]), ctg_lists[dest])
        except RoutingError as exc:
            blocked[i] = str(exc)
            plans[i] = Plan([], [], INF)
            continue
        plans[i] = plan
        res.book(legs, dest, t_hold, t_free)
    if blocked:
        log.info("Reserved routes for %d of %d aircraft (%d not routable)",
                 len(origins) - len(blocked), len(origins), len(blocked))
    idx = range(len(origins))
    return build_trajectories(graph, [plans[i].states for i in idx], scheduled_s, sim,
                              waits=[np.asarray(plans[i].waits, float) for i in idx],
                              sample=np.full(len(origins), sample), origins=origins)

"""FROZEN: pipeline/traffic/zone_search.py as of commit 5a86459, the test oracle of the planners.

Kept apart on purpose (issue 17, item 5): the reservation table here re-sorts
the whole table on every query and scans every interval of a piece, the one in
``pipeline/`` keeps merged intervals per piece and reads only the times a query
asks about. ``test_zone_table_equivalence.py`` checks that both give the same
plans, waits and expansions on seeded schedules. Do not import it from
``pipeline/`` and do not "deduplicate" it with the module it checks.

Zone-time reservations and the safe-interval search the zone planners share (DESIGN §8).

Reservation table
    An aircraft *occupies* each zone piece (:class:`~pipeline.traffic.zones.ConflictZones`)
    it drives from when it enters the piece until it leaves it; while it waits
    at a node it occupies the last piece it drove. A piece is *blocked* for
    the next aircraft while any piece close to it (within ``separation_m``) is
    occupied. Two aircraft whose occupancies of close pieces never overlap
    are never closer than ``separation_m`` (at any instant each is inside a
    piece it occupies), so plans that respect the table have zero encounters
    by :func:`~pipeline.traffic.separation.detect_encounters` (checked in the
    tests). Conservative by up to a piece (``zones.piece_m``).

Timing
    The cost model's speed rule (:func:`~pipeline.cost_model.drive_speed_kt`) on
    every transition, ``simulate.turn_delay_s`` before a turn, exactly as
    :func:`~pipeline.traffic.trajectory.build_trajectories` times a route, so a
    plan re-timed from its waits is the plan. Free flow (:func:`free_flow_s`) is
    the *fastest* route's time, so delay is never negative.

Search (:func:`plan_one`)
    A* in continuous time, earliest arrival first, heuristic the fastest
    time-to-go without traffic. An aircraft may wait only where
    :func:`~pipeline.traffic.zones.waiting_allowed` says (and at its gate before
    it appears: a gate delay, occupying nothing); elsewhere it drives on.
    Entering a segment is allowed outside the entry times its pieces' blocked
    intervals forbid (one interval per blocked interval and piece). A label is
    (state, earliest arrival at its head, *slack*): the chain of no-wait nodes
    since the last place it could wait may be shifted later by up to
    ``slack`` seconds, so the label stands for every arrival in
    ``[t, t + slack]``; one label per window of allowed entry times, pruned
    when an earlier one of the same state and safe interval covers it (at a
    node where waiting is allowed, any earlier one does: SIPP's rule). The
    last entry window of every segment is open-ended, so a plan always exists.
"""

from __future__ import annotations

import bisect
import heapq
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from pipeline.config import SimulateConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import RoutingError
from pipeline.traffic.trajectory import Trajectories, build_trajectories, turn_delay_s
from pipeline.traffic.zones import ConflictZones, wait_at_head

if TYPE_CHECKING:
    from pipeline.traffic.operations import RunwayOps

EPS = 1e-3  # seconds every reserved interval is widened by (re-timed plans may drift)
INF = float("inf")


class TimeModel:
    """Seconds per transition by the cost model's rule, and fastest times to go."""

    def __init__(self, graph: StateGraph, sim: SimulateConfig):
        self.graph, self.sim = graph, sim
        dst = graph.trans_dst
        self.trans_speed = graph.trans_speed_kt * KNOT_M_S  # the cost model's, limits in
        self.trans_turn = turn_delay_s(graph, graph.trans_theta, sim)
        self.start_speed = graph.start_speed_kt * KNOT_M_S
        time_graph = replace(graph, trans_cost=self.trans_turn + graph.length_m[dst]
                             / self.trans_speed)
        self._time_graph = time_graph
        self._ttg: dict[int, np.ndarray] = {}

    def time_to_go(self, destination: int) -> np.ndarray:
        """Fastest seconds from the head of every state to ``destination`` (inf: never)."""
        if destination not in self._ttg:
            from pipeline.router import cost_to_go

            self._ttg[destination] = cost_to_go(self._time_graph, destination)
        return self._ttg[destination]

    def fastest_s(self, origin: int, destination: int) -> float:
        """Free-flow taxi time: the fastest route's, from entering its first segment."""
        first = self.graph.leaving(origin)
        first = first[self.graph.enabled[first]]
        if len(first) == 0:
            return INF
        drive = self.graph.length_m[first] / self.start_speed[first]
        return float(np.min(drive + self.time_to_go(destination)[first]))

    def fastest_route(self, origin: int, destination: int) -> list[int]:
        """States of a fastest route (ties: the lower state index)."""
        graph, ttg = self.graph, self.time_to_go(destination)
        first = graph.leaving(origin)
        first = first[graph.enabled[first]]
        total = graph.length_m[first] / self.start_speed[first] + ttg[first]
        if not len(first) or not np.isfinite(total.min()):
            raise RoutingError(f"node {graph.net.node_ids[destination]} cannot be reached "
                               f"from node {graph.net.node_ids[origin]}; draw reachable pairs.")
        state, route = int(first[np.argmin(total)]), []
        route.append(state)
        while int(graph.head[state]) != destination:
            lo, hi = graph.trans_ptr[state], graph.trans_ptr[state + 1]
            cost = self._time_graph.trans_cost[lo:hi] + ttg[graph.trans_dst[lo:hi]]
            state = int(graph.trans_dst[lo + int(np.argmin(cost))])
            route.append(state)
        return route


def free_flow_s(model: TimeModel, origins: Sequence[int], destinations: Sequence[int]
                ) -> np.ndarray:
    """Fastest free-flow taxi time of each (origin, destination), seconds."""
    return np.array([model.fastest_s(int(o), int(d))
                     for o, d in zip(origins, destinations, strict=True)])


class ZoneTable:
    """Blocked intervals per zone piece, from the aircraft reserved so far (one sample)."""

    def __init__(self, zones: ConflictZones):
        self.zones = zones
        self.n_pieces = zones.n_pieces
        # blocked intervals as arrays grouped by piece with a CSR pointer; blocks
        # added since the last query wait in _pending and are sorted in on the next query
        self._key = np.zeros(0, np.int64)
        self._lo = np.zeros(0)
        self._hi = np.zeros(0)
        self._ptr = np.zeros(self.n_pieces + 1, np.int64)
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._merged: dict[int, tuple[list[float], list[float]]] = {}
        self._windows: dict[tuple, list[tuple[float, float]]] = {}
        layout = _layout(zones)
        self.state_pieces, self.state_frac, self.wait_ok = layout

    def occupancy_rows(self, traj: Trajectories
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per leg, the pieces it occupies and when (waits at the last piece included).

        Returns (leg, piece, start, end), one row per (leg, piece).
        """
        legs, pieces, t0, t1 = [], [], [], []
        last = len(traj.state) - 1
        for leg in range(len(traj.state)):
            s = int(traj.state[leg])
            p = self.state_pieces[s]
            f0, f1 = self.state_frac[s]
            t_in, t_out = float(traj.t_enter[leg]), float(traj.t_exit[leg])
            start, end = t_in + f0 * (t_out - t_in), t_in + f1 * (t_out - t_in)
            if leg < last and traj.leg_aircraft[leg + 1] == traj.leg_aircraft[leg]:
                end = end.copy()
                end[-1] = max(end[-1], float(traj.t_enter[leg + 1]))  # waiting at the head
            legs.append(np.full(len(p), leg, np.int64))
            pieces.append(p)
            t0.append(start)
            t1.append(end)
        if not pieces:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        return (np.concatenate(legs), np.concatenate(pieces), np.concatenate(t0),
                np.concatenate(t1))

    def occupancy(self, traj: Trajectories) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pieces each leg occupies and when (waits at the last piece included)."""
        return self.occupancy_rows(traj)[1:]

    def blocks(self, traj: Trajectories) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What an aircraft's trajectory blocks: (piece, start, end), merged per piece."""
        return self.occupied_blocks(*self.occupancy(traj))

    def occupied_blocks(self, pieces: np.ndarray, t0: np.ndarray, t1: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What occupying ``pieces`` over ``[t0, t1]`` blocks (:func:`occupied_blocks`)."""
        return occupied_blocks(self.zones, pieces, t0, t1)

    def add(self, traj: Trajectories) -> None:
        """Reserve what a planned aircraft occupies: block every close piece meanwhile."""
        self.add_blocks(self.blocks(traj))

    def add_blocks(self, blocks: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Reserve blocks from :meth:`blocks` (computed once, added to many tables)."""
        self._pending.append(blocks)
        self._merged.clear()
        self._windows.clear()

    def _sort_in(self) -> None:
        parts = [(self._key, self._lo, self._hi), *self._pending]
        key = np.concatenate([p[0] for p in parts])
        lo = np.concatenate([p[1] for p in parts])
        hi = np.concatenate([p[2] for p in parts])
        # a few sorted runs (the table so far, each aircraft's blocks): timsort merges them
        # in linear time; within a piece, blocked() sorts by start
        order = np.argsort(key, kind="stable")
        self._key, self._lo, self._hi = key[order], lo[order], hi[order]
        self._ptr = np.searchsorted(self._key, np.arange(self.n_pieces + 1))
        self._pending = []

    def blocked(self, piece: int) -> tuple[list[float], list[float]]:
        """Merged blocked intervals of a piece: sorted starts and ends (open intervals)."""
        hit = self._merged.get(piece)
        if hit is not None:
            return hit
        if self._pending:
            self._sort_in()
        a, b = self._ptr[piece], self._ptr[piece + 1]
        starts: list[float] = []
        ends: list[float] = []
        for lo, hi in sorted(zip(self._lo[a:b].tolist(), self._hi[a:b].tolist(), strict=True)):
            if starts and lo <= ends[-1]:
                ends[-1] = max(ends[-1], hi)
            else:
                starts.append(lo)
                ends.append(hi)
        self._merged[piece] = (starts, ends)
        return starts, ends

    def entry_windows(self, state: int, duration: float) -> list[tuple[float, float]]:
        """Allowed times to enter ``state`` driven in ``duration`` seconds: sorted windows."""
        hit = self._windows.get((state, duration))
        if hit is not None:
            return hit
        f0, f1 = self.state_frac[state]
        bad: list[tuple[float, float]] = []
        for p, a, b in zip(self.state_pieces[state].tolist(), (f0 * duration).tolist(),
                           (f1 * duration).tolist(), strict=True):
            starts, ends = self.blocked(p)
            bad.extend((s - b, e - a) for s, e in zip(starts, ends, strict=True))
        windows = _free_windows(bad)
        self._windows[(state, duration)] = windows
        return windows

    def hold_windows(self, pieces: np.ndarray, lead: float, hold: float
                     ) -> list[tuple[float, float]]:
        """Allowed times ``t`` such that ``pieces`` are free over ``[t + lead, t + lead + hold]``.

        What a departure entering its last state at ``t`` (driven in ``lead`` s)
        needs: its runway free for its take-off roll once it lines up; with
        ``lead = -hold``, what an arrival held in the air needs: its runway free for
        its landing window before it leaves the exit at ``t``. Cached by the
        ``pieces`` array's identity until the table changes.
        """
        key = ("hold", id(pieces), lead, hold)
        hit = self._windows.get(key)
        if hit is not None:
            return hit
        bad: list[tuple[float, float]] = []
        for p in np.asarray(pieces).tolist():
            starts, ends = self.blocked(p)
            bad.extend((s - lead - hold, e - lead) for s, e in zip(starts, ends, strict=True))
        windows = _free_windows(bad)
        self._windows[key] = windows
        return windows

    def safe_until(self, piece: int, t: float) -> tuple[float, int]:
        """End of the free stretch of ``piece`` that holds ``t``, and its index."""
        starts, _ = self.blocked(piece)
        i = bisect.bisect_right(starts, t)
        return (starts[i] if i < len(starts) else INF), i


def _free_windows(bad: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The complement of open intervals ``bad``: sorted windows, the last one open-ended."""
    bad.sort()
    windows, t = [], -INF
    for s, e in bad:
        if s > t:
            windows.append((t, s))
        t = max(t, e)
    windows.append((t, INF))
    return windows


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]
               ) -> list[tuple[float, float]]:
    """Intersection of two sorted lists of disjoint windows.

    >>> _intersect([(0.0, 5.0), (8.0, INF)], [(3.0, 9.0)])
    [(3.0, 5.0), (8.0, 9.0)]
    """
    out, i, j = [], 0, 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if lo < hi:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


def occupied_blocks(zones: ConflictZones, pieces: np.ndarray, t0: np.ndarray, t1: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What occupying ``pieces`` over ``[t0, t1]`` blocks: every close piece, its interval
    widened by :data:`EPS`, merged per piece (the one blocking rule of the planners and
    the reactive layer)."""
    target, lo, hi = fan_out(zones, pieces, np.asarray(t0, float), np.asarray(t1, float))
    return _merge_by_key(target, lo - EPS, hi + EPS)


def join_blocks(*parts: tuple[np.ndarray, np.ndarray, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Several (piece, start, end) block arrays as one."""
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]))


def fan_out(zones: ConflictZones, pieces: np.ndarray, t0: np.ndarray, t1: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every piece close to each of ``pieces`` (itself included), with its interval."""
    pieces = np.asarray(pieces, np.int64)
    fan = zones.close_ptr[pieces + 1] - zones.close_ptr[pieces]
    at = np.repeat(zones.close_ptr[pieces], fan) + (
        np.arange(int(fan.sum())) - np.repeat(np.cumsum(fan) - fan, fan))
    return zones.close_idx[at], np.repeat(t0, fan), np.repeat(t1, fan)


def _merge_by_key(key: np.ndarray, lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Union of overlapping intervals with the same key, vectorised.

    >>> k, a, b = _merge_by_key(np.array([1, 0, 1, 1]), np.array([0., 5, 1, 4]),
    ...                         np.array([2., 6, 3, 5]))
    >>> k.tolist(), a.tolist(), b.tolist()
    ([0, 1, 1], [5.0, 0.0, 4.0], [6.0, 3.0, 5.0])
    """
    if len(key) == 0:
        return key, lo, hi
    order = np.lexsort((lo, key))
    key, lo, hi = key[order], lo[order], hi[order]
    new_key = np.ones(len(key), bool)
    new_key[1:] = key[1:] != key[:-1]
    group = np.cumsum(new_key) - 1
    span = float(hi.max() - min(lo.min(), 0.0)) + 1.0
    reach = np.maximum.accumulate(hi + group * span) - group * span  # running max per key
    start = new_key.copy()
    start[1:] |= lo[1:] > reach[:-1]
    first = np.flatnonzero(start)
    last = np.concatenate([first[1:], [len(key)]]) - 1
    return key[first], lo[first], reach[last]


_LAYOUTS: dict[int, tuple[ConflictZones, tuple]] = {}


def _layout(zones: ConflictZones) -> tuple[list[np.ndarray], list[tuple], np.ndarray]:
    """Pieces of every state in driving order, their time fractions, and waiting at heads."""
    hit = _LAYOUTS.get(id(zones))
    if hit is not None and hit[0] is zones:
        return hit[1]
    graph = zones.graph
    ptr = zones.seg_piece_ptr
    total = zones.lines.cum[zones.lines.offset[1:] - 1]
    pieces_of, frac_of = [], []
    for s in range(graph.n_states):
        k = s // 2
        pieces = np.arange(ptr[k], ptr[k + 1])
        if total[k] > 0:
            f0, f1 = zones.piece_s0[pieces] / total[k], zones.piece_s1[pieces] / total[k]
        else:
            f0, f1 = np.zeros(len(pieces)), np.ones(len(pieces))
        if s % 2:
            pieces, f0, f1 = pieces[::-1], 1.0 - f1[::-1], 1.0 - f0[::-1]
        pieces_of.append(pieces)
        frac_of.append((f0, f1))
    layout = (pieces_of, frac_of, wait_at_head(zones))
    _LAYOUTS.clear()  # one graph at a time is what a run needs
    _LAYOUTS[id(zones)] = (zones, layout)
    return layout


@dataclass(frozen=True)
class ZonePlan:
    """One aircraft's plan: states, the wait before each (gate delay first), arrival time.

    ``fallback``: the route-free search ran out of budget and the aircraft was
    planned on its fastest route instead (:func:`plan_in_order`).
    """

    states: list[int]
    waits: list[float]
    arrival_s: float
    expansions: int
    fallback: bool = False


def plan_one(table: ZoneTable, model: TimeModel, origin: int, destination: int,
             scheduled_s: float, *, route: Sequence[int] | None = None,
             max_expansions: int = 20_000,
             final_hold: tuple[np.ndarray, float] | None = None,
             start_hold: tuple[np.ndarray, float] | None = None) -> ZonePlan:
    """Earliest-arrival plan of one aircraft through the reservations (see module doc).

    Parameters
    ----------
    route
        Fix the route (states); only the waits are searched. Default: any route.
    final_hold
        ``(pieces, seconds)``: on reaching the destination the aircraft goes on
        occupying those pieces that long (a departure's take-off roll,
        :meth:`~pipeline.traffic.operations.RunwayOps.final_hold`), so the last
        state is entered only when they are free for it.
    start_hold
        ``(pieces, seconds)``: an arrival's runway pieces and landing window
        (:meth:`~pipeline.traffic.operations.RunwayOps.start_hold`). It starts at
        ``scheduled_s`` (its window was reserved beforehand) or, held in the air, at a
        later time when those pieces are free for the ``seconds`` before it.

    Raises
    ------
    RoutingError
        The destination cannot be reached, or the search expanded ``max_expansions`` labels.
    """
    graph = model.graph
    ttg = model.time_to_go(destination)
    wait_ok = table.wait_ok
    on_route = None if route is None else {int(s): i for i, s in enumerate(route)}
    labels: list[tuple[int, float, float, int, float]] = []  # state, t, slack, parent, t_dep
    seen: dict[tuple[int, int], list[tuple[float, float]]] = {}
    heap: list[tuple[float, int]] = []

    def push(state: int, t_dep: float, slack: float, parent: int, speed: float) -> None:
        t_arr = t_dep + float(graph.length_m[state]) / speed
        if not np.isfinite(ttg[state]):
            return
        head_piece = int(table.state_pieces[state][-1])
        _, w = table.safe_until(head_piece, t_arr)
        cover_hi = INF if wait_ok[state] else t_arr + slack
        covers = seen.setdefault((state, w), [])
        if any(t <= t_arr and hi >= cover_hi for t, hi in covers):
            return
        covers.append((t_arr, cover_hi))
        labels.append((state, t_arr, slack, parent, t_dep))
        heapq.heappush(heap, (t_arr + float(ttg[state]), len(labels) - 1))

    def windows(state: int, duration: float) -> list[tuple[float, float]]:
        free = table.entry_windows(state, duration)
        if final_hold is not None and int(graph.head[state]) == destination:
            free = _intersect(free, table.hold_windows(final_hold[0], duration, final_hold[1]))
        return free

    def start_windows(state: int, duration: float) -> list[tuple[float, float]]:
        free = windows(state, duration)
        if start_hold is None:
            return free
        on_time = _intersect(free, [(scheduled_s, scheduled_s + 1e-9)])
        later = _intersect(free, table.hold_windows(start_hold[0], -start_hold[1],
                                                    start_hold[1]))
        return sorted(on_time + [w for w in later if w[1] > scheduled_s + 1e-9])

    first = graph.leaving(origin)
    first = first[graph.enabled[first]]
    if on_route is not None and route is not None:
        first = first[first == int(route[0])]
    for s in first.tolist():
        speed = float(model.start_speed[s])
        for w0, w1 in start_windows(s, float(graph.length_m[s]) / speed):
            if w1 > scheduled_s:
                t_dep = max(w0, scheduled_s)
                push(s, t_dep, w1 - t_dep, -1, speed)
    expansions = 0
    while heap:
        _, lid = heapq.heappop(heap)
        state, t_arr, slack, _, _ = labels[lid]
        if int(graph.head[state]) == destination:
            return _unwind(labels, lid, model, wait_ok, scheduled_s, expansions)
        expansions += 1
        if expansions > max_expansions:
            break
        safe_end, _ = table.safe_until(int(table.state_pieces[state][-1]), t_arr)
        lo, hi = graph.trans_ptr[state], graph.trans_ptr[state + 1]
        for t_idx in range(lo, hi):
            nxt = int(graph.trans_dst[t_idx])
            if on_route is not None and on_route.get(nxt) != on_route[state] + 1:
                continue
            turn, speed = float(model.trans_turn[t_idx]), float(model.trans_speed[t_idx])
            t_lo = t_arr + turn
            t_hi = safe_end if wait_ok[state] else min(t_arr + slack + turn,
                                                      safe_end if turn > 0 else INF)
            if t_lo > t_hi:
                continue
            for w0, w1 in windows(nxt, float(graph.length_m[nxt]) / speed):
                if w1 <= t_lo:
                    continue
                if w0 > t_hi:
                    break
                t_dep = max(w0, t_lo)
                push(nxt, t_dep, min(w1, t_hi) - t_dep, lid, speed)
    raise RoutingError(f"no plan from node {graph.net.node_ids[origin]} to node "
                       f"{graph.net.node_ids[destination]} within {max_expansions} expansions; "
                       "check the pair is reachable or raise zones.max_expansions.")


def _unwind(labels: list, lid: int, model: TimeModel, wait_ok: np.ndarray,
            scheduled_s: float, expansions: int) -> ZonePlan:
    """States and waits of a goal label; no-wait chains shifted to their children's times."""
    chain = []
    while lid >= 0:
        chain.append(labels[lid])
        lid = labels[lid][3]
    chain.reverse()
    graph = model.graph
    states = [c[0] for c in chain]
    n = len(states)
    dep = [0.0] * n
    dur = [0.0] * n
    turn = [0.0] * n
    for i, s in enumerate(states):
        if i == 0:
            speed = float(model.start_speed[s])
        else:
            t_idx = _transition(graph, states[i - 1], s)
            speed, turn[i] = float(model.trans_speed[t_idx]), float(model.trans_turn[t_idx])
        dur[i] = float(graph.length_m[s]) / speed
    dep[-1] = chain[-1][4]
    for i in range(n - 2, -1, -1):
        dep[i] = chain[i][4] if wait_ok[states[i]] else dep[i + 1] - turn[i + 1] - dur[i]
    waits = [max(dep[0] - scheduled_s, 0.0)]
    for i in range(1, n):  # exactly 0 where waiting is not allowed (no rounding residue)
        gap = dep[i] - turn[i] - (dep[i - 1] + dur[i - 1])
        waits.append(max(gap, 0.0) if wait_ok[states[i - 1]] else 0.0)
    return ZonePlan(states, waits, dep[-1] + dur[-1], expansions)


def _transition(graph: StateGraph, a: int, b: int) -> int:
    lo, hi = graph.trans_ptr[a], graph.trans_ptr[a + 1]
    return int(lo + np.flatnonzero(graph.trans_dst[lo:hi] == b)[0])


def plan_in_order(zones: ConflictZones, model: TimeModel, origins: Sequence[int] | np.ndarray,
                  destinations: Sequence[int] | np.ndarray,
                  scheduled_s: Sequence[float] | np.ndarray,
                  order: Sequence[int] | np.ndarray, *, fixed_routes: bool = False, sample: int = 0,
                  max_expansions: int = 20_000, ops: RunwayOps | None = None
                  ) -> tuple[Trajectories, np.ndarray, np.ndarray]:
    """Plan aircraft one after another in ``order`` through one reservation table.

    Parameters
    ----------
    fixed_routes
        Keep every aircraft on its fastest route (only waits are planned).
    ops
        Runway use of the sample (:mod:`pipeline.traffic.operations`): the
        arrivals' landing windows are reserved first, arrivals are planned
        before departures (each group in ``order``), and each planned
        aircraft's take-off roll (or wait on the runway) is reserved with it.

    Returns
    -------
    (Trajectories, expansions, fallbacks)
        In input order; the labels each aircraft's search expanded, and whether it
        fell back to its fastest route (the route-free search expanded
        ``max_expansions`` labels; the route-restricted one always finds a plan).
    """
    tables = _op_tables(zones, ops)
    sim = model.sim
    n = len(origins)
    plans: list[ZonePlan | None] = [None] * n
    if ops is not None:
        order = ops.arrivals_first(np.asarray(order))
    for i in order:
        table = tables[ops.table_key(int(i)) if ops is not None else None]
        o, d, t = int(origins[i]), int(destinations[i]), float(scheduled_s[i])
        fastest = model.fastest_route(o, d)
        hold = ops.final_hold(int(i)) if ops is not None else None
        landing = ops.start_hold(int(i)) if ops is not None else None
        try:
            plan = plan_one(table, model, o, d, t, route=fastest if fixed_routes else None,
                            max_expansions=max_expansions, final_hold=hold,
                            start_hold=landing)
        except RoutingError:
            if fixed_routes:
                raise
            # the free search ran out of budget: the fastest route's waits (complete, small)
            plan = plan_one(table, model, o, d, t, route=fastest,
                            max_expansions=100 * max_expansions, final_hold=hold,
                            start_hold=landing)
            plan = replace(plan, fallback=True)
        plans[i] = plan
        legs = build_trajectories(model.graph, [plan.states], [t], sim,
                                  waits=[np.asarray(plan.waits)])
        blocks = table.blocks(legs)
        if ops is not None:
            extra = table.occupied_blocks(*ops.after_plan(int(i), float(legs.start_s[0]),
                                                          float(legs.arrival_s[0])))
            blocks = join_blocks(blocks, extra)
        if ops is not None and ops.table_key(int(i)) is None and len(tables) > 1:
            tables = {None: tables[None]}  # the arrivals are planned: one table from here
        for each in tables.values():
            each.add_blocks(blocks)
    done = [p for p in plans if p is not None]
    traj = build_trajectories(model.graph, [p.states for p in done], scheduled_s, sim,
                              waits=[np.asarray(p.waits) for p in done],
                              sample=np.full(n, sample), origins=origins)
    return (traj, np.array([p.expansions for p in done], np.int64),
            np.array([p.fallback for p in done], bool))


def _op_tables(zones: ConflictZones, ops: RunwayOps | None) -> dict[str | None, ZoneTable]:
    """One reservation table, or with runway ops one per table key of
    :meth:`~pipeline.traffic.operations.RunwayOps.table_key` (every landing window but
    those of the key's runway reserved in it)."""
    tables: dict[str | None, ZoneTable] = {}
    keys: list[str | None] = [None] if ops is None else ops.table_keys()
    for key in keys:
        table = ZoneTable(zones)
        if ops is not None:
            table.add_blocks(table.occupied_blocks(*ops.landing_windows(exclude_ref=key)))
        tables[key] = table
    return tables


def delays_s(traj: Trajectories, free_flow: np.ndarray) -> np.ndarray:
    """Per aircraft: arrival - scheduled start - free-flow (fastest) taxi time (>= 0).

    Float residues under a microsecond (a plan re-timed by cumulative sums) read as 0.
    """
    delay = traj.arrival_s - traj.scheduled_s - free_flow
    return np.where(np.abs(delay) < 1e-6, 0.0, delay)


@dataclass(frozen=True)
class PlanResult:
    """A planner's output for one sample: trajectories, delays and planning effort.

    Attributes
    ----------
    traj : Trajectories
        In input order.
    free_flow_s, delay_s : float64 [N]
        Fastest free-flow taxi time and delay (arrival - scheduled - free flow, >= 0).
    order : int64 [N]
        The priority order the plan was made in.
    seconds : float
        Wall-clock planning time (all orders tried, for best-of-K).
    expansions : int64 [N]
        Labels expanded per aircraft (in the kept plan).
    fallbacks : bool [N]
        Aircraft planned on their fastest route because the route-free search ran
        out of budget (``zones.max_expansions``).
    """

    traj: Trajectories
    free_flow_s: np.ndarray
    delay_s: np.ndarray
    order: np.ndarray
    seconds: float
    expansions: np.ndarray
    fallbacks: np.ndarray

    @property
    def total_delay_s(self) -> float:
        return float(self.delay_s.sum())

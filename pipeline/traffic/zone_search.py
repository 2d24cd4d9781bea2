"""Zone-time reservations and the safe-interval search the zone planners share (DESIGN §8).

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

    On a fixed route the search also drops every label that its route bound
    (:class:`_RouteBound`: a relaxation of these rules, read only at the places to
    wait and the last state) shows cannot arrive by the best goal pushed so far or
    by a cap (retried fourfold wider until a goal is found), and reads each state's
    windows only from a floor before which none holds a label with a goal: a queue
    hours long is no longer searched gap by gap. The plans are the same
    (docs/scaling.md, "The route bound").
"""

from __future__ import annotations

import bisect
import heapq
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.config import SimulateConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import RoutingError
from pipeline.progress import ProgressCallback, no_progress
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
    """Blocked intervals per zone piece, from the aircraft reserved so far (one sample).

    Each piece keeps its blocked intervals merged (sorted, disjoint; intervals that
    touch are one), updated in place as aircraft are reserved, so a reservation costs
    a bisection per blocked piece and a query reads only the stretch of time it asks
    about: :attr:`since` (set by :func:`plan_one` to the aircraft's scheduled start;
    no query of that search is earlier) bounds it below, the ``until`` of
    :meth:`entry_windows` / :meth:`hold_windows` above. Neither depends on how many
    aircraft were reserved before, only on those overlapping the asked times.
    """

    def __init__(self, zones: ConflictZones):
        self.zones = zones
        self.n_pieces = zones.n_pieces
        self._starts: dict[int, list[float]] = {}  # piece -> merged starts (sorted)
        self._ends: dict[int, list[float]] = {}  # piece -> merged ends (sorted)
        # windows per query key, exact up to some time and extended on demand (_swept);
        # cleared when the table changes or since moves
        self._windows: dict[tuple, _Sweep] = {}
        # piece sets (a runway's) whose union of intervals is kept (blocked_any)
        self._unions: dict[int, tuple[np.ndarray, np.ndarray, list[float], list[float]]] = {}
        self.since = -INF
        layout = _layout(zones)
        self.state_pieces, self.state_frac, self.wait_ok = layout

    def focus(self, since: float) -> None:
        """Answer queries at times ``>= since`` only (windows before it may read merged)."""
        if since != self.since:
            self.since = since
            self._windows.clear()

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
        pieces, los, his = blocks
        starts_of, ends_of = self._starts, self._ends
        for p, lo, hi in zip(pieces.tolist(), los.tolist(), his.tolist(), strict=True):
            starts = starts_of.get(p)
            if starts is None:
                starts_of[p], ends_of[p] = [lo], [hi]
                continue
            ends = ends_of[p]
            if lo > ends[-1]:  # _insert's first case, inline: the common one
                starts.append(lo)
                ends.append(hi)
            else:
                _insert(starts, ends, lo, hi)
        for _, mask, starts, ends in self._unions.values():
            hit = mask[pieces]
            if hit.any():
                _, u_lo, u_hi = _merge_by_key(np.zeros(int(hit.sum()), np.int64), los[hit],
                                              his[hit])
                for lo, hi in zip(u_lo.tolist(), u_hi.tolist(), strict=True):
                    _insert(starts, ends, lo, hi)
        self._windows.clear()

    def blocked(self, piece: int) -> tuple[list[float], list[float]]:
        """Merged blocked intervals of a piece: sorted starts and ends (open intervals).

        The table's own lists: read them, do not change them.
        """
        starts = self._starts.get(piece)
        if starts is None:
            return [], []
        return starts, self._ends[piece]

    def blocked_any(self, pieces: np.ndarray) -> tuple[list[float], list[float]]:
        """Merged blocked intervals of the union of ``pieces`` (one array, e.g. a runway's).

        Built on the first call, then kept up to date by :meth:`add_blocks` (keyed by
        the array's identity). The table's own lists: read them, do not change them.
        """
        hit = self._unions.get(id(pieces))
        if hit is not None and hit[0] is pieces:
            return hit[2], hit[3]
        mask = np.zeros(self.n_pieces, bool)
        mask[pieces] = True
        parts = [self.blocked(p) for p in np.unique(pieces).tolist()]
        lo = np.array([s for starts, _ in parts for s in starts], float)
        hi = np.array([e for _, ends in parts for e in ends], float)
        _, lo, hi = _merge_by_key(np.zeros(len(lo), np.int64), lo, hi)
        union = (pieces, mask, lo.tolist(), hi.tolist())
        self._unions[id(pieces)] = union
        return union[2], union[3]

    def entry_windows(self, state: int, duration: float, until: float = INF,
                      since: float = -INF) -> list[tuple[float, float]]:
        """Allowed times to enter ``state`` driven in ``duration`` seconds: sorted windows.

        Exact over ``[max(since, self.since), until]`` (``since``: a later start of the
        times asked about, e.g. a fixed route's floor): windows that end before it may
        be missing, and the last window is open-ended but may truly end after ``until``.
        """
        f0, f1 = self.state_frac[state]
        return self._swept((state, duration), until, since, lambda: [
            (*self.blocked(p), b, 0.0, a) for p, a, b in zip(
                self.state_pieces[state].tolist(), (f0 * duration).tolist(),
                (f1 * duration).tolist(), strict=True)])

    def hold_windows(self, pieces: np.ndarray, lead: float, hold: float, until: float = INF,
                     since: float = -INF) -> list[tuple[float, float]]:
        """Allowed times ``t`` such that ``pieces`` are free over ``[t + lead, t + lead + hold]``.

        What a departure entering its last state at ``t`` (driven in ``lead`` s)
        needs: its runway free for its take-off roll once it lines up; with
        ``lead = -hold``, what an arrival held in the air needs: its runway free for
        its landing window before it leaves the exit at ``t``. Read from the union of
        the pieces' intervals (:meth:`blocked_any`: shifting a union is the union of
        the shifted), cached by the ``pieces`` array's identity until the table
        changes; exact over ``[since, until]`` as :meth:`entry_windows`.
        """
        return self._swept(("hold", id(pieces), lead, hold), until, since,
                           lambda: [(*self.blocked_any(pieces), lead, hold, lead)])

    def _swept(self, key: tuple, until: float, since: float, sources: Any
               ) -> list[tuple[float, float]]:
        """The free windows of ``key`` exact up to ``until``, extending the sweep kept in
        the cache rather than redoing it.

        ``sources()``: per source of blocked intervals, ``(starts, ends, b, c, a)``: an
        interval ``(s, e)`` forbids times in ``(s - b - c, e - a)`` (``b + c >= a``). Bad
        intervals are taken in order of start up to ``upto`` (which at least doubles
        on each extension); those that end before the sweep's start (``since``, at
        least :attr:`since`) are skipped (they forbid earlier times only; the sweep
        starts at the latest end they forbid, so a window that holds the start starts
        where it truly does). Taking the rest in order of start continues one sweep of
        :func:`_free_windows` over them all, so the windows are the same. A sweep is
        reused by a query that starts at or after its start, else redone.
        """
        since = max(since, self.since)
        sweep = self._windows.get(key)
        if sweep is not None and sweep.since > since:
            sweep = None  # it started later than this query asks
        elif (sweep is not None and sweep.windows
              and (sweep.upto == INF or sweep.upto > until)):
            return sweep.windows
        if sweep is None:
            srcs = sources()
            pos = [bisect.bisect_left(ends, since + a - 1.0) for _, ends, _, _, a in srcs]
            t0 = max([ends[j - 1] - a for (_, ends, _, _, a), j in zip(srcs, pos, strict=True)
                      if j > 0], default=-INF)
            sweep = _Sweep(srcs, pos, since, [], t0, since)
            self._windows[key] = sweep
        since = sweep.since
        done = sweep.upto - since if sweep.upto > -INF else 0.0
        upto = INF if until == INF else max(until, since) + max(60.0, until - since, done)
        bad: list[tuple[float, float]] = []
        for k, (starts, ends, b, c, a) in enumerate(sweep.sources):
            j, n = sweep.pos[k], len(starts)
            while j < n and starts[j] - b - c < upto:
                bad.append((starts[j] - b - c, ends[j] - a))
                j += 1
            sweep.pos[k] = j
        bad.sort()
        windows, t = sweep.windows, sweep.t
        if windows:
            windows.pop()  # the open-ended window: the sweep goes on from its start
        for s, e in bad:
            if s > t:
                windows.append((t, s))
            t = max(t, e)
        windows.append((t, INF))
        sweep.t, sweep.upto = t, upto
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


@dataclass
class _Sweep:
    """A sweep of :meth:`ZoneTable._swept`: its sources, how far each was read, the
    sweep's running end ``t``, how far it is exact (``upto``) and its windows."""

    sources: list[tuple[list[float], list[float], float, float, float]]
    pos: list[int]
    upto: float
    windows: list[tuple[float, float]]
    t: float = -INF
    since: float = -INF


def _insert(starts: list[float], ends: list[float], lo: float, hi: float) -> None:
    """Add ``[lo, hi]`` to merged sorted intervals in place (touching intervals merge).

    >>> s, e = [0.0, 10.0], [2.0, 12.0]
    >>> _insert(s, e, 2.0, 5.0); _insert(s, e, 20.0, 21.0); _insert(s, e, 4.0, 10.0)
    >>> s, e
    ([0.0, 20.0], [12.0, 21.0])
    """
    if not ends or lo > ends[-1]:  # after everything reserved here (planning in time order)
        starts.append(lo)
        ends.append(hi)
        return
    i = bisect.bisect_left(ends, lo)  # the first interval that ends at lo or later
    j = bisect.bisect_right(starts, hi)  # past the last that starts at hi or earlier
    if i < j:  # overlaps or touches intervals i..j-1: one interval from here
        starts[i:j] = [min(lo, starts[i])]
        ends[i:j] = [max(hi, ends[j - 1])]
    else:
        starts.insert(i, lo)
        ends.insert(i, hi)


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
             start_hold: tuple[np.ndarray, float] | None = None,
             vacated: tuple[ZoneTable, np.ndarray] | None = None) -> ZonePlan:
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
    vacated
        ``(table, clear)`` for an arrival planned in a ``table`` without its runway's
        landing windows: the table with them, and per state whether it has a piece
        clear of that runway (:attr:`~pipeline.traffic.operations.RunwayOps.clear`).
        The legs after it vacated its runway
        (:func:`~pipeline.traffic.operations.vacating_legs`) are planned in that table.

    Raises
    ------
    RoutingError
        The destination cannot be reached, or the search expanded ``max_expansions`` labels.
    """
    graph = model.graph
    ttg = model.time_to_go(destination)
    wait_ok = table.wait_ok
    table.focus(scheduled_s)  # every time this search asks about is at or after it
    after, clear = (table, None) if vacated is None else vacated
    after.focus(scheduled_s)
    on_route = None if route is None else {int(s): i for i, s in enumerate(route)}
    labels: list[tuple[int, float, float, int, float]] = []  # state, t, slack, parent, t_dep
    vacating: list[bool] = []  # per label: its state is a leg that vacates the runway
    seen: dict[tuple[int, int, bool], list[tuple[float, float]]] = {}
    # heap entries (f, *rank, label): a start label ranks (0, first state, window), any
    # other (1,) then by label index: the order of labels all pushed before the search
    heap: list[tuple] = []

    def vacates(parent: int) -> bool:
        """Whether a label after ``parent`` (-1: a start) is still a vacating leg."""
        return clear is not None and (parent < 0 or (vacating[parent]
                                                      and not clear[labels[parent][0]]))

    def push(state: int, t_dep: float, slack: float, parent: int, speed: float,
             rank: tuple = (1,)) -> None:
        t_arr = t_dep + float(graph.length_m[state]) / speed
        if not np.isfinite(ttg[state]):
            return
        vac = vacates(parent)
        head_piece = int(table.state_pieces[state][-1])
        safe_end, w = (table if vac else after).safe_until(head_piece, t_arr)
        cover_hi = INF if wait_ok[state] else t_arr + slack
        covers = seen.setdefault((state, w, vac), [])
        if any(t <= t_arr and hi >= cover_hi for t, hi in covers):
            return
        covers.append((t_arr, cover_hi))
        if bound is not None:  # a label that cannot arrive by the best goal found is not kept
            lb = bound.goal_bound(route_pos[state], t_arr, t_arr + slack, safe_end, best[0])
            if lb == INF or lb > best[0] + BOUND_TOL:
                return
            if int(graph.head[state]) == destination:
                best[0] = min(best[0], t_arr)
            lower.append(lb)
        labels.append((state, t_arr, slack, parent, t_dep))
        vacating.append(vac)
        heapq.heappush(heap, (t_arr + float(ttg[state]), *rank, len(labels) - 1))

    def windows(state: int, duration: float, until: float = INF, vac: bool = True,
                since: float | None = None) -> list[tuple[float, float]]:
        """Entry windows of ``state``, exact over ``[scheduled_s, until]`` (``vac``: in
        the table of a vacating leg); on a fixed route over ``[floor, until]``, the
        state's floor (:class:`_RouteBound`): windows that end before it hold no label
        the search keeps."""
        if since is None:
            since = floor_of.get(state, -INF)
        free = (table if vac else after).entry_windows(state, duration, until, since)
        if final_hold is not None and int(graph.head[state]) == destination:
            hold = table.hold_windows(final_hold[0], duration, final_hold[1], until, since)
            key = (state, duration, vac, since)
            hit = final_cache.get(key)
            # the intersection of the same two lists is kept while neither grew
            if hit is not None and hit[0] == len(free) and hit[1] == len(hold) \
                    and hit[2] == free[-1] and hit[3] == hold[-1]:
                return hit[4]
            both = _intersect(free, hold)
            final_cache[key] = (len(free), len(hold), free[-1], hold[-1], both)
            return both
        return free

    def start_windows(state: int, duration: float, until: float = INF
                      ) -> list[tuple[float, float]]:
        free = windows(state, duration, until)
        if start_hold is None:
            return free
        on_time = _intersect(free, [(scheduled_s, scheduled_s + 1e-9)])
        later = _intersect(free, table.hold_windows(start_hold[0], -start_hold[1],
                                                    start_hold[1], until,
                                                    floor_of.get(state, -INF)))
        return sorted(on_time + [w for w in later if w[1] > scheduled_s + 1e-9])

    floor_of: dict[int, float] = {}
    final_cache: dict[tuple, tuple] = {}
    # on a fixed route (no state twice) only start labels hold the first state, so they
    # may be pushed as the search reaches their times rather than all at once
    lazy = route is not None and len(set(route)) == len(route)
    bound = None if route is None or not lazy else _RouteBound(
        model, route, wait_ok, table, after, clear, windows, scheduled_s)
    route_pos: dict[int, int] = {} if on_route is None else on_route
    if bound is not None:
        floor_of = dict(zip(bound.route, bound.floor, strict=True))
    best = [INF]  # the cap: earliest goal arrival pushed so far, or the try's (fixed route)
    lower: list[float] = []  # per label: its bound (fixed route)
    first = graph.leaving(origin)
    first = first[graph.enabled[first]]
    if on_route is not None and route is not None:
        first = first[first == int(route[0])]
    starts = [_StartWindows(start_windows, s, float(graph.length_m[s])
                            / float(model.start_speed[s]), scheduled_s, lazy)
              for s in first.tolist()]
    if not lazy:
        for q, stream in enumerate(starts):
            while (w := stream.next()) is not None:
                push(stream.state, w[0], w[1] - w[0], -1, stream.speed(model), (0, q, stream.k))
    expansions = 0
    # a fixed route is searched under a cap on the goal arrival (labels that cannot
    # arrive by it are dropped), raised fourfold over its bound until a goal is found
    for cap in [INF] if bound is None else bound.caps():
        if bound is not None:
            for kept in (labels, vacating, heap, lower):
                kept.clear()
            seen.clear()
            best[0] = cap
            starts = [_StartWindows(start_windows, s, float(graph.length_m[s])
                                    / float(model.start_speed[s]), scheduled_s, lazy)
                      for s in first.tolist()]
        pending = starts[0].next() if lazy and starts else None
        while heap or pending is not None:
            while pending is not None:  # the start labels due before the heap's next one
                s, speed = starts[0].state, starts[0].speed(model)
                if bound is not None and pending[0] > best[0] - bound.rem[0] + CAP_TOL:
                    pending = None  # this and every later start arrives after the cap
                    break
                key = (pending[0] + float(graph.length_m[s]) / speed + float(ttg[s]), 0, 0,
                       starts[0].k)
                if heap and heap[0] < key:
                    break
                push(s, pending[0], pending[1] - pending[0], -1, speed, key[1:])
                pending = starts[0].next()
            if not heap:
                continue
            lid = heapq.heappop(heap)[-1]
            state, t_arr, slack, _, _ = labels[lid]
            if int(graph.head[state]) == destination:
                return _unwind(labels, lid, model, wait_ok, scheduled_s, expansions)
            if bound is not None and lower[lid] > best[0] + BOUND_TOL:
                continue  # a goal earlier than any it can reach was found since it was pushed
            expansions += 1
            if expansions > max_expansions:
                break
            safe_end, _ = (table if vacating[lid] else after).safe_until(
                int(table.state_pieces[state][-1]), t_arr)
            nxt_vac = vacates(lid)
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
                duration = float(graph.length_m[nxt]) / speed
                # on a fixed route, entries after lim arrive after the cap: not read
                lim = t_hi if bound is None else min(
                    t_hi, best[0] - bound.rem[route_pos[nxt]] + CAP_TOL)
                ws = windows(nxt, duration, lim, nxt_vac)
                for i, (w0, w1) in enumerate(ws):
                    if w1 <= t_lo:
                        continue
                    if w0 > lim:
                        break
                    if lim < t_hi and i == len(ws) - 1:  # its end may be past what was read
                        w1 = _window_end(windows, nxt, duration, nxt_vac, w0, lim, t_hi)
                    t_dep = max(w0, t_lo)
                    push(nxt, t_dep, min(w1, t_hi) - t_dep, lid, speed)
        if expansions > max_expansions:
            break
    raise RoutingError(f"no plan from node {graph.net.node_ids[origin]} to node "
                       f"{graph.net.node_ids[destination]} within {max_expansions} expansions; "
                       "check the pair is reachable or raise zones.max_expansions.")


BOUND_TOL = 1e-6  # seconds a route bound is widened by (its sums are in another order)
CAP_TOL = 1e-3  # seconds past a cap an entry is still read (over the bound's own slack)


def _window_end(windows: Any, state: int, duration: float, vac: bool, w0: float, lim: float,
                t_hi: float) -> float:
    """The end of the window of ``state`` that starts at ``w0``, exact up to ``t_hi``: the
    windows were read up to ``lim`` only, and it was the last (open-ended) one."""
    until = max(lim, w0)
    while True:
        span = until - w0
        until = t_hi if span > 1e7 else min(t_hi, w0 + 4.0 * span + 60.0)
        ws = windows(state, duration, until, vac)
        i = bisect.bisect_right(ws, w0, key=_w_start) - 1
        if i < len(ws) - 1 or until >= t_hi:
            return ws[i][1]


def _w_end(w: tuple[float, float]) -> float:
    return w[1]


def _w_start(w: tuple[float, float]) -> float:
    return w[0]


class _RouteBound:
    """The earliest goal arrival a fixed-route search could derive from a label (a lower bound;
    inf: it derives none), so that :func:`plan_one` drops the labels that cannot arrive by
    the best goal it has pushed (they would be expanded, and lead nowhere, before it).

    A relaxation of the search's own rules along the route: between the places the
    aircraft may wait (and the last state) it drives without waits, so its times there
    are its entry times shifted by the drive; only the entry windows of those places are
    read (the first that ends after the earliest entry, the last that starts before
    the latest), and waiting at one lasts at most until its head piece is next
    blocked after the latest arrival. Every time the search could reach is inside the
    bound's interval, so a label whose interval is empty, or starts after the best
    goal, has no descendant that arrives by it: dropping it (it stays in the search's
    covers) leaves the labels that do, their order and the goal popped first as they were.
    """

    def __init__(self, model: TimeModel, route: Sequence[int], wait_ok: np.ndarray,
                 table: ZoneTable, after: ZoneTable, clear: np.ndarray | None, windows: Any,
                 scheduled_s: float):
        graph = model.graph
        m = len(route)
        turn, dur = [0.0] * (m + 1), [0.0] * m
        for k, s in enumerate(route):
            if k == 0:
                speed = float(model.start_speed[s])
            else:
                t_idx = _transition(graph, int(route[k - 1]), int(s))
                speed, turn[k] = float(model.trans_speed[t_idx]), float(model.trans_turn[t_idx])
            dur[k] = float(graph.length_m[s]) / speed
        enter = [0.0] * m  # entry time of each state, driven from the first without waits
        for k in range(1, m):
            enter[k] = enter[k - 1] + dur[k - 1] + turn[k]
        vac = [clear is not None] * m
        for k in range(1, m):
            vac[k] = vac[k - 1] and not bool(clear[int(route[k - 1])])  # type: ignore[index]
        self.wait = [bool(wait_ok[int(s)]) for s in route]
        stop = [m - 1] * m  # the next place after each where the bound reads windows
        for k in range(m - 2, -1, -1):
            stop[k] = k + 1 if self.wait[k + 1] or k + 1 == m - 1 else stop[k + 1]
        self.route, self.turn, self.dur, self.enter, self.vac = list(route), turn, dur, enter, vac
        self.stop, self.m = stop, m
        self.head = [int(table.state_pieces[int(s)][-1]) for s in route]
        self.tables = (after, table)
        self.windows = windows
        # seconds from entering each state to arriving, driven without waits
        self.rem = [enter[m - 1] + dur[m - 1] - e for e in enter]
        self.floor, self.floor_arr = self._floors(scheduled_s)

    def caps(self) -> list[float]:
        """The caps on the goal arrival a search tries in turn: 2 minutes past the floor
        of the arrival, then 4 times as far each time, then none."""
        first = self.floor_arr[-1]
        return [first + 120.0 * 4.0 ** i for i in range(8)] + [INF]

    def _floors(self, scheduled_s: float) -> tuple[list[float], list[float]]:
        """Per position, a time before which no entry window holds a label with a goal:
        its entry (the window's start where the aircraft may wait, its end elsewhere)
        is later; and the same at the head (``+ dur``).

        Backwards from the last state: the first entry window after the earliest entry
        (the scheduled start, driven without waits); before a place where the aircraft
        may wait, the end of the last blocked interval of its head piece that starts
        before the latest departure the next floor allows (one that arrives earlier, it
        arrives outside the blocked intervals, is blocked again before it can go on;
        one that arrives at the very instant that interval starts is taken for blocked:
        the only case the search before could keep, measure zero, and where it would wait
        into the interval); elsewhere the next floor less the drive.

        Then the entry windows of the first place to wait are scanned in order, each
        bounded as a whole (:meth:`goal_bound`): those before the first that can reach
        a goal hold none, so the floors rise to it (and the last one to its bound), and
        are passed backwards again.
        """
        m, enter, dur, route = self.m, self.enter, self.dur, self.route
        q = m - 1
        earliest = scheduled_s + enter[q]
        ws = self.windows(route[q], dur[q], earliest + 1.0, self.vac[q], earliest - 1.0)
        i0 = bisect.bisect_right(ws, earliest - BOUND_TOL, key=_w_end)
        last = (max(ws[i0][0], earliest) if i0 < len(ws) else earliest) - BOUND_TOL
        floor = self._backward(last, -INF)
        c = self.stop[0]
        if c == m - 1 or not self.wait[c]:
            return floor, [f + d for f, d in zip(floor, dur, strict=True)]
        self.floor, self.floor_arr = floor, [f + d for f, d in zip(floor, dur, strict=True)]
        start = max(scheduled_s + enter[c], floor[c])
        until = start + 60.0
        while True:
            ws = self.windows(route[c], dur[c], until, self.vac[c], start - 1.0)
            found = None
            for i in range(bisect.bisect_right(ws, start - BOUND_TOL, key=_w_end), len(ws)):
                w0, w1 = ws[i]
                a, b = max(w0, start) + dur[c], w1 + dur[c]
                safe, _ = self.tables[self.vac[c]].safe_until(self.head[c], b)
                lb = self.goal_bound(c, a, b, safe, INF, whole=True)
                if lb < INF:
                    found = (i, max(w0, start), lb)
                    break
            if found is not None and (found[0] < len(ws) - 1 or until == INF):
                break
            if found is None and until == INF:
                return self.floor, self.floor_arr  # no window reaches a goal: left as they are
            span = until - start
            until = INF if span > 1e7 else start + 4.0 * span
        floor = self._backward(max(last, found[2] - dur[m - 1] - BOUND_TOL),
                               found[1] - BOUND_TOL, c)
        return floor, [f + d for f, d in zip(floor, dur, strict=True)]

    def _backward(self, last: float, at_c: float, c: int = -1) -> list[float]:
        """The floors backwards from the last state's (``last``), ``at_c`` the least at ``c``."""
        m, enter, dur = self.m, self.enter, self.dur
        floor = [-INF] * m
        floor[m - 1] = last
        for k in range(m - 2, -1, -1):
            nxt = self.stop[k]
            if self.wait[k]:
                latest = floor[nxt] - (enter[nxt] - enter[k + 1]) - BOUND_TOL
                starts, ends = self.tables[self.vac[k]].blocked(self.head[k])
                i = bisect.bisect_left(starts, latest)
                floor[k] = (ends[i - 1] if i > 0 else -INF) - dur[k] - BOUND_TOL
            else:
                floor[k] = floor[nxt] - (enter[nxt] - enter[k]) - BOUND_TOL
            if k == c:
                floor[k] = max(floor[k], at_c)
        return floor

    def goal_bound(self, j: int, a: float, b: float, safe_end: float, cap: float,
                   whole: bool = False) -> float:
        """The bound of a label at route position ``j`` arriving in ``[a, b]`` at its head,
        ``safe_end`` the end of its head piece's free stretch at ``a``; inf as well when
        every arrival it could reach is after ``cap`` (it reads no later times).
        ``whole``: of every label arriving in ``[a, b]`` (``safe_end`` at ``b``)."""
        m = self.m
        if (a if self.wait[j] and not whole else b) < self.floor_arr[j]:
            return INF
        if j == m - 1:
            return a
        turn, dur, enter, floor = self.turn, self.dur, self.enter, self.floor
        lo = a + turn[j + 1]  # departure into j + 1
        hi = safe_end if self.wait[j] else b + turn[j + 1]
        while True:
            q = self.stop[j]
            shift = enter[q] - enter[j + 1]
            e_lo = max(lo + shift - BOUND_TOL, floor[q])
            e_hi = min(hi + shift + BOUND_TOL, cap - self.rem[q] + CAP_TOL)
            if e_hi < e_lo:
                return INF
            until = e_hi if e_hi < INF else e_lo
            ws = self.windows(self.route[q], dur[q], max(until, e_lo), self.vac[q])
            i0 = bisect.bisect_right(ws, e_lo, key=_w_end)
            if i0 == len(ws) or ws[i0][0] > e_hi:
                return INF
            e_lo = max(ws[i0][0], e_lo)
            if e_hi < INF:
                i1 = bisect.bisect_right(ws, e_hi, key=_w_start)
                e_hi = min(e_hi, ws[i1 - 1][1])
            if q == m - 1:
                return e_lo + dur[q]
            lo = e_lo + dur[q] + turn[q + 1]
            hi, _ = self.tables[self.vac[q]].safe_until(self.head[q], e_hi + dur[q])
            j = q


class _StartWindows:
    """The start windows of one first state after the scheduled start, in order, as
    ``(departure, end)`` (:func:`plan_one`'s start labels).

    ``lazy``: the windows are read from the table only as far as they are asked for (a
    window is given once it is known to end: its end is at most ``until``, which grows
    fourfold as needed); else all at once.
    """

    def __init__(self, windows: Any, state: int, duration: float, scheduled_s: float,
                 lazy: bool):
        self.windows, self.state, self.duration = windows, state, duration
        self.scheduled_s = scheduled_s
        self.until = scheduled_s + 60.0 if lazy else INF
        self.found = self._read()
        self.k = 0  # windows given so far

    def _read(self) -> list[tuple[float, float]]:
        return [w for w in self.windows(self.state, self.duration, self.until)
                if w[1] > self.scheduled_s]

    def speed(self, model: TimeModel) -> float:
        return float(model.start_speed[self.state])

    def next(self) -> tuple[float, float] | None:
        """The next window as (departure time, end), None after the last."""
        while True:
            if self.k < len(self.found) and (self.until == INF
                                             or self.found[self.k][1] <= self.until):
                w0, w1 = self.found[self.k]
                self.k += 1
                return max(w0, self.scheduled_s), w1
            if self.until == INF:
                return None
            span = self.until - self.scheduled_s
            self.until = INF if span > 1e7 else self.scheduled_s + 4.0 * span
            self.found = self._read()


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


class BoundReached(Exception):
    """:func:`plan_in_order` stopped: the delays so far reached its ``give_up`` bound."""


def plan_in_order(zones: ConflictZones, model: TimeModel, origins: Sequence[int] | np.ndarray,
                  destinations: Sequence[int] | np.ndarray,
                  scheduled_s: Sequence[float] | np.ndarray,
                  order: Sequence[int] | np.ndarray, *, fixed_routes: bool = False, sample: int = 0,
                  max_expansions: int = 20_000, ops: RunwayOps | None = None,
                  progress: ProgressCallback = no_progress,
                  give_up: tuple[np.ndarray, float] | None = None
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
    progress
        Called ``progress("planning", k, n)`` as the ``k``-th of ``n`` aircraft is planned.
    give_up
        ``(free_flow_s, bound_s)``: stop, raising :class:`BoundReached`, as soon as the
        delays (:func:`delays_s`) of the aircraft planned so far reach
        ``bound_s``. Delays are never negative, so the whole plan's total
        would be at least the bound: best-of-K stops an order that cannot
        beat its best.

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
    delay_so_far = 0.0
    for k, i in enumerate(order):
        progress("planning", k, n)
        table = tables[ops.table_key(int(i)) if ops is not None else None]
        o, d, t = int(origins[i]), int(destinations[i]), float(scheduled_s[i])
        fastest = model.fastest_route(o, d)
        hold = ops.final_hold(int(i)) if ops is not None else None
        landing = ops.start_hold(int(i)) if ops is not None else None
        vacated = None if ops is None else ops.vacated(int(i), tables[None])
        try:  # on a fixed route the budget of the fallback (the queue may be long)
            plan = plan_one(table, model, o, d, t, route=fastest if fixed_routes else None,
                            max_expansions=(100 if fixed_routes else 1) * max_expansions,
                            final_hold=hold, start_hold=landing, vacated=vacated)
        except RoutingError:
            if fixed_routes:
                raise
            # the free search ran out of budget: the fastest route's waits (complete, small)
            plan = plan_one(table, model, o, d, t, route=fastest,
                            max_expansions=100 * max_expansions, final_hold=hold,
                            start_hold=landing, vacated=vacated)
            plan = replace(plan, fallback=True)
        plans[i] = plan
        legs = build_trajectories(model.graph, [plan.states], [t], sim,
                                  waits=[np.asarray(plan.waits)])
        if give_up is not None:
            delay_so_far += float(delays_s(legs, give_up[0][[i]])[0])
            if delay_so_far >= give_up[1]:
                raise BoundReached(delay_so_far)
        blocks = table.blocks(legs)
        if ops is not None:
            extra = table.occupied_blocks(*ops.after_plan(int(i), float(legs.start_s[0]),
                                                          float(legs.arrival_s[0])))
            blocks = join_blocks(blocks, extra)
        if ops is not None and ops.table_key(int(i)) is None and len(tables) > 1:
            tables = {None: tables[None]}  # the arrivals are planned: one table from here
        for each in tables.values():
            each.add_blocks(blocks)
    progress("planning", n, n)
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

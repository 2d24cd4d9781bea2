"""A rule-based reactive layer: fly given routes under noise, holding where allowed (DESIGN §8).

Rule
    Every aircraft follows its given route (a list of states). A *stretch* is the
    part of the route from a node where waiting is allowed
    (:func:`~pipeline.traffic.zones.waiting_allowed`), or the origin (its gate),
    to the next such node, or to the destination. At the start of each stretch,
    at the actual (noisy, :mod:`pipeline.traffic.noise`) time it gets there, the
    aircraft goes only if the stretch is *free*: the exact occupancy intervals
    of the stretch's zone pieces (:class:`~pipeline.traffic.zones.ConflictZones`)
    at its own noisy speeds (it knows its speed once it drives) overlap no
    interval already committed by another aircraft on a close piece (within
    ``separation_m``, widened by :data:`~pipeline.traffic.zone_search.EPS`). Going
    *commits* the stretch. The last piece of a committed stretch stays occupied
    open-ended (the aircraft may have to wait there) until the aircraft commits its
    next stretch or, on the last stretch, until it arrives and vacates. Otherwise
    it holds where it is (at its gate it has not pushed back and occupies
    nothing) and checks again when the interval that blocks it ends or when
    another aircraft's open-ended interval is cut short (it commits its next
    stretch, or is removed). Decisions are taken in time order, first come first
    served, ties by aircraft index. Turn delays (``simulate.turn_delay_s``) are
    part of the stretch's timing; an aircraft never stops elsewhere than at the
    start of a stretch.

Exact, event-driven
    No clock step: an aircraft that finds its stretch blocked computes the
    earliest departure at which it would be free of every interval committed so
    far (the end of the blocking intervals, in continuous time) and checks again
    then; intervals committed meanwhile only push that later, and a cut-short
    open-ended interval wakes the aircraft whose stretch it touches.

Safety
    At every instant an aircraft is inside a piece it has committed, and any two
    committed intervals on close pieces of two aircraft were checked not to overlap
    when the later one was committed (an open-ended interval only shrinks). So the
    flown trajectories have no encounter under ``separation_m``, conservative by
    about a piece, as the zone planners' plans (checked in the tests by the exact
    detector and by the brute-force sampled checker).

Deadlocks
    An aircraft is *stuck* when its stretch is blocked by an open-ended interval
    (no time at which it would be free). Stuck aircraft waiting on each other in a
    cycle (each one's stretch blocked by the open-ended interval of the next) can
    never move again: as soon as such a cycle closes, its aircraft are counted as
    deadlocked and removed where they stand, at that moment: their trajectory ends
    at the node they reached (the time they stood there until the removal is not in
    the trajectories; nothing came within separation meanwhile), their intervals end,
    and the others go on. Aircraft stuck behind a cycle without being on it are not
    deadlocked: they go on once it is removed.

Hooks (the lead fills them with runway occupancy)
    ``fixed_blocks``: pieces occupied over fixed intervals by something else
    (landings): no aircraft is on a close piece meanwhile. ``after_arrival``: per
    aircraft, pieces it keeps occupying for some seconds after it arrives (a
    take-off roll); they are part of its last stretch's check.
"""

from __future__ import annotations

import heapq
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np

from pipeline.config import NoiseConfig
from pipeline.errors import RoutingError
from pipeline.traffic.noise import sample_noise
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import EPS, TimeModel, ZoneTable, _merge_by_key
from pipeline.traffic.zones import ConflictZones

log = logging.getLogger(__name__)

INF = float("inf")
HOLD, MOVING, DONE, REMOVED = range(4)


@dataclass(frozen=True)
class ReactiveResult:
    """One sample flown by the reactive layer.

    Attributes
    ----------
    traj : Trajectories
        In input order; a deadlocked aircraft's ends where it was removed.
    deadlocked : bool [N]
        Removed from a deadlock cycle (their ``traj.destination`` is where they stood).
    deadlocks : int
        Cycles resolved.
    start_delay_s : float64 [N]
        The noise's start delays (included in the gate waits of ``traj``).
    seconds : float
        Wall-clock time of the flight.
    """

    traj: Trajectories
    deadlocked: np.ndarray
    deadlocks: int
    start_delay_s: np.ndarray
    seconds: float


@dataclass
class _Stretch:
    """Legs ``k0:k1`` of a route; occupancy relative to the moment the aircraft goes."""

    k0: int
    k1: int
    final: bool
    pieces: list[int]
    lo: list[float]
    hi: list[float]
    end: float  # reaching the stretch's last node
    first_enter: float  # entering its first leg (after a turn delay)
    piece_set: frozenset[int]


def occupied_blocks(zones: ConflictZones, pieces: np.ndarray, t0: np.ndarray,
                    t1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What occupying ``pieces`` over ``[t0, t1]`` blocks: every close piece, widened by EPS,
    merged per piece (the zone planners' rule, :meth:`ZoneTable.blocks`; finite times)."""
    pieces = np.asarray(pieces, np.int64)
    fan = zones.close_ptr[pieces + 1] - zones.close_ptr[pieces]
    at = np.repeat(zones.close_ptr[pieces], fan) + (
        np.arange(int(fan.sum())) - np.repeat(np.cumsum(fan) - fan, fan))
    return _merge_by_key(zones.close_idx[at], np.repeat(np.asarray(t0, float) - EPS, fan),
                         np.repeat(np.asarray(t1, float) + EPS, fan))


class _Flight:
    """The event-driven state of one sample (see module doc)."""

    def __init__(self, zones: ConflictZones, model: TimeModel, routes: list[np.ndarray],
                 scheduled: np.ndarray, start_delay: np.ndarray, factors: list[np.ndarray],
                 after_arrival: Sequence[tuple[np.ndarray, float] | None] | None):
        self.zones, self.routes = zones, routes
        table = ZoneTable(zones)
        self.state_pieces, self.state_frac, self.wait_ok = (table.state_pieces, table.state_frac,
                                                            table.wait_ok)
        timed = build_trajectories(model.graph, routes, np.zeros(len(routes)), model.sim,
                                   speed_factors=factors)
        self.dur = [(timed.t_exit - timed.t_enter)[f:f + n].tolist()
                    for f, n in zip(timed.first_leg, timed.n_legs, strict=True)]
        self.turn = [timed.wait_s[f:f + n].tolist()
                     for f, n in zip(timed.first_leg, timed.n_legs, strict=True)]
        self.after = list(after_arrival) if after_arrival is not None else [None] * len(routes)
        n = len(routes)
        self.bounds = [self._bounds(r) for r in routes]
        self.stretch_ix = [0] * n
        self.stretch: list[_Stretch | None] = [None] * n
        self.status = [HOLD] * n
        self.ready = (scheduled + start_delay).tolist()
        self.scheduled = scheduled.tolist()
        self.version = [0] * n
        self.stuck = [False] * n
        self.holding: set[int] = set()
        self.waits = [[0.0] * len(r) for r in routes]
        self.open: list[list[tuple[int, list]]] = [[] for _ in range(n)]  # open-ended blocks
        self.blocks: dict[int, list[list]] = {}  # piece -> [lo, hi, owner] (owner -1: fixed)
        self.deadlocked = np.zeros(n, bool)
        self.cycles = 0
        self.leftover = 0
        self.heap: list[tuple[float, int, int]] = []

    def _bounds(self, route: np.ndarray) -> list[int]:
        """Leg indices where stretches start, and the route's length."""
        wait = self.wait_ok[route[:-1]]
        return [0, *(np.flatnonzero(wait) + 1).tolist(), len(route)]

    def add_fixed(self, fixed: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        piece, lo, hi = (np.asarray(a) for a in fixed)
        if len(piece) and not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise RoutingError("fixed_blocks must have finite times; pass each occupancy's "
                               "start and end.")
        if len(piece):
            self._store(*occupied_blocks(self.zones, piece, lo, hi), -1)

    def _store(self, key: np.ndarray, lo: np.ndarray, hi: np.ndarray, owner: int
               ) -> list[tuple[int, list]]:
        made = []
        for p, a, b in zip(key.tolist(), lo.tolist(), hi.tolist(), strict=True):
            block = [a, b, owner]
            self.blocks.setdefault(p, []).append(block)
            made.append((p, block))
        return made

    def _make_stretch(self, i: int) -> _Stretch:
        j = self.stretch_ix[i]
        k0, k1 = self.bounds[i][j], self.bounds[i][j + 1]
        final = k1 == len(self.routes[i])
        pieces, lo, hi = [], [], []
        t, first_enter = 0.0, 0.0
        for k in range(k0, k1):
            t += self.turn[i][k]
            if k == k0:
                first_enter = t
            s, d = int(self.routes[i][k]), self.dur[i][k]
            f0, f1 = self.state_frac[s]
            if hi and k > k0:
                hi[-1] = max(hi[-1], t)  # standing at the node through the turn delay
            pieces.extend(self.state_pieces[s].tolist())
            lo.extend((t + f0 * d).tolist())
            hi.extend((t + f1 * d).tolist())
            t += d
        if not final:
            hi[-1] = INF  # it may wait at the stretch's end
        elif self.after[i] is not None:
            extra, seconds = self.after[i]
            extra = np.asarray(extra, np.int64).tolist()
            if not np.isfinite(seconds):
                raise RoutingError(f"after_arrival of aircraft {i} is not finite; pass seconds.")
            pieces.extend(extra)
            lo.extend([t] * len(extra))
            hi.extend([t + float(seconds)] * len(extra))
        return _Stretch(k0, k1, final, pieces, lo, hi, t, first_enter, frozenset(pieces))

    def earliest(self, i: int, st: _Stretch, now: float) -> float:
        """Earliest time >= now the aircraft may go: its stretch overlaps no other's block."""
        bad = []
        blocks = self.blocks
        for p, a, b in zip(st.pieces, st.lo, st.hi, strict=True):
            here = blocks.get(p)
            if not here:
                continue
            live = [blk for blk in here if blk[1] >= now]  # the past blocks nobody
            if len(live) != len(here):
                blocks[p] = live
            for lo, hi, owner in live:
                if owner != i and hi - a > now:
                    bad.append((lo - b, hi - a))
        bad.sort()
        t = now
        for s, e in bad:
            if s >= t:
                break
            if e > t:
                t = e
        return t

    def push(self, t: float, i: int) -> None:
        self.version[i] += 1
        heapq.heappush(self.heap, (t, i, self.version[i]))

    def run(self) -> None:
        for i, r in enumerate(self.routes):
            if len(r):
                self.push(self.ready[i], i)
        now = 0.0
        while True:
            while self.heap:
                now, i, v = heapq.heappop(self.heap)
                if v != self.version[i]:
                    continue
                if self.status[i] == MOVING:
                    self.reach(i, now)
                elif self.status[i] == HOLD:
                    self.attempt(i, now)
            if not self.holding:
                return
            # not expected (a stuck aircraft waits on a cycle, removed when it closes):
            # whoever still holds when nothing moves is deadlocked
            self.leftover += len(self.holding)
            log.warning("%d aircraft still holding with nothing moving: removed as deadlocked",
                        len(self.holding))
            self.cycles += 1
            for i in sorted(self.holding):
                self.remove(i, now)

    def reach(self, i: int, now: float) -> None:
        st = self.stretch[i]
        if st is not None and st.final:
            self.status[i] = DONE
            return
        self.status[i], self.ready[i] = HOLD, now
        self.stretch_ix[i] += 1
        self.stretch[i] = None
        self.attempt(i, now)

    def attempt(self, i: int, now: float) -> None:
        st = self.stretch[i] or self._make_stretch(i)
        self.stretch[i] = st
        self.holding.add(i)
        t = self.earliest(i, st, now)
        if t <= now:
            self.commit(i, st, now)
        elif t < INF:
            self.stuck[i] = False
            self.push(t, i)
        else:
            self.stuck[i] = True
            self.find_cycles(i, now)

    def commit(self, i: int, st: _Stretch, now: float) -> None:
        self.holding.discard(i)
        self.stuck[i] = False
        self.waits[i][st.k0] = now - (self.scheduled[i] if st.k0 == 0 else self.ready[i])
        cut = self.cut_open(i, now + st.first_enter + EPS)
        lo = np.asarray(st.lo) + now
        hi = np.asarray(st.hi) + now
        finite = np.isfinite(hi)
        pieces = np.asarray(st.pieces, np.int64)
        self._store(*occupied_blocks(self.zones, pieces[finite], lo[finite], hi[finite]), i)
        if not finite.all():
            key, b_lo, _ = occupied_blocks(self.zones, pieces[~finite], lo[~finite],
                                              lo[~finite])
            self.open[i] = self._store(key, b_lo, np.full(len(key), INF), i)
        self.status[i] = MOVING
        self.push(now + st.end, i)
        self.wake(cut, now)

    def cut_open(self, i: int, until: float) -> set[int]:
        """End aircraft i's open-ended blocks at ``until``; the pieces they were on."""
        for _, block in self.open[i]:
            block[1] = until
        cut = {p for p, _ in self.open[i]}
        self.open[i] = []
        return cut

    def wake(self, pieces: set[int], now: float) -> None:
        """Holding aircraft whose stretch touches ``pieces`` check again now."""
        if not pieces:
            return
        for h in sorted(self.holding):
            st = self.stretch[h]
            if st is not None and not st.piece_set.isdisjoint(pieces):
                self.push(now, h)

    def blockers(self, h: int) -> set[int]:
        """Aircraft whose open-ended blocks lie on h's stretch."""
        st = self.stretch[h]
        out = set()
        if st is None:
            return out
        for p in st.piece_set:
            for _, hi, owner in self.blocks.get(p, ()):
                if hi == INF and owner != h and owner >= 0:
                    out.add(owner)
        return out

    def find_cycles(self, i: int, now: float) -> None:
        """Remove the stuck aircraft on a cycle of waits reachable from i (see module doc)."""
        waits_for = nx.DiGraph()
        todo, seen = [i], {i}
        while todo:
            h = todo.pop()
            for o in self.blockers(h):
                if self.status[o] == HOLD and self.stuck[o]:
                    waits_for.add_edge(h, o)
                    if o not in seen:
                        seen.add(o)
                        todo.append(o)
        for group in nx.strongly_connected_components(waits_for):
            if len(group) > 1:
                self.cycles += 1
                for c in sorted(group):
                    self.remove(c, now)

    def remove(self, i: int, now: float) -> None:
        self.holding.discard(i)
        self.status[i], self.stuck[i] = REMOVED, False
        self.deadlocked[i] = True
        self.version[i] += 1
        self.wake(self.cut_open(i, now + EPS), now)

    def flown(self, i: int) -> int:
        """Legs aircraft i drove."""
        if self.status[i] == REMOVED:
            return self.bounds[i][self.stretch_ix[i]]
        return len(self.routes[i])


def fly_reactive(zones: ConflictZones, model: TimeModel,
                 routes: Sequence[Sequence[int] | np.ndarray],
                 scheduled_s: Sequence[float] | np.ndarray, noise: NoiseConfig | None = None,
                 *, sample: int = 0,
                 fixed_blocks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                 after_arrival: Sequence[tuple[np.ndarray, float] | None] | None = None
                 ) -> ReactiveResult:
    """Fly one sample's routes under noise with the reactive rule (see module doc).

    Parameters
    ----------
    zones, model
        Conflict zones and time model of one graph (``model.sim``: turn delays).
    routes
        One non-empty list of consecutive states per aircraft (e.g. its fastest route).
    scheduled_s
        Planned start of each aircraft (its noisy start adds the start delay).
    noise
        Noise to fly under (default ``model.sim.noise``); aircraft ``k`` gets the noise
        of aircraft ``k`` of sample ``sample`` (:func:`pipeline.traffic.noise.sample_noise`).
    fixed_blocks
        ``(piece, start, end)`` arrays: pieces occupied by something else over finite
        intervals (landings).
    after_arrival
        Per aircraft ``None`` or ``(pieces, seconds)``: pieces it keeps occupying for
        ``seconds`` after it arrives (a take-off roll).

    Raises
    ------
    RoutingError
        An empty or broken route, a hook with non-finite times.
    """
    tic = time.perf_counter()
    noise = noise or model.sim.noise
    routes = [np.asarray(r, np.int64) for r in routes]
    n = len(routes)
    if any(len(r) == 0 for r in routes):
        raise RoutingError("fly_reactive needs a non-empty route per aircraft; drop the "
                           "aircraft that do not move.")
    if after_arrival is not None and len(after_arrival) != n:
        raise RoutingError(f"after_arrival has {len(after_arrival)} entries for {n} aircraft; "
                           "pass one (or None) per aircraft.")
    scheduled = np.asarray(scheduled_s, float).reshape(n)
    drawn = sample_noise(noise, model.graph.net.n_segments, sample, n)
    factors = drawn.leg_factors(routes)
    flight = _Flight(zones, model, routes, scheduled, drawn.start_delay_s, factors,
                     after_arrival)
    if fixed_blocks is not None:
        flight.add_fixed(fixed_blocks)
    flight.run()
    legs = [flight.flown(i) for i in range(n)]
    traj = build_trajectories(model.graph, [r[:k] for r, k in zip(routes, legs, strict=True)],
                              scheduled, model.sim,
                              waits=[np.asarray(w[:k]) for w, k in zip(flight.waits, legs,
                                                                        strict=True)],
                              sample=np.full(n, sample),
                              origins=np.array([model.graph.tail[r[0]] for r in routes]),
                              speed_factors=[f[:k] for f, k in zip(factors, legs, strict=True)])
    return ReactiveResult(traj, flight.deadlocked, flight.cycles, drawn.start_delay_s,
                          time.perf_counter() - tic)

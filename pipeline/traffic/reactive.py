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

Chained (``chain=True``, the ``reactive_chain`` method)
    At the start of a stretch the aircraft goes on the longest of its *chains* that
    is free: the stretch, the stretch driven on through the next waiting point to the
    one after, and so on to the destination. It drives a committed chain without
    stopping, so the waiting points inside it are passed (finite claims), and only
    the chain's end is held open-ended: the others see where it will really be, not
    everywhere it might wait. It holds when no chain is free, and checks again at
    the earliest time one is. Same safety argument (every claim checked against
    every other when made).

Booked (``book=True``, the ``reactive_book`` method; chained too)
    The aircraft *books* its longest chain (to its destination) from the earliest
    time it is free, now or later: it commits it from then, and waits where it
    stands until then. The wait is a finite claim, so nobody's wait is open-ended:
    an aircraft behind sees when the place ahead is vacated and books its own chain
    to arrive after (a departure leaves its stand to reach the holding point as the
    one ahead lines up, not after it took off). In effect each aircraft, when ready
    at its gate or exit, is given the earliest conflict-free slot for its whole taxi
    at its known speeds, first come first served: a gate hold, as departure metering
    does. Only when that chain is blocked by an open-ended claim (none, unless some
    aircraft flies chained or unbooked) does it book the soonest free shorter chain,
    or hold. Same safety argument: a booking is a commit, checked against every
    claim made before it and checked by every claim made after it.

Arrivals (runway use, ``ops``)
    An arrival decides at the start of its landing window (``final_approach_s +
    landing_s`` before it leaves its exit at its noisy time): what it checks and
    commits is the window on its runway's pieces followed by its first stretch (or
    chain) from the exit. While that is not free it is held in the air, occupying
    nothing, and lands later, its window moved with it; so a moved window is
    checked against every commit, like any claim.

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
    never move again: when the last aircraft of such a cycle checks and finds itself
    stuck, the cycle's aircraft are counted as deadlocked and removed where they
    stand, at that moment: their trajectory ends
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
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np

from pipeline.config import NoiseConfig
from pipeline.errors import RoutingError
from pipeline.traffic.noise import sample_noise
from pipeline.traffic.operations import EPS as LANDING_EPS
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import EPS, TimeModel, ZoneTable, occupied_blocks
from pipeline.traffic.zones import ConflictZones

if TYPE_CHECKING:
    from pipeline.traffic.operations import RunwayOps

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
    """Legs ``k0:k1`` of a route; occupancy relative to the moment the aircraft goes.

    ``pieces`` (sorted, with their ``lo``, ``hi``): what it occupies, in driving order
    ``order``; ``end``: reaching the last node; ``first_enter``: entering the first leg;
    ``lead``: seconds before the first leg's start that the stretch already occupies
    (an arrival's landing window: it decides at the window's start). ``part`` (in
    ``pieces``' order, None when all are 0): :data:`WINDOW` for the pieces of that
    window, :data:`VACATE` for those of the legs on which the arrival vacates its
    runway (:func:`~pipeline.traffic.operations.vacating_legs`), 0 for the others
    (how its runway's landing claims bind them: :class:`Claims`).
    """

    k0: int
    k1: int
    final: bool
    pieces: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    end: float
    first_enter: float
    lead: float = 0.0
    part: np.ndarray | None = None


WINDOW, VACATE = 1, 2  # _Stretch.part: a landing window's pieces, a vacating leg's


@dataclass
class _Batch:
    """Blocks one commit made (``owner`` -1: fixed), sorted by piece; ``top`` = max end."""

    owner: int
    key: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    top: float

    def touches(self, pieces: np.ndarray) -> bool:
        return _touches(self.key, pieces)


def _touches(keys: np.ndarray, pieces: np.ndarray) -> bool:
    """Whether any of ``pieces`` is in ``keys`` (sorted).

    >>> _touches(np.array([2, 5, 9]), np.array([3, 9])), _touches(np.array([2]), np.array([1]))
    (True, False)
    """
    if not len(keys):
        return False
    at = np.minimum(np.searchsorted(keys, pieces), len(keys) - 1)
    return bool((keys[at] == pieces).any())


def make_stretch(state_pieces: list[np.ndarray], state_frac: list[tuple[np.ndarray, np.ndarray]],
                 states: Sequence[int], dur: Sequence[float], turn: Sequence[float], k0: int,
                 final: bool, after: tuple[np.ndarray, float] | None = None,
                 before: tuple[np.ndarray, float] | None = None, vacate: int = 0) -> _Stretch:
    """The occupancy of driving ``states`` (legs ``k0`` on) from the moment it goes.

    ``dur``, ``turn``: each leg's driving seconds and turn delay before it;
    ``state_pieces`` / ``state_frac``: the zone layout (:class:`ZoneTable`). Not
    ``final``: the last piece stays occupied open-ended (it may wait there); ``final``
    with ``after`` ``(pieces, seconds)``: those pieces are occupied for ``seconds``
    once it arrives (a take-off roll). ``before`` ``(pieces, seconds)``: those pieces
    are occupied for ``seconds`` from the moment it goes, and the legs start then
    (an arrival's landing window, :meth:`~pipeline.traffic.operations.RunwayOps.start_hold`;
    ``lead`` on the result). ``vacate``: the route's legs before that index vacate the
    arrival's runway (:meth:`~pipeline.traffic.operations.RunwayOps.vacating`): their
    pieces are the result's :data:`VACATE` part, the window's its :data:`WINDOW` part.
    """
    pieces: list[np.ndarray] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    part: list[int] = []  # per entry of ``pieces``
    lead = 0.0
    if before is not None:
        lead = _finite_seconds(before[1])
        window = np.asarray(before[0], np.int64)
        pieces.append(window)
        lo.append(np.zeros(len(window)))
        # it ends half a widening before RunwayOps' windows do: what others timed to
        # follow its fixed window (widened) then follows this one, and stored widened
        # it still lasts past the window runway_incursions counts, both by EPS / 2
        hi.append(np.full(len(window), lead - LANDING_EPS - EPS / 2))
        part.append(WINDOW)
    t, first_enter = lead, lead
    for k, (s, d, w) in enumerate(zip(states, dur, turn, strict=True)):
        t += w
        if k == 0:
            first_enter = t
        f0, f1 = state_frac[int(s)]
        if k > 0:
            hi[-1][-1] = max(hi[-1][-1], t)  # standing at the node through the turn delay
        pieces.append(state_pieces[int(s)])
        lo.append(t + f0 * d)
        hi.append(t + f1 * d)
        part.append(VACATE if k0 + k < vacate else 0)
        t += d
    if not final:
        hi[-1][-1] = INF  # it may wait at the stretch's end
    elif after is not None:
        extra, seconds = np.asarray(after[0], np.int64), _finite_seconds(after[1])
        pieces.append(extra)
        lo.append(np.full(len(extra), t))
        hi.append(np.full(len(extra), t + seconds))
        part.append(0)
    p, a, b = np.concatenate(pieces), np.concatenate(lo), np.concatenate(hi)
    order = np.argsort(p, kind="stable")
    flags = None
    if any(part):
        flags = np.repeat(np.array(part, np.int8), [len(x) for x in pieces])[order]
    return _Stretch(k0, k0 + len(states), final, p[order], a[order], b[order], t, first_enter,
                    lead, flags)


def _finite_seconds(seconds: float) -> float:
    if not np.isfinite(seconds):
        raise RoutingError("a runway occupancy before or after the legs is not finite; pass "
                           "seconds.")
    return float(seconds)


class Claims:
    """What the aircraft of one sample have committed (the reactive rule's table).

    Every commit is a batch of blocks (close pieces over intervals, :func:`occupied_blocks`);
    each aircraft's open-ended blocks (the piece it may wait on) are kept apart so that
    its next commit cuts them short. Arrival ``i``'s runway has two owners (< 0,
    :func:`add_landings`): ``landing_of[i]`` for its landing windows and what its
    arrivals commit on a :data:`WINDOW` part, ``vacating_of[i]`` for what they commit on
    a :data:`VACATE` part. Arrival ``i`` ignores the first on its own window and
    vacating legs, the second on its own window only (the approach spaces landings; on
    the ground 60 m holds); elsewhere both bind it like any claim
    (:func:`~pipeline.traffic.operations.vacating_legs`).
    Shared by :func:`fly_reactive` and the traffic env's shield
    (:mod:`pipeline.traffic.traffic_env`).
    """

    def __init__(self, zones: ConflictZones, n: int):
        self.zones = zones
        self.batches: list[_Batch] = []  # every commit's blocks still in the future
        self.open: list[_Batch | None] = [None] * n  # each aircraft's open-ended blocks
        self.landing_of: list[int | None] = [None] * n
        self.vacating_of: list[int | None] = [None] * n
        self.landing_exit: dict[int, float] = {}  # arrivals held in the air: earliest exit
        # blocks are kept this long after they end: a held arrival's moved window reaches
        # that far back (add_landings sets it to the landing window)
        self.keep_s = 0.0
        # every block of ``batches`` sorted by piece (:meth:`_blocks`); None: to be made
        self._index: tuple[np.ndarray, ...] | None = None

    def add_fixed(self, fixed: tuple[np.ndarray, np.ndarray, np.ndarray],
                  owner: int = -1) -> None:
        """Occupancy by something else; ``owner`` (< 0) names it (:attr:`landing_of`)."""
        piece, lo, hi = (np.asarray(a) for a in fixed)
        if len(piece) and not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise RoutingError("fixed_blocks must have finite times; pass each occupancy's "
                               "start and end.")
        if len(piece):
            self.store(owner, *occupied_blocks(self.zones, piece, lo, hi))

    def store(self, owner: int, key: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> _Batch:
        batch = _Batch(owner, key, lo, hi, float(hi.max()) if len(hi) else -INF)
        self.batches.append(batch)
        self._index = None
        return batch

    def _blocks(self) -> tuple[np.ndarray, ...]:
        """Every block of :attr:`batches`, sorted by piece: key, lo, hi, the position of
        its batch; and per batch its owner (made again after any change)."""
        if self._index is None:
            batches = self.batches
            sizes = [len(b.key) for b in batches]
            key = np.concatenate([b.key for b in batches]) if batches else np.zeros(0, np.int64)
            order = np.argsort(key, kind="stable")
            cat = (lambda xs: np.concatenate(xs)[order]) if batches else (
                lambda xs: np.zeros(0))
            self._index = (key[order], cat([b.lo for b in batches]), cat([b.hi for b in batches]),
                           np.repeat(np.arange(len(batches)), sizes)[order],
                           np.array([b.owner for b in batches], np.int64))
        return self._index

    def earliest(self, i: int, st: _Stretch, now: float, present: float | None = None
                 ) -> float:
        """Earliest time >= now aircraft i may go: its stretch overlaps no other's block
        (inf: blocked by an open-ended one). ``present``: the clock, when ``now`` is a
        later time asked about (a booking)."""
        clock = (now if present is None else present) - self.keep_s
        kept = [b for b in self.batches if b.top >= clock]  # the past blocks nobody
        if len(kept) < len(self.batches):
            self.batches, self._index = kept, None
        key, lo, hi, where, owner = self._blocks()
        # every (piece of the stretch, block on that piece) pair, as the batches' own
        # searches would find them; the answer depends on the set of pairs only
        left = np.searchsorted(key, st.pieces, "left")
        count = np.searchsorted(key, st.pieces, "right") - left
        total = int(count.sum())
        if not total:
            return now
        mine = np.repeat(np.arange(len(count)), count)
        at = np.repeat(left, count) + (np.arange(total) - np.repeat(np.cumsum(count) - count,
                                                                    count))
        of = owner[where[at]]
        keep = of != i
        if self.open[i] is not None:
            own_open = [k for k, b in enumerate(self.batches) if b is self.open[i]]
            if own_open:
                keep &= where[at] != own_open[0]
        landing = self.landing_of[i]
        if st.part is not None and landing is not None:
            part = st.part[mine]
            keep &= ~((of == landing) & (part > 0))
            if self.vacating_of[i] is not None:
                keep &= ~((of == self.vacating_of[i]) & (part == WINDOW))
        if not keep.all():
            mine, at = mine[keep], at[keep]
            if not len(at):
                return now
        s, e = lo[at] - st.hi[mine], hi[at] - st.lo[mine]
        order = np.argsort(s, kind="stable")
        s, e = s[order], e[order]
        # sweep: t starts at now and jumps to the end of every forbidden interval it is inside
        reach = np.maximum.accumulate(np.concatenate([[now], e]))
        free = np.flatnonzero(s >= reach[:-1])
        return float(reach[free[0]] if len(free) else reach[-1])

    def commit(self, i: int, st: _Stretch, now: float) -> np.ndarray | None:
        """Aircraft i goes now on ``st``: its blocks are stored, its previous open-ended
        ones end as it enters the first leg. Returns the pieces those were on.

        The finite blocks of its :data:`WINDOW` and :data:`VACATE` parts are stored
        under :attr:`landing_of` and :attr:`vacating_of` (see the class doc).
        """
        cut = self.cut_open(i, now + st.first_enter + EPS)
        lo, hi = st.lo + now, st.hi + now
        finite = np.isfinite(hi)
        mine = finite.copy()
        owners = ((WINDOW, self.landing_of[i]), (VACATE, self.vacating_of[i]))
        for code, owner in owners if st.part is not None else ():
            part = (st.part == code) & finite
            if owner is not None and part.any():
                self.store(owner, *occupied_blocks(self.zones, st.pieces[part], lo[part],
                                                   hi[part]))
                mine &= ~part
        self.store(i, *occupied_blocks(self.zones, st.pieces[mine], lo[mine], hi[mine]))
        if not finite.all():
            key, b_lo, _ = occupied_blocks(self.zones, st.pieces[~finite], lo[~finite],
                                           lo[~finite])
            self.open[i] = self.store(i, key, b_lo, np.full(len(key), INF))
        return cut

    def hold_landing(self, i: int, pieces: np.ndarray, window: float, now: float) -> float:
        """Arrival i, at its exit at ``now``, cannot leave it: it is held in the air.

        Its runway ``pieces`` (sorted) are claimed open-ended from the end of the last
        block on them (those of :attr:`landing_of` and :attr:`vacating_of` aside: its
        runway's windows and its arrivals' vacating), at the earliest from its window's start
        (``now - window``), until its first commit cuts the claim. Returns the earliest
        time it may leave its exit, a window after the claim starts (inf: an
        open-ended block lies on its runway; nothing is claimed). Asked again while
        held, it returns that time and claims nothing more. (The traffic env's shield,
        whose arrivals decide at their exit; :class:`_Flight`'s decide at their
        window's start instead.)
        """
        if i in self.landing_exit:
            return self.landing_exit[i]
        start = now - window
        for batch in self.batches:
            if batch.owner in (i, self.landing_of[i], self.vacating_of[i]):
                continue
            at = np.minimum(np.searchsorted(pieces, batch.key), len(pieces) - 1)
            hit = pieces[at] == batch.key
            if hit.any():
                start = max(start, float(batch.hi[hit].max()))
        if not np.isfinite(start):
            return INF
        key, lo, _ = occupied_blocks(self.zones, pieces, np.full(len(pieces), start),
                                     np.full(len(pieces), start))
        # its moved landing window: the arrivals of its runway ignore it as they do the
        # windows (landing_of), but it is i's to cut (open)
        owner = self.landing_of[i]
        self.open[i] = self.store(i if owner is None else owner, key, lo,
                                  np.full(len(key), INF))
        self.landing_exit[i] = start + window
        return start + window

    def cut_open(self, i: int, until: float) -> np.ndarray | None:
        """End aircraft i's open-ended blocks at ``until``; the pieces they were on."""
        batch = self.open[i]
        if batch is None:
            return None
        batch.hi[:] = until
        batch.top = until
        self.open[i] = None
        self._index = None
        return batch.key

    def release(self, i: int, until: float) -> None:
        """Aircraft i leaves (removed): all its blocks end by ``until``."""
        self.cut_open(i, until)
        for batch in self.batches:
            if batch.owner == i and batch.top > until:
                np.minimum(batch.hi, until, out=batch.hi)
                batch.top = until
        self._index = None

    def blockers(self, h: int, pieces: np.ndarray) -> set[int]:
        """Aircraft other than h whose open-ended blocks lie on ``pieces`` (sorted)."""
        return {o for o, batch in enumerate(self.open)
                if batch is not None and o != h and batch.touches(pieces)}


def wait_cycles(start: int, waits_on: Callable[[int], Iterable[int]]) -> list[set[int]]:
    """The cycles of aircraft waiting on each other reachable from ``start``:
    ``waits_on(h)`` are the (stuck) aircraft whose claims keep h waiting for ever.

    >>> wait_cycles(0, {0: [1], 1: [2], 2: [1]}.get)
    [{1, 2}]
    """
    waits_for = nx.DiGraph()
    todo, seen = [start], {start}
    while todo:
        h = todo.pop()
        for o in waits_on(h):
            waits_for.add_edge(h, o)
            if o not in seen:
                seen.add(o)
                todo.append(o)
    return [g for g in nx.strongly_connected_components(waits_for) if len(g) > 1]


def add_landings(claims: Claims, ops: RunwayOps) -> None:
    """The arrivals' landing windows as fixed claims, one owner per arrival runway
    (:attr:`Claims.landing_of`): an arrival ignores them, and its runway's arrivals
    ignore its landing window, only while it lands and vacates (the approach spaces
    them, as :func:`~pipeline.traffic.operations.runway_incursions` counts; the
    planners' rule). Blocks are kept a window after they end (:attr:`Claims.keep_s`),
    so that :meth:`Claims.hold_landing` sees the runway's use a moved window reaches."""
    claims.keep_s = max(claims.keep_s, ops.window_s)
    keys = ops.table_keys()[1:]
    for ref in keys:
        claims.add_fixed(ops.landing_windows(only_ref=ref), owner=-2 - 2 * keys.index(ref))
    for i in range(len(claims.open)):
        ref = ops.table_key(i)
        if ref is not None:
            claims.landing_of[i] = -2 - 2 * keys.index(ref)
            claims.vacating_of[i] = -3 - 2 * keys.index(ref)


class _Flight:
    """The event-driven state of one sample (see module doc)."""

    def __init__(self, zones: ConflictZones, model: TimeModel, routes: list[np.ndarray],
                 scheduled: np.ndarray, start_delay: np.ndarray, factors: list[np.ndarray],
                 after_arrival: Sequence[tuple[np.ndarray, float] | None] | None,
                 chain: bool = False,
                 before_start: Sequence[tuple[np.ndarray, float] | None] | None = None,
                 book: bool = False):
        self.zones, self.routes, self.chain, self.book = zones, routes, chain or book, book
        table = ZoneTable(zones)
        self.state_pieces, self.state_frac, self.wait_ok = (table.state_pieces, table.state_frac,
                                                            table.wait_ok)
        timed = build_trajectories(model.graph, routes, np.zeros(len(routes)), model.sim,
                                   speed_factors=factors)
        self.dur = [(timed.t_exit - timed.t_enter)[f:f + n].tolist()
                    for f, n in zip(timed.first_leg, timed.n_legs, strict=True)]
        self.turn = [timed.wait_s[f:f + n].tolist()
                     for f, n in zip(timed.first_leg, timed.n_legs, strict=True)]
        n = len(routes)
        self.after = list(after_arrival) if after_arrival is not None else [None] * n
        self.before = list(before_start) if before_start is not None else [None] * n
        self.vacate = [0] * n  # legs on which each arrival vacates its runway
        self.bounds = [self._bounds(r) for r in routes]
        self.stretch_ix = [0] * n
        self.stretch: list[_Stretch | None] = [None] * n
        self.chains: list[list[_Stretch] | None] = [None] * n  # what it may go on, shortest first
        self.status = [HOLD] * n
        self.ready = (scheduled + start_delay).tolist()
        self.scheduled = scheduled.tolist()
        self.version = [0] * n
        self.stuck = [False] * n
        self.holding: set[int] = set()
        self.waits = [[0.0] * len(r) for r in routes]
        self.claims = Claims(zones, n)
        self.deadlocked = np.zeros(n, bool)
        self.cycles = 0
        self.leftover = 0
        self.heap: list[tuple[float, int, int]] = []

    def _bounds(self, route: np.ndarray) -> list[int]:
        """Leg indices where stretches start, and the route's length."""
        wait = self.wait_ok[route[:-1]]
        return [0, *(np.flatnonzero(wait) + 1).tolist(), len(route)]

    def _make_chains(self, i: int) -> list[_Stretch]:
        """The stretch from where aircraft i stands, and (``chain``) it driven on through
        each following waiting point: every one to the next one and the destination."""
        j = self.stretch_ix[i]
        ends = self.bounds[i][j + 1:] if self.chain else self.bounds[i][j + 1:j + 2]
        k0 = self.bounds[i][j]
        out = []
        for k1 in ends:
            final = k1 == len(self.routes[i])
            out.append(make_stretch(self.state_pieces, self.state_frac,
                                    self.routes[i][k0:k1].tolist(), self.dur[i][k0:k1],
                                    self.turn[i][k0:k1], k0, final,
                                    self.after[i] if final else None,
                                    self.before[i] if k0 == 0 else None, self.vacate[i]))
        return out

    def lead(self, i: int) -> float:
        """Seconds before its start at which aircraft i decides (its landing window)."""
        before = self.before[i]
        return 0.0 if before is None else float(before[1])

    def push(self, t: float, i: int) -> None:
        self.version[i] += 1
        heapq.heappush(self.heap, (t, i, self.version[i]))

    def run(self) -> None:
        for i, r in enumerate(self.routes):
            if len(r):  # an arrival decides at its landing window's start
                self.push(self.ready[i] - self.lead(i), i)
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
        assert st is not None
        self.stretch_ix[i] = self.bounds[i].index(st.k1)
        self.stretch[i] = None
        self.attempt(i, now)

    def attempt(self, i: int, now: float) -> None:
        chains = self.chains[i] or self._make_chains(i)
        self.chains[i] = chains
        self.stretch[i] = chains[0]
        self.holding.add(i)
        if self.book:  # the whole chain, from when it is free
            whole = self.claims.earliest(i, chains[-1], now)
            if whole < INF:
                self.commit(i, chains[-1], max(whole, now), now)
                return
        times = [self.claims.earliest(i, st, now) for st in chains]
        free = [k for k, t in enumerate(times) if t <= now]
        t = min(times)
        if free:
            self.commit(i, chains[free[-1]], now)  # as far as it is free
        elif t < INF and self.book:  # the longest of those free the soonest, from then
            self.commit(i, chains[max(k for k, tk in enumerate(times) if tk == t)], t, now)
        elif t < INF:
            self.stuck[i] = False
            self.push(t, i)
        else:
            self.stuck[i] = True
            self.find_cycles(i, now)

    def commit(self, i: int, st: _Stretch, go: float, now: float | None = None) -> None:
        """Aircraft i goes on ``st`` at ``go`` (booked at ``now`` when later)."""
        self.stretch[i], self.chains[i] = st, None
        self.holding.discard(i)
        self.stuck[i] = False
        self.waits[i][st.k0] = go + st.lead - (self.scheduled[i] if st.k0 == 0
                                               else self.ready[i])
        cut = self.claims.commit(i, st, go)
        self.status[i] = MOVING
        self.push(go + st.end, i)
        if cut is not None:
            self.wake(cut, go if now is None else now)

    def wake(self, pieces: np.ndarray, now: float) -> None:
        """Holding aircraft whose stretch touches ``pieces`` (sorted) check again now."""
        for h in sorted(self.holding):
            chains = self.chains[h]
            if chains is not None and _touches(pieces, chains[-1].pieces):  # the longest
                self.push(now, h)

    def blockers(self, h: int) -> set[int]:
        """Aircraft whose open-ended blocks lie on h's stretch (the shortest it may go on)."""
        st = self.stretch[h]
        return set() if st is None else self.claims.blockers(h, st.pieces)

    def find_cycles(self, i: int, now: float) -> None:
        """Remove the stuck aircraft on a cycle of waits reachable from i (see module doc)."""
        for group in wait_cycles(i, lambda h: [o for o in self.blockers(h)
                                               if self.status[o] == HOLD and self.stuck[o]]):
            self.cycles += 1
            for c in sorted(group):
                self.remove(c, now)

    def remove(self, i: int, now: float) -> None:
        self.holding.discard(i)
        self.status[i], self.stuck[i] = REMOVED, False
        self.deadlocked[i] = True
        self.version[i] += 1
        cut = self.claims.cut_open(i, now + EPS)
        if cut is not None:
            self.wake(cut, now)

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
                 after_arrival: Sequence[tuple[np.ndarray, float] | None] | None = None,
                 ops: RunwayOps | None = None, chain: bool = False,
                 book: bool = False) -> ReactiveResult:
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
    ops
        Runway use (:mod:`pipeline.traffic.operations`), which fills both hooks: the
        arrivals' landing windows (an arrival ignores those of its own runway only while
        it vacates it, :func:`~pipeline.traffic.operations.vacating_legs`) and the
        departures' take-off rolls. An arrival's start delay is a
        later landing known beforehand (its landing window moves with it). An arrival
        decides at the start of its landing window: its first stretch (or chain) is
        the window on its runway's pieces, then the legs from its exit, checked and
        committed together; while that is not free it is held in the air (it lands
        later, its window moved) and occupies nothing.
    chain
        Go on the longest free chain of stretches (see module doc), not one stretch.
    book
        Chained, and book the whole chain (to the destination) from the earliest time
        it is free, waiting where it stands until then (see module doc).

    Raises
    ------
    RoutingError
        An empty or broken route, a hook with non-finite times.
    """
    tic = time.perf_counter()
    noise = noise or model.sim.noise
    flown = [np.asarray(r, np.int64) for r in routes]
    n = len(flown)
    if any(len(r) == 0 for r in flown):
        raise RoutingError("fly_reactive needs a non-empty route per aircraft; drop the "
                           "aircraft that do not move.")
    if after_arrival is not None and len(after_arrival) != n:
        raise RoutingError(f"after_arrival has {len(after_arrival)} entries for {n} aircraft; "
                           "pass one (or None) per aircraft.")
    scheduled = np.asarray(scheduled_s, float).reshape(n)
    drawn = sample_noise(noise, model.graph.net.n_segments, sample, n)
    factors = drawn.leg_factors(flown)
    before_start = None
    if ops is not None:
        after_arrival = [ops.final_hold(i) for i in range(n)]
        before_start = [ops.start_hold(i) for i in range(n)]
        # an arrival's start delay is a later landing, known beforehand (its new ETA)
        ops = replace(ops, scheduled_s=scheduled + drawn.start_delay_s)
    flight = _Flight(zones, model, flown, scheduled, drawn.start_delay_s, factors,
                     after_arrival, chain, before_start, book)
    if fixed_blocks is not None:
        flight.claims.add_fixed(fixed_blocks)
    if ops is not None:
        add_landings(flight.claims, ops)
        flight.vacate = [ops.vacating(i, r) for i, r in enumerate(flown)]
    flight.run()
    legs = [flight.flown(i) for i in range(n)]
    traj = build_trajectories(model.graph, [r[:k] for r, k in zip(flown, legs, strict=True)],
                              scheduled, model.sim,
                              waits=[np.asarray(w[:k]) for w, k in zip(flight.waits, legs,
                                                                        strict=True)],
                              sample=np.full(n, sample),
                              origins=np.array([model.graph.tail[r[0]] for r in flown]),
                              speed_factors=[f[:k] for f, k in zip(factors, legs, strict=True)])
    return ReactiveResult(traj, flight.deadlocked, flight.cycles, drawn.start_delay_s,
                          time.perf_counter() - tic)

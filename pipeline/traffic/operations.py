"""Runway operations of traffic samples: who uses which runway, and when it is occupied.

Operational traffic (``simulate.pairs: operational``, the default) is half
departures and half arrivals (DESIGN §4, §8):

- a **departure** taxis from a stand or gate to the line-up entry of a
  departure runway (:func:`pipeline.runways.departure_entry`, the entry nearest
  the threshold); from reaching it, the runway is occupied for
  ``simulate.takeoff_s`` (line-up and take-off roll);
- an **arrival** starts at an exit of an arrival runway at its scheduled time
  (when it leaves the runway) and taxis to a stand or gate. Its runway is
  occupied from ``final_approach_s + landing_s`` before that (no line-up or
  crossing while it is on short final, then touchdown to vacating) until it
  leaves the exit. An arrival never waits on the runway: when a planner starts
  it later than scheduled (its gate delay), it is held in the air and lands
  that much later, its landing window moved with it (``arrival_holds`` in the
  planners' table).

The runways are ``simulate.departure_runways`` / ``arrival_runways`` (null:
segregated by length, the longest for departures, the next for arrivals, and
so on in pairs, each in the direction of the first designator of its ref; a
single runway takes both). Arrivals
on one runway are spaced at least ``landing_s`` apart in the draw (the
approach's sequencing: one aircraft on the runway at a time): an arrival's
landing window does not block the others of its runway while they *vacate*
it, up to and including their first leg with a zone piece clear of the runway
(:func:`vacating_legs`). Once clear, an arrival is like any other aircraft: a
later crossing of its own runway waits for the landings there.

*Occupied* means what the zone model means for an aircraft
(:mod:`pipeline.traffic.zone_search`): the zone pieces of the runway's
segments are occupied, so every piece within ``separation_m`` of the
centreline is blocked for the others. :class:`RunwayOps` gives the planners
these occupancies; :func:`runway_incursions` finds the aircraft that were
inside a blocked piece while a runway was occupied by another (the planners'
plans have none; the tests check it with an independent sampler).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import pandas as pd

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import ConfigError, GraphError, RoutingError
from pipeline.runways import (
    Designator,
    arrival_exits,
    departure_entry,
    designators,
    normalise,
    normalise_designator,
)

if TYPE_CHECKING:
    from pipeline.traffic.trajectory import Trajectories
    from pipeline.traffic.zones import ConflictZones

NONE, DEPARTURE, ARRIVAL = 0, 1, 2
T = TypeVar("T")
ROLE_NAMES = {NONE: "other", DEPARTURE: "departure", ARRIVAL: "arrival"}
EPS = 2e-3  # a landing window ends this far before its exit time (the arrival leaves then)


@dataclass(frozen=True)
class RunwaySetup:
    """The runways operational traffic uses at one graph.

    Attributes
    ----------
    names : tuple of str
        Designators; ``Traffic.runway`` indexes this tuple.
    refs : tuple of str
        The runway (normalised ref) of each designator.
    departure, arrival : tuple of int
        Indices of the departure and arrival designators.
    entry : dict int -> int
        Line-up node of each departure designator.
    exits : dict int -> int64 array
        Exit nodes of each arrival designator.
    """

    names: tuple[str, ...]
    refs: tuple[str, ...]
    departure: tuple[int, ...]
    arrival: tuple[int, ...]
    entry: dict[int, int]
    exits: dict[int, np.ndarray]


def runway_setup(graph: StateGraph, sim: SimulateConfig) -> RunwaySetup:
    """Resolve ``simulate.departure_runways`` / ``arrival_runways`` on a graph.

    Raises
    ------
    ConfigError
        A designator the graph does not have, or one no taxiway serves.
    GraphError
        The graph has no runway a departure can line up on or an arrival vacate.
    """
    found = designators(graph.net)
    if not found:
        raise GraphError("the graph has no runway with a designator ref; use "
                         "simulate.pairs=random or a graph with aeroway=runway refs.")
    defaults = dict(zip(("departure_runways", "arrival_runways"),
                        _default_designators(graph, found), strict=True))
    names: list[str] = []

    def pick(asked: list[str] | None, key: str) -> list[int]:
        keys = (defaults[key] if asked is None
                else [normalise_designator(str(a)) for a in asked])
        out = []
        for k in keys:
            if k not in found:
                raise ConfigError(f"simulate.{key}: runway {k!r} is not in the graph (it has "
                                  f"{', '.join(d.name for d in found.values())}); fix the list.")
            if k not in names:
                names.append(k)
            out.append(names.index(k))
        return out

    dep, arr = pick(sim.departure_runways, "departure_runways"), pick(
        sim.arrival_runways, "arrival_runways")
    entry, exits = {}, {}
    for i in dep:
        try:
            entry[i] = departure_entry(graph, found[names[i]])
        except RoutingError as exc:
            if sim.departure_runways is not None:
                raise ConfigError(f"simulate.departure_runways: {exc}") from None
    for i in arr:
        try:
            exits[i] = arrival_exits(graph, found[names[i]], sim.exit_min_m)
        except RoutingError as exc:
            if sim.arrival_runways is not None:
                raise ConfigError(f"simulate.arrival_runways: {exc}") from None
    if not entry or not exits:
        raise GraphError("no runway of the graph can be lined up on and vacated by a taxiway; "
                         "use simulate.pairs=random.")
    return RunwaySetup(tuple(names), tuple(found[n].ref for n in names),
                       tuple(i for i in dep if i in entry), tuple(i for i in arr if i in exits),
                       entry, exits)


def _default_designators(graph: StateGraph, found: dict[str, Designator]
                         ) -> tuple[list[str], list[str]]:
    """Segregated runways by length: the longest for departures, the next for arrivals,
    the third for departures, ... (an even number of runways is used; a single runway
    takes both), each in the direction of the first designator of its ref."""
    from pipeline.geo import haversine_m

    net = graph.net
    by_ref: dict[str, tuple[float, str]] = {}
    for d in found.values():
        key = normalise_designator(d.ref.split("/")[0])
        if key in found and d.ref not in by_ref:
            length = float(haversine_m(net.lat[d.threshold], net.lon[d.threshold],
                                       net.lat[d.far_end], net.lon[d.far_end]))
            by_ref[d.ref] = (length, key)
    ranked = [key for _, key in sorted(by_ref.values(), key=lambda x: (-x[0], x[1]))]
    if len(ranked) == 1:
        return ranked, ranked
    ranked = ranked[:2 * (len(ranked) // 2)]
    return ranked[0::2], ranked[1::2]


def space_arrivals(scheduled_s: np.ndarray, role: np.ndarray, runway: np.ndarray,
                   gap_s: float) -> np.ndarray:
    """Push arrivals later so that those on one runway are ``gap_s`` apart (per sample row).

    >>> space_arrivals(np.array([[0.0, 10.0, 5.0]]), np.array([[2, 2, 1]]),
    ...                np.array([[0, 0, 0]]), 50.0).tolist()
    [[0.0, 50.0, 5.0]]
    """
    out = np.array(scheduled_s, float, copy=True)
    for s in range(out.shape[0]):
        for r in np.unique(runway[s][role[s] == ARRIVAL]):
            idx = np.flatnonzero((role[s] == ARRIVAL) & (runway[s] == r))
            idx = idx[np.lexsort((idx, out[s, idx]))]
            t = -np.inf
            for i in idx:
                t = max(out[s, i], t + gap_s)
                out[s, i] = t
    return out


def runway_pieces(zones: ConflictZones, ref: str) -> np.ndarray:
    """Zone pieces of the segments of runway ``ref`` (normalised ref)."""
    seg = zones.graph.net.segments
    if "aeroway" not in seg or "ref" not in seg:
        return np.zeros(0, np.int64)
    mine = (seg["aeroway"].to_numpy() == "runway") & np.array(
        [isinstance(r, str) and normalise(r) == ref for r in seg["ref"]])
    ptr = zones.seg_piece_ptr
    parts = [np.arange(ptr[k], ptr[k + 1]) for k in np.flatnonzero(mine)]
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)


@dataclass(frozen=True)
class RunwayOps:
    """Runway use of one sample's aircraft (see the module doc).

    Attributes
    ----------
    role : int8 [N]
        ``NONE``, ``DEPARTURE`` or ``ARRIVAL``.
    runway : int64 [N]
        Designator index (:class:`RunwaySetup`), -1 for none.
    scheduled_s : float64 [N]
    refs : tuple of str
        The runway (ref) of each designator index.
    pieces : dict int -> int64 array
        Zone pieces of each used designator's runway.
    sim : SimulateConfig
    clear : dict int -> bool array
        Per used designator, per state: whether it has a zone piece clear of the
        runway (not within ``separation_m`` of its pieces; :func:`vacating_legs`).
    """

    role: np.ndarray
    runway: np.ndarray
    scheduled_s: np.ndarray
    refs: tuple[str, ...]
    pieces: dict[int, np.ndarray]
    sim: SimulateConfig
    clear: dict[int, np.ndarray]

    @classmethod
    def of(cls, zones: ConflictZones, role: np.ndarray | None, runway: np.ndarray | None,
           refs: tuple[str, ...], scheduled_s: np.ndarray, sim: SimulateConfig
           ) -> RunwayOps | None:
        """The ops of one sample; None when no aircraft uses a runway."""
        if role is None or runway is None or not (np.asarray(role) != NONE).any():
            return None
        used = np.unique(np.asarray(runway)[np.asarray(role) != NONE])
        pieces = {int(r): _cached_pieces(zones, refs[int(r)]) for r in used}
        clear = {int(r): _cached_pieces(zones, refs[int(r)], clear=True) for r in used}
        return cls(np.asarray(role, np.int8), np.asarray(runway, np.int64),
                   np.asarray(scheduled_s, float), tuple(refs), pieces, sim, clear)

    @property
    def window_s(self) -> float:
        """Length of a landing window: short final, then touchdown to vacating."""
        return self.sim.final_approach_s + self.sim.landing_s

    def ref_of(self, i: int) -> str | None:
        """The runway aircraft ``i`` uses, None for none."""
        return self.refs[int(self.runway[i])] if self.role[i] != NONE else None

    def vacating(self, i: int, states: Sequence[int] | np.ndarray) -> int:
        """How many of ``states`` (arrival ``i``'s legs from its exit on) vacate its
        runway (:func:`vacating_legs`); 0 for a departure or an aircraft without one."""
        if self.role[i] != ARRIVAL:
            return 0
        return vacating_legs(self.clear[int(self.runway[i])], states)

    def clears(self, i: int, states: Sequence[int] | np.ndarray) -> bool:
        """Whether arrival ``i`` has vacated its runway once it drove ``states``
        (one has a zone piece clear of it); True for the other aircraft."""
        if self.role[i] != ARRIVAL:
            return True
        return bool(self.clear[int(self.runway[i])][np.asarray(states, np.int64)].any())

    def vacated(self, i: int, table: T) -> tuple[T, np.ndarray] | None:
        """An arrival's ``(table, clear)``: where a planner plans its legs once it
        vacated its runway (``table``: every landing window reserved) and its
        runway's :attr:`clear`; None for the other aircraft."""
        if self.role[i] != ARRIVAL:
            return None
        return table, self.clear[int(self.runway[i])]

    def table_key(self, i: int) -> str | None:
        """The reservation table aircraft ``i`` is planned in: an arrival's runway, else None."""
        return self.ref_of(i) if self.role[i] == ARRIVAL else None

    def table_keys(self) -> list[str | None]:
        """None (every landing window reserved) and each arrival runway."""
        return [None, *sorted({self.refs[int(r)] for r in self.runway[self.role == ARRIVAL]})]

    def landing_windows(self, exclude_ref: str | None = None, only_ref: str | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupancy (piece, start, end) of every arrival's runway before it leaves its exit.

        ``exclude_ref``: leave out the arrivals on that runway (an arrival there is
        planned against the others only); ``only_ref``: only those.
        """
        arrivals = [int(i) for i in np.flatnonzero(self.role == ARRIVAL)
                    if (exclude_ref is None or self.ref_of(int(i)) != exclude_ref)
                    and (only_ref is None or self.ref_of(int(i)) == only_ref)]
        return self._occupy([(int(i), self.scheduled_s[i] - self.window_s,
                              self.scheduled_s[i] - EPS) for i in arrivals])

    def after_plan(self, i: int, start_s: float, arrival_s: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What aircraft ``i`` occupies on its runway beyond its taxi legs, once planned.

        A departure: from reaching the entry for ``takeoff_s``. An arrival the plan
        starts later than scheduled (it lands later: held in the air, never on the
        runway): its landing window moved to the planned start.
        """
        role = int(self.role[i])
        if role == DEPARTURE and np.isfinite(arrival_s):
            return self._occupy([(i, arrival_s, arrival_s + self.sim.takeoff_s)])
        if role == ARRIVAL and self.held_s(i, start_s) > 0:
            return self._occupy([(i, start_s - self.window_s, start_s - EPS)])
        return self._occupy([])

    def final_hold(self, i: int) -> tuple[np.ndarray, float] | None:
        """A departure's runway pieces and take-off seconds (what it occupies on arrival)."""
        if self.role[i] != DEPARTURE:
            return None
        return self.pieces[int(self.runway[i])], self.sim.takeoff_s

    def start_hold(self, i: int) -> tuple[np.ndarray, float] | None:
        """An arrival's runway pieces and landing window length (what a later start needs)."""
        if self.role[i] != ARRIVAL:
            return None
        return self.pieces[int(self.runway[i])], self.window_s

    def held_s(self, i: int, start_s: float) -> float:
        """Seconds arrival ``i`` lands later than scheduled (0 for the others)."""
        if self.role[i] != ARRIVAL or not np.isfinite(start_s):
            return 0.0
        late = float(start_s) - float(self.scheduled_s[i])
        return late if late > 1e-6 else 0.0

    def arrival_holds_s(self, start_s: np.ndarray) -> np.ndarray:
        """Per aircraft, :meth:`held_s` (seconds each arrival was held in the air)."""
        return np.array([self.held_s(i, float(t)) for i, t in enumerate(start_s)])

    def arrivals_first(self, order: np.ndarray) -> np.ndarray:
        """``order`` with the arrivals moved ahead (stable): landing traffic has priority."""
        order = np.asarray(order, np.int64)
        return order[np.argsort(self.role[order] != ARRIVAL, kind="stable")]

    def uses(self, start_s: np.ndarray, arrival_s: np.ndarray,
             reached: np.ndarray | None = None) -> pd.DataFrame:
        """The take-off rolls and landing windows of the sample:
        ``aircraft, runway, kind, lo_s, hi_s``.

        A landing window ends when the arrival leaves its exit: at its scheduled
        start, later when it was held in the air (:meth:`held_s`); an arrival that never
        left it (removed from a wait cycle while held in the air) does not land. A
        departure takes off on arriving, if it ``reached`` its line-up entry (default:
        every one; one removed or cut short on the way never lines up).
        """
        rows = []
        for i in np.flatnonzero(self.role != NONE).tolist():
            if self.role[i] == DEPARTURE:
                if np.isfinite(arrival_s[i]) and (reached is None or reached[i]):
                    rows.append((i, int(self.runway[i]), "take_off", float(arrival_s[i]),
                                 float(arrival_s[i] + self.sim.takeoff_s)))
            elif np.isfinite(start_s[i]):  # one removed before it left its exit never landed
                end = float(self.scheduled_s[i]) + self.held_s(i, float(start_s[i]))
                rows.append((i, int(self.runway[i]), "landing", end - self.window_s, end - EPS))
        return pd.DataFrame(rows, columns=["aircraft", "runway", "kind", "lo_s", "hi_s"])

    def _occupy(self, spans: list[tuple[int, float, float]]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not spans:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        pieces = [self.pieces[int(self.runway[i])] for i, _, _ in spans]
        fan = np.array([len(p) for p in pieces])
        return (np.concatenate(pieces), np.repeat([lo for _, lo, _ in spans], fan).astype(float),
                np.repeat([hi for _, _, hi in spans], fan).astype(float))


def vacating_legs(clear: np.ndarray, states: Sequence[int] | np.ndarray) -> int:
    """How many of an arrival's legs ``states``, from its exit on, vacate its runway:
    up to and including the first with a zone piece clear of it (``clear``, per
    state: :attr:`RunwayOps.clear`); all of them while none is. Meanwhile the landing
    windows of its runway's arrivals do not block it, nor its theirs (the one rule of
    the planners, the reactive layer, the shield and :func:`runway_incursions`).

    >>> vacating_legs(np.array([False, False, True, False]), [1, 0, 2, 3])
    3
    >>> vacating_legs(np.array([False, True]), [0, 0])
    2
    """
    hit = np.flatnonzero(clear[np.asarray(states, np.int64)])
    return int(hit[0]) + 1 if len(hit) else len(states)


def _clear_states(zones: ConflictZones, pieces: np.ndarray) -> np.ndarray:
    """Per state, whether one of its zone pieces is clear of ``pieces`` (a runway's):
    not within ``separation_m`` of any of them (the zones' closeness)."""
    from pipeline.traffic.zone_search import fan_out

    pieces = np.asarray(pieces, np.int64)
    near = np.zeros(zones.n_pieces, bool)
    near[fan_out(zones, pieces, np.zeros(len(pieces)), np.zeros(len(pieces)))[0]] = True
    ptr = np.asarray(zones.seg_piece_ptr, np.int64)
    counts = np.diff(ptr)
    clear_seg = np.zeros(len(counts), bool)
    has = counts > 0
    clear_seg[has] = np.logical_or.reduceat(~near, ptr[:-1][has])
    return np.repeat(clear_seg, 2)


_PIECES: dict[tuple[int, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _cached_pieces(zones: ConflictZones, ref: str, clear: bool = False) -> np.ndarray:
    """:func:`runway_pieces`, kept per zones object (the same array each time, so that
    reservation tables can cache windows by it); ``clear``: its :func:`_clear_states`."""
    key = (id(zones.seg_piece_ptr), ref)
    hit = _PIECES.get(key)
    if hit is None or hit[0] is not zones.seg_piece_ptr:  # an id reused after GC misses
        if len(_PIECES) > 64:
            _PIECES.clear()
        pieces = runway_pieces(zones, ref)
        hit = _PIECES[key] = (zones.seg_piece_ptr, pieces, _clear_states(zones, pieces))
    return hit[2] if clear else hit[1]


def runway_incursions(zones: ConflictZones, traj: Trajectories, ops: RunwayOps | None,
                      destination: np.ndarray | None = None) -> pd.DataFrame:
    """Aircraft inside a piece blocked by another's runway occupancy, meanwhile.

    One row per (runway user, intruder, occupancy): ``a`` (the user), ``b``,
    ``runway`` (its ref), ``kind`` (``take_off`` / ``landing``), ``start_s, end_s``
    (the overlap). An arrival vacating its runway does not intrude on the landing
    windows of the others there (the approach spaces them; :func:`vacating_legs`).
    ``traj`` is one sample's trajectories; ``destination``: the planned ones, so
    that a departure whose trajectory ends elsewhere (removed from a deadlock, cut
    short) does not take off.
    """
    from pipeline.traffic.zone_search import ZoneTable, fan_out

    cols = ["a", "b", "runway", "kind", "start_s", "end_s"]
    if ops is None:
        return pd.DataFrame(columns=cols)
    reached = None if destination is None else traj.destination == np.asarray(destination)
    uses = ops.uses(traj.start_s, traj.arrival_s, reached)
    if uses.empty:
        return pd.DataFrame(columns=cols)
    leg, piece, t0, t1 = ZoneTable(zones).occupancy_rows(traj)
    aircraft = traj.leg_aircraft[leg]
    found = []
    for r, group in uses.groupby("runway"):
        ref = ops.refs[int(r)]
        near = ops.pieces[int(r)]
        blocked = np.zeros(zones.n_pieces, bool)
        blocked[fan_out(zones, near, np.zeros(len(near)), np.zeros(len(near)))[0]] = True
        hit = blocked[piece]
        occ = pd.DataFrame({"b": aircraft[hit], "t0": t0[hit], "t1": t1[hit]})
        # the legs of this runway's arrivals while they vacate it (vacating_legs)
        vacate = np.zeros(len(traj.state), bool)
        for k in [k for k in np.flatnonzero(ops.role == ARRIVAL).tolist()
                  if ops.ref_of(k) == ref]:
            first = int(traj.first_leg[k])
            legs = slice(first, first + int(traj.n_legs[k]))
            vacate[first:first + ops.vacating(k, traj.state[legs])] = True
        occ["vacating"] = vacate[leg[hit]]
        for u in group.itertuples(index=False):
            o = occ[(occ["t1"] > u.lo_s) & (occ["t0"] < u.hi_s) & (occ["b"] != u.aircraft)]
            if u.kind == "landing":
                o = o[~o["vacating"].to_numpy(bool)]
            for b, part in o.groupby("b"):
                found.append((int(u.aircraft), int(b), ref, u.kind,
                              max(float(part["t0"].min()), u.lo_s),
                              min(float(part["t1"].max()), u.hi_s)))
    return pd.DataFrame(found, columns=cols)

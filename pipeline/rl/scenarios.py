"""Precomputed tables of the taxi environment and the departure/destination pairs.

States
------
Each airport contributes its :class:`~pipeline.cost_model.StateGraph` states
(directed segments, local index ``0 .. 2S-1``) plus one virtual *departure
state* per node (local index ``2S + node``): the aircraft at its departure node
with no incoming segment. A departure state's slots are
:func:`pipeline.rl.slots.departure_candidates` (theta = 0). A node whose departures
do not fit in ``n_max`` slots (``fits`` False, e.g. a degree-6 node with
``n_max=5``) is never used as a departure (it is counted in the log).
Several airports are concatenated with state and node offsets, so one
integer table ``slots [n_states_total, n_max]`` (next global state, -1 empty)
and one ``slot_cost`` (seconds, inf = reverse / forbidden turn / empty) serve
a multi-airport run.

Destinations and pairs
----------------------
Cost-to-go rows are kept only for a destination pool: up to
``env.destinations_per_airport`` nodes per airport drawn from the seed (all of
them when the airport is smaller). Any node that can be arrived at is a
possible destination and any node whose departure fits ``n_max`` a possible
departure (junctions, dead ends, stands, holding positions alike: taxiing from
a stand to a holding point is the real use). Training draws from a pair pool of
``env.departures_per_destination`` departures per destination (reachable,
departure != destination); held-back evaluation pairs come from another seed
stream and avoid the training pool.

``hops`` is the optimal number of moves from each state to each destination
(following the arg-min slot, the first one on exact ties), so
``SP_nodes = hops(departure state) + 1`` is the optimal route's node count.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from pipeline.cost_model import StateGraph
from pipeline.errors import GraphError, TrainingError
from pipeline.rl.slots import (
    arrival_ok,
    candidates,
    departure_candidates,
    departures_fit,
    slot_drive_s,
)

log = logging.getLogger(__name__)

CtgFn = Callable[[StateGraph, np.ndarray], np.ndarray]
_CHUNK = 32


@dataclass(frozen=True)
class AirportTables:
    """Where one airport sits in the concatenated tables."""

    label: str
    graph: StateGraph
    state_offset: int
    node_offset: int
    n_states: int          # 2S + N (segment states, then departure states)
    destinations: np.ndarray  # dense node indices of this airport's destination rows
    dest_offset: int       # first destination row of this airport
    departure_ok: np.ndarray  # bool [N]: departures fit n_max and exist

    @property
    def n_segment_states(self) -> int:
        return self.graph.n_states

    def departure_state(self, node: np.ndarray | int) -> np.ndarray:
        """Global index of the departure state of dense node indices."""
        return self.state_offset + self.graph.n_states + np.asarray(node, np.int64)


@dataclass
class TaxiTables:
    """Every table the batched env reads, as torch tensors (see the module docstring).

    Attributes
    ----------
    slots : int64 [T, n_max]
        Next global state per slot, -1 for an empty slot.
    slot_cost : float32 [T, n_max]
        Transition cost (s); inf for the reverse segment, a forbidden turn, an empty slot.
    slot_cost64 : numpy float64 [T, n_max]
        The same in float64 (route costs of rollouts, exactly as the cost model prices them).
    slot_drive_s : float64 [T, n_max]
        Seconds of driving of each slot's move (the episode clock; 0 for an empty slot).
    head_node : int64 [T]
        Global node index where each state stands.
    ctg, hops : float32 / int32 [sum_k D_k * T_k]
        Flat cost-to-go (inf unreachable) and optimal move count (-1 unreachable);
        destination row ``d`` of airport ``k`` starts at ``dest_base[d]`` and is indexed by
        the state's local index (``state - dest_state_offset[d]``).
    dest_node : int64 [D]; dest_base, dest_state_offset : int64 [D]
    pair_state, pair_dest, pair_sp_nodes : int64 [P]
        The training pool: departure state, destination row, optimal node count.
    """

    n_max: int
    slots: torch.Tensor
    slot_cost: torch.Tensor
    head_node: torch.Tensor
    ctg: torch.Tensor
    hops: torch.Tensor
    dest_node: torch.Tensor
    dest_base: torch.Tensor
    dest_state_offset: torch.Tensor
    pair_state: torch.Tensor
    pair_dest: torch.Tensor
    pair_sp_nodes: torch.Tensor
    airports: list[AirportTables] = field(default_factory=list)
    obs_power: float = 1.0
    slot_cost64: np.ndarray | None = None
    slot_drive_s: torch.Tensor | None = None

    @property
    def slot_cost64_t(self) -> torch.Tensor:
        """``slot_cost64`` as a torch tensor (no copy; float32 costs when it is missing)."""
        if self.slot_cost64 is None:
            return self.slot_cost.double()
        return torch.from_numpy(self.slot_cost64)

    @property
    def n_states(self) -> int:
        return int(self.slots.shape[0])

    @property
    def n_destinations(self) -> int:
        return int(self.dest_node.shape[0])

    @property
    def n_pairs(self) -> int:
        return int(self.pair_state.shape[0])

    def flat_index(self, dest: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Index into ``ctg``/``hops`` of (destination row, global state); broadcasts."""
        return self.dest_base[dest] + (state - self.dest_state_offset[dest])

    def sp_nodes(self, dest: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Node count of the optimal route from ``state`` to destination row ``dest``."""
        if self.hops.numel() == 0 and self.ctg.numel() > 0:  # built with hops=False
            return torch.as_tensor(walk_hops(self, np.asarray(dest), np.asarray(state)),
                                   dtype=torch.int64) + 1
        return self.hops[self.flat_index(dest, state)].to(torch.int64) + 1

    def with_pairs(self, states: np.ndarray | torch.Tensor, dests: np.ndarray | torch.Tensor
                   ) -> TaxiTables:
        """A copy whose training pool is the given (departure state, destination row) pairs."""
        states = torch.as_tensor(np.asarray(states), dtype=torch.int64)
        dests = torch.as_tensor(np.asarray(dests), dtype=torch.int64)
        return dataclasses.replace(self, pair_state=states, pair_dest=dests,
                                   pair_sp_nodes=self.sp_nodes(dests, states))


def build_tables(graphs: Sequence[tuple[str, StateGraph]], n_max: int, *,
                 destinations_per_airport: int = 512, departures_per_destination: int = 64,
                 seed: int = 0, destinations: Sequence[np.ndarray] | None = None,
                 ctg_fn: CtgFn | None = None, obs_power: float = 1.0,
                 hops: bool = True, departures: Sequence[np.ndarray] | None = None
                 ) -> TaxiTables:
    """Precompute slots, cost-to-go, hops and the training pair pool for some airports.

    Parameters
    ----------
    graphs
        ``(label, StateGraph)`` per airport.
    n_max
        Slots per step; a state with more allowed transitions raises GraphError.
    destinations
        Dense node indices of the destinations per airport (overrides the seeded draw).
    departures_per_destination
        Size of the training pool per destination (0: no pool, for evaluation only).
    ctg_fn
        ``(graph, destinations) -> [D, 2S]`` cost-to-go; default
        :func:`pipeline.router.cost_to_go_table`.
    obs_power
        Observation sharpening exponent (see :func:`pipeline.rl.env.observe`).
    hops
        Also count the optimal moves of every (destination, state) (``TaxiTables.hops``, the
        step limits of sampled pairs); ``False`` for a caller that knows its pairs'
        optimal routes (validation): the tables then hold no hops and no training pool.
    departures
        With ``hops=False``: per airport, ``[P, 2]`` (destination row, departure node) of
        the only episodes the caller will start (validation's scenarios). The cost-to-go
        of the departure states is then computed for those pairs only (the same values)
        and left inf for every other (destination, departure state): the full rows
        (a min over the slots of every node, for every destination) are what the hop
        counts and the training pool need.

    Raises
    ------
    GraphError
        ``n_max`` is too small for a node of a graph.
    TrainingError
        A graph has no reachable departure/destination pair.
    """
    rng = np.random.default_rng(seed)
    ctg_fn = ctg_fn or _router_ctg
    if departures is not None and hops:
        raise ValueError("build_tables(departures=...) needs hops=False.")
    parts, airports = [], []
    state_off = node_off = dest_off = flat_off = 0
    for k, (label, graph) in enumerate(graphs):
        part = _airport_part(label, graph, n_max, rng, destinations_per_airport,
                             None if destinations is None else np.asarray(destinations[k]),
                             departures_per_destination if hops else 0, ctg_fn, hops,
                             None if departures is None else np.asarray(departures[k], np.int64))
        part["offsets"] = (state_off, node_off, dest_off, flat_off)
        airports.append(AirportTables(label, graph, state_off, node_off, part["n_states"],
                                      part["dest"], dest_off, part["departure_ok"]))
        parts.append(part)
        state_off += part["n_states"]
        node_off += graph.net.n_nodes
        dest_off += len(part["dest"])
        flat_off += part["ctg"].size
    tables = _concat(parts, airports, n_max)
    tables.obs_power = float(obs_power)
    return tables


def _router_ctg(graph: StateGraph, destinations: np.ndarray) -> np.ndarray:
    from pipeline.router import cost_to_go_table

    return np.asarray(cost_to_go_table(graph, destinations), np.float32)


def _airport_part(label: str, graph: StateGraph, n_max: int, rng: np.random.Generator,
                  n_dest: int, destinations: np.ndarray | None, per_dest: int,
                  ctg_fn: CtgFn, with_hops: bool = True,
                  only: np.ndarray | None = None) -> dict:
    try:
        seg_slots, seg_cost = candidates(graph, n_max)
    except GraphError as exc:
        raise GraphError(f"{label}: {exc}") from None
    dep_slots, dep_cost, fits = departure_candidates(graph, n_max)
    n_seg, n_nodes = graph.n_states, graph.net.n_nodes
    departure_ok = departures_fit(dep_slots, fits)  # departure_ok(graph, n_max), computed once
    if (~fits).any():
        log.info("%s: %d nodes have more than n_max=%d departures and are not used as "
                 "departures", label, int((~fits).sum()), n_max)
    dep_slots = np.where(fits[:, None], dep_slots, -1)
    dep_cost = np.where(fits[:, None], dep_cost, np.inf)
    slots = np.concatenate([seg_slots, dep_slots])           # local next states
    cost = np.concatenate([seg_cost, dep_cost])
    drive = np.concatenate([slot_drive_s(graph, seg_slots, np.arange(n_seg)),
                            slot_drive_s(graph, dep_slots)])
    head = np.concatenate([graph.head, np.arange(n_nodes)])
    arrivable = arrival_ok(graph)
    if destinations is None:
        pool = np.flatnonzero(arrivable)
        if len(pool) > n_dest:
            pool = np.sort(rng.choice(pool, n_dest, replace=False))
        destinations = pool
    if len(destinations) == 0:
        raise TrainingError(f"{label}: the graph has no node that can be reached; check the "
                            "annotate-segments artifact (one-way flags, segments).")
    ctg_seg = np.asarray(ctg_fn(graph, destinations), np.float32)
    ctg = np.empty((len(destinations), n_seg + n_nodes), np.float32)
    ctg[:, :n_seg] = ctg_seg
    hops = np.empty(ctg.shape if with_hops else (len(destinations), 0), np.int32)
    if only is not None:  # the departure states of the caller's pairs only
        ctg[:, n_seg:] = np.inf
        row, node = only.reshape(-1, 2).T
        ctg[row, n_seg + node] = pair_slot_min(dep_slots[node], dep_cost[node], ctg_seg, row)
    for lo in range(0, len(destinations) if only is None else 0, _CHUNK):
        hi = min(lo + _CHUNK, len(destinations))
        ctg[lo:hi, n_seg:] = slot_min(dep_slots, dep_cost, ctg_seg[lo:hi])
        if with_hops:
            hops[lo:hi] = _hops(slots, cost, ctg[lo:hi], head, destinations[lo:hi])
    pairs = _pair_pool(rng, ctg[:, n_seg:], departure_ok, destinations, per_dest)
    if per_dest > 0 and len(pairs) == 0:
        raise TrainingError(f"{label}: no reachable departure/destination pair (among "
                            f"{int(departure_ok.sum())} departures and {len(destinations)} "
                            "destinations); check the graph or raise env.n_max.")
    log.info("%s: tables for %d states, %d destinations, %d training pairs", label,
             len(slots), len(destinations), len(pairs))
    return {"slots": slots, "cost": cost, "drive": drive, "head": head, "ctg": ctg, "hops": hops,
            "dest": np.asarray(destinations, np.int64), "pairs": pairs,
            "n_states": len(slots), "departure_ok": departure_ok}


def _slot_best(slots: np.ndarray, cost: np.ndarray, ctg: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Min over slots of cost + ctg(next) per destination row, and the arg-min slot."""
    nxt = ctg[:, np.where(slots >= 0, slots, 0)]                # [d, rows, n_max]
    total = np.where(slots >= 0, cost + nxt, np.inf)
    arg = total.argmin(axis=2)
    return np.take_along_axis(total, arg[..., None], 2)[..., 0], arg


def slot_min(slots: np.ndarray, cost: np.ndarray, ctg: np.ndarray) -> np.ndarray:
    """The first array of :func:`_slot_best` (the min over slots), without the arg-min."""
    nxt = ctg[:, np.where(slots >= 0, slots, 0)]                # [d, rows, n_max]
    return np.where(slots >= 0, cost + nxt, np.inf).min(axis=2)


def pair_slot_min(slots: np.ndarray, cost: np.ndarray, ctg: np.ndarray, rows: np.ndarray
                  ) -> np.ndarray:
    """:func:`slot_min` of slot row ``p`` against its own cost-to-go row ``ctg[rows[p]]`` only.

    ``slots``/``cost`` ``[P, n_max]``, ``ctg`` ``[D, T]``: the value ``slot_min`` gives at
    ``[rows[p], p]``, computed the same way (float64 cost + cost-to-go, min over slots).
    """
    nxt = ctg[np.asarray(rows)[:, None], np.where(slots >= 0, slots, 0)]  # [P, n_max]
    return np.where(slots >= 0, cost + nxt, np.inf).min(axis=1)


def _hops(slots: np.ndarray, cost: np.ndarray, ctg: np.ndarray, head: np.ndarray,
          destinations: np.ndarray) -> np.ndarray:
    """Optimal move counts to each destination by pointer doubling over the arg-min slot."""
    n = slots.shape[0]
    best, arg = _slot_best(slots, cost, ctg)
    at_dest = head[None, :] == destinations[:, None]
    reach = np.isfinite(ctg)
    stop = at_dest | ~reach | ~np.isfinite(best)
    rows = np.arange(n)[None, :]
    jump = np.where(stop, rows, slots[np.arange(n)[None, :], arg])
    dist = np.where(stop, 0, 1).astype(np.int64)
    for _ in range(int(np.ceil(np.log2(max(n, 2)))) + 1):
        dist = dist + np.take_along_axis(dist, jump, 1)
        jump = np.take_along_axis(jump, jump, 1)
    return np.where(reach, np.minimum(dist, 2**31 - 1), -1).astype(np.int32)


def walk_hops(tables: TaxiTables, dest: np.ndarray, state: np.ndarray) -> np.ndarray:
    """``tables.hops`` at (destination row, global state) pairs, without the full table.

    Follows the same arg-min slot (float64 slot cost + float32 cost-to-go, first
    minimum) from each state until it stands at its destination or at a state
    without a finite move, counting the moves (capped like :func:`_hops`'s
    pointer doubling); -1 where the state cannot reach the destination.
    """
    dest, cur = np.asarray(dest, np.int64).ravel(), np.asarray(state, np.int64).ravel()
    slots, ctg = tables.slots.numpy(), tables.ctg.numpy()
    cost = tables.slot_cost64_t.numpy()
    head, dest_node = tables.head_node.numpy(), tables.dest_node.numpy()
    base = tables.dest_base.numpy()[dest] - tables.dest_state_offset.numpy()[dest]
    reach = np.isfinite(ctg[base + cur])
    count = np.zeros(len(cur), np.int64)
    live = reach.copy()
    cap = 2 ** (int(np.ceil(np.log2(max(len(slots), 2)))) + 1)
    for _ in range(cap):
        idx = np.flatnonzero(live)
        if len(idx) == 0:
            break
        at, b = cur[idx], base[idx]
        sl = slots[at]
        nxt = ctg[b[:, None] + np.where(sl >= 0, sl, 0)]
        total = np.where(sl >= 0, cost[at] + nxt, np.inf)
        arg = total.argmin(axis=1)
        best = total[np.arange(len(idx)), arg]
        stop = ((head[at] == dest_node[dest[idx]]) | ~np.isfinite(ctg[b + at])
                | ~np.isfinite(best))
        count[idx[~stop]] += 1
        live[idx[stop]] = False
        cur[idx[~stop]] = sl[np.arange(len(idx)), arg][~stop]
    return np.where(reach, np.minimum(count, 2**31 - 1), -1)


def _pair_pool(rng: np.random.Generator, dep_ctg: np.ndarray, departure_ok: np.ndarray,
               destinations: np.ndarray, per_dest: int) -> np.ndarray:
    """``[P, 2]`` (destination row, departure node) drawn per destination."""
    if per_dest <= 0:
        return np.zeros((0, 2), np.int64)
    rows = []
    for d, node in enumerate(destinations):
        ok = np.flatnonzero(departure_ok & np.isfinite(dep_ctg[d]))
        ok = ok[ok != node]
        if len(ok):
            pick = rng.choice(ok, min(per_dest, len(ok)), replace=False)
            rows.append(np.stack([np.full(len(pick), d), pick], 1))
    return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), np.int64)


def _concat(parts: list[dict], airports: list[AirportTables], n_max: int) -> TaxiTables:
    slots, cost, drive, head, pair_state, pair_dest, pair_sp = [], [], [], [], [], [], []
    dest_node, dest_base, dest_soff = [], [], []
    for part, ap in zip(parts, airports, strict=True):
        s_off, n_off, d_off, f_off = part["offsets"]
        slots.append(np.where(part["slots"] >= 0, part["slots"] + s_off, -1))
        cost.append(part["cost"])
        drive.append(part["drive"])
        head.append(part["head"] + n_off)
        n_t = part["n_states"]
        dest_node.append(part["dest"] + n_off)
        dest_base.append(f_off + n_t * np.arange(len(part["dest"])))
        dest_soff.append(np.full(len(part["dest"]), s_off))
        d, dep = part["pairs"][:, 0], part["pairs"][:, 1]
        local = ap.n_segment_states + dep
        pair_state.append(s_off + local)
        pair_dest.append(d_off + d)
        pair_sp.append(part["hops"][d, local].astype(np.int64) + 1)
    cat = np.concatenate
    t = torch.as_tensor
    return TaxiTables(
        n_max=n_max, slots=t(cat(slots)), slot_cost=t(cat(cost).astype(np.float32)),
        slot_cost64=cat(cost), slot_drive_s=t(cat(drive)), head_node=t(cat(head)),
        ctg=t(cat([p["ctg"].ravel() for p in parts])),
        hops=t(cat([p["hops"].ravel() for p in parts])),
        dest_node=t(cat(dest_node)), dest_base=t(cat(dest_base)),
        dest_state_offset=t(cat(dest_soff)), pair_state=t(cat(pair_state)),
        pair_dest=t(cat(pair_dest)), pair_sp_nodes=t(cat(pair_sp)), airports=airports)


def eval_pairs(tables: TaxiTables, n_pairs: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Held-back evaluation scenarios: ``(departure states, destination rows)``.

    Drawn from a separate seed stream among reachable pairs of the destination pool,
    avoiding the training pool (pairs may repeat when the graph is tiny); split evenly
    over the airports.
    """
    rng = np.random.default_rng(seed)
    train = set(zip(tables.pair_state.tolist(), tables.pair_dest.tolist(), strict=True))
    hops = tables.hops.numpy()
    base = tables.dest_base.numpy()
    states, dests = [], []
    for ap, need in zip(tables.airports, _split(n_pairs, len(tables.airports)), strict=True):
        nodes = np.flatnonzero(ap.departure_ok)
        rows = ap.dest_offset + np.arange(len(ap.destinations))
        got: list[tuple[int, int]] = []
        for _ in range(20):
            if len(got) >= need or len(nodes) == 0:
                break
            node = rng.choice(nodes, 8 * need)
            d = rng.choice(rows, 8 * need)
            state = ap.departure_state(node)
            ok = ((node != ap.destinations[d - ap.dest_offset])
                  & (hops[base[d] + state - ap.state_offset] > 0))
            fresh = [(int(s), int(r)) for s, r in zip(state[ok], d[ok], strict=True)
                     if (int(s), int(r)) not in train]
            got += fresh or [(int(s), int(r)) for s, r in zip(state[ok], d[ok], strict=True)]
        states += [s for s, _ in got[:need]]
        dests += [r for _, r in got[:need]]
    if not states:
        raise TrainingError("no reachable held-back evaluation pair; use a larger graph.")
    return np.array(states, np.int64), np.array(dests, np.int64)


def _split(total: int, parts: int) -> list[int]:
    return [len(x) for x in np.array_split(np.arange(total), parts)]

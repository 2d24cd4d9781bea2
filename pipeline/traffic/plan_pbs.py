"""Priority-based search (PBS, Ma et al. 2019) on the zone model: a coordinated planner.

Instead of fixing one priority order up front, PBS searches over partial
priority relations. A node of the high-level search holds a priority DAG
(``i`` before ``j``: ``j`` plans around ``i``), a plan per aircraft and its
cost (total delay). The root has no priorities: everyone flies free flow.
At each node, the exact detector (:func:`~pipeline.traffic.separation.detect_encounters`)
finds the encounters of the plans; the first one ``(a, b)`` branches into
``a`` before ``b`` and ``b`` before ``a``. In a child the lower aircraft is
replanned (:func:`~pipeline.traffic.zone_search.plan_one`) around every
aircraft above it, then, in topological order, every aircraft below it whose
plan now meets one above it. The search goes depth first, the cheaper child
first, and stops at the first node without encounters, so its result has
zero encounters by the detector. It is neither complete nor optimal (as PBS);
past ``zones.pbs_time_limit_s`` it returns ``None`` (the caller falls back to
a prioritised plan).

For small and medium instances: each replanning rebuilds the reservation
table of the aircraft above. With runway use (``ops``,
:mod:`pipeline.traffic.operations`), each table also holds the landing
windows (but those of the aircraft's own arrival runway) and the take-off
rolls of the aircraft above, and a runway incursion
(:func:`~pipeline.traffic.operations.runway_incursions`) branches like an
encounter.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.config import ZonesConfig
from pipeline.errors import RoutingError
from pipeline.traffic.operations import RunwayOps, runway_incursions
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import (
    PlanResult,
    TimeModel,
    ZonePlan,
    ZoneTable,
    delays_s,
    free_flow_s,
    join_blocks,
    plan_one,
)
from pipeline.traffic.zones import ConflictZones


@dataclass
class _Node:
    above: dict[int, set[int]]  # aircraft -> aircraft directly above it
    plans: list[ZonePlan]
    legs: list[Trajectories]
    cost: float = 0.0
    expansions: int = field(default=0)


class _PBS:
    def __init__(self, zones: ConflictZones, model: TimeModel, origins: Sequence[int],
                 destinations: Sequence[int], scheduled_s: Sequence[float], cfg: ZonesConfig,
                 ops: RunwayOps | None = None):
        self.zones, self.model, self.cfg, self.ops = zones, model, cfg, ops
        self.o = [int(x) for x in origins]
        self.d = [int(x) for x in destinations]
        self.t = [float(x) for x in scheduled_s]
        self.n = len(self.o)
        self.free = free_flow_s(model, self.o, self.d)
        self._blocks: dict[tuple[int, int], tuple[ZonePlan, tuple]] = {}

    def legs(self, i: int, plan: ZonePlan) -> Trajectories:
        return build_trajectories(self.model.graph, [plan.states], [self.t[i]], self.model.sim,
                                  waits=[np.asarray(plan.waits)])

    def blocks(self, table: ZoneTable, i: int, node: _Node):
        """What aircraft ``i``'s plan in ``node`` blocks (cached per plan object)."""
        key = (i, id(node.plans[i]))
        hit = self._blocks.get(key)
        if hit is None or hit[0] is not node.plans[i]:
            legs = node.legs[i]
            blocks = table.blocks(legs)
            if self.ops is not None:
                extra = table.occupied_blocks(*self.ops.after_plan(
                    i, float(legs.start_s[0]), float(legs.arrival_s[0])))
                blocks = join_blocks(blocks, extra)
            hit = (node.plans[i], blocks)
            self._blocks[key] = hit
        return hit[1]

    def plan(self, i: int, higher: set[int], node: _Node) -> ZonePlan:
        table = self.table(i, higher, node, self.ops.table_key(i) if self.ops else None)
        hold = self.ops.final_hold(i) if self.ops is not None else None
        landing = self.ops.start_hold(i) if self.ops is not None else None
        vacated = None
        if self.ops is not None and self.ops.table_key(i) is not None:  # once it vacated
            vacated = self.ops.vacated(i, self.table(i, higher, node, None))
        try:
            return plan_one(table, self.model, self.o[i], self.d[i], self.t[i],
                            max_expansions=self.cfg.max_expansions, final_hold=hold,
                            start_hold=landing, vacated=vacated)
        except RoutingError:
            route = self.model.fastest_route(self.o[i], self.d[i])
            return plan_one(table, self.model, self.o[i], self.d[i], self.t[i], route=route,
                            max_expansions=100 * self.cfg.max_expansions, final_hold=hold,
                            start_hold=landing, vacated=vacated)

    def table(self, i: int, higher: set[int], node: _Node, exclude_ref: str | None
              ) -> ZoneTable:
        """The reservations aircraft ``i`` is planned through: the landing windows (but
        those of ``exclude_ref``) and the plans of the ``higher`` aircraft."""
        table = ZoneTable(self.zones)
        if self.ops is not None:
            table.add_blocks(table.occupied_blocks(*self.ops.landing_windows(
                exclude_ref=exclude_ref)))
        for h in sorted(higher):
            table.add_blocks(self.blocks(table, h, node))
        return table

    def ancestors(self, above: dict[int, set[int]], i: int) -> set[int]:
        seen: set[int] = set()
        stack = list(above.get(i, ()))
        while stack:
            j = stack.pop()
            if j not in seen:
                seen.add(j)
                stack.extend(above.get(j, ()))
        return seen

    def cost(self, node: _Node) -> float:
        arrival = np.array([p.arrival_s for p in node.plans])
        delay = arrival - np.asarray(self.t) - self.free
        return float(np.where(np.abs(delay) < 1e-6, 0.0, delay).sum())

    def encounters(self, node: _Node) -> pd.DataFrame:
        """Encounters and runway incursions of the node's plans: ``start_s, a, b``, by time."""
        traj = _concat(self.model, node, self.t, self.o)
        enc = detect_encounters(self.zones, traj)[["start_s", "a", "b"]]
        if self.ops is not None:
            inc = runway_incursions(self.zones, traj, self.ops)[["start_s", "a", "b"]]
            enc = pd.concat([enc, inc.astype(enc.dtypes.to_dict())], ignore_index=True)
        return enc.sort_values(["start_s", "a", "b"], kind="stable").reset_index(drop=True)

    def root(self) -> _Node:
        node = _Node({}, [], [])
        for i in range(self.n):
            plan = self.plan(i, set(), node)
            node.plans.append(plan)
            node.legs.append(self.legs(i, plan))
        node.cost = self.cost(node)
        return node

    def child(self, node: _Node, hi: int, lo: int) -> _Node | None:
        """``node`` with ``hi`` before ``lo``; None if that makes a cycle."""
        if lo in self.ancestors(node.above, hi) or hi == lo:
            return None
        above = {k: set(v) for k, v in node.above.items()}
        above.setdefault(lo, set()).add(hi)
        kid = _Node(above, list(node.plans), list(node.legs))
        todo = {lo}
        while todo:
            # topologically first: no ancestor of it still waits to be replanned
            i = min(todo, key=lambda k: (len(self.ancestors(above, k) & todo) > 0, k))
            todo.discard(i)
            higher = self.ancestors(above, i)
            plan = self.plan(i, higher, kid)
            kid.plans[i], kid.legs[i] = plan, self.legs(i, plan)
            kid.expansions += plan.expansions
            lower = [j for j in range(self.n) if i in self.ancestors(above, j)]
            if lower:
                hit = _pairs_with(self.zones, self.model, kid, i, lower, self.t, self.o)
                todo |= hit | self.incursions_with(kid, i, lower)
        kid.cost = self.cost(kid)
        return kid

    def incursions_with(self, node: _Node, i: int, others: list[int]) -> set[int]:
        """Which of ``others`` now meet aircraft ``i`` on a runway (either way)."""
        if self.ops is None:
            return set()
        inc = runway_incursions(self.zones, _concat(self.model, node, self.t, self.o), self.ops)
        mine = set(others)
        return ({int(b) for a, b in zip(inc["a"], inc["b"], strict=True) if a == i and b in mine}
                | {int(a) for a, b in zip(inc["a"], inc["b"], strict=True)
                   if b == i and a in mine})


def _concat(model: TimeModel, node: _Node, scheduled: list[float], origins: list[int]
            ) -> Trajectories:
    return build_trajectories(model.graph, [p.states for p in node.plans], scheduled,
                              model.sim, waits=[np.asarray(p.waits) for p in node.plans],
                              origins=origins)


def _pairs_with(zones: ConflictZones, model: TimeModel, node: _Node, i: int,
                others: list[int], scheduled: list[float], origins: list[int]) -> set[int]:
    """Which of ``others`` now meet aircraft ``i``."""
    who = [i, *others]
    traj = build_trajectories(model.graph, [node.plans[k].states for k in who],
                              [scheduled[k] for k in who], model.sim,
                              waits=[np.asarray(node.plans[k].waits) for k in who],
                              origins=[origins[k] for k in who])
    enc = detect_encounters(zones, traj)
    enc = enc[enc["a"] == 0]
    return {who[int(b)] for b in enc["b"]}


def plan_pbs(zones: ConflictZones, model: TimeModel, origins: Sequence[int],
             destinations: Sequence[int], scheduled_s: Sequence[float], *, sample: int = 0,
             cfg: ZonesConfig | None = None, ops: RunwayOps | None = None
             ) -> PlanResult | None:
    """Priority-based search for one sample; None past ``cfg.pbs_time_limit_s``.

    Returns
    -------
    PlanResult or None
        ``order``: a topological order of the priorities found (aircraft with no
        priority by index); ``expansions``: low-level labels per aircraft, summed
        over every replanning of the search.
    """
    cfg = cfg or ZonesConfig()
    tic = time.perf_counter()
    pbs = _PBS(zones, model, origins, destinations, scheduled_s, cfg, ops)
    stack = [pbs.root()]
    effort = np.zeros(pbs.n, np.int64)
    while stack:
        if time.perf_counter() - tic > cfg.pbs_time_limit_s:
            return None
        node = stack.pop()
        enc = pbs.encounters(node)
        if enc.empty:
            traj = build_trajectories(model.graph, [p.states for p in node.plans],
                                      pbs.t, model.sim,
                                      waits=[np.asarray(p.waits) for p in node.plans],
                                      sample=np.full(pbs.n, sample), origins=pbs.o)
            order = _topological(node.above, pbs.n)
            effort += np.array([p.expansions for p in node.plans])
            return PlanResult(traj, pbs.free, delays_s(traj, pbs.free), order,
                              time.perf_counter() - tic, effort, np.zeros(pbs.n, bool))
        first = enc.iloc[0]
        a, b = int(first["a"]), int(first["b"])
        kids = [(round(k.cost, 6), rank, k) for rank, k in
                enumerate((pbs.child(node, a, b), pbs.child(node, b, a))) if k is not None]
        # the cheaper child on top of the stack; on a tie, a (the lower index) before b
        stack.extend(k for _, _, k in sorted(kids, key=lambda c: (-c[0], -c[1])))
    return None


def _topological(above: dict[int, set[int]], n: int) -> np.ndarray:
    order: list[int] = []
    done: set[int] = set()
    while len(order) < n:
        ready = [i for i in range(n) if i not in done and above.get(i, set()) <= done]
        order.append(ready[0])
        done.add(ready[0])
    return np.array(order, np.int64)

"""Prioritised planning: several priority orders through one planner, best of K kept.

Orders, in this sequence until ``zones.best_of_k`` are tried: first come
first served, shortest free-flow taxi first, longest first, latest scheduled
first, then seeded random permutations (``seed`` + sample). Each order plans
every aircraft in turn with :func:`~pipeline.traffic.zone_search.plan_in_order`
(the safe-interval search, or fixed fastest routes), and the plan with the
least total delay is kept (ties: the earlier order). FCFS is the first order,
so the kept plan is never worse than the FCFS one. An order stops as soon as
the delays of the aircraft it has planned reach the best total so far (delays
are never negative, so it could not be kept): the kept plan is the one every
order planned to the end would give. With runway use
(``ops``), arrivals go before departures in every order.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from pipeline.config import ZonesConfig
from pipeline.traffic.operations import RunwayOps
from pipeline.traffic.plan_fcfs import fcfs_order
from pipeline.traffic.zone_search import (
    BoundReached,
    PlanResult,
    TimeModel,
    delays_s,
    free_flow_s,
    plan_in_order,
)
from pipeline.traffic.zones import ConflictZones

NAMED_ORDERS = ("fcfs", "shortest_first", "longest_first", "latest_first")
_TIE_S = 1e-9  # total delays closer than this are a tie (the earlier order is kept)


def priority_orders(scheduled_s: Sequence[float], free_flow: np.ndarray, k: int,
                    seed: int) -> list[tuple[str, np.ndarray]]:
    """The first ``k`` priority orders (named ones, then seeded permutations).

    >>> [name for name, _ in priority_orders([0.0, 1.0], np.array([9.0, 3.0]), 6, 0)]
    ['fcfs', 'shortest_first', 'longest_first', 'latest_first', 'random_0', 'random_1']
    """
    sched = np.asarray(scheduled_s, float)
    idx = np.arange(len(sched))
    named = {
        "fcfs": fcfs_order(sched),
        "shortest_first": np.lexsort((sched, free_flow)),
        "longest_first": np.lexsort((sched, -free_flow)),
        "latest_first": np.lexsort((idx, -sched)),
    }
    out = [(name, named[name]) for name in NAMED_ORDERS][:k]
    rng = np.random.default_rng(seed)
    for r in range(k - len(out)):
        out.append((f"random_{r}", rng.permutation(len(sched))))
    return out


def plan_best_of_k(zones: ConflictZones, model: TimeModel, origins: Sequence[int],
                   destinations: Sequence[int], scheduled_s: Sequence[float], *,
                   sample: int = 0, seed: int = 0, cfg: ZonesConfig | None = None,
                   fixed_routes: bool = False, ops: RunwayOps | None = None
                   ) -> tuple[PlanResult, list[dict]]:
    """Plan one sample in ``cfg.best_of_k`` priority orders; keep the least total delay.

    Returns
    -------
    (PlanResult, tried)
        The kept plan (``seconds``: all orders together) and, per order tried,
        ``{"order": name, "total_delay_s": ...}`` (``None`` for an order
        stopped once it could not beat the best).
    """
    cfg = cfg or ZonesConfig()
    tic = time.perf_counter()
    free = free_flow_s(model, origins, destinations)
    best = None
    tried: list[dict] = []
    for name, order in priority_orders(scheduled_s, free, cfg.best_of_k, seed + sample):
        try:
            traj, expansions, fallbacks = plan_in_order(
                zones, model, origins, destinations, scheduled_s, order,
                fixed_routes=fixed_routes, sample=sample, max_expansions=cfg.max_expansions,
                ops=ops, give_up=None if best is None else (free, float(best[1].sum())))
        except BoundReached:
            tried.append({"order": name, "total_delay_s": None})
            continue
        delay = delays_s(traj, free)
        tried.append({"order": name, "total_delay_s": float(delay.sum())})
        if best is None or delay.sum() < best[1].sum() - _TIE_S:
            best = (traj, delay, order, expansions, fallbacks)
    assert best is not None  # priority_orders yields at least the FCFS order
    traj, delay, order, expansions, fallbacks = best
    return (PlanResult(traj, free, delay, np.asarray(order), time.perf_counter() - tic,
                       expansions, fallbacks), tried)

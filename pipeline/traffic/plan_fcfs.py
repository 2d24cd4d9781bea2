"""First-come-first-served reservation of zone-time intervals (the reservation baseline).

Aircraft are planned in order of scheduled start (ties: lower index), each on
its fastest route (:meth:`~pipeline.traffic.zone_search.TimeModel.fastest_route`);
only its waits are chosen: the earliest arrival that respects what the
aircraft before it reserved (:func:`~pipeline.traffic.zone_search.plan_one`
restricted to the route). It waits at its gate, or where waiting is allowed
(:func:`~pipeline.traffic.zones.waiting_allowed`), never elsewhere. Its
plans have zero encounters by :func:`~pipeline.traffic.separation.detect_encounters`
by construction of the reservations (checked in the tests).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from pipeline.config import ZonesConfig
from pipeline.progress import ProgressCallback, no_progress
from pipeline.traffic.operations import RunwayOps
from pipeline.traffic.zone_search import (
    PlanResult,
    TimeModel,
    delays_s,
    free_flow_s,
    plan_in_order,
)
from pipeline.traffic.zones import ConflictZones


def fcfs_order(scheduled_s: Sequence[float] | np.ndarray) -> np.ndarray:
    """Indices by scheduled start, ties by index.

    >>> fcfs_order([5.0, 1.0, 5.0]).tolist()
    [1, 0, 2]
    """
    return np.lexsort((np.arange(len(scheduled_s)), np.asarray(scheduled_s, float)))


def plan_fcfs(zones: ConflictZones, model: TimeModel, origins: Sequence[int],
              destinations: Sequence[int], scheduled_s: Sequence[float], *, sample: int = 0,
              cfg: ZonesConfig | None = None, fixed_routes: bool = True,
              ops: RunwayOps | None = None, progress: ProgressCallback = no_progress
              ) -> PlanResult:
    """Plan one sample first come, first served (fixed fastest routes unless told).

    Parameters
    ----------
    zones, model
        Conflict zones and the time model of one graph.
    origins, destinations, scheduled_s
        Dense nodes and earliest start of each aircraft.
    fixed_routes
        False lets each aircraft choose its route too (that is :mod:`plan_sipp`).
    ops
        Runway use (:func:`~pipeline.traffic.zone_search.plan_in_order`).
    progress
        Called per aircraft planned (:func:`~pipeline.traffic.zone_search.plan_in_order`).
    """
    cfg = cfg or ZonesConfig()
    tic = time.perf_counter()
    order = fcfs_order(scheduled_s)
    traj, expansions, fallbacks = plan_in_order(
        zones, model, origins, destinations, scheduled_s, order, fixed_routes=fixed_routes,
        sample=sample, max_expansions=cfg.max_expansions, ops=ops, progress=progress)
    free = free_flow_s(model, origins, destinations)
    return PlanResult(traj, free, delays_s(traj, free), order, time.perf_counter() - tic,
                      expansions, fallbacks)

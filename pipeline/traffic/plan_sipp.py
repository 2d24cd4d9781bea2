"""Safe-interval (SIPP-style) planning on the zone model: route and timing together.

Aircraft are planned first come, first served, each by the continuous-time
safe-interval search of :func:`~pipeline.traffic.zone_search.plan_one` over
every route: earliest arrival given the zone-time reservations of the
aircraft before it, waiting only where allowed. Unlike :mod:`plan_fcfs` an
aircraft may take another route to avoid a wait.
"""

from __future__ import annotations

from collections.abc import Sequence

from pipeline.config import ZonesConfig
from pipeline.progress import ProgressCallback, no_progress
from pipeline.traffic.operations import RunwayOps
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.zone_search import PlanResult, TimeModel
from pipeline.traffic.zones import ConflictZones


def plan_sipp(zones: ConflictZones, model: TimeModel, origins: Sequence[int],
              destinations: Sequence[int], scheduled_s: Sequence[float], *, sample: int = 0,
              cfg: ZonesConfig | None = None, ops: RunwayOps | None = None,
              progress: ProgressCallback = no_progress) -> PlanResult:
    """Plan one sample in schedule order, routes free (see module doc)."""
    return plan_fcfs(zones, model, origins, destinations, scheduled_s, sample=sample, cfg=cfg,
                     fixed_routes=False, ops=ops, progress=progress)

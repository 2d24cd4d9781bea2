"""The planners' table on the zone model: one row per method, over seeded samples.

For the lead to wire into ``simulate --samples`` (issue 10, item 6). Every
method flies the same :class:`~pipeline.traffic.experiment.Traffic` (paired
comparison) and is judged by the same exact detector:

- ``shared``: the optimal routes, no control (the study);
- ``fcfs``, ``sipp``, ``best_of_k``, ``pbs``: the zone planners
  (:mod:`plan_fcfs`, :mod:`plan_sipp`, :mod:`plan_priority`, :mod:`plan_pbs`).

Per sample: encounters per 100 movements, aircraft with a loss of separation
(share), minimum distance, mean and 95th-percentile delay (free flow is the
fastest route), makespan (last arrival - first scheduled start), stops per
aircraft (en-route waits, the gate delay excluded), waits where waiting is not
allowed, planning milliseconds per aircraft. The table gives their mean over
samples and, for encounters and delay, a 95 % normal confidence half-width.
A PBS sample past its time limit counts in ``unsolved`` and is left out of
PBS's figures.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from pipeline.config import SimulateConfig, ZonesConfig
from pipeline.traffic.experiment import RouteTable, Traffic
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_pbs import plan_pbs
from pipeline.traffic.plan_priority import plan_best_of_k
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import TimeModel, delays_s, free_flow_s
from pipeline.traffic.zones import ConflictZones, waiting_allowed

METHODS = ("shared", "fcfs", "sipp", "best_of_k", "pbs")


def sample_figures(zones: ConflictZones, traj: Trajectories, free_flow: np.ndarray,
                   seconds: float, sim: SimulateConfig) -> dict[str, float]:
    """The figures of one flown sample (see module doc).

    ``forbidden_waits``: en-route waits (turn delays of ``simulate.turn_delay_s``
    aside) at nodes where :func:`~pipeline.traffic.zones.waiting_allowed` is False.
    """
    n = traj.n_aircraft
    enc = detect_encounters(zones, traj)
    involved = set(enc["a"].tolist()) | set(enc["b"].tolist())
    delay = delays_s(traj, free_flow)
    en_route = np.ones(len(traj.state), bool)
    en_route[traj.first_leg[traj.moved]] = False
    turn = np.where(traj.theta_deg > zones.graph.params.turn_threshold_deg, sim.turn_delay_s,
                    0.0)
    waited = (traj.wait_s - turn > 1e-9) & en_route
    stops = int(waited.sum())
    forbidden = int((waited & ~waiting_allowed(zones)[traj.tail]).sum())
    return {
        "encounters_per_100": 100.0 * len(enc) / max(n, 1),
        "loss_share": len(involved) / max(n, 1),
        "min_distance_m": float(enc["min_distance_m"].min()) if len(enc) else float("nan"),
        "delay_mean_s": float(delay.mean()),
        "delay_p95_s": float(np.percentile(delay, 95)),
        "makespan_s": float(np.nanmax(traj.arrival_s) - np.min(traj.scheduled_s)),
        "stops_per_aircraft": stops / max(n, 1),
        "forbidden_waits": forbidden,
        "plan_ms_per_aircraft": 1000.0 * seconds / max(n, 1),
    }


def zone_table(zones: ConflictZones, routes: RouteTable, traffic: Traffic,
               sim: SimulateConfig, cfg: ZonesConfig,
               methods: Sequence[str] = METHODS) -> pd.DataFrame:
    """One row per method over every sample of ``traffic`` (see module doc).

    Returns
    -------
    DataFrame
        ``method, samples, unsolved`` then the mean of each figure of
        :func:`sample_figures`, and ``encounters_per_100_ci``, ``delay_mean_s_ci``
        (95 % half-widths).
    """
    model = TimeModel(zones.graph, sim)
    runs: dict[str, Callable] = {
        "fcfs": lambda *a, s: plan_fcfs(*a, sample=s, cfg=cfg),
        "sipp": lambda *a, s: plan_sipp(*a, sample=s, cfg=cfg),
        "best_of_k": lambda *a, s: plan_best_of_k(*a, sample=s, seed=sim.seed, cfg=cfg)[0],
        "pbs": lambda *a, s: plan_pbs(*a, sample=s, cfg=cfg),
    }
    per: dict[str, list[dict]] = {m: [] for m in methods}
    unsolved = dict.fromkeys(methods, 0)
    for s in range(traffic.n_samples):
        o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
        free = free_flow_s(model, o, d)
        for method in methods:
            tic = time.perf_counter()
            if method == "shared":
                traj = build_trajectories(zones.graph, routes.routes(o, d), t, sim)
                per[method].append(sample_figures(zones, traj, free,
                                                  time.perf_counter() - tic, sim))
                continue
            res = runs[method](zones, model, o, d, t, s=s)
            if res is None:
                unsolved[method] += 1
                continue
            per[method].append(sample_figures(zones, res.traj, free, res.seconds, sim))
    rows = []
    for method in methods:
        frame = pd.DataFrame(per[method])
        row: dict[str, float | str] = {"method": method, "samples": len(frame),
                                       "unsolved": unsolved[method]}
        if len(frame):
            row.update(frame.mean().to_dict())
            for col in ("encounters_per_100", "delay_mean_s"):
                half = 1.96 * frame[col].std(ddof=1) / np.sqrt(len(frame)) if len(frame) > 1 \
                    else float("nan")
                row[f"{col}_ci"] = float(half)
        rows.append(row)
    return pd.DataFrame(rows)

"""The planners' table on the zone model: one row per method, over seeded samples.

``simulate --samples`` prints it (:func:`pipeline.traffic.simulate.experiment_table`). Every
method flies the same :class:`~pipeline.traffic.experiment.Traffic` (paired
comparison) and is judged by the same exact detector:

- ``shared``: the optimal routes, no control (the study);
- ``fcfs``, ``sipp``, ``best_of_k``, ``pbs``: the zone planners
  (:mod:`plan_fcfs`, :mod:`plan_sipp`, :mod:`plan_priority`, :mod:`plan_pbs`);
- under execution noise (``simulate.noise``, :mod:`pipeline.traffic.noise`):
  ``fcfs_open_loop`` (the FCFS plan executed as planned) and ``reactive`` (the
  rule-based reactive layer, :mod:`pipeline.traffic.reactive`; its deadlocked
  aircraft, removed where they stand, count in ``deadlocked_share`` and not in
  the delays), ``reactive_chain`` (the same going on the longest free chain
  of stretches) and ``reactive_book`` (chained, booking a chain free at a known
  later time);
- a traffic-aware policy (:mod:`pipeline.traffic.traffic_train`, ``simulate
  --policy`` one): ``traffic_policy`` without noise, ``traffic_policy_noise``
  under it, and the same shielded (``traffic_policy_shield``,
  ``traffic_policy_shield_noise``: its moves filtered by the reactive layer's
  claims, ``traffic.shield``; an aircraft removed from a wait cycle counts in
  ``deadlocked_share``); its decisions are taken as it flies
  (``plan_ms_per_aircraft`` is its flying time), and an aircraft it did not bring
  home counts in ``reached_share``.

Per sample: encounters per 100 movements, aircraft with a loss of separation
(share), minimum distance, mean and 95th-percentile delay (free flow is the
fastest route), makespan (last arrival - first scheduled start), stops per
aircraft (en-route waits, the gate delay excluded), waits where waiting is not
allowed, planning milliseconds per aircraft. The table gives their mean over
samples (the minimum distance: the minimum) and, for encounters and delay, a
95 % normal confidence half-width. Operational traffic adds the runway
figures (runway incursions, arrivals held in the air, occupancy of the
busiest runway).
A PBS sample past its time limit counts in ``unsolved`` and is left out of
PBS's figures.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config import ExecutionConfig, SimulateConfig, ZonesConfig
from pipeline.errors import AirgroundError, UsageError
from pipeline.progress import ProgressCallback, no_progress
from pipeline.router import RouteTable
from pipeline.traffic.experiment import Traffic
from pipeline.traffic.noise import execute_open_loop
from pipeline.traffic.operations import RunwayOps, runway_incursions
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_pbs import plan_pbs
from pipeline.traffic.plan_priority import plan_best_of_k
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.reactive import fly_reactive
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import TimeModel, delays_s, free_flow_s
from pipeline.traffic.zones import ConflictZones, waiting_allowed

REACTIVE_METHODS = ("reactive", "reactive_chain", "reactive_book")
METHODS = ("shared", "fcfs", "sipp", "best_of_k", "pbs", "fcfs_open_loop", *REACTIVE_METHODS)
# need a traffic policy (agent=); *_noise under simulate.noise, *_shield shielded
AGENT_METHODS = ("traffic_policy", "traffic_policy_noise", "traffic_policy_shield",
                 "traffic_policy_shield_noise")


def with_agent_methods(methods: Sequence[str]) -> list[str]:
    """``methods`` with a traffic policy's rows: every one of :data:`AGENT_METHODS`
    unless some are listed (then only those)."""
    out = list(methods)
    if not any(m in AGENT_METHODS for m in out):
        out += AGENT_METHODS
    return out


def agent_run(method: str) -> tuple[bool, bool]:
    """Whether an agent method flies under noise, and whether shielded."""
    return method.endswith("_noise"), "_shield" in method


def sample_figures(zones: ConflictZones, traj: Trajectories, free_flow: np.ndarray,
                   seconds: float, sim: SimulateConfig, ops: RunwayOps | None = None,
                   destination: np.ndarray | None = None) -> dict[str, float]:
    """The figures of one flown sample (see module doc).

    ``reached_share``: aircraft that reached ``destination`` (a policy may not);
    delays are over those.

    ``forbidden_waits``: en-route waits (turn delays of ``simulate.turn_delay_s``
    aside) at nodes where :func:`~pipeline.traffic.zones.waiting_allowed` is False.
    Runway figures (with ``ops``): ``runway_incursions``
    (:func:`~pipeline.traffic.operations.runway_incursions`), ``arrival_holds`` and
    ``arrival_hold_s`` (arrivals held in the air: landing later than scheduled,
    their seconds; an arrival never waits on the runway) and ``runway_occupancy``
    (share of ``simulate.horizon_s`` the busiest runway is occupied by take-off
    rolls and landing windows).
    """
    n = traj.n_aircraft
    enc = detect_encounters(zones, traj)
    involved = set(enc["a"].tolist()) | set(enc["b"].tolist())
    reached = (traj.moved & (traj.destination == destination) if destination is not None
               else traj.moved)
    delay = delays_s(traj, free_flow)[reached]
    en_route = np.ones(len(traj.state), bool)
    en_route[traj.first_leg[traj.moved]] = False
    turn = np.where(traj.theta_deg > zones.graph.params.turn_threshold_deg, sim.turn_delay_s,
                    0.0)
    waited = (traj.wait_s - turn > 1e-9) & en_route
    stops = int(waited.sum())
    forbidden = int((waited & ~waiting_allowed(zones)[traj.tail]).sum())
    out = {
        "encounters_per_100": 100.0 * len(enc) / max(n, 1),
        "loss_share": len(involved) / max(n, 1),
        "min_distance_m": float(enc["min_distance_m"].min()) if len(enc) else float("nan"),
        "reached_share": float(reached.mean()) if n else float("nan"),
        "delay_mean_s": float(delay.mean()) if len(delay) else float("nan"),
        "delay_p95_s": float(np.percentile(delay, 95)) if len(delay) else float("nan"),
        "makespan_s": float(np.nanmax(traj.arrival_s) - np.min(traj.scheduled_s))
        if reached.any() else float("nan"),
        "stops_per_aircraft": stops / max(n, 1),
        "forbidden_waits": forbidden,
        "plan_ms_per_aircraft": 1000.0 * seconds / max(n, 1),
    }
    if ops is not None:
        held = ops.arrival_holds_s(traj.start_s)
        uses = ops.uses(traj.start_s, traj.arrival_s, reached if destination is not None
                        else None)
        out.update({
            "runway_incursions": len(runway_incursions(zones, traj, ops, destination)),
            "arrival_holds": int((held > 0).sum()),
            "arrival_hold_s": float(held.sum()),
            "runway_occupancy": _busiest_share(uses, sim.horizon_s),
        })
    return out


def _busiest_share(uses: pd.DataFrame, horizon_s: float) -> float:
    """Share of ``horizon_s`` the busiest runway is occupied (union of its intervals).

    >>> uses = pd.DataFrame({"runway": [0, 0, 0, 1], "lo_s": [0.0, 50.0, 200.0, 0.0],
    ...                      "hi_s": [100.0, 150.0, 210.0, 20.0]})
    >>> _busiest_share(uses, 1000.0)  # runway 0: [0, 150] and [200, 210]
    0.16
    """
    if uses.empty or horizon_s <= 0:
        return float("nan")
    best = 0.0
    for _, group in uses.groupby("runway"):
        total, end = 0.0, -np.inf
        for lo, hi in sorted(zip(group["lo_s"], group["hi_s"], strict=True)):
            lo = max(lo, end)
            if hi > lo:
                total += hi - lo
                end = hi
        best = max(best, total)
    return best / horizon_s


@dataclass(frozen=True)
class _Planning:
    """What every chunk of :func:`zone_table` shares (one object-store copy on Ray)."""

    zones: ConflictZones
    routes: RouteTable
    traffic: Traffic
    sim: SimulateConfig
    cfg: ZonesConfig
    methods: tuple[str, ...]
    route_fn: Callable[[np.ndarray, np.ndarray], list[np.ndarray]] | None = None
    cache_dir: Path | None = None
    agent: Any = None


@dataclass(frozen=True)
class Flown:
    """One sample flown one way: trajectories, planning (or flying) seconds, deadlocks."""

    traj: Trajectories
    seconds: float
    deadlocked: np.ndarray | None = None


def plan_sample(method: str, zones: ConflictZones, model: TimeModel, routes: RouteTable,
                traffic: Traffic, s: int, sim: SimulateConfig, cfg: ZonesConfig,
                route_fn: Callable[[np.ndarray, np.ndarray], list[np.ndarray]] | None = None,
                agent: Any = None, progress: ProgressCallback = no_progress) -> Flown | None:
    """Fly sample ``s`` of ``traffic`` one way (see module doc).

    ``shared`` flies ``route_fn(origins, destinations)`` (a policy's rollout; the
    router's routes by default) with no control; ``fcfs_open_loop`` executes the
    FCFS plan under ``simulate.noise`` without knowing it
    (:func:`~pipeline.traffic.noise.execute_open_loop`); ``reactive`` flies the
    fastest routes under that noise with the rule-based reactive layer
    (:func:`~pipeline.traffic.reactive.fly_reactive`). None when the method found
    no plan (PBS past its time limit). ``progress``: per aircraft planned (fcfs, sipp).
    """
    o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
    ops = traffic.ops(zones, s, sim)
    tic = time.perf_counter()
    if method in AGENT_METHODS:
        if agent is None:
            raise UsageError(f"method {method} flies a traffic-aware policy; pass simulate "
                             "--policy with one (airground train configs/traffic.yaml).")
        noisy, shield = agent_run(method)
        traj, seconds, removed = agent.fly_sample(zones, traffic, s, sim,
                                                  sim.noise if noisy else None, shield=shield)
        return Flown(traj, seconds, removed if shield else None)
    if method == "shared":
        flown = (route_fn or routes.routes)(o, d)
        traj = build_trajectories(zones.graph, flown, t, sim, sample=np.full(len(o), s),
                                  origins=o)
        return Flown(traj, time.perf_counter() - tic)
    if method in REACTIVE_METHODS:
        fastest = [model.fastest_route(int(a), int(b)) for a, b in zip(o, d, strict=True)]
        react = fly_reactive(zones, model, fastest, t, sim.noise, sample=s, ops=ops,
                             chain=method == "reactive_chain", book=method == "reactive_book")
        return Flown(react.traj, time.perf_counter() - tic, react.deadlocked)
    if method == "fcfs_open_loop":
        plan = plan_fcfs(zones, model, o, d, t, sample=s, cfg=cfg, ops=ops)
        return Flown(execute_open_loop(zones.graph, plan.traj, sim.noise, sim), plan.seconds)
    if method == "fcfs":
        res = plan_fcfs(zones, model, o, d, t, sample=s, cfg=cfg, ops=ops, progress=progress)
    elif method == "sipp":
        res = plan_sipp(zones, model, o, d, t, sample=s, cfg=cfg, ops=ops, progress=progress)
    elif method == "best_of_k":
        res = plan_best_of_k(zones, model, o, d, t, sample=s, seed=sim.seed, cfg=cfg, ops=ops)[0]
    elif method == "pbs":
        found = plan_pbs(zones, model, o, d, t, sample=s, cfg=cfg, ops=ops)
        if found is None:
            return None
        res = found
    else:
        raise ValueError(f"unknown method {method!r}")
    return Flown(res.traj, res.seconds)


def plan_chunk(planning: _Planning, samples: tuple[int, int]) -> dict[str, list[dict | None]]:
    """Figures of samples ``[lo, hi)`` for every method (None: no plan): a chunk task.

    With ``planning.cache_dir`` the result is also written there (atomically, one
    JSON file per chunk) and read back instead of recomputed, so a run that was
    interrupted or failed re-plans only the chunks it had not finished.
    """
    done = _chunk_file(planning, samples)
    if done is not None and done.exists():
        return json.loads(done.read_text(encoding="utf-8"))
    out = _plan_chunk(planning, samples)
    if done is not None:
        done.parent.mkdir(parents=True, exist_ok=True)
        part = done.with_suffix(f".{os.getpid()}.part")
        part.write_text(json.dumps(out), encoding="utf-8")
        os.replace(part, done)
    return out


def _chunk_file(planning: _Planning, samples: tuple[int, int]) -> Path | None:
    if planning.cache_dir is None:
        return None
    return planning.cache_dir / f"chunk-{samples[0]}-{samples[1]}.json"


def _plan_chunk(planning: _Planning, samples: tuple[int, int]) -> dict[str, list[dict | None]]:
    zones, sim, traffic = planning.zones, planning.sim, planning.traffic
    model = TimeModel(zones.graph, sim)
    out: dict[str, list[dict | None]] = {m: [] for m in planning.methods}
    flights = _agent_flights(planning, samples)
    for s in range(*samples):
        o, d = traffic.origin[s], traffic.destination[s]
        free = free_flow_s(model, o, d)
        ops = traffic.ops(zones, s, sim)
        for method in planning.methods:
            flown = flights[method][s - samples[0]] if method in flights else plan_sample(
                method, zones, model, planning.routes, traffic, s, sim, planning.cfg,
                planning.route_fn, planning.agent)
            if flown is None:
                out[method].append(None)
                continue
            figures = sample_figures(zones, flown.traj, free, flown.seconds, sim, ops, d)
            if flown.deadlocked is not None:
                figures["deadlocked_share"] = float(flown.deadlocked.mean())
            out[method].append(figures)
    return out


def _agent_flights(planning: _Planning, samples: tuple[int, int]) -> dict[str, list[Flown]]:
    """The traffic policy's flights of a chunk, all its samples flown together (batched)."""
    out: dict[str, list[Flown]] = {}
    if planning.agent is None:
        return out
    which = np.arange(*samples)
    for method in (m for m in planning.methods if m in AGENT_METHODS):
        noisy, shield = agent_run(method)
        trajs, seconds, removed = planning.agent.fly_samples(
            planning.zones, planning.traffic, which, planning.sim,
            planning.sim.noise if noisy else None, shield=shield)
        out[method] = [Flown(t, seconds / len(which), r if shield else None)
                       for t, r in zip(trajs, removed, strict=True)]
    return out


def zone_table(zones: ConflictZones, routes: RouteTable, traffic: Traffic,
               sim: SimulateConfig, cfg: ZonesConfig,
               methods: Sequence[str] = METHODS, execution: ExecutionConfig | None = None,
               progress: ProgressCallback = no_progress,
               route_fn: Callable[[np.ndarray, np.ndarray], list[np.ndarray]] | None = None,
               route_source: str = "router", cache_dir: Path | None = None,
               agent: Any = None) -> pd.DataFrame:
    """One row per method over every sample of ``traffic`` (see module doc).

    ``route_fn``: the ``shared`` rows' routes (a policy's rollout, recorded as
    ``route_source``); the router's by default. ``cache_dir``: where finished chunks
    are kept (:func:`plan_chunk`); the caller names it after everything the table
    depends on. Figures read back from it equal the computed ones (JSON floats
    round-trip exactly).

    Samples are flown in chunks of ``execution.chunk_samples`` on the
    ``execution`` engine (:func:`pipeline.execution.map_tasks`); the table does
    not depend on the engine (``plan_ms_per_aircraft`` aside, which is measured).

    Returns
    -------
    DataFrame
        ``method, samples, unsolved`` then the mean of each figure of
        :func:`sample_figures`, and ``encounters_per_100_ci``, ``delay_mean_s_ci``
        (95 % half-widths).

    Raises
    ------
    AirgroundError
        The first error a chunk failed with.
    """
    from pipeline.execution import map_tasks

    execution = execution or ExecutionConfig()
    planning = _Planning(zones, routes, traffic, sim, cfg, tuple(methods), route_fn, cache_dir,
                         agent)
    step = execution.chunk_samples
    chunks = [(lo, min(lo + step, traffic.n_samples)) for lo in range(0, traffic.n_samples, step)]
    outcomes = map_tasks(plan_chunk, chunks, execution, context=planning,
                         on_done=lambda k, total: progress("experiment", k, total,
                                                           step="sample chunks"))
    per: dict[str, list[dict]] = {m: [] for m in methods}
    unsolved = dict.fromkeys(methods, 0)
    for outcome in outcomes:
        if not outcome.ok:
            raise outcome.exception or AirgroundError(
                f"a chunk of traffic samples failed ({outcome.error}); run again, or with "
                "execution.engine=local to see the error where it happens.")
        for method, figures in outcome.get().items():
            per[method] += [f for f in figures if f is not None]
            unsolved[method] += sum(f is None for f in figures)
    rows = []
    for method in methods:
        frame = pd.DataFrame(per[method])
        row: dict[str, float | str] = {
            "method": method, "route_source": route_source if method == "shared" else method,
            "samples": len(frame), "unsolved": unsolved[method]}
        if len(frame):
            row.update(frame.mean().to_dict())
            row["min_distance_m"] = float(frame["min_distance_m"].min())
            for col in ("encounters_per_100", "delay_mean_s"):
                half = 1.96 * frame[col].std(ddof=1) / np.sqrt(len(frame)) if len(frame) > 1 \
                    else float("nan")
                row[f"{col}_ci"] = float(half)
        rows.append(row)
    return pd.DataFrame(rows)

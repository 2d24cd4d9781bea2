"""Seeded traffic samples and the many-aircraft experiment table (docs/design.md §8).

A traffic sample is ``N`` aircraft, each with a departure node, a destination
node and a scheduled start drawn uniformly in ``[0, simulate.horizon_s)``.
``pairs="random"`` draws (departure, destination) uniformly among all
reachable node pairs (unlike validation, which draws a pool of destinations
first, then departures for them), ``"operational"`` draws half departures
(stand or gate -> holding position or runway end) and half arrivals (the
reverse). Every pair is reachable under the cost model, and every departure
fits ``n_max`` candidate slots (so a policy can fly it).

Two ways to fly a sample:

- ``shared``: every aircraft follows its own route (the shared policy's, or
  the optimal router's), with no conflict management, as in the study;
- ``reservation``: :func:`pipeline.traffic.reservation.reserve_routes`,
  conflict-free by construction (checked by the same detector).

Delay of an aircraft = arrival - scheduled start - its free-flow taxi time on
the optimal route (gate delay, waits and detours).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import GraphError
from pipeline.progress import ProgressCallback, no_progress
from pipeline.router import RouteTable
from pipeline.traffic.conflicts import CONFLICT_TYPES, detect_conflicts, summarize_conflicts
from pipeline.traffic.reservation import reserve_routes
from pipeline.traffic.trajectory import Trajectories, build_trajectories, turn_delay_s

log = logging.getLogger(__name__)

DEPARTURE_KINDS = ("stand", "gate")
RUNWAY_KINDS = ("holding_position", "runway_end")

RouteFn = Callable[[np.ndarray, np.ndarray], list[np.ndarray]]


@dataclass(frozen=True)
class Traffic:
    """Traffic samples: dense origin, destination and scheduled start, each ``[S, N]``."""

    origin: np.ndarray
    destination: np.ndarray
    scheduled_s: np.ndarray

    @property
    def n_samples(self) -> int:
        return self.origin.shape[0]

    @property
    def n_aircraft(self) -> int:
        return self.origin.shape[1]


def draw_traffic(routes: RouteTable, n_aircraft: int, n_samples: int,
                 sim: SimulateConfig, seed: int | None = None,
                 departure_ok: np.ndarray | None = None) -> Traffic:
    """Seeded samples of reachable pairs and start times (see module doc).

    ``random`` pairs are uniform over every reachable (departure, destination)
    pair, not validation's destination-first pool (``validate.destination_pool``).
    ``departure_ok`` restricts departures (a policy whose slots a node's first moves
    do not fit, :func:`pipeline.rl.slots.departure_ok`); the router departs anywhere.

    Raises
    ------
    GraphError
        The graph has no reachable pair of the asked kind.
    """
    rng = np.random.default_rng(sim.seed if seed is None else seed)
    reach = np.isfinite(routes.reach_cost)
    if departure_ok is not None:
        reach &= np.asarray(departure_ok, bool)[:, None]
    if sim.pairs == "operational":
        kinds = routes.graph.net.nodes.get("kind", pd.Series([""] * routes.graph.net.n_nodes))
        gate = kinds.isin(DEPARTURE_KINDS).to_numpy()
        runway = kinds.isin(RUNWAY_KINDS).to_numpy()
        outbound = reach & gate[:, None] & runway[None, :]
        inbound = reach & runway[:, None] & gate[None, :]
        allowed = [np.argwhere(outbound), np.argwhere(inbound)]
    else:
        allowed = [np.argwhere(reach)]
    if any(len(a) == 0 for a in allowed):
        raise GraphError(f"the graph has no reachable {sim.pairs} pair; use "
                         "simulate.pairs=random or check the graph's node kinds.")
    total = n_aircraft * n_samples
    which = np.arange(total) % len(allowed)
    pairs = np.empty((total, 2), np.int64)
    for k, cand in enumerate(allowed):
        rows = which == k
        pairs[rows] = cand[rng.integers(0, len(cand), int(rows.sum()))]
    shape = (n_samples, n_aircraft)
    start = rng.uniform(0.0, sim.horizon_s, shape) if sim.horizon_s > 0 else np.zeros(shape)
    return Traffic(pairs[:, 0].reshape(shape), pairs[:, 1].reshape(shape), start)


def fly_shared(graph: StateGraph, traffic: Traffic, route_fn: RouteFn,
               sim: SimulateConfig) -> Trajectories:
    """Every aircraft of every sample on its own route, no conflict management."""
    routes = route_fn(traffic.origin.ravel(), traffic.destination.ravel())
    sample = np.repeat(np.arange(traffic.n_samples), traffic.n_aircraft)
    return build_trajectories(graph, routes, traffic.scheduled_s.ravel(), sim, sample=sample)


def fly_reservation(graph: StateGraph, traffic: Traffic, routes: RouteTable,
                    sim: SimulateConfig, progress: ProgressCallback = no_progress
                    ) -> Trajectories:
    """Every sample through the reservation baseline, samples concatenated."""
    parts = []
    cache: dict[int, np.ndarray] = {}
    for s in range(traffic.n_samples):
        for d in np.unique(traffic.destination[s]).tolist():
            if d not in cache:
                cache[d] = routes.ctg(d)
        parts.append(reserve_routes(graph, traffic.origin[s], traffic.destination[s],
                                    traffic.scheduled_s[s], cache, sim, sample=s))
        progress("reservation", s + 1, traffic.n_samples, aircraft=traffic.n_aircraft)
    return concat_trajectories(graph, parts, sim)


def concat_trajectories(graph: StateGraph, parts: list[Trajectories],
                        sim: SimulateConfig) -> Trajectories:
    """One :class:`Trajectories` of several (aircraft renumbered in order)."""
    routes = [r for p in parts for r in p.routes()]
    waits = [p.wait_s[f:f + n] - _turn_delays(graph, p, f, n, sim)
             for p in parts for f, n in zip(p.first_leg, p.n_legs, strict=True)]
    return build_trajectories(graph, routes, np.concatenate([p.scheduled_s for p in parts]),
                              sim, waits=waits,
                              sample=np.concatenate([p.sample for p in parts]),
                              origins=np.concatenate([p.origin for p in parts]))


def _turn_delays(graph: StateGraph, traj: Trajectories, first: int, n: int,
                 sim: SimulateConfig) -> np.ndarray:
    return turn_delay_s(graph, traj.theta_deg[first:first + n], sim)


def free_flow_s(routes: RouteTable, traffic: Traffic) -> np.ndarray:
    """Free-flow taxi time of each aircraft's optimal route, [S * N]."""
    best = routes.routes(traffic.origin.ravel(), traffic.destination.ravel())
    traj = build_trajectories(routes.graph, best)
    return traj.taxi_time_s


def summarize_flight(graph: StateGraph, traj: Trajectories, reference_s: np.ndarray,
                     sim: SimulateConfig) -> dict[str, float]:
    """Conflicts by type per 100 movements, taxi time and delay of one way of flying.

    Taxi time and delay are over the aircraft that moved; ``not_routed`` counts
    the others (no reservation-respecting route, or no valid policy move).
    """
    conflicts = detect_conflicts(graph, traj, sim, locate=False)
    out = summarize_conflicts(conflicts, traj.n_aircraft)
    moved = traj.moved
    delay = (traj.arrival_s - traj.scheduled_s - reference_s)[moved]
    taxi = traj.taxi_time_s[moved]
    n_samples = max(int(traj.sample.max()) + 1 if traj.n_aircraft else 1, 1)
    out.update({
        "not_routed": int((~moved).sum()),
        "taxi_time_mean_s": float(taxi.mean()) if len(taxi) else float("nan"),
        "taxi_time_total_s_per_sample": float(taxi.sum() / n_samples),
        "delay_mean_s": float(delay.mean()) if len(delay) else float("nan"),
        "delay_total_s_per_sample": float(delay.sum() / n_samples),
        "delay_max_s": float(delay.max()) if len(delay) else float("nan"),
        "delayed_share": float((delay > 1e-6).mean()) if len(delay) else float("nan"),
        "wait_mean_s": float(traj.delay_s[moved].mean()) if len(delay) else float("nan"),
    })
    return out


def traffic_experiment(graph: StateGraph, sim: SimulateConfig, *,
                       sizes: list[int] | None = None, samples: int | None = None,
                       route_fn: RouteFn | None = None, route_source: str = "router",
                       reservation: bool = True, routes: RouteTable | None = None,
                       departure_ok: np.ndarray | None = None,
                       progress: ProgressCallback = no_progress) -> pd.DataFrame:
    """The conflicts / delay table: one row per (aircraft count, way of flying).

    Parameters
    ----------
    sizes, samples
        Aircraft per sample and samples per size (default: ``sim.sizes``, ``sim.samples``).
    route_fn
        ``(origins, destinations) -> list of state arrays`` for the shared-policy
        rows (a policy's rollout); the optimal router's routes when omitted.
    route_source
        What ``route_fn`` is, recorded in the table (``router`` or a policy id).
    reservation
        Also fly the reservation baseline.
    departure_ok
        Nodes aircraft may depart from (:func:`draw_traffic`).

    Returns
    -------
    DataFrame
        Columns ``aircraft, method, route_source, samples, seconds`` then the
        figures of :func:`summarize_flight`.
    """
    routes = routes or RouteTable(graph)
    route_fn = route_fn or routes.routes
    rows = []
    for n in sizes or sim.sizes:
        traffic = draw_traffic(routes, n, samples or sim.samples, sim, seed=sim.seed + n,
                               departure_ok=departure_ok)
        reference = free_flow_s(routes, traffic)
        tic = time.perf_counter()
        shared = fly_shared(graph, traffic, route_fn, sim)
        row = summarize_flight(graph, shared, reference, sim)
        rows.append({"aircraft": n, "method": "shared", "route_source": route_source,
                     "samples": traffic.n_samples, "seconds": time.perf_counter() - tic, **row})
        log.info("Flew %s samples of %d aircraft on shared routes: %.2f conflicts per 100 "
                 "movements", f"{traffic.n_samples:,}", n, row["conflicts_per_100"])
        if reservation:
            tic = time.perf_counter()
            booked = fly_reservation(graph, traffic, routes, sim, progress)
            row = summarize_flight(graph, booked, reference, sim)
            rows.append({"aircraft": n, "method": "reservation", "route_source": "reservation",
                         "samples": traffic.n_samples, "seconds": time.perf_counter() - tic,
                         **row})
            log.info("Flew %s samples of %d aircraft with reservations: %d conflicts, mean "
                     "delay %.1f s", f"{traffic.n_samples:,}", n, row["conflicts"],
                     row["delay_mean_s"])
    table = pd.DataFrame(rows)
    ordered = ["aircraft", "method", "route_source", "samples", "movements", "conflicts",
               *[f"{k}_per_100" for k in CONFLICT_TYPES], "conflicts_per_100"]
    return table[ordered + [c for c in table.columns if c not in ordered]]

"""Seeded traffic samples and the many-aircraft experiment table (docs/design.md §8).

A traffic sample is ``N`` aircraft, each with a departure node, a destination
node and a scheduled start drawn uniformly in ``[0, simulate.horizon_s)``.
``pairs="random"`` draws (departure, destination) uniformly among all
reachable node pairs (unlike validation, which draws a pool of destinations
first, then departures for them), ``"operational"`` draws half departures
(stand or gate -> holding position or runway end) and half arrivals (the
reverse). Every pair is reachable under the cost model; when a policy flies
the sample, its departures are also limited to the nodes whose first moves fit
its slots (``departure_ok``, :func:`pipeline.rl.slots.departure_ok`).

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

from pipeline.config import ExecutionConfig, SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import AirgroundError, GraphError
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
    return summarize_parts([flight_part(graph, traj, reference_s, sim)])


@dataclass(frozen=True)
class FlightPart:
    """What :func:`summarize_parts` needs of some samples flown one way (a chunk's result).

    Per aircraft arrays (all aircraft, in order): ``moved``, ``delay_s`` (arrival -
    scheduled - free flow), ``taxi_time_s``, ``wait_s``; ``conflicts`` with ``sample``
    numbered from ``first_sample``.
    """

    conflicts: pd.DataFrame
    moved: np.ndarray
    delay_s: np.ndarray
    taxi_time_s: np.ndarray
    wait_s: np.ndarray
    n_samples: int
    seconds: float = 0.0


def flight_part(graph: StateGraph, traj: Trajectories, reference_s: np.ndarray,
                sim: SimulateConfig, *, first_sample: int = 0, seconds: float = 0.0
                ) -> FlightPart:
    """Detect the conflicts of some flown samples and keep the per-aircraft figures."""
    conflicts = detect_conflicts(graph, traj, sim, locate=False)
    conflicts["sample"] = conflicts["sample"] + first_sample
    n_samples = max(int(traj.sample.max()) + 1 if traj.n_aircraft else 1, 1)
    return FlightPart(conflicts, traj.moved, traj.arrival_s - traj.scheduled_s - reference_s,
                      traj.taxi_time_s, traj.delay_s, n_samples, seconds)


def summarize_parts(parts: list[FlightPart]) -> dict[str, float]:
    """The figures of :func:`summarize_flight` over parts, as if flown at once (same floats)."""
    conflicts = pd.concat([p.conflicts for p in parts], ignore_index=True)
    moved = np.concatenate([p.moved for p in parts])
    out = summarize_conflicts(conflicts, len(moved))
    delay = np.concatenate([p.delay_s for p in parts])[moved]
    taxi = np.concatenate([p.taxi_time_s for p in parts])[moved]
    wait = np.concatenate([p.wait_s for p in parts])[moved]
    n_samples = sum(p.n_samples for p in parts)
    out.update({
        "not_routed": int((~moved).sum()),
        "taxi_time_mean_s": float(taxi.mean()) if len(taxi) else float("nan"),
        "taxi_time_total_s_per_sample": float(taxi.sum() / n_samples),
        "delay_mean_s": float(delay.mean()) if len(delay) else float("nan"),
        "delay_total_s_per_sample": float(delay.sum() / n_samples),
        "delay_max_s": float(delay.max()) if len(delay) else float("nan"),
        "delayed_share": float((delay > 1e-6).mean()) if len(delay) else float("nan"),
        "wait_mean_s": float(wait.mean()) if len(delay) else float("nan"),
    })
    return out


@dataclass(frozen=True)
class _Flying:
    """What every chunk task of :func:`traffic_experiment` shares (one object-store copy)."""

    graph: StateGraph
    routes: RouteTable
    route_fn: RouteFn
    sim: SimulateConfig
    reservation: bool


@dataclass(frozen=True)
class Chunk:
    """Samples ``[first, first + len)`` of one aircraft count, drawn in the driver."""

    aircraft: int
    first: int
    traffic: Traffic
    reference_s: np.ndarray


def fly_chunk(flying: _Flying, chunk: Chunk) -> dict[str, FlightPart]:
    """Fly one chunk of samples each way (``shared``, ``reservation``): the task of the table."""
    graph, sim, traffic = flying.graph, flying.sim, chunk.traffic
    tic = time.perf_counter()
    shared = fly_shared(graph, traffic, flying.route_fn, sim)
    out = {"shared": flight_part(graph, shared, chunk.reference_s, sim, first_sample=chunk.first,
                                 seconds=time.perf_counter() - tic)}
    if flying.reservation:
        tic = time.perf_counter()
        booked = fly_reservation(graph, traffic, flying.routes, sim)
        out["reservation"] = flight_part(graph, booked, chunk.reference_s, sim,
                                         first_sample=chunk.first,
                                         seconds=time.perf_counter() - tic)
    return out


def traffic_experiment(graph: StateGraph, sim: SimulateConfig, *,
                       sizes: list[int] | None = None, samples: int | None = None,
                       route_fn: RouteFn | None = None, route_source: str = "router",
                       reservation: bool = True, routes: RouteTable | None = None,
                       departure_ok: np.ndarray | None = None,
                       execution: ExecutionConfig | None = None,
                       progress: ProgressCallback = no_progress) -> pd.DataFrame:
    """The conflicts / delay table: one row per (aircraft count, way of flying).

    The traffic of every size is drawn here (seeded, as one draw per size), then
    flown in chunks of ``execution.chunk_samples`` samples (:func:`fly_chunk`) on the
    ``execution`` engine (:func:`pipeline.execution.map_tasks`) and summarised per size
    as if flown at once. The table does not depend on the engine (``seconds`` aside,
    which is measured); another chunk size may change its floats in the last bits
    (trajectory times are accumulated per chunk).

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
    execution
        Where the chunks are flown (``execution`` section; default local).

    Returns
    -------
    DataFrame
        Columns ``aircraft, method, route_source, samples, seconds`` then the
        figures of :func:`summarize_flight`.

    Raises
    ------
    AirgroundError
        The first error a chunk failed with (the table needs every sample).
    """
    from pipeline.execution import map_tasks

    routes = routes or RouteTable(graph)
    execution = execution or ExecutionConfig()
    flying = _Flying(graph, routes, route_fn or routes.routes, sim, reservation)
    chunks = []
    for n in sizes or sim.sizes:
        traffic = draw_traffic(routes, n, samples or sim.samples, sim, seed=sim.seed + n,
                               departure_ok=departure_ok)
        reference = free_flow_s(routes, traffic).reshape(traffic.origin.shape)
        step = execution.chunk_samples
        chunks += [Chunk(n, lo, _samples(traffic, lo, lo + step), reference[lo:lo + step].ravel())
                   for lo in range(0, traffic.n_samples, step)]
    outcomes = map_tasks(fly_chunk, chunks, execution, context=flying,
                         on_done=lambda k, total: progress("experiment", k, total,
                                                           step="sample chunks"))
    for outcome in outcomes:
        if not outcome.ok:
            raise outcome.exception or AirgroundError(
                f"a chunk of traffic samples failed ({outcome.error}); run again, or with "
                "execution.engine=local to see the error where it happens.")
    rows = []
    for n in dict.fromkeys(c.aircraft for c in chunks):
        mine = [o.get() for c, o in zip(chunks, outcomes, strict=True) if c.aircraft == n]
        for method in ("shared", "reservation") if reservation else ("shared",):
            parts = [m[method] for m in mine]
            row = summarize_parts(parts)
            rows.append({"aircraft": n, "method": method,
                         "route_source": route_source if method == "shared" else method,
                         "samples": sum(p.n_samples for p in parts),
                         "seconds": sum(p.seconds for p in parts), **row})
            log.info("Flew %s samples of %d aircraft (%s): %d conflicts, mean delay %.1f s",
                     f"{rows[-1]['samples']:,}", n, method, row["conflicts"],
                     row["delay_mean_s"])
    table = pd.DataFrame(rows)
    ordered = ["aircraft", "method", "route_source", "samples", "movements", "conflicts",
               *[f"{k}_per_100" for k in CONFLICT_TYPES], "conflicts_per_100"]
    return table[ordered + [c for c in table.columns if c not in ordered]]


def _samples(traffic: Traffic, lo: int, hi: int) -> Traffic:
    return Traffic(traffic.origin[lo:hi], traffic.destination[lo:hi], traffic.scheduled_s[lo:hi])

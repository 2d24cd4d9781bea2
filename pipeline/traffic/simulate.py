"""The ``simulate`` stage: many aircraft with one shared policy, in time, with conflicts.

Reads the graph (an annotate-segments artifact) and a policy (a ``train``
artifact; ``policy_ref="router"`` flies the optimal router's routes instead,
which an optimal policy reproduces). The traffic is a schedule file, else
``simulate.n_aircraft`` seeded random pairs with start times in
``[0, simulate.horizon_s)`` (:func:`pipeline.traffic.experiment.draw_traffic`).

Schedule file (CSV or Parquet): one row per aircraft, columns ``departure``
and ``destination`` (any endpoint name :mod:`pipeline.endpoints` resolves:
OSM node id, stand/gate ref, ``hold:...``, runway designator) and optional
``start_s`` (seconds, default 0).

Artifact (stage ``simulate``, schema 1):

- ``aircraft.parquet``: per aircraft, endpoints, reached, nodes of its route
  and of the optimal one, ``delta`` (validation's success coefficient),
  scheduled/arrival times, taxi time; the reservation baseline's start,
  arrival, taxi time and delay beside it;
- ``trajectories.parquet``: the time-stamped legs (``method`` shared or
  reservation);
- ``conflicts.parquet``: every conflict (``method`` shared or reservation;
  the latter is empty by construction), with time, place, aircraft, type;
- ``routes.json``: each aircraft's route as OSM node ids; ``routes.geojson``:
  the same as lon/lat LineStrings (``method`` shared or reservation), for
  QGIS and the report's figures (:mod:`pipeline.traffic.figures`);
- ``tracks.parquet``: position samples every ``tracks.rate_s`` in the layout of
  the ``traffic`` library (:mod:`pipeline.traffic.tracks`); every output carries
  the flight names (a schedule's ``flight`` / ``callsign`` columns);
- ``experiment.parquet`` when ``samples`` is given: the conflicts / delay
  table of :func:`pipeline.traffic.experiment.traffic_experiment`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.artifacts import ArtifactStore, StageResult, sha256_file
from pipeline.config import Config, SimulateConfig, section_dict, validate_config
from pipeline.cost_model import StateGraph
from pipeline.errors import InputDataError, UsageError
from pipeline.network import load_network
from pipeline.paths import check_input_file, utf8_problem
from pipeline.progress import ProgressCallback, no_progress
from pipeline.router import RouteTable
from pipeline.runways import schedule_node
from pipeline.stages import SIMULATE
from pipeline.traffic.conflicts import CONFLICT_TYPES, detect_conflicts, summarize_conflicts
from pipeline.traffic.experiment import (
    Traffic,
    draw_traffic,
    traffic_experiment,
)
from pipeline.traffic.figures import routes_geojson
from pipeline.traffic.reservation import reserve_routes
from pipeline.traffic.tracks import flight_names, named_features, sample_tracks, with_flights
from pipeline.traffic.trajectory import Trajectories, build_trajectories

log = logging.getLogger(__name__)

ROUTER = "router"


@dataclass(frozen=True)
class Flight:
    """One simulated traffic sample: routes, trajectories and conflicts of both methods."""

    traffic: Traffic
    aircraft: pd.DataFrame
    shared: Trajectories
    reservation: Trajectories
    conflicts: pd.DataFrame
    summary: dict[str, Any]


def run_simulate(store: ArtifactStore, config: Config, policy_ref: str = "latest",
                 graph_ref: str = "latest", *, n_aircraft: int | None = None,
                 schedule: Path | None = None, seed: int | None = None,
                 samples: int | None = None, force: bool = False,
                 progress: ProgressCallback = no_progress) -> StageResult:
    """Simulate one traffic sample (and optionally the experiment table) into an artifact.

    Parameters
    ----------
    policy_ref
        ``latest``, a train artifact id or path, or ``"router"`` for optimal routes.
    n_aircraft, seed
        Override ``simulate.n_aircraft`` and ``simulate.seed``.
    schedule
        CSV or Parquet schedule (see the module doc); replaces the random draw.
    samples
        Also run the experiment table with this many samples per size in
        ``simulate.sizes``.

    Raises
    ------
    ArtifactError
        Missing or stale graph or policy.
    InputDataError
        An unreadable schedule, or endpoints it names that the graph lacks.
    """
    sim = _section(config.simulate, n_aircraft, seed, samples)
    net, graph_art = load_network(store, graph_ref)
    policy = None if policy_ref == ROUTER else _load_policy(store, policy_ref)
    graph = (StateGraph.build(net, config.route) if policy is None
             else policy.prepare_graph(net, config.route, graph_art.label))
    inputs = [graph_art] + ([policy.artifact] if policy is not None and policy.artifact else [])
    extra = {"schedule": sha256_file(schedule)} if schedule is not None else {}
    read = {"simulate": section_dict(sim), "route": section_dict(config.route),
            "routes_from": ROUTER if policy is None else "policy",
            "experiment": samples is not None, "tracks": section_dict(config.tracks)}
    writer, done = store.begin(SIMULATE, graph_art.label, config=read, inputs=inputs,
                               extra_inputs=extra, force=force)
    if done is not None:
        return done
    progress("simulate", 0, 3, step="routes")
    routes = RouteTable(graph)
    departs = departure_mask(graph, policy)
    traffic = (read_schedule(schedule, graph) if schedule is not None
               else draw_traffic(routes, sim.n_aircraft, 1, sim, departure_ok=departs))
    flight = simulate_traffic(graph, traffic, routes, sim, policy, progress=progress)
    progress("simulate", 1, 3, step="experiment" if samples else "writing")
    with writer:
        names = flight_names(traffic.n_aircraft, config.tracks, schedule, graph,
                             (traffic.origin[0], traffic.destination[0]))
        writer.write_table("aircraft.parquet", with_flights(flight.aircraft, names))
        legs = pd.concat([flight.shared.legs_frame(graph).assign(method="shared"),
                          flight.reservation.legs_frame(graph).assign(method="reservation")],
                         ignore_index=True)
        writer.write_table("trajectories.parquet", with_flights(legs, names))
        writer.write_table("conflicts.parquet", with_flights(with_flights(
            flight.conflicts, names, "aircraft_a", "_a"), names, "aircraft_b", "_b"))
        writer.write_table("tracks.parquet", sample_tracks(
            {"shared": flight.shared, "reservation": flight.reservation}, graph, config.tracks,
            names))
        writer.write_json("routes.json", {
            "aircraft": [{"aircraft": int(i), "flight": names["flight"][i], "nodes": [
                int(x) for x in graph.net.node_ids[_nodes(graph, r, o)]]} for i, (r, o) in
                enumerate(zip(flight.shared.routes(), flight.shared.origin, strict=True))]})
        writer.write_json("routes.geojson", named_features(routes_geojson(
            graph.net.segments, graph.net.node_ids,
            {"shared": flight.shared.routes(), "reservation": flight.reservation.routes()}),
            names))
        summary = dict(flight.summary)
        if samples is not None:
            route_fn = route_function(graph, policy, routes, sim.step_limit_alpha)
            table = traffic_experiment(graph, sim, route_fn=route_fn,
                                       route_source=route_source_name(policy), routes=routes,
                                       departure_ok=departs, execution=config.execution,
                                       progress=progress)
            writer.write_table("experiment.parquet", table)
            summary["experiment_rows"] = len(table)
        result = store.finish(writer, summary)
    progress("simulate", 3, 3, step="done")
    return result


def simulate_traffic(graph: StateGraph, traffic: Traffic, routes: RouteTable,
                     sim: SimulateConfig, policy: Any = None,
                     progress: ProgressCallback = no_progress) -> Flight:
    """Fly one sample with the shared policy (or the router) and with reservations.

    ``progress("simulate", 0, 3, step=...)`` names each step as it starts (routes,
    trajectories, reservations, conflicts), so a long run shows where it is.
    """
    origin, dest = traffic.origin[0], traffic.destination[0]
    start = traffic.scheduled_s[0]
    optimal = routes.routes(origin, dest)
    if policy is None:
        flown, reached = optimal, np.ones(len(origin), bool)
    else:
        progress("simulate", 0, 3, step="policy routes", aircraft=len(origin))
        flown, reached = policy_routes(graph, policy, origin, dest, sim.step_limit_alpha)
    progress("simulate", 0, 3, step="trajectories", aircraft=len(origin))
    shared = build_trajectories(graph, flown, start, sim, origins=origin)
    unrouted: dict[int, str] = {}
    progress("simulate", 0, 3, step="reservations", aircraft=len(origin))
    booked = reserve_routes(graph, origin, dest, start,
                            {int(d): routes.ctg(int(d)) for d in np.unique(dest)}, sim,
                            unrouted=unrouted)
    progress("simulate", 0, 3, step="conflicts", aircraft=len(origin))
    conflicts = pd.concat([detect_conflicts(graph, shared, sim).assign(method="shared"),
                           detect_conflicts(graph, booked, sim).assign(method="reservation")],
                          ignore_index=True)
    aircraft = _aircraft_table(graph, traffic, optimal, flown, reached, shared, booked,
                               unrouted)
    summary = _summary(aircraft, conflicts, route_source_name(policy))
    log.info("Simulated %d aircraft: %d reached (%d made no move), %d conflicts (shared), "
             "%d (reservation, %d not routable)", len(origin), summary["reached"],
             summary["no_move"], summary["conflicts"], summary["reservation_conflicts"],
             summary["reservation_not_routable"])
    return Flight(traffic, aircraft, shared, booked, conflicts, summary)


def policy_routes(graph: StateGraph, policy: Any, origins: np.ndarray, destinations: np.ndarray,
                  alpha: float = 3.0) -> tuple[list[np.ndarray], np.ndarray]:
    """The shared policy's greedy routes (batched rollout) and whether each reached.

    An aircraft that has not arrived after ``ceil(alpha * N_optimal)`` moves stops
    where it is (its trajectory ends there) and is not reached; one whose policy
    makes no valid move gets an empty route (it stays at its departure, not reached).
    """
    from pipeline.rl.policy import rollout

    pairs = np.column_stack([origins, destinations])
    frame = rollout(policy, graph, pairs, greedy=True, alpha=alpha)
    routes = [np.asarray(path, np.int64) for path in frame["state_path"]]
    reached = frame["reached"].to_numpy(bool) & np.array([len(r) > 0 for r in routes], bool)
    stuck = sum(len(r) == 0 for r in routes)
    if stuck:
        log.warning("The policy made no valid move for %d of %d aircraft (not reached); "
                    "validate the policy (`airground validate`).", stuck, len(routes))
    return routes, reached


def read_schedule(path: Path, graph: StateGraph) -> Traffic:
    """A schedule file as one traffic sample (see the module doc).

    Raises
    ------
    InputDataError
        Unreadable file, missing columns, unknown endpoints or negative start times.
    """
    from pipeline.endpoints import EndpointIndex

    check_input_file(path, "schedule", "pass a CSV or Parquet file with columns departure, "
                                       "destination[, start_s]")
    try:
        frame = (pd.read_parquet(path) if path.suffix.lower() in {".parquet", ".pq"}
                 else pd.read_csv(path, dtype={"departure": str, "destination": str}))
    except UnicodeDecodeError:  # pandas' offset is within a buffer: find the file's own
        raise InputDataError(f"schedule {path} is not UTF-8 text ({utf8_problem(path)}); save "
                             "it as UTF-8.") from None
    except (OSError, ValueError) as exc:
        raise InputDataError(f"schedule {path} cannot be read ({exc}); pass a CSV or Parquet "
                             "file with columns departure, destination[, start_s].") from None
    missing = [c for c in ("departure", "destination") if c not in frame]
    if missing or frame.empty:
        raise InputDataError(f"schedule {path} lacks {missing or 'rows'}; expected columns "
                             "departure, destination and optionally start_s.")
    index = EndpointIndex(graph.net)
    origin, dest = [], []
    csv = path.suffix.lower() not in {".parquet", ".pq"}
    for number, (a, b) in enumerate(zip(frame["departure"], frame["destination"], strict=True),
                                    start=1):
        try:
            origin.append(schedule_node(graph, index.resolve(str(a), "departure"), "departure"))
            dest.append(schedule_node(graph, index.resolve(str(b), "destination"),
                                      "destination"))
        except Exception as exc:  # RoutingError / GraphError from the endpoint index
            line = f" (line {number + 1})" if csv else ""
            raise InputDataError(f"schedule {path}, row {number}{line}: {exc}") from None
    start = (pd.to_numeric(frame["start_s"], errors="coerce").to_numpy(float)
             if "start_s" in frame else np.zeros(len(frame)))
    bad = np.flatnonzero(~(np.isfinite(start) & (start >= 0)))
    if len(bad):
        raise InputDataError(f"schedule {path}, row {bad[0] + 1}: start_s "
                             f"{frame['start_s'].iloc[bad[0]]!r} is not a number of seconds "
                             f">= 0 ({len(bad)} such row(s)); fix the start_s column.")
    return Traffic(np.array([origin], np.int64), np.array([dest], np.int64), start[None, :])


def _aircraft_table(graph: StateGraph, traffic: Traffic, optimal: list[np.ndarray],
                    flown: list[np.ndarray], reached: np.ndarray, shared: Trajectories,
                    booked: Trajectories, unrouted: dict[int, str]) -> pd.DataFrame:
    from pipeline.metrics import success_coefficient

    frame = shared.aircraft_frame(graph).drop(columns=["sample", "delay_s"])
    frame["destination"] = graph.net.node_ids[traffic.destination[0]]  # asked, not reached
    n_opt = np.array([len(r) + 1 for r in optimal])
    n_agent = np.array([len(r) + 1 for r in flown])
    frame["reached"] = reached & (shared.destination == traffic.destination[0])
    frame["no_move"] = ~shared.moved
    frame["n_optimal"] = n_opt
    frame["delta"] = success_coefficient(n_opt, n_agent, frame["reached"].to_numpy())
    frame["not_reached_reason"] = [
        None if ok else "no valid move" if len(r) == 0 else "step limit"
        for ok, r in zip(frame["reached"], flown, strict=True)]
    frame["cost_s"] = [graph.route_cost(r) if len(r) else np.nan for r in flown]
    frame["cost_optimal_s"] = [graph.route_cost(r) for r in optimal]
    free = build_trajectories(graph, optimal).taxi_time_s
    frame["reservation_start_s"] = booked.start_s
    frame["reservation_arrival_s"] = booked.arrival_s
    frame["reservation_taxi_time_s"] = booked.taxi_time_s
    delay = booked.arrival_s - booked.scheduled_s - free
    frame["reservation_delay_s"] = np.where(np.abs(delay) < 1e-6, 0.0, delay)
    frame["reservation_routed"] = booked.moved
    frame["reservation_reason"] = [unrouted.get(i) for i in range(len(frame))]
    return frame


def _summary(aircraft: pd.DataFrame, conflicts: pd.DataFrame, source: str) -> dict[str, Any]:
    shared = conflicts[conflicts["method"] == "shared"]
    booked = conflicts[conflicts["method"] == "reservation"]
    counts = summarize_conflicts(shared, len(aircraft))
    out: dict[str, Any] = {
        "aircraft": len(aircraft), "routes_from": source,
        "reached": int(aircraft["reached"].sum()),
        "no_move": int(aircraft["no_move"].sum()),
        "delta_mean": float(aircraft["delta"].mean()),
        "optimal_routes": int((aircraft["cost_s"] - aircraft["cost_optimal_s"]).abs()
                              .lt(1e-6).sum()),
        "conflicts": int(counts["conflicts"]),
        **{f"{k}_conflicts": int(counts[f"{k}_conflicts"]) for k in CONFLICT_TYPES},
        "conflicting_pairs": int(counts["conflicting_pairs"]),
        "taxi_time_total_s": float(aircraft["taxi_time_s"].sum()),
        "last_arrival_s": float(aircraft["arrival_s"].max()),
        "reservation_conflicts": len(booked),
        "reservation_not_routable": int((~aircraft["reservation_routed"]).sum()),
        "reservation_taxi_time_total_s": float(aircraft["reservation_taxi_time_s"].sum()),
        "reservation_delay_total_s": float(aircraft["reservation_delay_s"].sum()),
        "reservation_last_arrival_s": float(aircraft["reservation_arrival_s"].max()),
    }
    return out


def _section(sim: SimulateConfig, n_aircraft: int | None, seed: int | None,
             samples: int | None) -> SimulateConfig:
    update: dict[str, Any] = {}
    if n_aircraft is not None:
        if n_aircraft < 1:
            raise UsageError(f"--aircraft {n_aircraft}: expected at least 1 aircraft.")
        update["n_aircraft"] = n_aircraft
    if seed is not None:
        update["seed"] = seed
    if samples is not None:
        if samples < 1:
            raise UsageError(f"--samples {samples}: expected at least 1 sample.")
        update["samples"] = samples
    return validate_config(SimulateConfig, {**sim.model_dump(), **update}, "simulate options")


def _load_policy(store: ArtifactStore, ref: str) -> Any:
    from pipeline.rl.policy import load_policy

    return load_policy(store, ref)


def route_source_name(policy: Any) -> str:
    """``router``, or ``policy:<artifact id>``."""
    if policy is None:
        return ROUTER
    return f"policy:{policy.artifact.id}" if policy.artifact is not None else "policy"


def route_function(graph: StateGraph, policy: Any, routes: RouteTable, alpha: float = 3.0
                   ) -> Any:
    """``(origins, destinations) -> routes``: the policy's rollout, or the router's routes."""
    if policy is None:
        return routes.routes
    return lambda o, d: policy_routes(graph, policy, o, d, alpha)[0]


def _nodes(graph: StateGraph, states: np.ndarray, origin: int) -> np.ndarray:
    return np.concatenate([[origin], graph.head[states]]).astype(np.int64)



def departure_mask(graph: StateGraph, policy: Any) -> np.ndarray | None:
    """Nodes a policy can depart from (its slots must fit); None for the router."""
    if policy is None:
        return None
    from pipeline.rl.slots import departure_ok

    n = int(policy.slots_for(graph)) if hasattr(policy, "slots_for") else int(policy.n_max)
    return departure_ok(graph, n)

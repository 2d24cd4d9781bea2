"""The ``simulate`` stage: many aircraft in time, separation checked in metres.

Reads the graph (an annotate-segments artifact) and a policy (a ``train``
artifact; ``policy_ref="router"`` flies the optimal router's routes instead,
which an optimal policy reproduces). The traffic is a schedule file, else
``simulate.n_aircraft`` seeded aircraft with start times in
``[0, simulate.horizon_s)`` (:func:`pipeline.traffic.experiment.draw_traffic`;
``simulate.pairs: operational`` by default: departures to a runway, arrivals
from one, :mod:`pipeline.traffic.operations`). The same seed draws the same
traffic whatever flies it (router or policy): an aircraft a policy cannot move
counts as not reached.

Two ways to fly it, judged by the same exact geometric detector
(:func:`pipeline.traffic.separation.detect_encounters`, DESIGN §8):

- ``shared``: every aircraft on its own route (the policy's or the router's),
  no conflict management (the study);
- the planner ``simulate.planner`` (``fcfs``, ``sipp``, ``best_of_k``, ``pbs``;
  :mod:`pipeline.traffic.zone_experiment`): zone-time reservations with
  runway occupancy, zero encounters by construction (checked by the tests
  with an independent sampler). PBS past its time limit falls back to
  best-of-K (``planner_fallback`` in the summary).

Schedule file (CSV or Parquet): one row per aircraft, columns ``departure``
and ``destination`` (any endpoint name :mod:`pipeline.endpoints` resolves:
OSM node id, stand/gate ref, ``hold:...``, runway designator) and optional
``start_s`` (seconds, default 0).

Artifact (stage ``simulate``, schema 3):

- ``aircraft.parquet``: per aircraft, endpoints, reached, nodes of its route
  and of the optimal one, ``delta`` (validation's success coefficient),
  scheduled/arrival times, taxi time, ``role`` and ``runway`` (operational
  traffic); the planner's start, arrival, taxi time and delay (``planned_*``;
  delay against the fastest route's free-flow time, never negative) beside it;
- ``trajectories.parquet``: the time-stamped legs (``method``: ``shared`` or
  the planner's name);
- ``encounters.parquet``: every loss of separation (``method``, ``aircraft_a``,
  ``aircraft_b``, start, end, minimum distance, where, ``kind``: at_node /
  following / head_on / converging / crossing), once per encounter;
- ``incursions.parquet``: aircraft within a runway's blocked pieces while it is
  occupied by another's take-off roll or landing
  (:func:`pipeline.traffic.operations.runway_incursions`);
- ``routes.json``: each aircraft's route as OSM node ids; ``routes.geojson``:
  the same as lon/lat LineStrings (``method``), for QGIS and the report's
  figures (:mod:`pipeline.traffic.figures`);
- ``tracks.parquet``: position samples every ``tracks.rate_s`` in the layout of
  the ``traffic`` library (:mod:`pipeline.traffic.tracks`); every output carries
  the flight names (a schedule's ``flight`` / ``callsign`` columns);
- ``experiment.parquet`` when ``samples`` is given: the planners' table
  (:func:`pipeline.traffic.zone_experiment.zone_table`), one row per
  (``aircraft`` per sample in ``simulate.sizes``, method in ``simulate.methods``).
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.artifacts import CACHE, ArtifactStore, StageResult, sha256_file
from pipeline.config import Config, SimulateConfig, ZonesConfig, section_dict, validate_config
from pipeline.cost_model import StateGraph
from pipeline.errors import InputDataError, UsageError
from pipeline.network import load_network
from pipeline.paths import check_input_file, utf8_problem
from pipeline.progress import ProgressCallback, no_progress
from pipeline.router import RouteTable
from pipeline.runways import schedule_node
from pipeline.stages import SIMULATE
from pipeline.traffic.experiment import Traffic, draw_traffic
from pipeline.traffic.figures import routes_geojson
from pipeline.traffic.operations import ROLE_NAMES, runway_incursions
from pipeline.traffic.separation import detect_encounters, summarize_encounters
from pipeline.traffic.tracks import flight_names, named_features, sample_tracks, with_flights
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_experiment import plan_sample, with_agent_methods, zone_table
from pipeline.traffic.zone_search import TimeModel, delays_s, free_flow_s
from pipeline.traffic.zones import ConflictZones, zones_for

log = logging.getLogger(__name__)

ROUTER = "router"


@dataclass(frozen=True)
class Flight:
    """One simulated traffic sample: trajectories, encounters and incursions of both ways."""

    traffic: Traffic
    aircraft: pd.DataFrame
    shared: Trajectories
    planned: Trajectories
    planner: str
    encounters: pd.DataFrame
    incursions: pd.DataFrame
    summary: dict[str, Any]


def run_simulate(store: ArtifactStore, config: Config, policy_ref: str = "latest",
                 graph_ref: str = "latest", *, n_aircraft: int | None = None,
                 schedule: Path | None = None, seed: int | None = None,
                 samples: int | None = None, force: bool = False,
                 progress: ProgressCallback = no_progress) -> StageResult:
    """Simulate one traffic sample (and optionally the planners' table) into an artifact.

    Parameters
    ----------
    policy_ref
        ``latest``, a train artifact id or path, or ``"router"`` for optimal routes.
    n_aircraft, seed
        Override ``simulate.n_aircraft`` and ``simulate.seed``.
    schedule
        CSV or Parquet schedule (see the module doc); replaces the random draw.
    samples
        Also run the planners' table with this many samples per size in
        ``simulate.sizes`` (methods ``simulate.methods``).

    Raises
    ------
    ArtifactError
        Missing or stale graph or policy.
    InputDataError
        An unreadable schedule, or endpoints it names that the graph lacks.
    ConfigError
        Runways in ``simulate`` the graph lacks.
    """
    sim = _section(config.simulate, n_aircraft, seed, samples)
    net, graph_art = load_network(store, graph_ref)
    policy = None if policy_ref == ROUTER else _load_policy(store, policy_ref)
    graph = (StateGraph.build(net, config.route) if policy is None
             else policy.prepare_graph(net, config.route, graph_art.label))
    inputs = [graph_art] + ([policy.artifact] if policy is not None and policy.artifact else [])
    extra = {"schedule": sha256_file(schedule)} if schedule is not None else {}
    read = {"simulate": section_dict(sim), "route": section_dict(config.route),
            "zones": section_dict(config.zones),
            "routes_from": ROUTER if policy is None else "policy",
            "experiment": samples is not None, "tracks": section_dict(config.tracks)}
    writer, done = store.begin(SIMULATE, graph_art.label, config=read, inputs=inputs,
                               extra_inputs=extra, force=force)
    if done is not None:
        return done
    progress("simulate", 0, 3, step="routes")
    routes = RouteTable(graph)
    traffic = (read_schedule(schedule, graph, sim) if schedule is not None
               else draw_traffic(routes, sim.n_aircraft, 1, sim))
    zcfg = config.zones
    zones = zones_for(graph, sim.separation_m, piece_m=zcfg.piece_m,
                      strip_half_width_m=zcfg.strip_half_width_m)
    flight = simulate_traffic(zones, traffic, routes, sim, zcfg, policy, progress=progress)
    progress("simulate", 1, 3, step="experiment" if samples else "writing")
    with writer:
        names = flight_names(traffic.n_aircraft, config.tracks, schedule, graph,
                             (traffic.origin[0], traffic.destination[0]))
        methods = {"shared": flight.shared, flight.planner: flight.planned}
        writer.write_table("aircraft.parquet", with_flights(flight.aircraft, names))
        legs = pd.concat([t.legs_frame(graph).assign(method=m) for m, t in methods.items()],
                         ignore_index=True)
        writer.write_table("trajectories.parquet", with_flights(legs, names))
        writer.write_table("encounters.parquet", with_flights(with_flights(
            flight.encounters, names, "aircraft_a", "_a"), names, "aircraft_b", "_b"))
        writer.write_table("incursions.parquet", with_flights(with_flights(
            flight.incursions, names, "aircraft_a", "_a"), names, "aircraft_b", "_b"))
        writer.write_table("tracks.parquet", sample_tracks(methods, graph, config.tracks,
                                                           names))
        writer.write_json("routes.json", {
            "aircraft": [{"aircraft": int(i), "flight": names["flight"][i], "nodes": [
                int(x) for x in graph.net.node_ids[_nodes(graph, r, o)]]} for i, (r, o) in
                enumerate(zip(flight.shared.routes(), flight.shared.origin, strict=True))]})
        writer.write_json("routes.geojson", named_features(routes_geojson(
            graph.net.segments, graph.net.node_ids,
            {m: t.routes() for m, t in methods.items()}), names))
        summary = dict(flight.summary)
        chunks = store.root / CACHE / f"simulate-{writer.fingerprint}"
        if samples is not None:
            agent = as_agent(policy)
            if agent is not None:
                agent.shield_mode = sim.shield
            table = experiment_table(zones, routes, sim, zcfg, config, progress,
                                     route_fn=None if agent is not None else route_function(
                                         graph, policy, routes, sim.step_limit_alpha),
                                     route_source=ROUTER if agent is not None
                                     else route_source_name(policy), cache_dir=chunks,
                                     agent=agent)
            writer.write_table("experiment.parquet", table)
            summary["experiment_rows"] = len(table)
        result = store.finish(writer, summary)
    shutil.rmtree(chunks, ignore_errors=True)  # the artifact holds the table now
    progress("simulate", 3, 3, step="done")
    return result


def experiment_table(zones: ConflictZones, routes: RouteTable, sim: SimulateConfig,
                     zcfg: ZonesConfig, config: Config,
                     progress: ProgressCallback = no_progress, *, route_fn: Any = None,
                     route_source: str = ROUTER, cache_dir: Path | None = None,
                     agent: Any = None) -> pd.DataFrame:
    """The planners' table for every size in ``simulate.sizes`` (seed ``simulate.seed + size``).

    ``route_fn``: the shared rows' routes (:func:`route_function`); ``cache_dir``: where
    finished chunks are kept, one folder per size (a re-run of an interrupted
    ``simulate --samples`` re-plans only the rest). ``agent``: a traffic-aware policy
    (:func:`pipeline.traffic.traffic_train.as_agent`), whose rows
    (:func:`~pipeline.traffic.zone_experiment.with_agent_methods`) are added to
    ``simulate.methods``.
    """
    methods: list[str] = with_agent_methods(sim.methods) if agent is not None else list(
        sim.methods)
    parts = []
    for n in sim.sizes:
        traffic = draw_traffic(routes, n, sim.samples, sim, seed=sim.seed + n)
        table = zone_table(zones, routes, traffic, sim, zcfg, methods,
                           execution=config.execution, progress=progress, route_fn=route_fn,
                           route_source=route_source,
                           cache_dir=None if cache_dir is None else cache_dir / f"size-{n}",
                           agent=agent)
        parts.append(table.assign(aircraft=n))
        log.info("Planned %s samples of %d aircraft with %s", f"{sim.samples:,}", n,
                 ", ".join(methods))
    table = pd.concat(parts, ignore_index=True)
    return table[["aircraft", *[c for c in table.columns if c != "aircraft"]]]


def simulate_traffic(zones: ConflictZones, traffic: Traffic, routes: RouteTable,
                     sim: SimulateConfig, zcfg: ZonesConfig | None = None, policy: Any = None,
                     progress: ProgressCallback = no_progress) -> Flight:
    """Fly one sample with the shared policy (or the router) and with ``simulate.planner``.

    ``progress("simulate", 0, 3, step=...)`` names each step as it starts (routes,
    trajectories, planning, encounters), so a long run shows where it is.
    """
    graph, zcfg = zones.graph, zcfg or ZonesConfig()
    origin, dest = traffic.origin[0], traffic.destination[0]
    start = traffic.scheduled_s[0]
    optimal = routes.routes(origin, dest)
    agent = as_agent(policy)
    if agent is not None:  # a traffic-aware policy flies (and holds, slows) as it goes
        progress("simulate", 0, 3, step="traffic policy", aircraft=len(origin))
        shared = agent.fly_sample(zones, traffic, 0, sim)[0]
        flown = shared.routes()
        reached = np.array([len(r) > 0 and graph.head[r[-1]] == d
                            for r, d in zip(flown, dest, strict=True)], bool)
    elif policy is None:
        flown, reached = optimal, np.ones(len(origin), bool)
    else:
        progress("simulate", 0, 3, step="policy routes", aircraft=len(origin))
        flown, reached = policy_routes(graph, policy, origin, dest, sim.step_limit_alpha)
    if agent is None:
        progress("simulate", 0, 3, step="trajectories", aircraft=len(origin))
        shared = build_trajectories(graph, flown, start, sim, origins=origin)
    progress("simulate", 0, 3, step=f"planning ({sim.planner})", aircraft=len(origin))
    model = TimeModel(graph, sim)
    planner, fallback = sim.planner, False
    plan = plan_sample(planner, zones, model, routes, traffic, 0, sim, zcfg, progress=progress)
    if plan is None:  # PBS past its time limit: the prioritised plan
        planner, fallback = "best_of_k", True
        plan = plan_sample(planner, zones, model, routes, traffic, 0, sim, zcfg)
    assert plan is not None  # only PBS gives up
    planned, seconds = plan.traj, plan.seconds
    progress("simulate", 0, 3, step="encounters", aircraft=len(origin))
    ops = traffic.ops(zones, 0, sim)
    flights = {"shared": shared, sim.planner: planned}
    found: dict[str, pd.DataFrame] = {m: detect_encounters(zones, t, progress,
                                                           f"encounters ({m})")
                                      for m, t in flights.items()}
    encounters = pd.concat([_named(f).assign(method=m) for m, f in found.items()],
                           ignore_index=True)
    incursions = pd.concat([_named(runway_incursions(zones, t, ops, dest)).assign(method=m)
                            for m, t in flights.items()], ignore_index=True)
    free = free_flow_s(model, origin, dest)
    aircraft = _aircraft_table(graph, traffic, optimal, flown, reached, shared, planned, free)
    summary = _summary(aircraft, found, incursions, route_source_name(policy), sim.planner,
                       seconds)
    summary["planner_fallback"] = planner if fallback else None
    log.info("Simulated %d aircraft: %d reached (%d made no move), %d encounters (shared), "
             "%d (%s)", len(origin), summary["reached"], summary["no_move"],
             summary["encounters"], summary["planner_encounters"], sim.planner)
    return Flight(traffic, aircraft, shared, planned, sim.planner, encounters, incursions,
                  summary)


def as_agent(policy: Any) -> Any:
    """:func:`pipeline.traffic.traffic_train.as_agent`, imported only for a traffic policy
    (the router's and the single-aircraft policy's runs do not load torchrl for it)."""
    if policy is None or "traffic" not in getattr(policy, "signature", {}):
        return None
    from pipeline.traffic.traffic_train import as_agent as agent_of

    return agent_of(policy)


def _named(frame: pd.DataFrame) -> pd.DataFrame:
    """``a, b`` as ``aircraft_a, aircraft_b`` (the artifact's and the tracks' names)."""
    return frame.rename(columns={"a": "aircraft_a", "b": "aircraft_b"}).drop(
        columns=[c for c in ("sample",) if c in frame])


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


def read_schedule(path: Path, graph: StateGraph, sim: SimulateConfig | None = None) -> Traffic:
    """A schedule file as one traffic sample (see the module doc).

    A runway designator as destination makes the aircraft a departure on that
    runway, as departure an arrival (runway occupancy,
    :mod:`pipeline.traffic.operations`).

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
    from pipeline.traffic.operations import ARRIVAL, DEPARTURE, NONE

    index = EndpointIndex(graph.net)
    origin, dest, role, runway = [], [], [], []
    names: list[str] = []
    refs: list[str] = []
    csv = path.suffix.lower() not in {".parquet", ".pq"}
    for number, (a, b) in enumerate(zip(frame["departure"], frame["destination"], strict=True),
                                    start=1):
        try:
            end_a = index.resolve(str(a), "departure")
            end_b = index.resolve(str(b), "destination")
            origin.append(schedule_node(graph, end_a, "departure"))
            dest.append(schedule_node(graph, end_b, "destination"))
            used = end_b.runway or end_a.runway
            role.append(NONE if used is None else DEPARTURE if end_b.runway else ARRIVAL)
            if used is not None and used.name not in names:
                names.append(used.name)
                refs.append(used.ref)
            runway.append(-1 if used is None else names.index(used.name))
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
    if sim is not None and any(r == ARRIVAL for r in role):
        from pipeline.traffic.operations import space_arrivals

        start = space_arrivals(start[None, :], np.array([role]), np.array([runway]),
                               sim.landing_s)[0]
    return Traffic(np.array([origin], np.int64), np.array([dest], np.int64), start[None, :],
                   np.array([role], np.int8), np.array([runway], np.int64), tuple(names),
                   tuple(refs))


def _aircraft_table(graph: StateGraph, traffic: Traffic, optimal: list[np.ndarray],
                    flown: list[np.ndarray], reached: np.ndarray, shared: Trajectories,
                    planned: Trajectories, free_flow: np.ndarray) -> pd.DataFrame:
    from pipeline.metrics import success_coefficient

    frame = shared.aircraft_frame(graph).drop(columns=["sample", "delay_s"])
    frame["destination"] = graph.net.node_ids[traffic.destination[0]]  # asked, not reached
    if traffic.role is not None and traffic.runway is not None:
        frame["role"] = [ROLE_NAMES[int(r)] for r in traffic.role[0]]
        frame["runway"] = [traffic.runways[int(r)] if r >= 0 else None
                           for r in traffic.runway[0]]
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
    frame["free_flow_s"] = free_flow
    frame["planned_start_s"] = planned.start_s
    frame["planned_arrival_s"] = planned.arrival_s
    frame["planned_taxi_time_s"] = planned.taxi_time_s
    frame["planned_delay_s"] = delays_s(planned, free_flow)
    return frame


def _summary(aircraft: pd.DataFrame, found: dict[str, pd.DataFrame], incursions: pd.DataFrame,
             source: str, planner: str, seconds: float) -> dict[str, Any]:
    n = len(aircraft)
    shared = summarize_encounters(found["shared"], n)
    mine = found[planner]
    out: dict[str, Any] = {
        "aircraft": n, "routes_from": source, "planner": planner,
        "reached": int(aircraft["reached"].sum()),
        "no_move": int(aircraft["no_move"].sum()),
        "delta_mean": float(aircraft["delta"].mean()),
        "optimal_routes": int((aircraft["cost_s"] - aircraft["cost_optimal_s"]).abs()
                              .lt(1e-6).sum()),
        "encounters": int(shared["encounters"]),
        "encounters_per_100": float(shared["encounters_per_100"]),
        "distinct_pairs": int(shared["distinct_pairs"]),
        "aircraft_in_loss": int(shared["aircraft_in_loss"]),
        "min_distance_m": shared["min_distance_m"],
        "runway_incursions": int((incursions["method"] == "shared").sum()),
        "taxi_time_total_s": float(aircraft["taxi_time_s"].sum()),
        "last_arrival_s": float(aircraft["arrival_s"].max()),
        "planner_encounters": len(mine),
        "planner_runway_incursions": int((incursions["method"] == planner).sum()),
        "planner_taxi_time_total_s": float(aircraft["planned_taxi_time_s"].sum()),
        "planner_delay_mean_s": float(aircraft["planned_delay_s"].mean()),
        "planner_delay_total_s": float(aircraft["planned_delay_s"].sum()),
        "planner_last_arrival_s": float(aircraft["planned_arrival_s"].max()),
        "planner_ms_per_aircraft": 1000.0 * seconds / max(n, 1),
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

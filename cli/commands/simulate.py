"""``airground simulate``: many aircraft in time, separation checked in metres."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import (
    ConfigOpt,
    ForceOpt,
    JsonOpt,
    SetOpt,
    WideOpt,
    config_from,
    console,
    examples,
    frame_table,
    graph_ids,
    print_json,
    progress,
    show,
    state_of,
    summary_table,
)

_AIRCRAFT_COLUMNS = ("aircraft", "role", "runway", "origin", "destination", "reached", "n_nodes",
                     "n_optimal", "delta", "scheduled_s", "arrival_s", "taxi_time_s",
                     "planned_arrival_s", "planned_delay_s")
# The table's columns at 80 columns, by importance (--wide: all of _AIRCRAFT_COLUMNS + names).
_PRIORITY = ("aircraft", "callsign", "role", "runway", "reached", "delta", "taxi_time_s",
             "planned_delay_s", "scheduled_s", "arrival_s", "n_nodes", "n_optimal")
_EXPERIMENT_COLUMNS = ("aircraft", "method", "samples", "encounters_per_100",
                       "encounters_per_100_ci", "loss_share", "min_distance_m", "delay_mean_s",
                       "delay_mean_s_ci", "delay_p95_s", "makespan_s", "stops_per_aircraft",
                       "runway_occupancy", "runway_incursions", "forbidden_waits",
                       "plan_ms_per_aircraft", "unsolved")


def simulate_command(
    ctx: typer.Context,
    policy: str = typer.Option("latest", "--policy", "-p",
                               help="Train artifact (latest, id or path), or 'router' for "
                                    "the optimal router's routes."),
    graph: str = typer.Option("latest", "--graph", "-g",
                              help="Graph (annotate-segments artifact): latest, id or path."),
    airport: str | None = typer.Option(None, "--airport", "-a",
                                       help="ICAO label: restrict 'latest' to this airport."),
    aircraft: int | None = typer.Option(None, "--aircraft", "-n",
                                        help="Aircraft in the sample (simulate.n_aircraft)."),
    schedule: Path | None = typer.Option(
        None, "--schedule", exists=True, dir_okay=False,
        help="CSV/Parquet with departure, destination[, start_s] instead of random pairs."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the draw (simulate.seed)."),
    samples: int | None = typer.Option(
        None, "--samples",
        help="Also run the planners' table: this many samples per size in simulate.sizes, "
             "methods simulate.methods."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
    wide: bool = WideOpt,
) -> None:
    """Fly N aircraft with one shared policy and with a planner; check separation in metres.

    The planner (simulate.planner: fcfs, sipp, best_of_k, pbs) reserves conflict
    zones and runways. Writes the legs, every loss of separation (encounters),
    runway incursions and 1 Hz position samples (tracks.parquet, as the traffic
    library).
    """
    from pipeline.network import resolve_graph
    from pipeline.traffic.simulate import run_simulate
    state = state_of(ctx)
    cfg = config_from(config, sets)
    if airport is not None:
        graph = str(resolve_graph(state.store, graph, airport).path)
    with progress(state, enabled=not json_out) as callback:
        result = run_simulate(state.store, cfg, policy, graph, n_aircraft=aircraft,
                              schedule=schedule, seed=seed, samples=samples, force=force,
                              progress=callback)
    artifact = result.artifact
    aircraft_frame = artifact.read_table("aircraft.parquet")
    names = [c for c in ("flight", "callsign") if c in aircraft_frame]
    shown = aircraft_frame[["aircraft", *names, *[c for c in _AIRCRAFT_COLUMNS[1:]
                                                   if c in aircraft_frame]]]
    if json_out:
        print_json({"artifact": str(artifact.path), "reused": result.reused,
                    "summary": artifact.summary,
                    "aircraft": shown.to_dict("records")})
        return
    verb = "reused (up to date; --force to redo)" if result.reused else "wrote"
    console.print(summary_table(f"simulate {artifact.label} on {graph_ids(artifact)}: "
                                f"{verb} {artifact.path}",
                                artifact.summary))
    show(frame_table("aircraft", shown, wide=wide, priority=_PRIORITY))
    if "experiment.parquet" in artifact.manifest["outputs"]:
        table = artifact.read_table("experiment.parquet")
        columns = [c for c in _EXPERIMENT_COLUMNS if c in table]
        show(frame_table("planners", table[columns], wide=wide, priority=(
            "aircraft", "method", "samples", "encounters_per_100", "delay_mean_s",
            "delay_p95_s", "runway_incursions")))


def register(app: typer.Typer) -> None:
    app.command("simulate", epilog=examples(
        "airground simulate --policy router --aircraft 20",
        "airground simulate --policy router --aircraft 70 --set simulate.planner=sipp",
        "airground simulate --policy router --samples 200 --set 'simulate.sizes=[70]'",
        "airground simulate --schedule flights.csv --set tracks.rate_s=0.5",
    ))(simulate_command)

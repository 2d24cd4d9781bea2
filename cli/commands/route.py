"""``airground route``: the optimal (or plain) taxi route between two endpoints, or a batch."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cli.common import (
    ConfigOpt,
    JsonOpt,
    SetOpt,
    State,
    config_from,
    console,
    frame_table,
    print_json,
    progress,
    state_of,
    summary_table,
)
from pipeline.errors import UsageError

if TYPE_CHECKING:  # pipeline.route (networkx, scipy) is imported when the command runs
    import pandas as pd

    from pipeline.route import Router

ENDPOINT_HELP = ("OSM node id, stand/gate ref, holding-position ref or runway designator "
                 "(prefixes node:, stand:, gate:, hold:, runway: when ambiguous).")

SHOWN_STEPS = ("step", "segment", "ref", "name", "aeroway", "turn_deg", "speed_kt", "length_m",
               "seconds")


def route_command(
    ctx: typer.Context,
    origin: str | None = typer.Option(None, "--from", help=f"Departure: {ENDPOINT_HELP}"),
    destination: str | None = typer.Option(None, "--to", help=f"Destination: {ENDPOINT_HELP}"),
    graph: str = typer.Option("latest", "--graph", "-g",
                              help="Graph artifact: latest, an id (prefix) or a folder."),
    airport: str | None = typer.Option(None, "--airport", "-a",
                                       help="ICAO label: restrict 'latest' to this airport."),
    heading: float | None = typer.Option(None, "--heading", help="Departure heading (deg)."),
    plain: bool = typer.Option(False, "--plain",
                               help="Plain shortest path by length (turns ignored) instead."),
    geojson: Path | None = typer.Option(None, "--geojson", help="Write the route as GeoJSON."),
    pairs: Path | None = typer.Option(None, "--pairs",
                                      help="Batch: CSV with columns from,to."),
    out: Path | None = typer.Option(None, "--out", "-o",
                                    help="Batch output (.parquet or .csv); default "
                                         "<pairs>-routes.parquet."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
) -> None:
    """Route between two endpoints (A*, docs/design.md §4), or every pair of a CSV (--pairs)."""
    from pipeline.route import (
        check_output,
        load_router,
        read_pairs,
        route_geojson,
        route_pair,
        route_steps,
    )

    state = state_of(ctx)
    cfg = config_from(config, sets).route
    if pairs is None and (origin is None or destination is None):
        raise UsageError("pass --from and --to (or --pairs FILE for a batch).")
    if pairs is not None and (origin is not None or destination is not None):
        raise UsageError("pass either --from/--to or --pairs, not both.")
    if pairs is not None:  # check the output name and read the pairs before any routing
        target = check_output(out or pairs.with_name(f"{pairs.stem}-routes.parquet"))
        frame = read_pairs(pairs)
        router = load_router(state.store, graph, cfg, airport=airport)
        _batch(state, router, frame, target, plain, json_out)
        return
    router = load_router(state.store, graph, cfg, airport=airport)
    result = route_pair(router, str(origin), str(destination), heading_deg=heading,
                        plain=plain)
    if geojson is not None:
        geojson.parent.mkdir(parents=True, exist_ok=True)
        geojson.write_text(json.dumps(route_geojson(router, result)), encoding="utf-8")
    if json_out:
        print_json({"artifact": str(router.artifact.path), **result.to_dict()})
        return
    kind = "plain shortest path" if plain else "optimal route"
    title = f"{kind} {result.origin.label} -> {result.destination.label} ({router.artifact.id})"
    steps = route_steps(router, result.route)
    console.print(frame_table(title, steps[list(SHOWN_STEPS)], max_rows=1000))
    r = result.route
    totals: dict[str, object] = {
        "cost (s)": r.cost_s, "taxi time (s)": r.taxi_time_s, "length (m)": r.length_m,
        "nodes": r.n_nodes, "largest turn (deg)": r.max_turn_deg}
    if plain:
        totals[f"turns over {cfg.max_turn_deg:g} deg"] = result.sharp_turns
        totals["one-way segments driven backwards"] = result.wrong_way
    if geojson is not None:
        totals["geojson"] = str(geojson)
    console.print(summary_table("totals", totals))


def _batch(state: State, router: Router, frame: pd.DataFrame, target: Path, plain: bool,
           json_out: bool) -> None:
    from pipeline.route import batch_summary, route_pairs, write_routes

    with progress(state, enabled=not json_out) as callback:
        routes = route_pairs(router, frame, plain=plain, progress=callback)
    meta = {**router.meta, "plain": plain}
    write_routes(routes, target, meta)
    summary = batch_summary(routes)
    if json_out:
        print_json({"artifact": str(router.artifact.path), "output": str(target),
                    **summary})
        return
    console.print(summary_table(f"route batch -> {target}", summary))


def register(app: typer.Typer) -> None:
    app.command("route")(route_command)

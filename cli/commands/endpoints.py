"""``airground endpoints``: the names ``route --from/--to`` accepts, with node ids and kinds."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import (
    ConfigOpt,
    JsonOpt,
    SetOpt,
    WideOpt,
    config_from,
    examples,
    frame_table,
    print_json,
    show,
    state_of,
)

PRIORITY = ("use", "kind", "node_id", "runway", "heading_deg", "name")


def endpoints_command(
    ctx: typer.Context,
    graph: str = typer.Option("latest", "--graph", "-g",
                              help="Graph artifact: latest, an id (prefix) or a folder."),
    airport: str | None = typer.Option(None, "--airport", "-a",
                                       help="ICAO label: restrict 'latest' to this airport."),
    kind: str | None = typer.Option(None, "--kind", "-k",
                                    help="Only stand, gate, hold, runway or exit."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    wide: bool = WideOpt,
) -> None:
    """List the endpoint names of a graph: stands, gates, holding positions, runways, exits.

    ``use`` is what to pass to ``route --from/--to`` (the name, a prefixed name when it is
    ambiguous, or the node id); exits are the nodes an arrival on a runway may start at
    (under the route config: closed refs and one-way overrides apply).
    """
    from pipeline.endpoints import check_kind, list_endpoints
    from pipeline.route import load_router

    state = state_of(ctx)
    cfg = config_from(config, sets).route
    check_kind(kind)  # before loading the graph
    router = load_router(state.store, graph, cfg, airport=airport)
    frame = list_endpoints(router.endpoints, router.graph, kind)
    if json_out:
        records = frame.astype(object).where(frame.notna(), None).to_dict("records")
        print_json({"artifact": str(router.artifact.path), "airport": router.artifact.label,
                    "graph": router.artifact.id, "endpoints": records})
        return
    title = (f"endpoints of graph {router.artifact.id}" + (f" ({kind})" if kind else "")
             + f": {len(frame)}")
    show(frame_table(title, frame, max_rows=10_000, wide=wide, priority=PRIORITY))


def register(app: typer.Typer) -> None:
    app.command("endpoints", epilog=examples(
        "airground endpoints --airport LFPO",
        "airground endpoints --airport LFPO --kind runway",
        "airground endpoints --kind stand --json",
    ))(endpoints_command)

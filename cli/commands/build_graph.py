"""``airground build-graph``: OSM extract (file or fetched ICAO) -> junction graph artifact."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import (
    ConfigOpt,
    ForceOpt,
    JsonOpt,
    SetOpt,
    config_from,
    console,
    examples,
    print_json,
    progress,
    state_of,
    summary_table,
)

# Figures shown in the table, in reading order (all of them are in the manifest summary).
SHOWN = ("movement_ways", "stand_ways", "ways_missing_nodes", "duplicate_nodes_merged",
         "zero_length_pieces", "crossings_without_node", "runway_crossings_without_node",
         "crossings_connected", "level_crossings_kept_apart", "components", "components_dropped",
         "nodes_dropped", "holding_positions", "holding_positions_snapped", "stands_attached",
         "stand_ways_snapped", "gates_attached", "junctions", "segments")


def build_graph_command(
    ctx: typer.Context,
    source: str = typer.Argument(..., metavar="PATH_OR_ICAO",
                                 help="An .osm file, or an ICAO code fetched with fetch-osm."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
) -> None:
    """Build the taxi network graph: repairs, components, stands, junction graph."""
    from pipeline.build_graph import run_build_graph
    state = state_of(ctx)
    cfg = config_from(config, sets)
    with progress(state, enabled=not json_out) as callback:
        result = run_build_graph(state.store, cfg, source, force=force, progress=callback)
    artifact, summary = result.artifact, result.summary
    if json_out:
        print_json({"artifact": str(artifact.path), "reused": result.reused, **summary})
        return
    verb = "up to date (--force to rebuild)" if result.reused else "wrote"
    rows = {key: summary[key] for key in SHOWN if key in summary}
    rows.update({f"kind {k}": v for k, v in summary.get("kinds", {}).items()})
    console.print(summary_table(f"build-graph {artifact.label}: {verb} {artifact.path}", rows))
    for problem in artifact.read_json("report.json")["problems"]:
        console.print(f"[yellow]note:[/] {problem}", highlight=False)  # wrapped at words


def register(app: typer.Typer) -> None:
    app.command("build-graph", epilog=examples(
        "airground build-graph LFPO",
        "airground build-graph cyul.osm --set build_graph.connect_crossings=true",
    ))(build_graph_command)

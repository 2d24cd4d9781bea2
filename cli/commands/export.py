"""``airground export``: the graph as GeoParquet, GeoPackage, GeoJSON or GraphML (OSMnx)."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import JsonOpt, console, examples, print_json, state_of, summary_table


def export_command(
    ctx: typer.Context,
    fmt: str = typer.Option(..., "--format", "-F", metavar="FORMAT",
                            help="geoparquet (a folder: nodes.parquet, edges.parquet), gpkg "
                                 "(layers nodes, edges), geojson (one file) or graphml (an "
                                 "OSMnx MultiDiGraph)."),
    out: Path = typer.Option(..., "--out", "-o", help="File (folder for geoparquet) to write."),
    graph: str = typer.Option("latest", "--graph", "-g", metavar="latest|ID|PATH",
                              help="The annotate-segments artifact to export."),
    airport: str | None = typer.Option(None, "--airport", "-a", metavar="ICAO",
                                       help="Restrict 'latest' to this airport."),
    json_out: bool = JsonOpt,
) -> None:
    """Export the graph for geopandas/QGIS (GeoParquet, GeoPackage, GeoJSON) or OSMnx.

    Read back with geopandas.read_parquet, geopandas.read_file or
    osmnx.load_graphml (see docs/interop.md).
    """
    from pipeline.export import export_graph
    from pipeline.network import load_network

    state = state_of(ctx)
    net, art = load_network(state.store, graph, label=airport)
    result = export_graph(net, fmt, out, art.label)
    summary = {"format": result.format, "nodes": result.nodes, "edges": result.edges,
               "files": ", ".join(p.name for p in result.files)}
    if json_out:
        print_json({"output": str(result.path), **summary, "files": [str(p) for p in
                                                                     result.files]})
        return
    console.print(summary_table(f"export: wrote {result.path}", summary))


def register(app: typer.Typer) -> None:
    app.command("export", epilog=examples(
        "airground export --format graphml --out lfpo.graphml",
        "airground export --format geoparquet --out lfpo/ --airport LFPO",
    ))(export_command)

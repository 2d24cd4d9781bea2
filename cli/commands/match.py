"""``airground match``: real surface tracks onto the graph, against the optimal routes."""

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
    frame_table,
    print_json,
    progress,
    state_of,
    summary_table,
)

SHOWN = ("kind", "stand_group", "runway", "flights", "taxi_time_median_s", "unimpeded_model_s",
         "unimpeded_percentile_s", "additional_model_mean_s")
HEADERS = {"stand_group": "stands", "taxi_time_median_s": "taxi s (median)",
           "unimpeded_model_s": "unimpeded s (model)",
           "unimpeded_percentile_s": "unimpeded s (pct)",
           "additional_model_mean_s": "additional s (mean)"}


def match_command(
    ctx: typer.Context,
    tracks: list[Path] = typer.Argument(
        ..., metavar="TRACKS...", help="Track files in the traffic/OpenSky layout: Parquet, "
        "CSV or JSON lines, optionally .gz."),
    graph: str = typer.Option("latest", "--graph", "-g", metavar="latest|ID|PATH",
                              help="The annotate-segments artifact (graph) to match on."),
    airport: str | None = typer.Option(
        None, "--airport", "-a", metavar="ICAO_OR_OSM",
        help="Build (or reuse) the graph of this airport instead of --graph."),
    mirror: Path | None = typer.Option(None, "--mirror", help="Folder of <ICAO>.osm files."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
) -> None:
    """Map-match surface tracks, compare them with the optimal routes, calibrate speeds."""
    from pipeline.match.stage import run_match
    from pipeline.validate import graph_targets

    state = state_of(ctx)
    cfg = config_from(config, sets)
    with progress(state, enabled=not json_out) as callback:
        if airport:
            graph = graph_targets(state.store, cfg, [airport], mirror=mirror,
                                  progress=callback)[0]
        result = run_match(state.store, cfg, tracks, graph, force=force, progress=callback)
    summary = result.artifact.summary
    if json_out:
        print_json({"artifact": str(result.artifact.path), "reused": result.reused,
                    "summary": summary,
                    "groups": result.artifact.read_table("groups.parquet").to_dict("records")})
        return
    verb = "up to date (--force to redo)" if result.reused else "wrote"
    shown = {k: v for k, v in summary.items() if not isinstance(v, list | dict) and v is not None}
    console.print(summary_table(f"match {result.artifact.label}: {verb} {result.artifact.path}",
                                shown))
    groups = result.artifact.read_table("groups.parquet")
    if len(groups):
        console.print(frame_table("taxi time per stand group and runway",
                                  groups[list(SHOWN)].rename(columns=HEADERS)))
    if summary.get("calibration"):
        console.print("speed calibration: " + " ".join(f"--set {s}"
                                                       for s in summary["calibration"]))


def register(app: typer.Typer) -> None:
    app.command("match", epilog=examples(
        "airground match tracks.parquet --airport LFPO --mirror ../shared/osm",
        "airground match day1.csv.gz day2.jsonl --graph latest --json",
    ))(match_command)

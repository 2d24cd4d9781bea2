"""``airground annotate-segments``: segment attributes -> the graph artifact."""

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


def annotate_segments_command(
    ctx: typer.Context,
    graph: str = typer.Option("latest", "--graph", "-g", metavar="latest|ID|PATH",
                              help="The build-graph artifact to annotate."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
) -> None:
    """Add length, bearings, curvature, speed limit and turning flag; write GeoJSON and PNG."""
    from pipeline.annotate_segments import run_annotate_segments
    state = state_of(ctx)
    cfg = config_from(config, sets)
    with progress(state, enabled=not json_out) as callback:
        result = run_annotate_segments(state.store, cfg, graph, force=force, progress=callback)
    artifact, summary = result.artifact, result.summary
    if json_out:
        print_json({"artifact": str(artifact.path), "reused": result.reused, **summary})
        return
    verb = "up to date (--force to redo)" if result.reused else "wrote"
    rows = {k: v for k, v in summary.items() if not isinstance(v, dict)}
    rows.update({f"kind {k}": v for k, v in summary["kinds"].items()})
    rows.update({f"segments {k}": v for k, v in summary["segment_types"].items()})
    console.print(summary_table(f"annotate-segments {artifact.label}: {verb} {artifact.path}",
                                rows))


def register(app: typer.Typer) -> None:
    app.command("annotate-segments", epilog=examples(
        "airground annotate-segments",
        "airground annotate-segments --graph LFPO-1a2b3c --force",
    ))(annotate_segments_command)

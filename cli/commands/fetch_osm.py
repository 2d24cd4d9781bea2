"""``airground fetch-osm``: one aerodrome's raw OSM XML (Overpass, mirror or file)."""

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

_SHOWN = ("icao", "source_kind", "source", "osm_base", "aerodrome", "bytes", "nodes", "ways",
          "taxiways", "relations", "sha256")


def fetch_osm_command(
    ctx: typer.Context,
    icao_or_path: str = typer.Argument(
        ..., metavar="ICAO_OR_PATH",
        help="ICAO (or 3-letter IATA) code, or the path of an .osm file."),
    mirror: Path | None = typer.Option(
        None, "--mirror", "-m",
        help="Folder of <ICAO>.osm files read instead of Overpass "
             "(else fetch_osm.mirror, else $AIRGROUND_OSM_MIRROR)."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
) -> None:
    """Fetch an aerodrome's taxiways, runways, stands and gates as OSM XML into an artifact."""
    from pipeline.fetch_osm import run_fetch_osm
    state = state_of(ctx)
    cfg = config_from(config, sets)
    with progress(state, enabled=not json_out) as callback:
        result = run_fetch_osm(state.store, cfg, icao_or_path, mirror=mirror, force=force,
                               progress=callback)
    artifact = result.artifact
    if json_out:
        print_json({"artifact": str(artifact.path), "reused": result.reused,
                    "summary": artifact.summary})
        return
    summary = artifact.summary
    rows = {key: summary[key] for key in _SHOWN if summary.get(key) is not None}
    verb = "reused (up to date; --force to redo)" if result.reused else "wrote"
    console.print(summary_table(f"fetch-osm {artifact.label}: {verb} {artifact.path}", rows))


def register(app: typer.Typer) -> None:
    app.command("fetch-osm", epilog=examples(
        "airground fetch-osm LFPO --mirror ../shared/osm",
        "airground fetch-osm CYUL",
    ))(fetch_osm_command)

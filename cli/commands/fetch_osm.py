"""``airground fetch-osm``: one aerodrome's raw OSM XML (Overpass, mirror or file)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from cli.common import (
    ConfigOpt,
    ForceOpt,
    JsonOpt,
    SetOpt,
    State,
    config_from,
    console,
    examples,
    frame_table,
    print_json,
    progress,
    state_of,
    summary_table,
)
from pipeline.config import Config
from pipeline.errors import FetchError, UsageError

_SHOWN = ("icao", "source_kind", "source", "osm_base", "aerodrome", "bytes", "nodes", "ways",
          "taxiways", "relations", "sha256")


def fetch_osm_command(
    ctx: typer.Context,
    icao_or_path: str | None = typer.Argument(
        None, metavar="ICAO_OR_PATH",
        help="ICAO (or 3-letter IATA) code, or the path of an .osm file."),
    airports: Path | None = typer.Option(
        None, "--airports", metavar="FILE",
        help="Fetch every airport of a list (one ICAO code or .osm path a line), one "
             "Overpass request at a time, execution.fetch_interval_s apart."),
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
    if (icao_or_path is None) == (airports is None):
        raise UsageError("pass one ICAO_OR_PATH or --airports FILE (not both, not neither).")
    if airports is not None:
        _fetch_list(state, cfg, airports, mirror, json_out, force)
        return
    assert icao_or_path is not None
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


def _fetch_list(state: State, cfg: Config, airports: Path, mirror: Path | None, json_out: bool,
                force: bool) -> None:
    """Every airport of a list: one table (or JSON); exit 1 when one failed."""
    from pipeline.fetch_osm import fetch_airports, read_airport_list
    targets = read_airport_list(airports)
    with progress(state, enabled=not json_out) as callback:
        fetched = fetch_airports(state.store, cfg, targets, mirror=mirror, force=force,
                                 progress=callback)
    rows = [{"airport": f.target, "artifact": str(f.result.artifact.path) if f.result else "",
             "reused": bool(f.result and f.result.reused), "error": f.error or ""}
            for f in fetched]
    if json_out:
        print_json({"airports": rows})
    else:
        console.print(frame_table(f"fetch-osm: {len(rows)} airports from {airports}",
                                  _frame(rows)))
    failed = [f.target for f in fetched if f.error]
    if failed:
        raise FetchError(f"{len(failed)} of {len(rows)} airports failed ({', '.join(failed)}); "
                         "the others were fetched. Fix or drop them and run again.")


def register(app: typer.Typer) -> None:
    app.command("fetch-osm", epilog=examples(
        "airground fetch-osm LFPO --mirror ../shared/osm",
        "airground fetch-osm CYUL",
    ))(fetch_osm_command)


def _frame(rows: list[dict]) -> Any:
    import pandas as pd  # imported when the command runs: `--help` stays light

    return pd.DataFrame(rows)

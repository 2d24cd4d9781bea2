"""``airground validate``: a policy against the optimal router on seeded scenarios, per airport."""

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
    examples,
    frame_table,
    graph_ids,
    print_json,
    progress,
    show,
    state_of,
)

# Columns of the per-airport table, in reading order (all figures are in summary.parquet).
SHOWN = ("airport", "scenarios", "delta_mean", "delta_std", "delta_min", "cost_ratio_mean",
         "exact_match_rate", "success_rate")
HEADERS = {"scenarios": "n", "delta_mean": "δ mean", "delta_std": "δ std", "delta_min": "δ min",
           "cost_ratio_mean": "cost %", "exact_match_rate": "exact %",
           "success_rate": "reached %"}
JSON_FIGURES = (*SHOWN[1:], "delta_median", "delta_hist", "delta_hist_edges",
                "invalid_actions_mean", "plain_sharp_turn_rate")


def validate_command(
    ctx: typer.Context,
    targets: list[str] | None = typer.Argument(
        None, metavar="[ICAO_OR_OSM]...",
        help="Airports to validate on: ICAO codes (mirror or Overpass) or .osm files; their "
             "graphs are built (or reused when up to date)."),
    policy: str = typer.Option("latest", "--policy", "-p", metavar="latest|ID|PATH",
                               help="The train artifact (policy) to validate."),
    graphs: list[str] | None = typer.Option(
        None, "--graph", "-g", metavar="latest|ID|PATH",
        help="An annotate-segments artifact; repeatable (default: latest, when no airport "
             "is named)."),
    airport: str | None = typer.Option(
        None, "--airport", "-a",
        help="ICAO label: restrict --graph latest (or an id prefix) to this airport."),
    airports: Path | None = typer.Option(
        None, "--airports", metavar="FILE",
        help="A list of airports, one ICAO code or .osm path a line (# comments)."),
    mirror: Path | None = typer.Option(None, "--mirror", help="Folder of <ICAO>.osm files."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
    wide: bool = WideOpt,
) -> None:
    """Validate a policy against the optimal router; exit 1 when a threshold is missed.

    The validation artifact is written before the thresholds are checked, so a
    failed run still leaves its evidence.
    """
    from pipeline.fetch_osm import read_airport_list
    from pipeline.validate import check_thresholds, run_validate
    state = state_of(ctx)
    cfg = config_from(config, sets)
    named = [*(targets or []), *(read_airport_list(airports) if airports else [])]
    if airport is not None:  # --graph refs of that airport, resolved as route resolves them
        from pipeline.errors import UsageError
        from pipeline.network import resolve_graph

        if named:
            raise UsageError("--airport picks among built graphs (--graph); to build airports "
                             "name them as arguments, without --airport.")
        graphs = [str(resolve_graph(state.store, ref, airport).path)
                  for ref in (graphs or ["latest"])]
    with progress(state, enabled=not json_out) as callback:
        result = run_validate(state.store, cfg, policy, list(graphs or []), targets=named,
                              mirror=mirror, force=force, progress=callback)
    policy_id = result.policy_id
    if json_out:
        records = result.artifact.summary["airports"]  # plain JSON (the manifest's copy)
        print_json({"artifact": str(result.artifact.path), "reused": result.reused,
                    "policy": policy_id,
                    "passed": not any(result.missed.values()), "missed": result.missed,
                    "failed": result.artifact.summary.get("failed", {}),
                    "airports": {k: {f: v[f] for f in JSON_FIGURES if f in v}
                                 for k, v in records.items()}})
    else:
        frame = result.table[list(SHOWN)].copy()
        frame["scenarios"] = ["-" if v != v else f"{v:,.0f}" for v in frame["scenarios"]]
        for column in SHOWN[2:]:  # two decimals keep the table within 80 columns
            frame[column] = ["-" if v != v else f"{v:.2f}" for v in frame[column]]
        frame = frame.rename(columns=HEADERS)
        frame["gate"] = ["missed" if result.missed.get(a) else "ok"
                         for a in result.table["airport"]]  # details: the error line
        if "error" in result.table:  # an airport that failed: its error beside its row
            frame["gate"] = ["failed" if isinstance(e, str) else g
                             for e, g in zip(result.table["error"], frame["gate"], strict=True)]
        verb = "up to date (--force to redo)" if result.reused else "wrote"
        show(frame_table(f"validate policy {policy_id} on {graph_ids(result.artifact)}: "
                         f"{verb} {result.artifact.path}",
                         frame, wide=wide))
    check_thresholds(result)


def register(app: typer.Typer) -> None:
    app.command("validate", epilog=examples(
        "airground validate LFPO --mirror ../shared/osm",
        "airground validate --policy latest --graph latest --json",
    ))(validate_command)

"""``airground report``: an HTML page with PNG figures and CSV tables from the artifacts."""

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


def report_command(
    ctx: typer.Context,
    validation: str = typer.Option("latest", "--validation", metavar="latest|ID|PATH",
                                   help="The validate artifact to report on."),
    policy: str = typer.Option("latest", "--policy", "-p", metavar="latest|ID|PATH",
                               help="The train artifact for the training curves (default: the "
                                    "validation's policy)."),
    simulation: str = typer.Option("latest", "--simulation", metavar="latest|ID|PATH",
                                   help="The simulate artifact for the many-aircraft section."),
    airport: str | None = typer.Option(None, "--airport", "-a",
                                       help="ICAO label: report on the latest validation and "
                                            "simulation of this airport."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
) -> None:
    """Write the HTML report (figures, tables, provenance, OSM attribution).

    Sections whose artifacts do not exist yet say so; with no validate, train
    or simulate artifact at all the command fails.
    """
    from pipeline.report import run_report
    state = state_of(ctx)
    cfg = config_from(config, sets)
    with progress(state, enabled=not json_out) as callback:
        result = run_report(state.store, cfg, validation_ref=validation, policy_ref=policy,
                            simulation_ref=simulation, force=force, progress=callback,
                            airport=airport)
    if json_out:
        print_json({"artifact": str(result.artifact.path), "page": str(result.page),
                    "reused": result.reused, "sections": result.sections,
                    "figures": result.artifact.summary.get("figures", 0),
                    "inputs": result.artifact.summary.get("inputs", [])})
        return
    verb = "up to date (--force to redo)" if result.reused else "wrote"
    rows = {"page": str(result.page), **{f"section {k}": v for k, v in result.sections.items()},
            "figures": result.artifact.summary.get("figures", 0)}
    where = f" {airport}" if airport else ""
    console.print(summary_table(f"report{where}: {verb} {result.artifact.path}", rows))


def register(app: typer.Typer) -> None:
    app.command("report", epilog=examples(
        "airground report",
        "airground report --validation latest --simulation latest --force",
    ))(report_command)

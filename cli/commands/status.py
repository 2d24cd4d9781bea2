"""``airground status``: list the artifacts with their state."""

from __future__ import annotations

import typer
from rich.table import Table

from cli.common import JsonOpt, console, examples, print_json, state_of


def status(ctx: typer.Context, json_out: bool = JsonOpt) -> None:
    """List every artifact (stage, id, created, state: ok / stale / corrupt)."""
    store = state_of(ctx).store
    rows = []
    for stage in store.stages():
        for artifact in store.list(stage):
            rows.append({"stage": stage, "artifact": artifact.id, "path": str(artifact.path),
                         "created_at": artifact.manifest.get("created_at"),
                         "state": store.state(artifact)})
    if json_out:
        print_json({"artifacts": rows, "root": str(store.root)})
        return
    table = Table(title=f"artifacts in {store.root}", title_justify="left")
    for column in ("stage", "artifact", "created (UTC)", "state"):
        table.add_column(column)
    colours = {"ok": "green", "stale": "yellow", "corrupt": "red"}
    for row in rows:
        table.add_row(row["stage"], row["artifact"], _short_time(row["created_at"]),
                      f"[{colours[row['state']]}]{row['state']}[/]")
    console.print(table if rows else f"no artifacts in {store.root}")


def _short_time(stamp: object) -> str:
    """ISO time to the second, without the zone (times are UTC): fits 80 columns.

    >>> _short_time("2026-12-15T01:20:31.123456+00:00")
    '2026-12-15 01:20:31'
    """
    return str(stamp)[:19].replace("T", " ") if stamp else "-"


def register(app: typer.Typer) -> None:
    app.command("status", epilog=examples(
        "airground status", "airground status --json"))(status)

"""``airground status``: list the artifacts with their state, and what ``.tmp`` holds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from cli.common import JsonOpt, console, examples, print_json, state_of

COLOURS = {"ok": "green", "stale": "yellow", "corrupt": "red", "unreadable": "red",
           "broken": "red"}


def status(ctx: typer.Context, json_out: bool = JsonOpt,
           clean: bool = typer.Option(False, "--clean",
                                      help="Remove the leftovers in .tmp (unfinished artifacts "
                                           "of killed commands, old copies, checkpoints).")
           ) -> None:
    """List every artifact (state: ok / stale / corrupt / unreadable / broken) and leftovers.

    ``broken``: a folder without a readable manifest (not an artifact). Leftovers in
    ``.tmp`` that no running command uses are listed with their size; ``--clean``
    removes them (every command removes those older than a day, checkpoints aside).
    """
    store = state_of(ctx).store
    removed = store.clean() if clean else []
    rows = store.listing()
    left: list[dict[str, Any]] = [
        {"path": str(x.path), "kind": x.kind, "bytes": x.bytes, "age_s": round(x.age_s)}
        for x in store.leftovers()]
    gone: list[dict[str, Any]] = [{"path": str(x.path), "kind": x.kind, "bytes": x.bytes}
                                  for x in removed]
    if json_out:
        print_json({"artifacts": rows, "root": str(store.root), "leftovers": left,
                    "removed": gone})
        return
    table = Table(title=f"artifacts in {store.root}", title_justify="left")
    for column in ("stage", "artifact", "created (UTC)", "state"):
        table.add_column(column)
    for row in rows:
        table.add_row(row["stage"], row["artifact"], _short_time(row["created_at"]),
                      f"[{COLOURS[row['state']]}]{row['state']}[/]")
    console.print(table if rows else f"no artifacts in {store.root}")
    if gone:
        console.print(f"removed {len(gone)} leftover(s), {_mb(gone)} MB")
    if left:
        listed = Table(title=f"leftovers in {store.root / '.tmp'} ({_mb(left)} MB; "
                             "airground status --clean removes them)", title_justify="left")
        for column in ("leftover", "kind", "MB", "age (h)"):
            listed.add_column(column, overflow="fold")
        for item in left:
            name = Path(item["path"]).relative_to(store.root / ".tmp").as_posix()
            listed.add_row(name, item["kind"], f"{item['bytes'] / 1e6:,.1f}",
                           f"{item['age_s'] / 3600:,.1f}")
        console.print(listed)


def _mb(items: list[dict]) -> str:
    return f"{sum(i['bytes'] for i in items) / 1e6:,.1f}"


def _short_time(stamp: object) -> str:
    """ISO time to the second, without the zone (times are UTC): fits 80 columns.

    >>> _short_time("2026-12-15T01:20:31.123456+00:00")
    '2026-12-15 01:20:31'
    """
    return str(stamp)[:19].replace("T", " ") if stamp else "-"


def register(app: typer.Typer) -> None:
    app.command("status", epilog=examples(
        "airground status", "airground status --json"))(status)

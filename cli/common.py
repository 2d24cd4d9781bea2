"""Shared CLI pieces: state, consoles, stage options, JSON and table output, progress."""

from __future__ import annotations

import contextlib
import errno
import json
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer
from pydantic import ValidationError
from rich.console import Console, Group
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from pipeline.artifacts import ArtifactStore
from pipeline.config import Config, load_config
from pipeline.errors import AirgroundError
from pipeline.progress import ProgressCallback

console = Console()
err_console = Console(stderr=True)


@dataclass
class State:
    """What the global options decided; stored in ``ctx.obj``."""

    artifacts: Path
    debug: bool = False
    quiet: bool = False

    @property
    def store(self) -> ArtifactStore:
        return ArtifactStore(self.artifacts)


# Reusable option declarations: every stage command takes these.
ConfigOpt = typer.Option(None, "--config", "-c", help="YAML config file (defaults otherwise).")
SetOpt = typer.Option(None, "--set", "-s", metavar="SECTION.KEY=VALUE",
                      help="Override one config value; repeatable.")
JsonOpt = typer.Option(False, "--json", help="Print one JSON object instead of tables.")
ForceOpt = typer.Option(False, "--force", "-f",
                        help="Re-run even when an up-to-date artifact exists.")


def state_of(ctx: typer.Context) -> State:
    obj = ctx.obj
    if not isinstance(obj, State):  # invoked without the callback (tests calling a command)
        obj = State(artifacts=Path("artifacts"))
        ctx.obj = obj
    return obj


def config_from(path: Path | None, overrides: list[str] | None) -> Config:
    return load_config(path, overrides or [])


def print_json(obj: Mapping[str, Any]) -> None:
    """One JSON object on stdout, nothing else."""
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def summary_table(title: str, rows: Mapping[str, Any]) -> Group:
    """A title line (never wrapped into the table's width) over a key/value table."""
    table = Table(show_header=False)
    table.add_column("figure", style="bold")
    table.add_column("value", justify="right")
    for key, value in rows.items():
        table.add_row(key, _fmt(value))
    return Group(Text(title, style="bold"), table)


def frame_table(title: str, frame: Any, max_rows: int = 60) -> Group:
    """A title line over a rich table of a pandas DataFrame (first ``max_rows`` rows)."""
    table = Table()
    for column in frame.columns:
        table.add_column(str(column), justify="right")
    for row in frame.head(max_rows).itertuples(index=False):
        table.add_row(*(_fmt(v) for v in row))
    return Group(Text(title, style="bold"), table)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:,.3f}" if abs(value) < 1000 else f"{value:,.1f}"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return str(value)


@contextlib.contextmanager
def progress(state: State, enabled: bool = True) -> Iterator[ProgressCallback]:
    """A rich progress display on stderr, handed to the library as a callback."""
    if state.quiet or not enabled:
        yield lambda description, completed, total=None, **fields: None
        return
    if not err_console.is_terminal:  # a log file or CI: plain lines, not a live bar
        yield LineProgress(err_console)
        return
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[info]}"), TimeElapsedColumn())
    bar = Progress(*columns, console=err_console, transient=False)
    tasks: dict[str, Any] = {}

    def update(description: str, completed: float, total: float | None = None,
               **fields: Any) -> None:
        info = "  ".join(f"{k} {_fmt(v)}" for k, v in fields.items())
        if description not in tasks:
            if not tasks:
                bar.start()  # only once there is something to show: no blank line otherwise
            tasks[description] = bar.add_task(description, total=total, info=info)
        bar.update(tasks[description], completed=completed, total=total, info=info)

    try:
        yield update
    finally:
        if tasks:
            bar.stop()


class LineProgress:
    """Progress as plain lines (no TTY): one when a task starts, changes its step or ends,
    and otherwise at most one per ``every_s`` seconds or per tenth of the total."""

    def __init__(self, console: Console, every_s: float = 10.0,
                 clock: Any = time.monotonic) -> None:
        self.console, self.every_s, self.clock = console, every_s, clock
        self._last: dict[str, tuple[float, float, Any]] = {}  # time, completed, step

    def __call__(self, description: str, completed: float, total: float | None = None,
                 **fields: Any) -> None:
        now = self.clock()
        step = fields.get("step")
        last = self._last.get(description)
        tenth = (total or 0) / 10
        if last is not None and step == last[2] and completed != total and \
                now - last[0] < self.every_s and (not tenth or completed - last[1] < tenth):
            return
        self._last[description] = (now, completed, step)
        done = f"{_fmt(completed)}/{_fmt(total)}" if total else _fmt(completed)
        info = "  ".join(f"{k} {_fmt(v)}" for k, v in fields.items())
        self.console.print(Text(f"{description} {done}  {info}".rstrip()), highlight=False,
                           soft_wrap=True)


# ------------------------------------------------------------------------- error rendering

# The fix for an operating-system error, by errno: what to do about the path it names.
_PERMISSION = "check its permissions (ls -l, chmod) or pass another path"
OS_ERROR_FIXES = {
    errno.EACCES: _PERMISSION,
    errno.EPERM: _PERMISSION,
    errno.EROFS: "it is on a read-only file system; pass a path on a writable disk",
    errno.ENOSPC: "the disk is full; free space there or pass --artifacts DIR on another disk",
    errno.EDQUOT: "the disk quota is used up; free space or pass --artifacts DIR elsewhere",
    errno.EISDIR: "pass a file, not a folder",
    errno.ENOTDIR: "a part of the path is a file, not a folder; pass a path under a folder",
    errno.ENOENT: "check the path",
    errno.ENAMETOOLONG: "the name is too long; pass a shorter path",
    errno.EMFILE: "too many open files; raise the limit (ulimit -n) and retry",
    errno.EIO: "the disk reported an I/O error; check the disk and retry",
}


def error_line(exc: BaseException) -> tuple[str, int] | None:
    """The one-line message and exit code of an error the CLI reports without a traceback.

    The one place where the library's errors, invalid values that reached a model,
    and operating-system errors (a path the system refused, a full disk, text that is
    not UTF-8) become a line naming the problem and the fix. ``None``: a bug, to be
    shown with its traceback.

    >>> error_line(FileNotFoundError(2, "No such file or directory", "/x/y.osm"))[0]
    'No such file or directory: /x/y.osm; check the path.'
    """
    if isinstance(exc, AirgroundError):
        return str(exc), exc.exit_code
    if isinstance(exc, ValidationError):  # a value that reached a model without load_config
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']} (got {e['input']!r})"
                             for e in exc.errors())
        return f"invalid value: {problems}", 2
    if isinstance(exc, UnicodeDecodeError):
        return (f"an input is not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset "
                f"{exc.start} of what was read); save the file as UTF-8."), 1
    if isinstance(exc, OSError):
        return os_error_line(exc), 1
    return None


def os_error_line(exc: OSError) -> str:
    """``<what the system said>: <path>[ -> <path2>]; <the fix>.``"""
    what = exc.strerror or str(exc) or type(exc).__name__
    paths = " -> ".join(str(p) for p in (exc.filename, exc.filename2) if p is not None)
    fix = OS_ERROR_FIXES.get(exc.errno or 0, "check the path and retry")
    return f"{what}: {paths}; {fix}." if paths else f"{what}; {fix}."

"""Shared CLI pieces: state, consoles, stage options, JSON and table output, progress.

Imports stay light (no pandas, numpy, networkx, torch, pydantic at import time): ``airground
--help`` and ``--version`` load only typer and rich; each command imports the library inside
its function.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console, Group, RenderableType
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Column, Table
from rich.text import Text

from pipeline.errors import AirgroundError

if TYPE_CHECKING:
    from pipeline.artifacts import ArtifactStore
    from pipeline.config import Config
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
        from pipeline.artifacts import ArtifactStore

        return ArtifactStore(self.artifacts)


# Reusable option declarations: every stage command takes these.
ConfigOpt = typer.Option(None, "--config", "-c", help="YAML config file (defaults otherwise).")
WideOpt = typer.Option(False, "--wide", "-w",
                       help="Every column of the tables, however wide (default: the columns "
                            "that fit the terminal).")
SetOpt = typer.Option(None, "--set", "-s", metavar="SECTION.KEY=VALUE",
                      help="Override one config value; repeatable.")
JsonOpt = typer.Option(False, "--json", help="Print one JSON object instead of tables.")
ForceOpt = typer.Option(False, "--force", "-f",
                        help="Re-run even when an up-to-date artifact exists.")


def examples(*lines: str) -> str:
    """A command's epilog: its example command lines (rich markup escaped)."""
    from rich.markup import escape

    return "Examples:\n\n" + "\n\n".join(f"  [bold]{escape(line)}[/]" for line in lines)


def state_of(ctx: typer.Context) -> State:
    obj = ctx.obj
    if not isinstance(obj, State):  # invoked without the callback (tests calling a command)
        obj = State(artifacts=Path("artifacts"))
        ctx.obj = obj
    return obj


def config_from(path: Path | None, overrides: list[str] | None) -> Config:
    from pipeline.config import load_config

    return load_config(path, overrides or [])


def graph_ids(artifact: Any) -> str:
    """The graphs an artifact was computed on, for titles: ``graph LFPO-0d5c5d1067``, two
    ids, or ``19 graphs`` (from its manifest's inputs)."""
    ids = [i["artifact_id"] for i in artifact.manifest.get("inputs", [])
           if i.get("stage") == "annotate-segments"]
    if len(ids) > 2:
        return f"{len(ids)} graphs"
    return f"graph{'s' if len(ids) > 1 else ''} {', '.join(ids) or '?'}"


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
    table.add_column("value", justify="right", overflow="fold")
    for key, value in rows.items():
        table.add_row(key, fmt(value))
    return Group(Text(title, style="bold"), table)


def frame_table(title: str, frame: Any, max_rows: int = 60, *, wide: bool = False,
                priority: tuple[str, ...] = (), width: int | None = None) -> RenderableType:
    """A title line over a rich table of a pandas DataFrame (first ``max_rows`` rows).

    Unless ``wide``, only the columns that fit ``width`` (the console's) are shown:
    those named in ``priority`` first, then the others in their order; the table keeps
    the frame's column order and a note names what was left out (``--wide`` shows it).
    """
    head = frame.head(max_rows)
    cells = {str(c): [fmt(v) for v in head[c]] for c in head.columns}
    width = width or console.width
    shown = list(cells) if wide else fit_columns(cells, priority, width)
    table = Table()
    for column in shown:
        table.add_column(column, justify="right", no_wrap=True)
    for i in range(len(head)):
        table.add_row(*(cells[c][i] for c in shown))
    parts: list[RenderableType] = [Text(title, style="bold"), table]
    if len(frame) > max_rows:
        parts.append(Text(f"first {max_rows} of {len(frame)} rows (--json for all)"))
    left = [c for c in cells if c not in shown]
    if left:
        parts.append(Text(f"not shown at this width: {', '.join(left)} (--wide shows them)",
                          style="dim"))
    need = 1 + sum(max([len(c), *map(len, cells[c])]) + 3 for c in shown)
    return Group(*parts) if need <= width else _AtWidth(Group(*parts), need)


class _AtWidth:
    """Render at ``width`` columns even when the console is narrower (``--wide``; print it
    with :func:`show`, which does not crop)."""

    def __init__(self, renderable: RenderableType, width: int) -> None:
        self.renderable, self.width = renderable, width

    def __rich_console__(self, console: Console, options: Any) -> Any:
        yield from console.render(self.renderable, options.update_width(self.width))


def show(renderable: RenderableType) -> None:
    """Print a table on stdout, never cropped to the terminal (``--wide`` tables overflow)."""
    console.print(renderable, crop=False)


def fit_columns(cells: Mapping[str, list[str]], priority: tuple[str, ...], width: int
                ) -> list[str]:
    """The columns (in table order) that fit ``width``, taken by priority.

    A rich table with borders needs ``3`` characters per column plus ``1``.

    >>> fit_columns({"a": ["1"], "bbbb": ["2"], "c": ["3"]}, ("c",), 12)
    ['a', 'c']
    """
    need = {c: max([len(c), *map(len, values)]) + 3 for c, values in cells.items()}
    order = [c for c in priority if c in cells] + [c for c in cells if c not in priority]
    chosen: set[str] = set()
    used = 1
    for column in order:
        if used + need[column] <= width or not chosen:
            chosen.add(column)
            used += need[column]
    return [c for c in cells if c in chosen]


def fmt(value: Any) -> str:
    """How the CLI prints a value: integers plainly (node ids paste back), floats with 2
    decimals (3 significant digits below 0.01), missing values as ``-``.

    >>> [fmt(v) for v in (2113976443, 3.14159, 1e-05, float("nan"), None, True, "LFPO")]
    ['2113976443', '3.14', '1e-05', '-', '-', 'yes', 'LFPO']
    """
    if value is None:
        return "-"
    if hasattr(value, "item") and not isinstance(value, str):  # numpy scalars
        value = value.item()
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if value != 0 and abs(value) < 0.01:
            return f"{value:.3g}"
        return f"{value:.2f}"
    return str(value)


class _Progress(Progress):
    """The bar line (description, bar, count, elapsed, ETA), then each task's figures on a
    line of their own that wraps at the terminal's width."""

    def get_renderables(self) -> Any:
        yield self.make_tasks_table(self.tasks)
        for task in self.tasks:
            if task.fields.get("info"):
                yield Text(f"  {task.fields['info']}", overflow="fold")


@contextlib.contextmanager
def progress(state: State, enabled: bool = True) -> Iterator[ProgressCallback]:
    """A rich progress display on stderr, handed to the library as a callback."""
    if state.quiet or not enabled:
        yield lambda description, completed, total=None, **fields: None
        return
    if not err_console.is_terminal:  # a log file or CI: plain lines, not a live bar
        yield LineProgress(err_console)
        return
    columns = (TextColumn("[bold]{task.description}", table_column=Column(no_wrap=True)),
               BarColumn(bar_width=24), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("eta"), TimeRemainingColumn())
    bar = _Progress(*columns, console=err_console, transient=False, expand=False)
    tasks: dict[str, Any] = {}

    def update(description: str, completed: float, total: float | None = None,
               **fields: Any) -> None:
        info = "  ".join(f"{k} {fmt(v)}" for k, v in fields.items())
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
        self._start: dict[str, tuple[float, float]] = {}  # time, completed at the first line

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
        t0, c0 = self._start.setdefault(description, (now, completed))
        done = f"{fmt(completed)}/{fmt(total)}" if total else fmt(completed)
        if total and completed > c0:  # the remaining time at the rate seen so far
            left = (now - t0) * (total - completed) / (completed - c0)
            done += f"  eta {_clock(left)}"
        info = "  ".join(f"{k} {fmt(v)}" for k, v in fields.items())
        self.console.print(Text(f"{description} {done}  {info}".rstrip()), highlight=False,
                           soft_wrap=True)


def _clock(seconds: float) -> str:
    """``h:mm:ss``.

    >>> _clock(3725.4), _clock(0.0)
    ('1:02:05', '0:00:00')
    """
    s = max(round(seconds), 0)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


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
    pydantic = sys.modules.get("pydantic")  # imported only once a command loaded a model
    if pydantic is not None and isinstance(exc, pydantic.ValidationError):
        # a value that reached a model without load_config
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

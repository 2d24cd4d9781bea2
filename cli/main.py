"""The ``airground`` entry point: global options, command discovery, error rendering."""

from __future__ import annotations

import contextlib
import importlib
import logging
import pkgutil
import signal
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.text import Text
from typer.core import TyperGroup, TyperOption

from cli import _interrupted_while_starting, commands
from cli.common import State, err_console, error_line
from pipeline import __version__
from pipeline.errors import UsageError

if TYPE_CHECKING:  # the base Context that TyperGroup's methods take (click's, vendored by typer)
    from typer._click import Context as ClickContext

# Commands in the order the data flows; modules not listed follow alphabetically.
ORDER = ["fetch_osm", "build_graph", "annotate_segments", "route", "train", "validate",
         "simulate", "report", "status", "export"]


class AirgroundGroup(TyperGroup):
    """Catches errors once: one line from :func:`cli.common.error_line`, exit 1 (2 usage)."""

    def list_commands(self, ctx: ClickContext) -> list[str]:
        return list(self.commands)

    def invoke(self, ctx: ClickContext) -> Any:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            err_console.print("[bold red]interrupted[/]: no artifact was left half-written.")
            raise typer.Exit(130) from None
        except Exception as exc:
            rendered = error_line(exc)
            state = ctx.obj if isinstance(ctx.obj, State) else None
            if rendered is None or (state is not None and state.debug):
                raise
            # plain text: a message holding "[...]" is not rich markup
            err_console.print(Text.assemble(("error:", "bold red"), " ", rendered[0]),
                              highlight=False, soft_wrap=True)
            raise typer.Exit(rendered[1]) from None


_display_type_rich = TyperOption.display_type_rich


def _no_flag_placeholder(self: TyperOption, ctx: Any) -> str | None:
    """Flags (--json, --force, -v) take no value: no ``<bool>`` / ``<int>`` after them."""
    if self.metavar is None and (self.is_flag or self.count):
        return None
    return _display_type_rich(self, ctx)


TyperOption.display_type_rich = _no_flag_placeholder  # type: ignore[method-assign]

app = typer.Typer(
    cls=AirgroundGroup,
    help="OpenStreetMap airport data to taxi-routing graphs, optimal routes and PPO taxi agents.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"airground {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    ctx: typer.Context,
    artifacts: str = typer.Option("artifacts", "--artifacts", envvar="AIRGROUND_ARTIFACTS",
                                  help="Folder holding the artifacts."),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More log output."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only warnings and errors."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks of errors."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """Global options shared by every command."""
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    from rich.logging import RichHandler

    root = logging.getLogger()
    root.handlers[:] = [RichHandler(console=err_console, show_path=False, show_time=False)]
    root.setLevel(level)
    ctx.obj = State(artifacts=artifacts_folder(artifacts), debug=debug, quiet=quiet)
    from pipeline.artifacts import LEFTOVER_MAX_AGE_S

    with contextlib.suppress(OSError):  # a read-only store keeps its leftovers
        for item in ctx.obj.store.clean(older_than_s=LEFTOVER_MAX_AGE_S):
            logging.getLogger(__name__).info("Removed %s, left over %.0f h ago",
                                             item.path, item.age_s / 3600)


def artifacts_folder(value: str) -> Path:
    """The ``--artifacts`` folder: not empty, not a file (checked before any command)."""
    if not value.strip():
        raise UsageError("--artifacts is empty; pass a folder (default: ./artifacts).")
    root = Path(value).expanduser()
    if root.exists() and not root.is_dir():
        raise UsageError(f"--artifacts {root} is a file, not a folder; pass a folder "
                         "(check --artifacts and AIRGROUND_ARTIFACTS).")
    return root


def _register_commands() -> None:
    names = [m.name for m in pkgutil.iter_modules(commands.__path__)]
    for name in sorted(names, key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n)):
        module = importlib.import_module(f"cli.commands.{name}")
        module.register(app)


_register_commands()
if signal.getsignal(signal.SIGINT) is _interrupted_while_starting:  # imported: Ctrl-C as usual
    signal.signal(signal.SIGINT, signal.default_int_handler)


def main() -> None:
    """Console-script entry point."""
    app()

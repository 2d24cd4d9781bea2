"""The ``airground`` entry point: global options, command discovery, error rendering."""

from __future__ import annotations

import importlib
import logging
import pkgutil
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperGroup, TyperOption

from cli import commands
from cli.common import State, err_console
from pipeline import __version__
from pipeline.errors import AirgroundError

# Commands in the order the data flows; modules not listed follow alphabetically.
ORDER = ["fetch_osm", "build_graph", "annotate_segments", "export", "route", "train", "validate",
         "simulate", "report", "status"]


class AirgroundGroup(TyperGroup):
    """Catches the library's errors once: one message, exit 1 (2 for usage/config)."""

    def list_commands(self, ctx: typer.Context) -> list[str]:
        return list(self.commands)

    def invoke(self, ctx: typer.Context) -> Any:
        try:
            return super().invoke(ctx)
        except AirgroundError as exc:
            state = ctx.obj if isinstance(ctx.obj, State) else None
            if state is not None and state.debug:
                raise
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
        except Exception as exc:
            if not _is_validation_error(exc):
                raise
            # a value that reached a model without load_config
            state = ctx.obj if isinstance(ctx.obj, State) else None
            if state is not None and state.debug:
                raise
            problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']} (got {e['input']!r})"
                                 for e in exc.errors())  # type: ignore[attr-defined]
            err_console.print(f"[bold red]error:[/] invalid value: {problems}", highlight=False,
                              soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err_console.print("[bold red]interrupted[/]: no artifact was left half-written.")
            raise typer.Exit(130) from None


def _is_validation_error(exc: BaseException) -> bool:
    """A pydantic ValidationError (pydantic is imported only if a command loaded it)."""
    import sys

    pydantic = sys.modules.get("pydantic")
    return pydantic is not None and isinstance(exc, pydantic.ValidationError)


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
    artifacts: Path = typer.Option(Path("artifacts"), "--artifacts", envvar="AIRGROUND_ARTIFACTS",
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
    ctx.obj = State(artifacts=artifacts, debug=debug, quiet=quiet)


def _register_commands() -> None:
    names = [m.name for m in pkgutil.iter_modules(commands.__path__)]
    for name in sorted(names, key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n)):
        module = importlib.import_module(f"cli.commands.{name}")
        module.register(app)


_register_commands()


def main() -> None:
    """Console-script entry point."""
    app()

"""``airground config``: print the resolved configuration as YAML."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import ConfigOpt, JsonOpt, SetOpt, config_from, examples, print_json


def show_config(config: Path | None = ConfigOpt, sets: list[str] | None = SetOpt,
                json_out: bool = JsonOpt,
                bare: bool = typer.Option(False, "--bare", help="Without the comments.")) -> None:
    """Print the configuration that a stage would run with (defaults, file, then --set)."""
    from pipeline.config import to_yaml

    resolved = config_from(config, sets)
    if json_out:
        print_json(resolved.model_dump(mode="json"))
        return
    typer.echo(to_yaml(resolved, comments=not bare), nl=False)


def register(app: typer.Typer) -> None:
    app.command("config", epilog=examples(
        "airground config --set route.max_turn_deg=75",
        "airground config -c configs/ppo.yaml --bare > my.yaml",
    ))(show_config)

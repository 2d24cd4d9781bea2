"""The CLI shell: every command has help, global options, config errors exit 2."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()
COMMANDS = sorted(app.registered_commands and [c.name for c in app.registered_commands if c.name])


def test_top_level_help_lists_the_stages() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for name in ("status", "config"):
        assert name in result.output


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_has_help(name: str) -> None:
    result = runner.invoke(app, [name, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output and len(result.output.strip()) > 80


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.startswith("airground ")


def test_config_typo_exits_2_with_one_line_and_no_traceback() -> None:
    result = runner.invoke(app, ["config", "--set", "route.max_trun_deg=3"])
    assert result.exit_code == 2
    assert "did you mean 'max_turn_deg'" in result.output
    assert "Traceback" not in result.output


def test_config_prints_resolved_values_as_json() -> None:
    result = runner.invoke(app, ["config", "--json", "--set", "route.turn_speed_kt=12"])
    assert result.exit_code == 0
    assert json.loads(result.stdout)["route"]["turn_speed_kt"] == 12


def test_status_on_an_empty_store(tmp_path) -> None:
    result = runner.invoke(app, ["--artifacts", str(tmp_path), "status", "--json"])
    assert result.exit_code == 0
    assert json.loads(result.stdout) == {"artifacts": [], "root": str(tmp_path), "leftovers": [],
                                         "removed": []}


@pytest.mark.parametrize("args", [
    ["simulate", "--policy", "router", "--aircraft", "100000"],
    ["simulate", "--policy", "router", "--seed", "-1"],
    ["train", "configs/ppo.yaml", "--set", "train.seed=-1"],
])
def test_out_of_range_options_are_one_line_exit_2(tmp_path, args: list[str]) -> None:
    result = runner.invoke(app, ["--artifacts", str(tmp_path), *args])
    assert result.exit_code == 2, result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in result.output
    assert not any(tmp_path.iterdir()) or not any((tmp_path / ".tmp").glob("*"))

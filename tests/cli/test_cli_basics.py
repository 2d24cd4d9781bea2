"""The CLI shell: every command has help, global options, config errors exit 2."""

from __future__ import annotations

import json
import re

import pytest

from cli.main import app
from pipeline import __version__

COMMANDS = sorted(c.name for c in app.registered_commands if c.name)
# The stages in the order the data flows through them (DESIGN, README), then the tools.
STAGES = ["fetch-osm", "build-graph", "annotate-segments", "route", "train", "validate",
          "simulate", "report"]


def test_top_level_help_lists_the_stages(airground) -> None:
    result = airground("--help")
    assert result.exit_code == 0
    panel = result.output.split("Commands")[1]
    listed = re.findall(r"^│ ([a-z][a-z-]+) ", panel, flags=re.MULTILINE)
    assert listed[:len(STAGES)] == STAGES  # every stage, in data-flow order, first
    assert {"status", "config", "train-multi"} <= set(listed[len(STAGES):])
    assert sorted(listed) == COMMANDS  # and nothing registered is left out


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_has_help(name: str, airground) -> None:
    result = airground(name, "--help")
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert re.search(rf"Usage: \S+ {name} \[OPTIONS\]", text), text  # the runner names it root
    callback = next(c.callback for c in app.registered_commands if c.name == name)
    summary = (callback.__doc__ or "").strip().split("\n")[0]  # its docstring is its help
    assert summary and " ".join(summary.split()[:5]) in text


def test_version(airground) -> None:
    result = airground("--version")
    assert result.exit_code == 0 and result.output == f"airground {__version__}\n"


def test_config_typo_exits_2_with_one_line_and_no_traceback(airground) -> None:
    result = airground("config", "--set", "route.max_trun_deg=3")
    assert result.exit_code == 2
    assert "did you mean 'max_turn_deg'" in result.output
    assert "Traceback" not in result.output


def test_config_prints_resolved_values_as_json(airground) -> None:
    result = airground("config", "--json", "--set", "route.turn_speed_kt=12")
    assert result.exit_code == 0
    assert json.loads(result.stdout)["route"]["turn_speed_kt"] == 12


def test_status_on_an_empty_store(tmp_path, airground) -> None:
    result = airground("--artifacts", str(tmp_path), "status", "--json")
    assert result.exit_code == 0
    assert json.loads(result.stdout) == {"artifacts": [], "root": str(tmp_path), "leftovers": [],
                                         "removed": []}


@pytest.mark.parametrize(("args", "fragment"), [
    (["simulate", "--policy", "router", "--aircraft", "100000"], "n_aircraft: Input should be"),
    (["simulate", "--policy", "router", "--seed", "-1"], "seed: Input should be greater"),
    (["train", "configs/ppo.yaml", "--set", "train.seed=-1"], "--set: train.seed: Input"),
])
def test_out_of_range_options_are_one_line_exit_2(tmp_path, args: list[str], fragment: str,
                                                  invoke, failed_cleanly) -> None:
    failed_cleanly(invoke(tmp_path, *args), tmp_path, 2, fragment)

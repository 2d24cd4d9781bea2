"""The CLI read in an 80-column terminal: help, tables, numbers, completion, start-up cost."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from rich.console import Console
from typer.testing import CliRunner

from cli.common import fmt, frame_table
from cli.main import app
from tests.pipeline.traffic.test_simulate import GRID_NODES, GRID_SEGMENTS
from tests.policies import write_detour_graph as write_graph
from tests.policies import write_graph as write_hand_graph

REPO = Path(__file__).resolve().parents[2]
COMMANDS = sorted(c.name for c in app.registered_commands if c.name)
HEAVY = ("pandas", "scipy", "networkx", "torch", "numpy", "pyarrow", "matplotlib")
runner = CliRunner(env={"COLUMNS": "80"})


def widest(text: str) -> int:
    return max((len(line) for line in text.splitlines()), default=0)


@pytest.mark.parametrize("name", COMMANDS)
def test_help_fits_80_columns_with_an_example_and_no_bool(name: str) -> None:
    result = runner.invoke(app, [name, "--help"], terminal_width=80)
    assert result.exit_code == 0, result.output
    assert widest(result.output) <= 80
    assert "Examples:" in result.output and f"airground {name}" in result.output
    assert "<bool>" not in result.output and "<int>  More log" not in result.output


def test_top_level_help_offers_completion() -> None:
    result = runner.invoke(app, ["--help"], terminal_width=80)
    assert result.exit_code == 0 and widest(result.output) <= 80
    assert "--install-completion" in result.output and "--show-completion" in result.output
    assert "<bool>" not in result.output
    # the script --show-completion prints for bash (asked for by name: --show-completion
    # itself detects the calling shell, which is sh under make)
    script = runner.invoke(app, [], prog_name="airground",
                           env={"_AIRGROUND_COMPLETE": "source_bash"})
    assert script.exit_code == 0, (script.output, repr(script.exception))
    assert "_AIRGROUND_COMPLETE=complete_bash" in script.output
    assert "complete -o default -F _airground_completion airground" in script.output


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["route", "--help"]])
def test_version_and_help_import_no_heavy_library(args: list[str]) -> None:
    code = ("import json, sys\n"
            "from cli.main import main\n"
            f"sys.argv = ['airground', *{args!r}]\n"
            "try:\n    main()\n"
            "except SystemExit:\n    pass\n"
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "80"},
                         cwd=REPO, timeout=60, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_numbers_print_plainly_with_one_precision() -> None:
    assert fmt(2113976443) == "2113976443"  # a node id pastes back into --from
    assert [fmt(v) for v in (3.14159, 1000.0, 29.9982, 0.0)] == ["3.14", "1000.00", "30.00",
                                                                 "0.00"]


def test_a_wide_frame_keeps_the_priority_columns_and_names_the_rest() -> None:
    frame = pd.DataFrame({c: [123456.789] for c in ("alpha_long_name", "beta_long_name",
                                                     "gamma_long_name", "delta_long_name",
                                                     "epsilon_long_name", "zeta_long_name")})
    narrow = Console(width=80, record=True)
    narrow.print(frame_table("t", frame, priority=("zeta_long_name",), width=80))
    text = narrow.export_text()
    assert widest(text) <= 80 and "zeta_long_name" in text.splitlines()[2]
    assert "not shown at this width: " in text and "(--wide shows them)" in text
    wide = Console(width=80, record=True)
    wide.print(frame_table("t", frame, wide=True), crop=False)  # as cli.common.show does
    text = wide.export_text()
    assert all(c in text for c in frame.columns) and widest(text) > 80


def test_route_table_at_80_columns_and_wide(tmp_path: Path) -> None:
    write_graph(tmp_path)
    args = ["--artifacts", str(tmp_path), "-q", "route", "--from", "1", "--to", "S1",
            "--set", "route.free_turns_at_stands=false", "--segments"]
    narrow = runner.invoke(app, args, terminal_width=80)
    assert narrow.exit_code == 0, narrow.output
    assert widest(narrow.stdout) <= 80
    header = next(line for line in narrow.stdout.splitlines() if "step" in line)
    for column in ("ref", "turn_deg", "speed_kt", "length_m", "seconds"):
        assert column in header
    wide = runner.invoke(app, [*args, "--wide"], terminal_width=80)
    header = next(line for line in wide.stdout.splitlines() if "step" in line)
    assert all(c in header for c in ("segment", "name", "aeroway", "seconds"))


def test_simulate_table_at_80_columns(tmp_path: Path) -> None:
    from pipeline.artifacts import ArtifactStore

    store = ArtifactStore(tmp_path)
    write_hand_graph(store, "GRID", GRID_NODES, GRID_SEGMENTS)
    result = runner.invoke(app, ["--artifacts", str(tmp_path), "-q", "simulate", "--policy",
                                 "router", "--aircraft", "4", "--set", "simulate.horizon_s=30",
                                 "--set", "simulate.pairs=random"],
                           terminal_width=80)
    assert result.exit_code == 0, result.output
    assert widest(result.stdout) <= 80
    assert "AGD001" in result.stdout and "not shown at this width" in result.stdout


def test_status_fits_80_columns(tmp_path: Path) -> None:
    write_graph(tmp_path)
    result = runner.invoke(app, ["--artifacts", str(tmp_path), "status"], terminal_width=80)
    assert result.exit_code == 0 and widest(result.stdout) <= 80
    assert "annotate-segments" in result.stdout and "ok" in result.stdout


def test_training_progress_has_an_eta_and_one_final_line(tmp_path: Path) -> None:
    from pipeline.artifacts import ArtifactStore
    from tests.cli.training import FAST, _sets
    from tests.pipeline.rl.nets import grid_frames, write_graph_artifact

    write_graph_artifact(ArtifactStore(tmp_path), "GRID", *grid_frames(3, 3))
    result = runner.invoke(app, ["--artifacts", str(tmp_path), "train", *_sets(FAST)],
                           terminal_width=80)
    assert result.exit_code == 0, result.output
    # no TTY here: progress comes as plain lines (at most one per tenth of the total), with
    # the ETA at the rate seen so far, and the final state printed once
    lines = result.stderr.splitlines()
    bars = [line for line in lines if line.startswith("train ")]
    assert 2 <= len(bars) <= 11, result.stderr
    assert all("eta " in bar for bar in bars[1:])
    final = [bar for bar in bars if "4096/4096" in bar]
    assert len(final) == 1 and "eta 0:00:00" in final[0], result.stderr
    assert "alpha 1.00" in final[0] and "eval" in final[0]
    assert widest(result.stdout) <= 80


def test_cli_doctests() -> None:
    import doctest

    from cli import common
    from cli.commands import status

    for module in (common, status):
        result = doctest.testmod(module)
        assert result.attempted >= 1 and result.failed == 0, module.__name__

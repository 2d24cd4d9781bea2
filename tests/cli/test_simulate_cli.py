"""``airground simulate`` through CliRunner: JSON, tables, exit codes, help."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from typer.testing import CliRunner

from cli.main import app
from pipeline.artifacts import ArtifactStore
from tests.pipeline.traffic.test_simulate import GRID_NODES, GRID_SEGMENTS
from tests.policies import write_graph

runner = CliRunner()


def grid_root(tmp_path: Path) -> Path:
    root = tmp_path / "artifacts"
    write_graph(ArtifactStore(root), "GRID", GRID_NODES, GRID_SEGMENTS)
    return root


def test_json_prints_only_the_artifact_summary_and_aircraft(tmp_path: Path):
    root = grid_root(tmp_path)
    result = runner.invoke(app, ["--artifacts", str(root), "simulate", "--policy", "router",
                                 "--aircraft", "6", "--seed", "2", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert Path(out["artifact"]).is_dir()
    assert out["summary"]["aircraft"] == 6
    assert out["summary"]["reservation_conflicts"] == 0
    assert len(out["aircraft"]) == 6 and all(a["reached"] for a in out["aircraft"])


def test_table_output_names_the_artifact(tmp_path: Path):
    root = grid_root(tmp_path)
    result = runner.invoke(app, ["--artifacts", str(root), "simulate", "--policy", "router",
                                 "--samples", "3", "--set", "simulate.sizes=[2,4]"])
    assert result.exit_code == 0, result.output
    assert "simulate GRID: wrote" in result.stdout
    assert "experiment" in result.stdout


def test_schedule_with_unknown_node_fails_with_one_error_line(tmp_path: Path):
    root = grid_root(tmp_path)
    schedule = tmp_path / "s.csv"
    pd.DataFrame({"departure": [1], "destination": [12345]}).to_csv(schedule, index=False)
    result = runner.invoke(app, ["--artifacts", str(root), "simulate", "--policy", "router",
                                 "--schedule", str(schedule)])
    assert result.exit_code == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "12345" in errors[0]
    assert not (root / "simulate").exists()


def test_bad_counts_and_missing_graph_exit_with_codes(tmp_path: Path):
    root = grid_root(tmp_path)
    bad = runner.invoke(app, ["--artifacts", str(root), "simulate", "--policy", "router",
                              "--aircraft", "0"])
    assert bad.exit_code == 2
    typo = runner.invoke(app, ["--artifacts", str(root), "simulate", "--policy", "router",
                               "--set", "simulate.separaton_m=50"])
    assert typo.exit_code == 2 and "separation_m" in typo.stderr
    empty = runner.invoke(app, ["--artifacts", str(tmp_path / "none"), "simulate",
                                "--policy", "router"])
    assert empty.exit_code == 1 and "annotate-segments" in empty.stderr


def test_help_lists_the_options():
    result = runner.invoke(app, ["simulate", "--help"])
    assert result.exit_code == 0
    for option in ("--policy", "--graph", "--aircraft", "--schedule", "--seed", "--samples"):
        assert option in result.stdout

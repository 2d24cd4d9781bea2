"""``airground simulate`` through CliRunner: JSON, tables, exit codes, help."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from tests.policies import grid_root


@pytest.fixture
def command() -> list[str]:
    return ["simulate", "--policy", "router", "--set", "simulate.pairs=random"]


def test_json_prints_only_the_artifact_summary_and_aircraft(tmp_path: Path, invoke):
    result = invoke(grid_root(tmp_path), "--aircraft", "6", "--seed", "2", "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert Path(out["artifact"]).is_dir()
    assert out["summary"]["aircraft"] == 6
    assert out["summary"]["planner_encounters"] == 0
    assert len(out["aircraft"]) == 6 and all(a["reached"] for a in out["aircraft"])


def test_table_output_names_the_artifact(tmp_path: Path, invoke):
    result = invoke(grid_root(tmp_path), "--samples", "3", "--set", "simulate.sizes=[2,4]")
    assert result.exit_code == 0, result.output
    assert "simulate GRID on graph GRID-" in result.stdout and ": wrote" in result.stdout
    assert "planners" in result.stdout and "fcfs" in result.stdout


def test_schedule_with_unknown_node_fails_with_one_error_line(tmp_path: Path, invoke,
                                                              failed_cleanly):
    root = grid_root(tmp_path)
    schedule = tmp_path / "s.csv"
    pd.DataFrame({"departure": [1], "destination": [12345]}).to_csv(schedule, index=False)
    failed_cleanly(invoke(root, "--schedule", str(schedule)), root, 1, "12345",
                   stage="simulate")


def test_bad_counts_and_missing_graph_exit_with_codes(tmp_path: Path, invoke, one_error):
    root = grid_root(tmp_path)
    one_error(invoke(root, "--aircraft", "0"), 2, "--aircraft")
    one_error(invoke(root, "--set", "simulate.separaton_m=50"), 2, "separation_m")
    one_error(invoke(tmp_path / "none"), 1, "annotate-segments")


def test_help_lists_the_options(airground):
    result = airground("simulate", "--help")
    assert result.exit_code == 0
    for option in ("--policy", "--graph", "--aircraft", "--schedule", "--seed", "--samples"):
        assert option in result.stdout


def test_a_traffic_policy_flies_through_the_shield_that_simulate_shield_names(
        tmp_path: Path, airground):
    """``simulate --policy <traffic policy> --samples``: its ``traffic_policy_shield`` rows
    fly through the shield ``simulate.shield`` names (a hand-made traffic policy on the
    street grid, congested): 0 encounters either way, and booking (the whole chain from
    when it is free) gives other delays than the chained shield on the same traffic."""
    from pipeline.artifacts import ArtifactStore
    from tests.policies import traffic_hand_policy

    root = grid_root(tmp_path)
    policy = traffic_hand_policy(ArtifactStore(root))

    def row(shield: str) -> pd.Series:
        result = airground("--artifacts", root, "simulate", "--policy", policy.id,
                           "--samples", "2", "--set", "simulate.pairs=random",
                           "--set", "simulate.sizes=[12]", "--set", "simulate.horizon_s=240",
                           "--set", "simulate.methods=[traffic_policy_shield]",
                           "--set", f"simulate.shield={shield}", "--json")
        assert result.exit_code == 0, result.output
        table = pd.read_parquet(Path(json.loads(result.stdout)["artifact"])
                                / "experiment.parquet")
        return table.set_index("method").loc["traffic_policy_shield"]

    chain, book = row("chain"), row("book")
    assert chain["encounters_per_100"] == 0 and book["encounters_per_100"] == 0
    assert chain["reached_share"] == 1.0 and book["reached_share"] == 1.0
    assert chain["delay_mean_s"] != pytest.approx(book["delay_mean_s"])

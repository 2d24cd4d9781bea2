"""``airground validate`` through typer's CliRunner: JSON, table, exit codes, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore
from tests.policies import DETOUR_NODES, DETOUR_SEGMENTS, hand_policy, write_graph

SMALL = ["--set", "validate.scenarios=30"]


@pytest.fixture
def command() -> list[str]:
    return ["validate"]


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return tmp_path / "artifacts"


@pytest.fixture
def store(root: Path) -> ArtifactStore:
    store = ArtifactStore(root)
    write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    return store


def test_help_names_the_options(airground) -> None:
    result = airground("validate", "--help")
    assert result.exit_code == 0
    for word in ("--policy", "--graph", "--mirror", "--json", "--set", "--force", "ICAO"):
        assert word in result.output


def test_json_summary_per_airport(root: Path, store: ArtifactStore, invoke) -> None:
    hand_policy(store, "oracle")
    result = invoke(root, *SMALL, "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert Path(out["artifact"]).is_dir() and out["passed"] and not out["reused"]
    figures = out["airports"]["DTR"]
    for key in ("delta_mean", "delta_std", "delta_min", "cost_ratio_mean", "exact_match_rate",
                "success_rate", "scenarios"):
        assert key in figures
    assert figures["scenarios"] == 30 and figures["delta_mean"] == 100.0
    again = json.loads(invoke(root, *SMALL, "--json").stdout)
    assert again["reused"] and again["artifact"] == out["artifact"]


def test_table_output(root: Path, store: ArtifactStore, invoke) -> None:
    hand_policy(store, "oracle")
    result = invoke(root, *SMALL)
    assert result.exit_code == 0, result.output
    assert "DTR" in result.stdout and "δ mean" in result.stdout and "ok" in result.stdout
    assert "100.00" in result.stdout


def test_missed_threshold_exits_1_naming_airport_and_figure(root: Path, store: ArtifactStore,
                                                            invoke, one_error) -> None:
    hand_policy(store, "stuck")
    result = invoke(root, *SMALL, "--json")
    assert result.exit_code == 1
    assert "DTR: delta_mean 0 < 99" in one_error(result)
    out = json.loads(result.stdout)  # the JSON is still printed, and the artifact written
    assert not out["passed"] and Path(out["artifact"]).is_dir()
    assert out["missed"]["DTR"][0] == "delta_mean 0 < 99"


def test_missing_policy(root: Path, store: ArtifactStore, invoke, one_error) -> None:
    result = invoke(root, *SMALL)
    assert result.exit_code == 1
    assert "no artifact of stage train" in one_error(result)
    assert result.stdout == ""


def test_signature_that_does_not_fit(root: Path, store: ArtifactStore, invoke, one_error) -> None:
    hand_policy(store, "paper", n_max=1)
    result = invoke(root, *SMALL)
    assert result.exit_code == 1
    assert "does not fit" in one_error(result)
    assert not (root / "validate").exists()


def test_airport_without_scenarios(root: Path, store: ArtifactStore, invoke, one_error) -> None:
    loop = write_graph(store, "LOOP", {1: (0, 0)}, [(1, 1, [(50, 50), (100, 0)])])
    hand_policy(store, "oracle")
    result = invoke(root, *SMALL, "--graph", str(loop.path))
    assert result.exit_code == 1
    assert "LOOP: no validation scenario can be drawn" in one_error(result)


def test_bad_threshold_key_is_a_config_error(root: Path, store: ArtifactStore, invoke,
                                             one_error) -> None:
    hand_policy(store, "oracle")
    result = invoke(root, "--set", "validate.airport_thresholds={LFPO: {delta_maen: 99}}")
    assert result.exit_code == 2
    assert "delta_maen" in one_error(result)


@pytest.mark.airports
def test_icao_from_the_mirror(root: Path, osm_mirror: Path, invoke) -> None:
    # A real extract: fetch, build and annotate run first (CYHZ has at most 3 moves a node).
    hand_policy(ArtifactStore(root), "oracle")
    result = invoke(root, "CYHZ", "--mirror", str(osm_mirror), *SMALL, "--json")
    assert result.exit_code == 0, result.output
    figures = json.loads(result.stdout)["airports"]["CYHZ"]
    assert figures["success_rate"] == 100.0 and figures["exact_match_rate"] == 100.0
    assert (root / "annotate-segments").is_dir()

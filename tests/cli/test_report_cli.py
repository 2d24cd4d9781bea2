"""``airground report`` through typer's CliRunner: JSON, table, exit codes, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.artifacts import ArtifactStore
from tests.policies import DETOUR_NODES, DETOUR_SEGMENTS, hand_policy, write_graph


def test_help_names_the_options(airground) -> None:
    result = airground("report", "--help")
    assert result.exit_code == 0
    for word in ("--validation", "--policy", "--simulation", "--json", "--set", "--force"):
        assert word in result.output


def test_validate_then_report(tmp_path: Path, invoke) -> None:
    store = ArtifactStore(tmp_path)
    write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    hand_policy(store, "oracle", label="DTR")
    assert invoke(tmp_path, "validate", "--set", "validate.scenarios=20").exit_code == 0
    result = invoke(tmp_path, "report", "--json", "--set", "report.route_maps=1")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert Path(out["page"]).is_file() and Path(out["artifact"]).is_dir()
    assert out["sections"]["airports"] == "ok" and out["sections"]["simulation"] == "missing"
    assert out["figures"] >= 8 and not out["reused"]
    assert any(i.startswith("validate/") for i in out["inputs"])
    table = invoke(tmp_path, "report", "--set", "report.route_maps=1")
    assert table.exit_code == 0 and "up to date" in table.stdout


def test_nothing_to_report_exits_1(tmp_path: Path, invoke, one_error) -> None:
    result = invoke(tmp_path, "report")
    assert result.exit_code == 1
    assert "nothing to report" in one_error(result)
    assert result.stdout == ""


def test_unknown_validation_exits_1(tmp_path: Path, invoke, one_error) -> None:
    hand_policy(ArtifactStore(tmp_path), "oracle")
    result = invoke(tmp_path, "report", "--validation", "NOPE")
    assert result.exit_code == 1
    assert "no artifact 'NOPE' of stage validate" in one_error(result)


def test_bad_report_config_exits_2(tmp_path: Path, invoke, one_error) -> None:
    result = invoke(tmp_path, "report", "--set", "report.engines=0")
    assert result.exit_code == 2
    assert "report.engines" in one_error(result)

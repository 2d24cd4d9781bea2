"""Bad input and broken state through the CLI: one error line, no traceback (issue 17)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from cli.main import app
from pipeline.artifacts import ArtifactStore
from tests.policies import DETOUR_NODES, DETOUR_SEGMENTS, hand_policy, write_graph

runner = CliRunner()


def invoke(root: Path, *args: str) -> Result:
    return runner.invoke(app, ["--artifacts", str(root), *args])


def one_error(result: Result) -> str:
    """The single ``error:`` line of a failed command (and no traceback)."""
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.output
    assert "Traceback" not in result.output
    return errors[0]


# ------------------------------------------------------------ 1. a stale policy is refused

@pytest.fixture
def stale_policy_root(tmp_path: Path) -> Path:
    """A policy trained on EHLE, whose graph is then removed; a DTR graph is latest."""
    root = tmp_path / "artifacts"
    store = ArtifactStore(root)
    ehle = write_graph(store, "EHLE", DETOUR_NODES, DETOUR_SEGMENTS)
    hand_policy(store, "oracle", inputs=(ehle,))
    shutil.rmtree(ehle.path)
    write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    return root


@pytest.mark.parametrize("command", [
    ["validate", "--graph", "latest", "--set", "validate.scenarios=5"],
    ["simulate", "--policy", "latest", "--aircraft", "2"],
    ["report"],
])
def test_a_stale_latest_policy_is_refused(stale_policy_root: Path, command: list[str]) -> None:
    result = invoke(stale_policy_root, *command)
    assert result.exit_code == 1, result.output
    line = one_error(result)
    assert "stale" in line and "re-run `airground train`" in line
    stage = command[0]
    assert not (stale_policy_root / stage).exists()  # nothing written from the stale policy

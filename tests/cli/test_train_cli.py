"""``airground train``: JSON output, config errors, help."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cli.main import app
from pipeline.artifacts import ArtifactStore
from tests.pipeline.rl.nets import grid_frames, write_graph_artifact

FAST = ["env.airports=[GRID]", "env.num_aircraft=64", "collector.frames_per_batch=512",
        "collector.total_frames=1024", "model.kind=candidate_scorer",
        "train.eval_interval_frames=512", "train.eval_pairs=20", "loss.mini_batch_size=256"]


def _sets(values: list[str]) -> list[str]:
    return [arg for v in values for arg in ("--set", v)]


def test_train_json(tmp_path) -> None:
    store = ArtifactStore(tmp_path)
    write_graph_artifact(store, "GRID", *grid_frames(3, 4))
    result = CliRunner().invoke(app, ["--artifacts", str(tmp_path), "train", *_sets(FAST),
                                      "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)      # stdout holds the JSON object and nothing else
    assert out["env_steps"] == 1024 and out["reused"] is False
    assert {"artifact", "wall_s", "eval_delta_mean", "airports"} <= set(out)
    again = CliRunner().invoke(app, ["--artifacts", str(tmp_path), "train", *_sets(FAST),
                                     "--json"])
    assert json.loads(again.stdout)["reused"] is True


def test_config_typo_and_bad_kind_exit_2(tmp_path) -> None:
    config = tmp_path / "bad.yaml"
    config.write_text("optim:\n  lerning_rate: 0.1\n")
    result = CliRunner().invoke(app, ["--artifacts", str(tmp_path), "train", str(config)])
    assert result.exit_code == 2
    assert "unknown key 'optim.lerning_rate'" in result.output
    result = CliRunner().invoke(app, ["--artifacts", str(tmp_path), "train", "--set",
                                      "model.kind=transformer"])
    assert result.exit_code == 2
    assert "'paper_mlp' or 'candidate_scorer'" in result.output


def test_missing_graph_names_the_stage(tmp_path) -> None:
    result = CliRunner().invoke(app, ["--artifacts", str(tmp_path), "train"])
    assert result.exit_code == 1
    assert "annotate-segments" in result.output and "LFPO" in result.output


def test_help() -> None:
    result = CliRunner().invoke(app, ["train", "--help"])
    assert result.exit_code == 0 and "--resume" in result.output

"""The fan-out options of the CLI on the local engine: ``train --seeds``,
``validate --airports FILE`` and ``fetch-osm --airports FILE``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.artifacts import ArtifactStore
from tests.pipeline.rl.nets import grid_frames, write_graph_artifact
from tests.policies import hand_policy

TINY_TRAIN = ["env.airports=[GRID]", "env.num_aircraft=32", "collector.frames_per_batch=256",
              "collector.total_frames=512", "model.kind=candidate_scorer",
              "train.eval_interval_frames=0", "train.eval_pairs=20",
              "loss.mini_batch_size=128", "loss.ppo_epochs=1"]


def _sets(values: list[str]) -> list[str]:
    return [arg for v in values for arg in ("--set", v)]


def invoke(root: Path, *args: str) -> object:
    return CliRunner().invoke(app, ["--artifacts", str(root), *args])


def test_train_seeds_one_artifact_per_seed_reused_on_rerun(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    write_graph_artifact(store, "GRID", *grid_frames(3, 4))
    result = invoke(tmp_path, "train", *_sets(TINY_TRAIN), "--seeds", "3-4", "--json")
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)["seeds"]
    assert [r["seed"] for r in rows] == [3, 4] and not any(r["reused"] for r in rows)
    arts = [store.resolve("train", r["artifact"]) for r in rows]
    assert [a.summary["seed"] for a in arts] == [3, 4] and arts[0].id != arts[1].id
    # the artifact of seed 4 is the one `train --set train.seed=4` writes (same fingerprint)
    single = invoke(tmp_path, "train", *_sets([*TINY_TRAIN, "train.seed=4"]), "--json")
    assert json.loads(single.stdout)["reused"] is True
    assert json.loads(single.stdout)["artifact"] == rows[1]["artifact"]
    again = invoke(tmp_path, "train", *_sets(TINY_TRAIN), "--seeds", "3,4", "--json")
    assert all(r["reused"] for r in json.loads(again.stdout)["seeds"])
    bad = invoke(tmp_path, "train", *_sets(TINY_TRAIN), "--seeds", "4-3")
    assert bad.exit_code == 2 and "--seeds '4-3'" in bad.output


@pytest.mark.airports
def test_validate_airport_list_reports_the_failed_one(tmp_path: Path, osm_mirror: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    policy = hand_policy(store, "oracle")
    (tmp_path / "bad.osm").write_text("<osm>")
    listing = tmp_path / "airports.txt"
    listing.write_text("# two airports and a broken file\nEHLE\nbad.osm\n")
    result = invoke(store.root, "validate", "--airports", str(listing), "KJFK",
                    "--mirror", str(osm_mirror), "--policy", str(policy.path),
                    "--set", "validate.scenarios=20", "--json")
    assert result.exit_code == 1  # the broken airport misses the gate
    out = json.loads(result.stdout)
    assert sorted(out["airports"]) == ["EHLE", "KJFK"]  # the validated ones
    assert out["airports"]["EHLE"]["delta_mean"] == 100.0
    assert list(out["failed"]) == ["BAD"] and "bad.osm" in out["failed"]["BAD"]
    assert out["missed"]["BAD"][0].startswith("failed: ") and out["missed"]["EHLE"] == []
    assert "BAD: failed" in result.stderr


@pytest.mark.airports
def test_fetch_osm_airport_list(tmp_path: Path, osm_mirror: Path) -> None:
    listing = tmp_path / "airports.txt"
    listing.write_text("EHLE\nLLBG\nZZZZ\n")
    result = invoke(tmp_path / "artifacts", "fetch-osm", "--airports", str(listing),
                    "--mirror", str(osm_mirror), "--json")
    assert result.exit_code == 1
    rows = json.loads(result.stdout)["airports"]
    assert [r["airport"] for r in rows] == ["EHLE", "LLBG", "ZZZZ"]
    assert [bool(r["artifact"]) for r in rows] == [True, True, False]
    assert "ZZZZ" in rows[2]["error"]
    assert "1 of 3 airports failed (ZZZZ)" in result.stderr
    neither = invoke(tmp_path / "artifacts", "fetch-osm")
    assert neither.exit_code == 2 and "--airports FILE" in neither.output

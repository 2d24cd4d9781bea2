"""Continuing a single-aircraft policy in the multi-aircraft env gives a train artifact."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.rl.policy import load_policy
from pipeline.traffic.multi_train import run_train_multi
from tests.pipeline.traffic.layouts import GRID_NODES, GRID_SEGMENTS
from tests.policies import hand_policy, write_graph


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    store = ArtifactStore(tmp_path / "artifacts")
    write_graph(store, "GRID", GRID_NODES, GRID_SEGMENTS)
    return store


def test_continued_training_writes_a_policy_artifact_from_the_parent(store: ArtifactStore):
    parent = hand_policy(store, "oracle")
    cfg = load_config(overrides=[
        "multi.n_agents=5", "multi.num_envs=4", "multi.total_frames=800",
        "collector.frames_per_batch=400", "loss.mini_batch_size=100", "loss.ppo_epochs=1",
        "train.eval_pairs=20", "env.destinations_per_airport=16",
        "env.departures_per_destination=8"])
    result = run_train_multi(store, cfg, policy_ref=parent.id)
    art = result.artifact
    assert not result.reused
    assert art.stage == "train"
    assert [i["artifact_id"] for i in art.manifest["inputs"]][1] == parent.id
    curves = art.read_table("curves.parquet")
    assert curves["frames"].tolist() == [400, 800]  # two batches of 400 aircraft-steps
    summary = art.summary
    assert summary["started_from"] == parent.id and summary["multi_agents"] == 5
    assert summary["eval_delta_mean_start"] == 100.0  # the oracle starts optimal
    # two small PPO batches move the weights but keep it optimal on the grid
    assert summary["eval_delta_mean"] == 100.0 and summary["eval_success_rate"] == 1.0
    child, start = load_policy(store, art.id), load_policy(store, parent.id)
    assert child.signature == start.signature
    moved = [not torch.equal(a, b) for a, b in zip(child.actor_net.state_dict().values(),
                                                    start.actor_net.state_dict().values(),
                                                    strict=True)]
    assert all(moved)
    obs = torch.tensor([[1.0, 0.5, -1.0, -1.0, -1.0]])
    assert int(child.actor_net(obs).argmax()) == 0
    again = run_train_multi(store, cfg, policy_ref=parent.id)
    assert again.reused and again.artifact.id == art.id


def test_a_policy_of_another_airport_is_refused_unless_told(store: ArtifactStore):
    from pipeline.errors import UsageError

    grid = store.resolve("annotate-segments", "latest")
    parent = hand_policy(store, "oracle", inputs=(grid,))  # trained on GRID
    other = write_graph(store, "GRID2", GRID_NODES, GRID_SEGMENTS)  # now the latest graph
    cfg = load_config(overrides=["multi.total_frames=400", "collector.frames_per_batch=400",
                                 "multi.num_envs=4", "loss.mini_batch_size=100",
                                 "loss.ppo_epochs=1", "train.eval_pairs=20",
                                 "env.destinations_per_airport=16",
                                 "env.departures_per_destination=8"])
    with pytest.raises(UsageError, match=rf"trained on GRID, but graph {other.id} is GRID2"):
        run_train_multi(store, cfg, policy_ref=parent.id)
    told = cfg.model_copy(update={"multi": cfg.multi.model_copy(update={"other_airport": True})})
    art = run_train_multi(store, told, policy_ref=parent.id).artifact
    assert art.label == "GRID2" and art.summary["started_from"] == parent.id

"""``train --resume``: the result never passes for the uninterrupted run (issue 17, item 2).

A resumed run restarts the env's episodes, so its policy differs from the
uninterrupted run's; it must therefore carry another artifact id, and its manifest
names the checkpoint it continued from.
"""

from __future__ import annotations

import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.rl.train import checkpoint_path, run_train
from tests.pipeline.rl.nets import FAST, grid_frames, write_graph_artifact


def _store(root) -> ArtifactStore:
    store = ArtifactStore(root)
    write_graph_artifact(store, "GRID", *grid_frames(4, 5))
    return store


def test_a_resumed_run_gets_its_own_id(tmp_path) -> None:
    cfg = load_config(overrides=[*FAST, "train.checkpoint_interval_batches=100"])
    straight = run_train(_store(tmp_path / "a"), cfg).artifact
    # the route tables are cached in the one cache folder (<root>/cache), not in .tmp
    assert list((tmp_path / "a" / "cache").glob("route-table-*.npy"))
    assert not (tmp_path / "a" / ".tmp" / "route-tables").exists()

    store = _store(tmp_path / "b")
    batches = []

    def interrupt(description: str, completed: float, total: float | None = None,
                  **fields: object) -> None:
        batches.append(completed)
        if len(batches) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_train(store, cfg, progress=interrupt)
    resumed = run_train(store, cfg, resume=True).artifact
    assert resumed.id != straight.id and resumed.fingerprint != straight.fingerprint
    files = [i for i in resumed.manifest["inputs"] if i["stage"] == "file"]
    assert len(files) == 1 and files[0]["artifact_id"].startswith("resumed at batch ")
    assert not checkpoint_path(store, straight.fingerprint).exists()  # used up
    # without --resume the same config trains afresh: the uninterrupted run's id and bytes
    again = run_train(store, cfg).artifact
    assert again.id == straight.id
    assert (again.path / "policy.pt").read_bytes() == (straight.path / "policy.pt").read_bytes()

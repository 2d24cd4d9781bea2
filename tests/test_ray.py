"""The Ray engine against the local one, on a local Ray (2 CPUs) and real airports.

Both engines call the same task functions; what is checked here is that the Ray
path (tasks in other processes, inputs read by artifact folder, results gathered
in the driver) writes the same tables: validate over EHLE, KJFK and LLBG byte for
byte, the 20-sample traffic experiment frame for frame (its ``seconds`` column is
measured time), and that a bad extract, a dead worker and Ctrl-C are handled.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore, sha256_file
from pipeline.config import Config, ExecutionConfig, load_config
from pipeline.execution import map_tasks
from pipeline.traffic.simulate import run_simulate
from pipeline.validate import run_validate
from tests import ray_tasks
from tests.policies import hand_policy

pytestmark = pytest.mark.airports

AIRPORTS = ["EHLE", "KJFK", "LLBG"]
RAY = ["execution.engine=ray"]


def config(*sets: str) -> Config:
    return load_config(overrides=["validate.scenarios=40", "simulate.sizes=[5, 20]",
                                  "execution.chunk_samples=5", *sets])


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory, osm_mirror: Path
              ) -> tuple[ArtifactStore, Any, list[str]]:
    """Validate on the local engine: graphs built from the mirror, plus a bad extract."""
    root = tmp_path_factory.mktemp("local")
    bad = root / "BROKEN.osm"
    bad.write_text('<?xml version="1.0"?>\n<osm version="0.6"><node id="1" lat="')
    store = ArtifactStore(root / "artifacts")
    policy = hand_policy(store, "oracle")
    targets = [*AIRPORTS, str(bad)]
    result = run_validate(store, config(), str(policy.path), [], targets=targets,
                          mirror=osm_mirror)
    return store, result, targets


def copy_without(store: ArtifactStore, dest: Path, *stages: str) -> ArtifactStore:
    """The store with its graphs and policy, without the given stages' artifacts."""
    shutil.copytree(store.root, dest, ignore=lambda d, names: [n for n in names
                                                                if n in stages])
    return ArtifactStore(dest)


def test_validate_on_ray_writes_the_same_tables(local_ray: Any, local_run: Any, tmp_path: Path,
                                                osm_mirror: Path) -> None:
    local_store, local, targets = local_run
    store = copy_without(local_store, tmp_path / "ray", "validate")
    policy = store.list("train")[0]
    result = run_validate(store, config(*RAY), str(policy.path), [], targets=targets,
                          mirror=osm_mirror)
    assert result.artifact.id == local.artifact.id and not result.reused
    for name in ("scenarios.parquet", "summary.parquet"):
        assert sha256_file(result.artifact.file(name)) == sha256_file(local.artifact.file(name))
    table = result.table.set_index("airport")
    assert list(table.index) == [*AIRPORTS, "BROKEN"]
    assert (table.loc[AIRPORTS, "delta_mean"] == 100).all()  # the oracle policy
    assert (table.loc[AIRPORTS, "scenarios"] == 40).all()
    assert table.loc[AIRPORTS, "error"].isna().all()
    assert "BROKEN.osm" in table.loc["BROKEN", "error"]
    assert result.missed["BROKEN"][0].startswith("failed: ")
    frame = result.artifact.read_table("scenarios.parquet")
    assert frame.groupby("airport").size().to_dict() == dict.fromkeys(AIRPORTS, 40)
    # a re-run reuses every airport and the whole; each airport's own artifact is there
    again = run_validate(store, config(*RAY), str(policy.path), [], targets=targets,
                         mirror=osm_mirror)
    assert again.reused and again.artifact.id == result.artifact.id
    assert sorted(a.label for a in store.list("validate")) == sorted(
        [*AIRPORTS, result.artifact.label])


def test_experiment_on_ray_gives_the_local_table(local_ray: Any, local_run: Any,
                                                 tmp_path: Path) -> None:
    base = copy_without(local_run[0], tmp_path / "base", "validate", "simulate")
    graph = next(a for a in base.list("annotate-segments") if a.label == "EHLE")
    tables = {}
    for engine in ("local", "ray"):
        store = copy_without(base, tmp_path / engine)
        policy = store.list("train")[0]  # the oracle: its rollout runs inside the tasks
        sets = RAY if engine == "ray" else []
        result = run_simulate(store, config(*sets), str(policy.path), str(graph.path),
                              samples=20)
        tables[engine] = result.artifact.read_table("experiment.parquet")
    local, ray = tables["local"], tables["ray"]
    assert local["samples"].tolist() == [20] * 6  # 4 chunks of 5 samples per size and method
    assert local["route_source"].tolist()[::3] == [f"policy:{policy.id}"] * 2
    shared = local[local["method"] == "shared"]
    assert shared["encounters_per_100"].sum() > 0  # aircraft do meet on shared routes
    assert (local[local["method"] != "shared"]["encounters_per_100"] == 0).all()
    timing = ["plan_ms_per_aircraft"]
    pd.testing.assert_frame_equal(local.drop(columns=timing), ray.drop(columns=timing),
                                  check_exact=True)


def test_dead_worker_is_reported_and_ctrl_c_cancels(local_ray: Any, tmp_path: Path) -> None:
    ray_cfg = ExecutionConfig(engine="ray", max_retries=0)
    pids = map_tasks(ray_tasks.pid, [0, 1], ray_cfg)
    assert all(o.value not in (None, os.getpid()) for o in pids)  # other processes
    died = map_tasks(ray_tasks.die_or_sleep, [0, 1], ray_cfg, context=str(tmp_path))
    assert died[0].value == 0
    assert not died[1].ok and "worker died" in str(died[1].error).lower()

    def interrupt(finished: int, total: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        map_tasks(ray_tasks.die_or_sleep, [0, 2, 3], ray_cfg, context=str(tmp_path),
                  on_done=interrupt)
    # the two sleeping tasks were cancelled: both CPUs are free for the next map at once
    again = map_tasks(ray_tasks.die_or_sleep, [0, 0], ray_cfg, context=str(tmp_path))
    assert [o.value for o in again] == [0, 0]
    assert not list(tmp_path.glob("done-*"))


def test_train_seeds_on_ray_write_the_local_policies(local_ray: Any, tmp_path: Path) -> None:
    from pipeline.train_seeds import run_train_seeds
    from tests.cli.test_fanout_cli import TINY_TRAIN
    from tests.pipeline.rl.nets import grid_frames, write_graph_artifact

    policies = {}
    for engine in ("local", "ray"):
        store = ArtifactStore(tmp_path / engine)
        write_graph_artifact(store, "GRID", *grid_frames(3, 4))
        cfg = load_config(overrides=[*TINY_TRAIN, *(RAY if engine == "ray" else [])])
        table = run_train_seeds(store, cfg, [0, 1])
        assert table["error"].tolist() == ["", ""] and not table["reused"].any()
        arts = [store.resolve("train", p) for p in table["artifact"]]
        policies[engine] = [(a.id, sha256_file(a.file("policy.pt"))) for a in arts]
    assert policies["ray"] == policies["local"]
    assert policies["local"][0] != policies["local"][1]  # two seeds, two policies

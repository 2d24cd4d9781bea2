"""``train`` with TorchRL loggers: the CSV files and TensorBoard's event files read back.

The TensorBoard events are read with tensorboard's own EventAccumulator and
compared with the policy artifact's ``curves.parquet`` (the project's record).
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.errors import ConfigError
from pipeline.rl.train import run_train
from tests.pipeline.rl.nets import grid_frames, write_graph_artifact

TINY = ["env.airports=[GRID]", "env.num_aircraft=64", "collector.frames_per_batch=512",
        "collector.total_frames=2048", "model.kind=candidate_scorer", "env.masked=true",
        "train.eval_interval_frames=1024", "train.eval_pairs=20", "loss.mini_batch_size=256"]


def train(tmp_path: Path, *logger: str) -> tuple[ArtifactStore, pd.DataFrame]:
    store = ArtifactStore(tmp_path / "artifacts")
    write_graph_artifact(store, "GRID", *grid_frames(3, 3))
    result = run_train(store, load_config(overrides=[*TINY, *logger]))
    return store, result.artifact.read_table("curves.parquet")


def test_tensorboard_events_hold_every_curve(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logs = tmp_path / "tb"
    _, curves = train(tmp_path, "logger.backend=tensorboard", f"logger.log_dir={logs}",
                      "logger.exp_name=grid")
    events = EventAccumulator(str(logs / "grid"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/alpha", "loss/approx_kl", "eval/delta_mean", "time/frames_per_s"} <= tags
    assert "frames" not in tags and "batch" not in tags  # the step, not a metric
    for tag in ("train/alpha", "loss/objective", "eval/delta_mean"):
        logged = [(e.step, e.value) for e in events.Scalars(tag)]
        column = curves[["frames", tag]].dropna()
        assert [s for s, _ in logged] == column["frames"].astype(int).tolist()
        assert [v for _, v in logged] == pytest.approx(column[tag].tolist(), rel=1e-6)
    assert len(events.Scalars("train/alpha")) == len(curves) == 4  # 2048 / 512 batches


def test_csv_logger_writes_one_file_per_metric(tmp_path: Path) -> None:
    store, curves = train(tmp_path, "logger.backend=csv")
    runs = list((store.root / "logs").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("train-GRID-")
    alpha = pd.read_csv(runs[0] / "scalars" / "train" / "alpha.csv", header=None,
                        names=["step", "value"])
    assert alpha["step"].tolist() == curves["frames"].astype(int).tolist()
    assert alpha["value"].tolist() == pytest.approx(curves["train/alpha"].tolist())
    delta = pd.read_csv(runs[0] / "scalars" / "eval" / "delta_mean.csv", header=None)
    assert len(delta) == curves["eval/delta_mean"].notna().sum() == 2
    assert all(math.isfinite(v) for v in delta[1])


def test_logger_is_not_part_of_the_fingerprint_and_options_are_checked(tmp_path: Path) -> None:
    store, _ = train(tmp_path)
    cfg = load_config(overrides=[*TINY, "logger.backend=csv"])
    assert run_train(store, cfg).reused  # logging does not change the policy
    with pytest.raises(ConfigError, match=r"logger.backend"):
        load_config(overrides=["logger.backend=neptune"])
    bad = load_config(overrides=[*TINY, "logger.backend=csv", "logger.options={project: x}",
                                 "train.seed=5"])
    with pytest.raises(ConfigError, match=r"csv backend takes none"):
        run_train(store, bad)


@pytest.mark.parametrize("backend", ["wandb", "mlflow"])
def test_a_backend_without_its_package_says_what_to_install(backend: str, tmp_path: Path) -> None:
    import importlib.util

    from pipeline.config import LoggerConfig
    from pipeline.rl.loggers import MetricsLogger

    if importlib.util.find_spec(backend) is not None:
        pytest.skip(f"{backend} is installed here (this checks the message without it)")
    with pytest.raises(ConfigError, match=rf"needs the {backend} package.*pip install {backend}"):
        MetricsLogger(LoggerConfig(backend=backend), tmp_path, "run")

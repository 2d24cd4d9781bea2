"""``airground train``: JSON output, config errors, help."""

from __future__ import annotations

import json

import pytest
import torch

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.metrics import success_coefficient
from pipeline.network import load_network
from pipeline.rl.policy import run_batch
from pipeline.rl.scenarios import eval_pairs
from pipeline.rl.train import env_graph, evaluate, make_models, make_tables, seed_everything
from tests.cli.training import FAST, _sets
from tests.pipeline.rl.nets import grid_frames, write_graph_artifact


@pytest.fixture
def command() -> list[str]:
    return ["train"]




def _baselines(store: ArtifactStore) -> tuple[float, float]:
    """Mean delta on training's held-back pairs of a uniformly random valid slot, and of
    the untrained network (seed 1: its initial scorer prefers bad slots)."""
    cfg = load_config(overrides=FAST)
    net, _ = load_network(store, "latest", label="GRID")
    tables = make_tables([("GRID", env_graph(net, "GRID", cfg))], cfg)
    states, dests = eval_pairs(tables, cfg.train.eval_pairs, cfg.train.eval_seed)
    gen = torch.Generator().manual_seed(0)
    run = run_batch(lambda obs: torch.multinomial((obs >= 0).float(), 1, generator=gen)[:, 0],
                    tables, torch.as_tensor(states), torch.as_tensor(dests))
    random = float(success_coefficient(run.sp_nodes, (run.moved >= 0).sum(1) + 1,
                                       run.reached).mean())
    seed_everything(cfg)
    untrained = make_models(cfg)[0]
    return random, evaluate(untrained, tables, (states, dests), True)["eval/delta_mean"]


def test_train_json(tmp_path, invoke) -> None:
    store = ArtifactStore(tmp_path)
    write_graph_artifact(store, "GRID", *grid_frames(3, 4))
    result = invoke(tmp_path, *_sets(FAST), "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)      # stdout holds the JSON object and nothing else
    assert out["env_steps"] == 4096 and out["reused"] is False
    assert {"artifact", "wall_s", "eval_delta_mean", "airports"} <= set(out)
    # It learned: on the held-back pairs a random valid slot scores 32 % and the untrained
    # network 0 %; training ends at >= 90 % (100 % measured); the last eval is the figure.
    random_delta, untrained_delta = _baselines(store)
    assert random_delta < 50.0 and untrained_delta < 50.0
    assert out["eval_delta_mean"] >= 90.0
    assert out["eval_delta_mean"] > max(random_delta, untrained_delta) + 40.0
    curves = store.resolve("train", "latest").read_table("curves.parquet")
    assert curves["eval/delta_mean"].dropna().iloc[-1] == out["eval_delta_mean"]
    assert curves["train/alpha"].iloc[-1] == 1.0
    again = invoke(tmp_path, *_sets(FAST), "--json")
    assert json.loads(again.stdout)["reused"] is True


def test_config_typo_and_bad_kind_exit_2(tmp_path, invoke, one_error) -> None:
    config = tmp_path / "bad.yaml"
    config.write_text("optim:\n  lerning_rate: 0.1\n")
    one_error(invoke(tmp_path, str(config)), 2, "unknown key 'optim.lerning_rate'")
    one_error(invoke(tmp_path, "--set", "model.kind=transformer"), 2,
              "'paper_mlp' or 'candidate_scorer'")


def test_missing_graph_names_the_stage(tmp_path, invoke, one_error) -> None:
    line = one_error(invoke(tmp_path), 1, "annotate-segments")
    assert "LFPO" in line


def test_help(airground) -> None:
    result = airground("train", "--help")
    assert result.exit_code == 0 and "--resume" in result.output

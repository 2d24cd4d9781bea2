"""PPO smoke test on a small grid: a tiny budget, and the agent must beat a random policy."""

from __future__ import annotations

import numpy as np
import torch

from pipeline.config import load_config
from pipeline.metrics import success_coefficient
from pipeline.rl.policy import run_batch
from pipeline.rl.scenarios import build_tables, eval_pairs
from pipeline.rl.train import train_loop
from tests.pipeline.rl.nets import grid_graph

SMOKE = ["env.num_aircraft=256", "collector.frames_per_batch=4096",
         "collector.total_frames=49152", "model.kind=paper_mlp", "model.hidden=32",
         "optim.lr_actor=0.01", "optim.lr_critic=0.01", "loss.gamma=0.9",
         "loss.mini_batch_size=1024", "loss.ppo_epochs=4", "curriculum.kind=linear",
         "curriculum.alpha_start=3", "curriculum.decay_frames=30000",
         "train.eval_interval_frames=16384", "train.eval_pairs=200"]


def _delta(act, tables, pairs) -> tuple[float, float]:
    run = run_batch(act, tables, torch.as_tensor(pairs[0]), torch.as_tensor(pairs[1]), 1.0)
    delta = success_coefficient(run.sp_nodes, (run.moved >= 0).sum(1) + 1, run.reached)
    return float(run.reached.mean()), float(delta.mean())


def test_ppo_learns_on_a_grid_beyond_a_random_policy() -> None:
    cfg = load_config(overrides=SMOKE)
    tables = build_tables([("GRID", grid_graph(5, 5))], 5, departures_per_destination=16)
    actor_net, _, state = train_loop(cfg, tables)
    pairs = eval_pairs(tables, 300, seed=99)
    gen = torch.Generator().manual_seed(0)
    random_success, _ = _delta(
        lambda obs: torch.randint(5, (len(obs),), generator=gen), tables, pairs)
    trained_success, trained_delta = _delta(lambda obs: actor_net(obs).argmax(-1), tables, pairs)
    assert trained_success > random_success + 0.4, (trained_success, random_success)
    assert trained_delta > 85.0, trained_delta
    curves = state.curves
    assert curves[-1]["train/alpha"] == 1.0
    assert {"loss/approx_kl", "loss/clip_fraction", "loss/explained_variance",
            "eval/delta_mean", "time/frames_per_s"} <= set().union(*curves)
    assert state.frames == 49152


def test_same_config_same_curves() -> None:
    cfg = load_config(overrides=[*SMOKE, "collector.total_frames=8192"])
    tables = build_tables([("GRID", grid_graph(4, 4))], 5, departures_per_destination=8)
    a = train_loop(cfg, tables)[2].curves
    b = train_loop(cfg, tables)[2].curves
    keys = sorted(k for k in set().union(*a) if not k.startswith("time/"))
    assert [[r.get(k) for k in keys] for r in a] == [[r.get(k) for k in keys] for r in b]
    assert np.isfinite(a[-1]["loss/objective"])


def test_invalid_rate_counts_the_configured_invalid_reward() -> None:
    from tensordict import TensorDict

    from pipeline.rl.train import episode_metrics

    reward = torch.tensor([[-0.5], [-3.0], [-5.0], [-1.0]])
    flag = torch.tensor([[False], [False], [False], [True]])
    data = TensorDict({"next": {"reward": reward, "done": flag, "terminated": flag,
                                "step_count": torch.tensor([[1], [2], [3], [4]]),
                                "episode_reward": reward}}, batch_size=[4])
    assert episode_metrics(data, invalid_reward=-3.0)[0]["train/invalid_rate"] == 0.25
    assert episode_metrics(data)[0]["train/invalid_rate"] == 0.25     # the paper's -5


def test_eval_target_is_the_configured_stop_or_98() -> None:
    from pipeline.rl.train import eval_target

    assert eval_target(load_config()) == 98.0
    assert eval_target(load_config(overrides=["train.stop_at_eval_delta=50"])) == 50.0

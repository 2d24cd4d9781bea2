"""Continue a single-aircraft policy's PPO in the multi-aircraft env (the study's strategy).

The study trains one aircraft first, then "enhances its performance using a
multi-agent environment". :func:`run_multi_train` loads a ``train``
artifact, steps :class:`~pipeline.traffic.multi_env.MultiTaxiEnv` with the
shared actor (TorchRL ``Collector``, multi-agent keys under ``"agents"``),
and updates the same networks with the single-aircraft PPO pieces of
:mod:`pipeline.rl.train` (``make_models``, ``make_loss``, ``make_optimizer``,
``ppo_update``, ``episode_metrics``, ``evaluate``): each batch ``[E, T]`` of
N aircraft is laid out as ``E * N`` single-aircraft trajectories of length
``T``, GAE runs on those, and the steps an aircraft spent done (waiting for
the others, reward 0) are dropped before the PPO epochs. The result is a
``train`` artifact like any other (policy, signature, curves), whose inputs
are the graph and the starting policy.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch.distributions import Categorical
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import MaskedCategorical, ProbabilisticActor

from pipeline.artifacts import ArtifactStore, StageResult, trained_airports
from pipeline.config import Config, ModelConfig, RouteConfig, section_dict
from pipeline.errors import TrainingError, UsageError
from pipeline.network import load_network
from pipeline.progress import ProgressCallback, no_progress
from pipeline.rl.env import Rewards
from pipeline.stages import TRAIN
from pipeline.traffic.multi_env import AGENTS, MultiTaxiEnv

log = logging.getLogger(__name__)

SECTIONS = ("route", "env", "collector", "loss", "optim", "train", "multi")


def make_multi_actor(actor_net: torch.nn.Module, masked: bool) -> ProbabilisticActor:
    """The shared actor over ``("agents", ...)`` keys (the same network as the single one)."""
    logits = TensorDictModule(actor_net, in_keys=[(AGENTS, "observation")],
                              out_keys=[(AGENTS, "logits")])
    if masked:
        return ProbabilisticActor(logits, in_keys={"logits": (AGENTS, "logits"),
                                                   "mask": (AGENTS, "action_mask")},
                                  out_keys=[(AGENTS, "action")],
                                  distribution_class=MaskedCategorical, return_log_prob=True)
    return ProbabilisticActor(logits, in_keys={"logits": (AGENTS, "logits")},
                              out_keys=[(AGENTS, "action")], distribution_class=Categorical,
                              return_log_prob=True)


def per_aircraft(data: TensorDictBase, log_prob_key: str) -> tuple[TensorDict, torch.Tensor]:
    """``[E, T]`` multi-agent batch -> ``[E * N, T]`` single-aircraft trajectories.

    Every key of the ``"agents"`` group (and of ``("next", "agents")``) is laid out
    under its own name, the log-probability under ``log_prob_key`` (as
    :mod:`pipeline.rl.train`'s loss reads it). Returns the trajectories and the
    ``[E * N, T]`` mask of steps where the aircraft was not done yet.
    """
    agents, nxt = data[AGENTS], data["next", AGENTS]
    e, t, n = agents.batch_size

    def lay(x: torch.Tensor) -> torch.Tensor:  # [E, T, N, ...] -> [E * N, T, ...]
        return x.transpose(1, 2).reshape(e * n, t, *x.shape[3:])

    now = {(log_prob_key if str(k).endswith("log_prob") else k): lay(v)
           for k, v in agents.items()}
    later = {k: lay(v) for k, v in nxt.items()}
    flat = TensorDict({**now, "next": TensorDict(later, batch_size=(e * n, t))},
                      batch_size=(e * n, t))
    return flat, ~lay(agents["done"])[..., 0]


def multi_train_loop(cfg: Config, tables: Any, actor_net: torch.nn.Module,
                     critic_net: torch.nn.Module, *, progress: ProgressCallback = no_progress
                     ) -> list[dict[str, float]]:
    """PPO on the multi-aircraft env, updating ``actor_net`` / ``critic_net`` in place.

    Returns one metrics row per batch (``train/``, ``loss/``, ``eval/``, ``time/``).
    """
    from pipeline.rl import train as single
    from pipeline.rl.scenarios import eval_pairs

    single.seed_everything(cfg)
    multi, env_cfg = cfg.multi, cfg.env
    rewards = Rewards(env_cfg.reward_optimal, env_cfg.reward_viable, env_cfg.reward_worst,
                      env_cfg.reward_invalid)
    env = MultiTaxiEnv(tables, multi.n_agents, multi.num_envs, rewards=rewards,
                       alpha=multi.alpha, seed=cfg.train.seed)
    actor = single.models.make_actor(actor_net, env_cfg.masked)
    critic = single.models.make_critic(critic_net)
    loss_module, gae = single.make_loss(actor, critic, cfg)
    optimizer = single.make_optimizer(actor_net, critic_net, cfg)
    per_step = multi.num_envs * multi.n_agents
    steps = max(1, math.ceil(cfg.collector.frames_per_batch / per_step))
    batches = max(1, math.ceil(multi.total_frames / (steps * per_step)))
    collector = Collector(env, make_multi_actor(actor_net, env_cfg.masked),
                          frames_per_batch=steps * multi.num_envs,
                          total_frames=batches * steps * multi.num_envs,
                          auto_register_policy_transforms=False)
    size = steps * per_step
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(size),
                                    sampler=SamplerWithoutReplacement(drop_last=False),
                                    batch_size=min(cfg.loss.mini_batch_size, size))
    held_back = eval_pairs(tables, cfg.train.eval_pairs, cfg.train.eval_seed)
    key = loss_module.tensor_keys.sample_log_prob
    before = single.evaluate(actor_net, tables, held_back, env_cfg.masked)
    rows, frames, start = [], 0, time.perf_counter()
    try:
        for batch, data in enumerate(collector, start=1):
            flat, live = per_aircraft(data, key)
            with torch.no_grad():
                gae(flat)
            moving = flat[live]
            frames += int(live.numel())
            row, _ = single.episode_metrics(moving, env_cfg.reward_invalid)
            row.update(single.ppo_update(moving, loss_module, lambda td: td, optimizer,
                                         buffer, cfg))
            collector.update_policy_weights_()
            if batch == 1:
                row.update({f"{k}_start": v for k, v in before.items()})
            if batch == batches:
                row.update(single.evaluate(actor_net, tables, held_back, env_cfg.masked))
            wall = time.perf_counter() - start
            row.update({"frames": float(frames), "batch": float(batch),
                        "train/alpha": multi.alpha, "train/moving_share":
                        float(live.float().mean()), "time/wall_s": wall,
                        "time/frames_per_s": frames / max(wall, 1e-9)})
            rows.append(row)
            progress("train-multi", frames, batches * size,
                     success=round(row.get("train/success_rate", float("nan")), 3))
            if batch >= batches:
                break
    finally:
        collector.shutdown()
    return rows


def refuse_other_airport(policy: Any, graph_art: Any, allowed: bool, option: str) -> None:
    """Continuing ``policy`` on a graph of an airport it was not trained on needs ``option``.

    Raises
    ------
    UsageError
        Naming both airports and the option.
    """
    parent = policy.artifact
    trained = trained_airports(parent) if parent is not None else []
    if trained and graph_art.label not in trained and not allowed:
        raise UsageError(
            f"policy {parent.id} was trained on {', '.join(trained)}, but graph "
            f"{graph_art.id} is {graph_art.label}; pass --graph with a {trained[0]} graph, or "
            f"--set {option}=true to continue it at another airport.")


def as_trained(cfg: Config, sig: dict[str, Any], masked: bool | None = None) -> Config:
    """``cfg`` with the model, cost model and env layout a policy was trained with (its
    signature); ``masked`` overrides the signature's masking."""
    env = {"n_max": int(sig["action"]["n"]),
           "masked": bool(sig["masked"]) if masked is None else masked,
           "oversize": sig.get("oversize", "error"),
           "obs_power": float(sig["observation"].get("power", 1.0))}
    return cfg.model_copy(update={"model": ModelConfig(**sig["model"]),
                                  "route": RouteConfig(**sig["cost_model"]),
                                  "env": cfg.env.model_copy(update=env)})


def run_train_multi(store: ArtifactStore, cfg: Config, *, policy_ref: str | None = None,
                    graph_ref: str = "latest", force: bool = False,
                    progress: ProgressCallback = no_progress) -> StageResult:
    """Load a single-aircraft policy, continue PPO with N aircraft, write a ``train`` artifact.

    Raises
    ------
    ArtifactError
        Missing graph or policy.
    UsageError
        The graph is of an airport the policy was not trained on (unless
        ``multi.other_airport``).
    TrainingError
        The graph does not fit the policy's signature, or no reachable pair.
    """
    import pandas as pd

    from pipeline.rl import train as single
    from pipeline.rl.policy import (
        CURVES_FILE,
        POLICY_FILE,
        SIGNATURE_FILE,
        load_policy,
        policy_bytes,
    )

    policy = load_policy(store, policy_ref or cfg.multi.policy)
    net, graph_art = load_network(store, graph_ref)
    refuse_other_airport(policy, graph_art, cfg.multi.other_airport, "multi.other_airport")
    sig = policy.signature
    cfg = as_trained(cfg, sig)
    read = {name: section_dict(getattr(cfg, name)) for name in SECTIONS}
    read["model"] = section_dict(cfg.model)
    inputs = [graph_art] + ([policy.artifact] if policy.artifact is not None else [])
    writer, done = store.begin(TRAIN, graph_art.label, config={"multi_train": read},
                               inputs=inputs, force=force)
    if done is not None:
        return done
    # as the policy was trained: its n_max slots and oversize rule (the critic needs n_max)
    graph = single.env_graph(net, graph_art.label, cfg)
    tables = single.make_tables([(graph_art.label, graph)], cfg)
    if tables.n_pairs == 0:
        raise TrainingError(f"{graph_art.label} has no reachable training pair; check the graph.")
    rows = multi_train_loop(cfg, tables, policy.actor_net, policy.critic_net,
                            progress=progress)
    last = rows[-1]
    with writer:
        (writer.path / POLICY_FILE).write_bytes(policy_bytes(policy.actor_net,
                                                             policy.critic_net))
        writer.write_json(SIGNATURE_FILE, sig)
        writer.write_table(CURVES_FILE, pd.DataFrame(rows))
        result = store.finish(writer, {
            "airports": [graph_art.label], "started_from": policy.artifact.id
            if policy.artifact else None, "multi_agents": cfg.multi.n_agents,
            "env_steps": int(last["frames"]), "batches": len(rows),
            "wall_s": round(last["time/wall_s"], 3),
            "eval_delta_mean": last.get("eval/delta_mean"),
            "eval_success_rate": last.get("eval/success_rate"),
            "eval_delta_mean_start": rows[0].get("eval/delta_mean_start"),
            "model_kind": cfg.model.kind, "masked": cfg.env.masked, "seed": cfg.train.seed,
        })
    log.info("Continued %s with %d aircraft per episode for %s aircraft-steps: eval delta "
             "%.2f %%", writer.summary["started_from"], cfg.multi.n_agents,
             f"{int(last['frames']):,}", last.get("eval/delta_mean") or float("nan"))
    return result

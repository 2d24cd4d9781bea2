"""``train``: PPO on the batched taxi env (TorchRL), curriculum on alpha, a policy artifact.

Layout after TorchRL's sota-implementations/ppo, in short functions:
:func:`make_env`, :func:`make_models`, :func:`make_collector`, :func:`make_loss`,
:func:`make_optimizer`, and :func:`train_loop`; :func:`run_train` is the stage
(resolve graphs, skip if up to date, build tables, train, write the artifact).

Metric names are namespaced ``train/...`` (episodes finished in the batch),
``loss/...`` (PPO diagnostics: approx_kl, clip_fraction, explained_variance),
``eval/...`` (greedy rollouts on held-back pairs, alpha = 1) and ``time/...``.
Each batch's metrics are one row of ``curves.parquet``.

Frames are aircraft-steps; ``collector.frames_per_batch`` is rounded up to a
multiple of ``env.num_aircraft``. Checkpoints (``<store>/.tmp/checkpoints/``,
keyed by the stage fingerprint) hold the state after the last complete batch;
Ctrl-C writes that checkpoint and leaves no artifact; ``resume=True`` continues
from it. A resumed run restarts the env's episodes, so it is not bit-identical to
an uninterrupted one: its artifact records the checkpoint as an input and has
its own id.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDictBase, is_tensor_collection
from tensordict.nn import (
    CompositeDistribution,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
)
from torch import nn
from torchrl._utils import _standardize
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.ppo import _broadcast_advantage_to_log_weight, _check_advantage_broadcast
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value import GAE

from pipeline.artifacts import Artifact, ArtifactStore, ArtifactWriter, StageResult, sha256_file
from pipeline.config import Config, section_dict
from pipeline.cost_model import StateGraph
from pipeline.errors import TrainingError
from pipeline.metrics import success_coefficient
from pipeline.network import Network, load_network
from pipeline.progress import ProgressCallback, no_progress
from pipeline.rl import models
from pipeline.rl.curriculum import Curriculum
from pipeline.rl.env import Rewards, TaxiEnv
from pipeline.rl.lean_optim import AdamSteps, clip_grad_norm
from pipeline.rl.loggers import MetricsLogger
from pipeline.rl.policy import (
    CURVES_FILE,
    POLICY_FILE,
    SIGNATURE_FILE,
    make_signature,
    policy_bytes,
    run_batch,
)
from pipeline.rl.scenarios import TaxiTables, build_tables, eval_pairs
from pipeline.rl.slots import fit_graph
from pipeline.stages import TRAIN

log = logging.getLogger(__name__)

SECTIONS = ("route", "env", "model", "collector", "loss", "optim", "curriculum", "train")


# ----------------------------------------------------------------------------- factories

def make_tables(graphs: list[tuple[str, StateGraph]], cfg: Config,
                cache: tuple[Path, list[str]] | None = None) -> TaxiTables:
    """Tables for the airports; cost-to-go rows cached on disk when ``cache`` is given."""
    ctg_fn = None
    if cache is not None:
        from pipeline.router import cached_cost_to_go_table

        folder, fingerprints = cache
        by_graph = {id(g): fp for (_, g), fp in zip(graphs, fingerprints, strict=True)}

        def ctg_fn(graph: StateGraph, dest: np.ndarray) -> np.ndarray:
            return cached_cost_to_go_table(graph, dest, folder, by_graph[id(graph)])

    env = cfg.env
    return build_tables(graphs, env.n_max, destinations_per_airport=env.destinations_per_airport,
                        departures_per_destination=env.departures_per_destination,
                        seed=cfg.train.seed, ctg_fn=ctg_fn, obs_power=env.obs_power)


def make_env(tables: TaxiTables, cfg: Config, alpha: float) -> TaxiEnv:
    """The batched env with the config's rewards and seed."""
    env = cfg.env
    rewards = Rewards(env.reward_optimal, env.reward_viable, env.reward_worst, env.reward_invalid)
    return TaxiEnv(tables, env.num_aircraft, rewards=rewards, alpha=alpha, seed=cfg.train.seed,
                   shuffle_slots=cfg.model.shuffle_slots)


def make_models(cfg: Config) -> tuple[nn.Module, nn.Module, Any, Any]:
    """``(actor_net, critic_net, actor, critic)``: plain networks and their TorchRL wrappers."""
    actor_net, critic_net = models.make_networks(cfg.model, cfg.env.n_max)
    actor = models.make_actor(actor_net, cfg.env.masked, cfg.model.shuffle_slots)
    return actor_net, critic_net, actor, models.make_critic(critic_net)


def frames_per_batch(cfg: Config) -> int:
    """``collector.frames_per_batch`` rounded up to a multiple of ``env.num_aircraft``."""
    b = cfg.env.num_aircraft
    return b * math.ceil(cfg.collector.frames_per_batch / b)


def make_collector(env: TaxiEnv, actor: Any, cfg: Config, remaining: int) -> Collector:
    """A single-process TorchRL Collector over the batched env."""
    fpb = frames_per_batch(cfg)
    total = fpb * max(1, math.ceil(remaining / fpb))
    return Collector(env, actor, frames_per_batch=fpb, total_frames=total,
                     auto_register_policy_transforms=False)


def _clipped_gain(log_weight: torch.Tensor, advantage: torch.Tensor,
                  bounds: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """ClipPPOLoss's clipped surrogate gain and clip fraction (its ops, in its order)."""
    gain1 = log_weight.exp() * advantage
    log_weight_clip = log_weight.clamp(*bounds)
    clip_fraction = (log_weight_clip != log_weight).to(log_weight.dtype).mean()
    gain2 = log_weight_clip.exp() * advantage
    return torch.stack([gain1, gain2], -1).min(dim=-1).values, clip_fraction


class LeanClipPPOLoss(ClipPPOLoss):
    """ClipPPOLoss computing only what :func:`ppo_update` reads.

    With the advantage in the batch (GAE has run) the forward is ClipPPOLoss's own
    (torchrl 0.15: the same helpers, in the same order, so the same values and
    gradients), less the diagnostics nobody reads (ESS, max/mean ratio) and the
    output TensorDict: a dict of ``loss_objective``, ``loss_critic``, ``clip_fraction``,
    ``kl_approx`` (and ``loss_entropy``, ``entropy``). Anything else (no advantage,
    a delayed actor, a composite action) takes ClipPPOLoss's forward. Held to the
    stock loss in tests/pipeline/rl/test_ppo_update_reference.py.
    """

    def forward(self, tensordict: TensorDictBase) -> Any:
        advantage = tensordict.get(self.tensor_keys.advantage, None)
        if advantage is None or self.delay_actor or self.advantage_norm is not None:
            return super().forward(tensordict)
        tensordict = tensordict.clone(False)
        advantage = self._maybe_normalize_advantage(advantage, tensordict, update_norm=False)
        log_weight, dist, kl_approx, log_is_weight = self._log_weight(
            tensordict, adv_shape=advantage.shape[:-1])
        if is_tensor_collection(log_weight) or log_is_weight is not None:
            return super().forward(tensordict)
        advantage = _broadcast_advantage_to_log_weight(advantage, log_weight)
        _check_advantage_broadcast(advantage, log_weight)
        gain, clip_fraction = _clipped_gain(log_weight, advantage, self._clip_bounds)

        def reduce(loss: torch.Tensor) -> torch.Tensor:
            return self._reduce_loss(loss, tensordict).squeeze(-1)

        out = {"loss_objective": reduce(-gain), "clip_fraction": clip_fraction,
               "kl_approx": kl_approx.detach().mean()}
        if self.entropy_bonus:
            entropy = self._get_entropy(dist, adv_shape=advantage.shape[:-1])
            if is_tensor_collection(entropy):
                return super().forward(tensordict)
            out["entropy"] = entropy.detach().mean()
            out["loss_entropy"] = reduce(self._weighted_loss_entropy(entropy))
        if self._has_critic:
            out["loss_critic"] = reduce(self.loss_critic(tensordict)[0])
        return out

    def tensor_plan(self, keys: Sequence[Any]) -> TensorPlan | None:
        """How :meth:`forward_tensors` runs on a batch with these keys; None where it cannot.

        It can when :meth:`forward` would take its lean branch on such a batch (the
        advantage present, no delayed actor, no advantage scaling, no value clip, no
        importance-ratio cap, the modules' own parameters, mean reduction, no loss mask)
        and the actor is a plain logits module followed by the distribution module, the
        critic a plain module writing the state value.
        """
        keys = list(keys)
        tk = self.tensor_keys
        actor, critic = self.actor_network, self.critic_network
        if (self.delay_actor or self.advantage_norm is not None or self.clip_value
                or self.max_importance_ratio is not None or self.functional
                or self.reduction != "mean" or self._entropy_coeff_map is not None
                or any(k in keys for k in self._loss_mask_keys())
                or tk.advantage not in keys or tk.sample_log_prob not in keys
                or tk.action not in keys
                or type(actor).get_dist is not ProbabilisticTensorDictSequential.get_dist
                or getattr(actor, "return_composite", False) or len(actor.module) != 2):
            return None
        logits_module, dist_module = actor.module
        if (type(logits_module) is not TensorDictModule or len(logits_module.out_keys) != 1
                or not isinstance(dist_module, ProbabilisticTensorDictModule)
                or type(dist_module).get_dist is not ProbabilisticTensorDictModule.get_dist
                or issubclass(dist_module.distribution_class, CompositeDistribution)):
            return None
        logits_key = logits_module.out_keys[0]
        dist_in = tuple((name[-1] if isinstance(name, tuple) else name,
                         None if key == logits_key else key)
                        for name, key in zip(dist_module.dist_keys, dist_module.in_keys,
                                             strict=True))
        critic_in: tuple[Any, ...] = ()
        if self._has_critic:
            if (type(critic) not in (TensorDictModule, ValueOperator)
                    or list(critic.out_keys) != [tk.value] or tk.value_target not in keys):
                return None
            critic_in = tuple(critic.in_keys)
        plan = TensorPlan(logits_module.module, tuple(logits_module.in_keys),
                          dist_module.distribution_class, dict(dist_module.distribution_kwargs),
                          dist_in, critic.module if self._has_critic else None, critic_in,
                          tuple(b.detach() for b in self._clip_bounds),
                          self.critic_coeff.detach() if self._has_critic else None)
        return None if any(k not in keys for k in plan.keys) else plan

    def forward_tensors(self, plan: TensorPlan, batch: dict[Any, torch.Tensor]
                        ) -> dict[str, torch.Tensor]:
        """:meth:`forward`'s lean branch on plain tensors (``batch``: key -> minibatch tensor).

        The same operations in the same order, on the same tensors the TensorDict path
        reads (the logits network, the distribution class and its ``log_prob``,
        ClipPPOLoss's helpers), so the same values and gradients; only the TensorDict
        dispatch is left out. ``plan`` from :meth:`tensor_plan`.
        """
        tk = self.tensor_keys
        advantage = batch[tk.advantage]
        if self.normalize_advantage and advantage.numel() > 1:
            advantage = _standardize(advantage, self.normalize_advantage_exclude_dims)
        prev_log_prob = batch[tk.sample_log_prob]
        logits = plan.actor(*(batch[k] for k in plan.actor_in))
        dist = plan.distribution_class(
            **{name: logits if key is None else batch[key] for name, key in plan.dist_in},
            **plan.distribution_kwargs)
        log_prob = dist.log_prob(batch[tk.action])
        log_weight = (log_prob - prev_log_prob).unsqueeze(-1)
        kl_approx = (prev_log_prob - log_prob).unsqueeze(-1)
        advantage = _broadcast_advantage_to_log_weight(advantage, log_weight)
        if advantage.shape != log_weight.shape:  # equal shapes cannot broadcast wider
            _check_advantage_broadcast(advantage, log_weight)
        gain, clip_fraction = _clipped_gain(log_weight, advantage, plan.clip_bounds)

        def reduce(loss: torch.Tensor) -> torch.Tensor:
            return loss.mean().squeeze(-1)  # _reduce_loss: mean, no mask, no weights

        out = {"loss_objective": reduce(-gain), "clip_fraction": clip_fraction,
               "kl_approx": kl_approx.detach().mean()}
        if self.entropy_bonus:
            entropy = self._get_entropy(dist, adv_shape=advantage.shape[:-1])
            out["entropy"] = entropy.detach().mean()
            out["loss_entropy"] = reduce(self._weighted_loss_entropy(entropy))
        if plan.critic is not None:  # the loss has a critic
            target_return = batch[tk.value_target]
            state_value = plan.critic(*(batch[k] for k in plan.critic_in))
            target_return, state_value, _ = self._critic_loss_inputs(
                target_return, state_value, None)
            loss_value = distance_loss(target_return, state_value,
                                       loss_function=self.loss_critic_type)
            out["loss_critic"] = reduce(plan.critic_coeff * loss_value)
        return out


@dataclass(frozen=True)
class TensorPlan:
    """The plain modules and keys :meth:`LeanClipPPOLoss.forward_tensors` runs.

    ``dist_in``: ``(distribution argument, batch key)``, the key None for the logits. Made
    for one update (the clip bounds and critic coefficient are the loss' at that time).
    """

    actor: Callable[..., torch.Tensor]
    actor_in: tuple[Any, ...]
    distribution_class: type
    distribution_kwargs: dict[str, Any]
    dist_in: tuple[tuple[str, Any], ...]
    critic: Callable[..., torch.Tensor] | None
    critic_in: tuple[Any, ...]
    clip_bounds: tuple[torch.Tensor, torch.Tensor]  # the loss' _clip_bounds, computed once
    critic_coeff: torch.Tensor | None

    @property
    def keys(self) -> list[Any]:
        """The batch keys the plan reads (besides the loss' advantage, log-prob, action)."""
        return [*self.actor_in, *(k for _, k in self.dist_in if k is not None), *self.critic_in]


def make_loss(actor: Any, critic: Any, cfg: Config) -> tuple[ClipPPOLoss, GAE]:
    """ClipPPOLoss and its GAE estimator from the ``loss`` section."""
    loss = cfg.loss
    gae = GAE(gamma=loss.gamma, lmbda=loss.lmbda, value_network=critic, average_gae=False)
    module = LeanClipPPOLoss(actor, critic, clip_epsilon=loss.clip_epsilon,
                             entropy_bonus=loss.entropy_coef > 0,
                             entropy_coeff=loss.entropy_coef, critic_coeff=loss.critic_coef,
                             loss_critic_type=loss.critic_loss,
                             normalize_advantage=loss.normalize_advantage,
                             log_explained_variance=False,  # ppo_update computes it per batch
                             functional=False)  # the modules' own parameters, no swap per call
    return module, gae


def make_optimizer(actor_net: nn.Module, critic_net: nn.Module, cfg: Config
                   ) -> torch.optim.Adam:
    """Adam with separate actor and critic learning rates."""
    return torch.optim.Adam([{"params": actor_net.parameters(), "lr": cfg.optim.lr_actor},
                             {"params": critic_net.parameters(), "lr": cfg.optim.lr_critic}],
                            foreach=True)


def seed_everything(cfg: Config) -> None:
    """The one seeding block: torch, numpy, threads (the env takes its own seed).

    Also quiets torchrl's own logger, which prints INFO lines on stdout (``--json``).
    """
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.manual_seed(cfg.train.seed)
    np.random.seed(cfg.train.seed)
    torch.set_num_threads(cfg.train.torch_threads)


# ----------------------------------------------------------------------------- the loop

@dataclass
class LoopState:
    """Everything a checkpoint restores."""

    frames: int = 0
    batches: int = 0
    wall_s: float = 0.0
    curves: list[dict[str, float]] = field(default_factory=list)
    frames_to_target: int | None = None
    eval_delta_mean: float | None = None


def evaluate(actor_net: nn.Module, tables: TaxiTables, pairs: tuple[np.ndarray, np.ndarray],
             masked: bool) -> dict[str, float]:
    """Greedy rollouts on held-back pairs at alpha = 1: ``eval/delta_mean``, success rate."""
    actor_net.eval()
    run = run_batch(lambda obs: models.greedy_action(actor_net, obs, masked), tables,
                    torch.as_tensor(pairs[0]), torch.as_tensor(pairs[1]), alpha=1.0)
    actor_net.train()
    n_agent = (run.moved >= 0).sum(axis=1) + 1
    delta = success_coefficient(run.sp_nodes, n_agent, run.reached)
    return {"eval/delta_mean": float(delta.mean()), "eval/delta_min": float(delta.min()),
            "eval/success_rate": float(run.reached.mean()),
            "eval/invalid_per_episode": float(run.invalid.mean())}


def episode_metrics(data: TensorDictBase, invalid_reward: float = Rewards.invalid
                    ) -> tuple[dict[str, float], np.ndarray]:
    """Metrics of the episodes that ended in a batch, and their success flags.

    ``train/invalid_rate`` counts the steps rewarded ``invalid_reward`` (``env.reward_invalid``).
    """
    done = data["next", "done"][..., 0]
    success = data["next", "terminated"][..., 0][done].numpy()
    out = {"train/episodes": float(done.sum())}
    if done.any():
        out["train/success_rate"] = float(success.mean())
        out["train/episode_length"] = float(data["next", "step_count"][done].float().mean())
        out["train/episode_reward"] = float(data["next", "episode_reward"][done].mean())
    out["train/reward_per_step"] = float(data["next", "reward"].mean())
    invalid = (data["next", "reward"] - invalid_reward).abs() <= 1e-6
    out["train/invalid_rate"] = float(invalid.float().mean())
    return out, success


def ppo_update(data: TensorDictBase, loss_module: ClipPPOLoss, gae: GAE,
               optimizer: torch.optim.Optimizer, buffer: TensorDictReplayBuffer,
               cfg: Config) -> dict[str, float]:
    """GAE on the batch, then ``ppo_epochs`` passes of minibatches without replacement.

    The minibatches are the buffer sampler's (``SamplerWithoutReplacement``: one
    permutation per pass). Where the loss can (:meth:`LeanClipPPOLoss.tensor_plan`) they
    are gathered from the batch's flat tensors with the sampler's indices, one gather
    per pass, and the loss runs on them (:meth:`LeanClipPPOLoss.forward_tensors`, the
    same values and gradients); otherwise the buffer yields TensorDict minibatches for
    the loss' forward.
    The loss' distributions skip their argument checks meanwhile (``validate_args``: the
    logits and actions are the networks' and the env's own; the figures are the same),
    and the diagnostics are summed once at the end (each minibatch's value, in order).
    Gradient clipping and Adam run as :mod:`pipeline.rl.lean_optim` (the stock calls'
    own kernels, fewer Python calls; the stock calls where those do not apply).
    """
    with torch.no_grad():
        gae(data)
    flat = data.reshape(-1)
    selected = flat.select(*loss_keys(loss_module, flat))
    buffer.empty()
    buffer.extend(selected)
    minibatches = tensor_minibatches(selected, loss_module, buffer)
    params = [p for group in optimizer.param_groups for p in group["params"]]
    adam = AdamSteps(optimizer)
    logged: dict[str, list[torch.Tensor]] = {}
    count = 0
    with _no_distribution_checks():
        for _ in range(cfg.loss.ppo_epochs):
            for batch in (buffer if minibatches is None else minibatches()):
                out = loss_module(batch) if minibatches is None else \
                    loss_module.forward_tensors(minibatches.plan, batch)
                loss = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
                for p in params:  # optimizer.zero_grad() (set_to_none)
                    p.grad = None
                loss.backward()
                clip_grad_norm(params, cfg.optim.max_grad_norm)
                adam.step()
                for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy",
                            "kl_approx", "clip_fraction"):
                    if key in out:
                        logged.setdefault(key, []).append(out[key].detach())
                count += 1
    sums: dict[str, float] = {}
    for key, values in logged.items():
        total = 0.0
        for v in torch.stack(values).tolist():  # in order, as a running float sum
            total += v
        sums[key] = total
    target, value = flat["value_target"], flat["state_value"]
    var = float(target.var())
    names = {"kl_approx": "approx_kl", "loss_objective": "objective", "loss_critic": "critic",
             "loss_entropy": "entropy_bonus"}
    result = {f"loss/{names.get(k, k)}": v / max(count, 1) for k, v in sums.items()}
    result["loss/explained_variance"] = (1.0 - float((target - value).var()) / var
                                         if var > 0 else float("nan"))
    return result


class _TensorMinibatches:
    """One pass of minibatches as dicts of tensors, indexed by the buffer's sampler.

    Each call draws the pass' indices from the sampler exactly as iterating the buffer
    does (the same permutations, the same RNG draws, the next pass' permutation drawn
    when one runs out; nothing else in the update draws from the RNG), gathers the
    rows of the whole pass from the batch's flat tensors at once, and yields each
    minibatch as row slices of them (the values the buffer's own gather gives).
    """

    def __init__(self, columns: dict[Any, torch.Tensor], plan: TensorPlan,
                 buffer: TensorDictReplayBuffer):
        self.columns, self.plan, self.buffer = columns, plan, buffer

    def __call__(self) -> Iterator[dict[Any, torch.Tensor]]:
        sampler, storage, size = self.buffer.sampler, self.buffer.storage, self.buffer.batch_size
        sampler.ran_out = False
        indices = []
        while not sampler.ran_out:
            indices.append(sampler.sample(storage, size)[0])
        order = torch.cat(indices) if len(indices) > 1 else indices[0]
        rows = {k: t.index_select(0, order) for k, t in self.columns.items()}
        start = 0
        for index in indices:
            stop = start + len(index)
            yield {k: t[start:stop] for k, t in rows.items()}
            start = stop


def tensor_minibatches(selected: TensorDictBase, loss_module: ClipPPOLoss,
                        buffer: TensorDictReplayBuffer) -> _TensorMinibatches | None:
    """Tensor minibatches for the loss where it and the buffer allow, else None."""
    if not isinstance(loss_module, LeanClipPPOLoss):
        return None
    keys = list(selected.keys(include_nested=True, leaves_only=True))
    plan = loss_module.tensor_plan(keys)
    if (plan is None or type(buffer) is not TensorDictReplayBuffer
            or type(buffer.sampler) is not SamplerWithoutReplacement
            or len(buffer.transform) or buffer.batch_size is None or selected.ndim != 1):
        return None
    tk = loss_module.tensor_keys
    wanted = [tk.advantage, tk.sample_log_prob, tk.action, *plan.keys]
    if plan.critic is not None:
        wanted.append(tk.value_target)
    columns = {k: selected.get(k) for k in dict.fromkeys(wanted)}
    if not all(isinstance(t, torch.Tensor) for t in columns.values()):
        return None
    return _TensorMinibatches(columns, plan, buffer)


@contextlib.contextmanager
def _no_distribution_checks() -> Iterator[None]:
    """``torch.distributions`` without argument validation, restored after."""
    before = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        torch.distributions.Distribution.set_default_validate_args(before)


def loss_keys(loss_module: ClipPPOLoss, data: TensorDictBase) -> list[Any]:
    """The keys of a batch the loss reads once GAE has run (minibatches copy only these).

    The loss' own ``in_keys`` without the ``next`` ones (read by the value estimator,
    which has already run), plus the advantage, value target and state value.
    """
    keys = [k for k in loss_module.in_keys if not (isinstance(k, tuple) and k[0] == "next")]
    keys += ["advantage", "value_target", "state_value"]
    present = set(data.keys(include_nested=True))
    return [k for k in dict.fromkeys(keys) if k in present]


def train_loop(cfg: Config, tables: TaxiTables, *, state: LoopState | None = None,
               restore: dict[str, Any] | None = None, progress: ProgressCallback = no_progress,
               on_batch: Any = None) -> tuple[nn.Module, nn.Module, LoopState]:
    """Train on prepared tables; returns the actor and critic networks and the loop state.

    ``restore`` is a checkpoint dict (models, optimiser, curriculum, loop state);
    ``on_batch(snapshot)`` is called with a checkpoint dict after every batch.
    """
    seed_everything(cfg)
    state = state or LoopState()
    curriculum = Curriculum(cfg.curriculum)
    actor_net, critic_net, actor, critic = make_models(cfg)
    optimizer = make_optimizer(actor_net, critic_net, cfg)
    if restore is not None:
        actor_net.load_state_dict(restore["actor"])
        critic_net.load_state_dict(restore["critic"])
        optimizer.load_state_dict(restore["optim"])
        curriculum.load_state_dict(restore["curriculum"])
        state = copy.deepcopy(restore["loop"])
        torch.set_rng_state(restore["torch_rng"])
    env = make_env(tables, cfg, curriculum.alpha)
    if restore is not None:
        env.rng.set_state(restore["env_rng"])
    loss_module, gae = make_loss(actor, critic, cfg)
    fpb = frames_per_batch(cfg)
    mini = min(cfg.loss.mini_batch_size, fpb)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(fpb),
                                    sampler=SamplerWithoutReplacement(drop_last=False),
                                    batch_size=mini)
    held_back = eval_pairs(tables, cfg.train.eval_pairs, cfg.train.eval_seed)
    total = cfg.collector.total_frames
    collector = make_collector(env, actor, cfg, total - state.frames)
    lrs = [cfg.optim.lr_actor, cfg.optim.lr_critic]
    start = time.perf_counter() - state.wall_s
    next_eval = _next_eval(state.frames, cfg)
    try:
        for data in collector:
            t_batch = time.perf_counter()
            state.frames += data.numel()
            state.batches += 1
            row, success = episode_metrics(data, cfg.env.reward_invalid)
            alpha = curriculum.update(state.frames, success)
            env.set_alpha(alpha)
            if cfg.optim.anneal_lr:
                for group, lr in zip(optimizer.param_groups, lrs, strict=True):
                    group["lr"] = lr * max(0.0, 1.0 - state.frames / total)
            row.update(ppo_update(data, loss_module, gae, optimizer, buffer, cfg))
            collector.update_policy_weights_()
            if state.frames >= next_eval or state.frames >= total:
                row.update(evaluate(actor_net, tables, held_back, cfg.env.masked))
                next_eval = _next_eval(state.frames, cfg)
                state.eval_delta_mean = row["eval/delta_mean"]
                target = eval_target(cfg)
                if state.frames_to_target is None and state.eval_delta_mean >= target:
                    state.frames_to_target = state.frames
            state.wall_s = time.perf_counter() - start
            row.update({"frames": float(state.frames), "batch": float(state.batches),
                        "train/alpha": alpha, "train/window_success_rate":
                        curriculum.success_rate(), "time/wall_s": state.wall_s,
                        "time/update_s": time.perf_counter() - t_batch,
                        "time/frames_per_s": state.frames / max(state.wall_s, 1e-9),
                        "optim/lr_actor": optimizer.param_groups[0]["lr"]})
            state.curves.append(row)
            _report(progress, state, row, total)
            if on_batch is not None:
                on_batch(_snapshot(actor_net, critic_net, optimizer, curriculum, state, env))
            stop = cfg.train.stop_at_eval_delta
            if (stop is not None and "eval/delta_mean" in row and row["eval/delta_mean"] >= stop
                    and alpha <= cfg.curriculum.alpha_end + 1e-9):
                log.info("eval delta %.2f %% >= %.2f %%: stopping at %s frames",
                         state.eval_delta_mean, stop, f"{state.frames:,}")
                break
            if state.frames >= total:
                break
    finally:
        collector.shutdown()
    return actor_net, critic_net, state


def eval_target(cfg: Config) -> float:
    """The eval delta ``frames_to_eval_target`` waits for.

    ``train.stop_at_eval_delta``; 98 % (the paper's mean) when that is null.
    """
    stop = cfg.train.stop_at_eval_delta
    return 98.0 if stop is None else float(stop)


def _next_eval(frames: int, cfg: Config) -> int:
    every = cfg.train.eval_interval_frames
    return (frames // every + 1) * every if every > 0 else cfg.collector.total_frames


def _snapshot(actor_net: nn.Module, critic_net: nn.Module, optimizer: torch.optim.Optimizer,
              curriculum: Curriculum, state: LoopState, env: TaxiEnv) -> dict[str, Any]:
    return {"actor": copy.deepcopy(actor_net.state_dict()),
            "critic": copy.deepcopy(critic_net.state_dict()),
            "optim": copy.deepcopy(optimizer.state_dict()),
            "curriculum": curriculum.state_dict(), "loop": copy.deepcopy(state),
            "torch_rng": torch.get_rng_state(), "env_rng": env.rng.get_state()}


def _report(progress: ProgressCallback, state: LoopState, row: dict[str, float],
            total: int) -> None:
    fields: dict[str, Any] = {"steps/s": round(row["time/frames_per_s"]),
                              "alpha": round(row["train/alpha"], 2)}
    for key, name, digits in (("train/success_rate", "success", 2),
                              ("train/episode_length", "len", 1),
                              ("train/episode_reward", "reward", 1),
                              ("eval/delta_mean", "eval", 2)):
        if key in row:
            fields[name] = round(row[key], digits)
    progress("train", state.frames, total, **fields)


# ----------------------------------------------------------------------------- the stage

def load_graphs(store: ArtifactStore, airports: list[str],
                graph_ref: str | Sequence[str] | None) -> list[tuple[Network, Artifact]]:
    """Graphs to train on: ``graph_ref`` alone (or a list of them), else the latest of each."""
    if graph_ref is None or graph_ref == "latest":
        return [load_network(store, "latest", label=code.upper()) for code in airports]
    if isinstance(graph_ref, str):
        return [load_network(store, graph_ref)]
    return [load_network(store, ref) for ref in graph_ref]  # folders resolved by a driver


def env_graph(net: Network, label: str, cfg: Config) -> StateGraph:
    """A graph as the env sees it (``env.n_max`` and ``env.oversize`` applied)."""
    return fit_graph(net, cfg.route, cfg.env.n_max, cfg.env.oversize, label)


def stage_config(cfg: Config) -> dict[str, Any]:
    """The sections this stage reads, as recorded in the manifest and fingerprint."""
    return {name: section_dict(getattr(cfg, name)) for name in SECTIONS}


def checkpoint_path(store: ArtifactStore, fp: str) -> Path:
    return store.root / ".tmp" / "checkpoints" / f"train-{fp[:16]}.pt"


def save_checkpoint(path: Path, snapshot: dict[str, Any]) -> None:
    """Write atomically (temporary file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(snapshot, tmp)
    os.replace(tmp, path)


def run_train(store: ArtifactStore, cfg: Config, *,
              graph_ref: str | Sequence[str] | None = None,
              force: bool = False, resume: bool = False,
              progress: ProgressCallback = no_progress) -> StageResult:
    """The ``train`` stage: PPO on the configured airports into a policy artifact.

    Parameters
    ----------
    graph_ref
        An annotate-segments artifact (id or path), or a list of them, to train on instead
        of the latest graph of each of ``env.airports``.
    force
        Retrain even when an artifact with the same fingerprint exists.
    resume
        Continue from the checkpoint of the same fingerprint, when there is one.

    Raises
    ------
    ArtifactError
        A graph artifact is missing or stale.
    GraphError, TrainingError
        ``n_max`` too small for a graph, or no reachable pair.
    KeyboardInterrupt
        After writing the checkpoint of the last complete batch (no artifact).
    """
    loaded = load_graphs(store, cfg.env.airports, graph_ref)
    arts = [art for _, art in loaded]
    label = "+".join(a.label for a in arts)
    writer, done = store.begin(TRAIN, label, config=stage_config(cfg), inputs=arts, force=force)
    if done is not None:
        return done
    t0 = time.perf_counter()
    graphs = [(art.label, env_graph(net, art.label, cfg)) for net, art in loaded]
    tables = make_tables(graphs, cfg, (store.root / "cache",  # the one cache folder
                                       [a.fingerprint for a in arts]))
    tables_s = time.perf_counter() - t0
    ckpt = checkpoint_path(store, writer.fingerprint)
    restore = None
    if resume:
        if ckpt.is_file():
            restore = torch.load(ckpt, map_location="cpu", weights_only=False)
            log.info("Resuming from %s at %s frames", ckpt.name,
                     f"{restore['loop'].frames:,}")
            # Not bit-identical to an uninterrupted run (the env restarts its episodes), so
            # the result gets its own id: the checkpoint's hash enters the fingerprint.
            writer = store.writer(
                TRAIN, label, config=stage_config(cfg), inputs=arts, extra_inputs={
                    f"resumed at batch {restore['loop'].batches} from {ckpt.name}":
                        sha256_file(ckpt)})
        else:
            log.warning("No checkpoint for this config (%s); starting afresh", ckpt.name)
    last: dict[str, Any] = {}
    metrics = MetricsLogger(cfg.logger, store.root / "logs",
                            f"train-{label}-{writer.fingerprint[:8]}")

    def keep(snapshot: dict[str, Any]) -> None:
        last["snapshot"] = snapshot
        metrics.log_row(snapshot["loop"].curves[-1])  # the TorchRL logger (config `logger`)
        if snapshot["loop"].batches % cfg.train.checkpoint_interval_batches == 0:
            save_checkpoint(ckpt, snapshot)

    try:
        actor_net, critic_net, state = train_loop(cfg, tables, restore=restore,
                                                  progress=progress, on_batch=keep)
    except KeyboardInterrupt:
        if "snapshot" in last:
            save_checkpoint(ckpt, last["snapshot"])
            log.warning("Interrupted: checkpoint of batch %d written to %s; no artifact "
                        "(re-run with --resume)", last["snapshot"]["loop"].batches, ckpt)
        raise
    finally:
        metrics.close()
    result = _write(store, writer, cfg, actor_net, critic_net, state, tables, tables_s, arts)
    ckpt.unlink(missing_ok=True)
    return result


def _write(store: ArtifactStore, writer: ArtifactWriter, cfg: Config, actor_net: nn.Module,
           critic_net: nn.Module, state: LoopState, tables: TaxiTables, tables_s: float,
           arts: list[Artifact]) -> StageResult:
    if not state.curves:
        raise TrainingError("training ended before its first batch; raise collector.total_frames.")
    curves = pd.DataFrame(state.curves)
    last = state.curves[-1]
    signature = make_signature(cfg.env.n_max, cfg.env.masked, cfg.model,
                               section_dict(cfg.route), cfg.env.oversize, cfg.env.obs_power)
    with writer:
        (writer.path / POLICY_FILE).write_bytes(policy_bytes(actor_net, critic_net))
        writer.write_json(SIGNATURE_FILE, signature)
        writer.write_table(CURVES_FILE, curves)
        return store.finish(writer, {
            "airports": [a.label for a in arts],
            "graph_fingerprints": {a.label: a.fingerprint for a in arts},
            "env_steps": state.frames, "batches": state.batches,
            "wall_s": round(state.wall_s, 3), "tables_s": round(tables_s, 3),
            "eval_delta_mean": state.eval_delta_mean,
            "eval_success_rate": last.get("eval/success_rate"),
            "frames_to_eval_target": state.frames_to_target,
            "eval_target": eval_target(cfg),
            "final_alpha": last["train/alpha"], "model_kind": cfg.model.kind,
            "masked": cfg.env.masked, "seed": cfg.train.seed,
            "training_pairs": tables.n_pairs, "destinations": tables.n_destinations,
        })

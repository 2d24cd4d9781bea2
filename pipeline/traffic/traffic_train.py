"""Traffic-aware agents: the networks, multi-agent PPO and flying them (issue 11).

``airground train configs/traffic.yaml`` (``train.task: traffic``) loads the
single-aircraft policy ``traffic.policy``, wraps its slot scorer in
:class:`TrafficActor` and continues it with PPO in
:class:`~pipeline.traffic.traffic_env.TrafficEnv` (shared parameters: IPPO;
``traffic.critic: mappo`` adds the episode's mean own features to the value's
input, a centralised critic), over the curriculum ``traffic.stages`` (density
and noise). Each batch ``[E, T]`` of ``N`` aircraft is laid out as ``E * N``
trajectories (:func:`pipeline.traffic.multi_train.per_aircraft`), GAE runs on
them, and only the steps where the aircraft decided (and was not done) enter
the PPO epochs: the others had one allowed action and carry no gradient.

The result is a ``train`` artifact like any other: ``policy.pt`` (the traffic
networks), ``signature.json`` (the base policy's, plus a ``traffic`` block that
:func:`pipeline.rl.policy.load_policy` reads), ``curves.parquet``; ``simulate
--policy`` flies it (:class:`TrafficAgent`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.artifacts import ArtifactStore, StageResult
from pipeline.config import (
    Config,
    ModelConfig,
    NoiseConfig,
    SimulateConfig,
    TrafficConfig,
    section_dict,
)
from pipeline.cost_model import StateGraph
from pipeline.errors import UsageError
from pipeline.network import load_network
from pipeline.progress import ProgressCallback, no_progress
from pipeline.rl.models import make_networks, mlp
from pipeline.rl.policy import one_thread
from pipeline.stages import TRAIN
from pipeline.traffic.experiment import Traffic
from pipeline.traffic.traffic_env import (
    AGENTS,
    N_OWN,
    N_SLOT,
    Pool,
    TrafficEnv,
    World,
    obs_size,
    own_size,
)

log = logging.getLogger(__name__)

OBS_LAYOUT = "traffic_v1"


class TrafficActor(nn.Module):
    """Logits ``[..., 2 n_max + 1]`` from a traffic observation (see the env's module doc).

    ``base`` (the single-aircraft slot scorer) scores the slots' cost-to-go ratios;
    one MLP on each slot's features (ratio, approaches if it goes and if it goes slow,
    runway blocked) and the own features adds a go and a slow term; another on the
    own features and the slots' best approaches gives the hold logit. The base scores
    enter as log-probabilities over the valid slots; the heads start at 0 (go), -2
    (slow) and -2 (hold), so the policy starts as the single-aircraft one, mostly going.
    ``n_own``: own features per observation (:func:`~pipeline.traffic.traffic_env.own_size`).
    """

    def __init__(self, base: nn.Module, n_max: int, hidden: int, n_own: int = N_OWN):
        super().__init__()
        self.base, self.n_max, self.n_own = base, n_max, n_own
        self.slot = mlp(N_SLOT + n_own, hidden, 2)
        self.hold = mlp(n_own + N_SLOT - 2, hidden, 1)
        for head, bias in ((self.slot, [0.0, -2.0]), (self.hold, [-2.0])):
            last = head[-1]
            assert isinstance(last, nn.Linear)
            nn.init.zeros_(last.weight)
            with torch.no_grad():
                last.bias.copy_(torch.tensor(bias))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        k = n_slots(obs, self.n_own)      # any number of slots: the same MLPs on each
        slots, own = split_obs(obs, k, self.n_own)                    # [..., K, 6], [..., 6+]
        ratio = slots[..., 0]
        # the single-aircraft scores as log-probabilities over the valid slots (about 0 for
        # the best one), so that holding and slowing are on the same scale and explored
        scores = self.base(ratio).masked_fill(ratio < 0, -30.0)
        route = torch.log_softmax(scores, dim=-1)                      # [..., K]
        per = torch.cat([slots, own[..., None, :].expand(*own.shape[:-1], k, self.n_own)], -1)
        moves = (route[..., None] + self.slot(per)).reshape(*route.shape[:-1], 2 * k)
        best = slots[..., 1:N_SLOT - 1].max(dim=-2).values            # best approaches
        hold = self.hold(torch.cat([own, best], -1))
        return torch.cat([moves, hold], -1)


def n_slots(obs: torch.Tensor, n_own: int = N_OWN) -> int:
    """Slots of a traffic observation (its length is ``N_SLOT * slots + n_own``)."""
    return (obs.shape[-1] - n_own) // N_SLOT


def split_obs(obs: torch.Tensor, n_max: int, n_own: int = N_OWN
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """``[..., K, N_SLOT]`` per-slot features and ``[..., n_own]`` own features."""
    k = n_max
    slots = obs[..., :N_SLOT * k].reshape(*obs.shape[:-1], N_SLOT, k).transpose(-1, -2)
    return slots, obs[..., N_SLOT * k:]


class TrafficCritic(nn.Module):
    """State value from the slots (pooled: any slot order) and the own features.

    ``central``: also the episode's mean own features and share of aircraft present
    (``global_obs``, MAPPO's centralised critic).
    """

    def __init__(self, n_max: int, hidden: int, central: bool = False, n_own: int = N_OWN):
        super().__init__()
        self.n_max, self.central, self.n_own = n_max, central, n_own
        self.embed = mlp(N_SLOT, hidden, hidden)
        self.head = mlp(hidden + n_own + (n_own + 1 if central else 0), hidden, 1)

    def forward(self, obs: torch.Tensor, global_obs: torch.Tensor | None = None
                ) -> torch.Tensor:
        slots, own = split_obs(obs, n_slots(obs, self.n_own), self.n_own)
        pooled = self.embed(slots).max(dim=-2).values
        parts = [pooled, own]
        if self.central:
            if global_obs is None:
                raise ValueError("the centralised critic needs global_obs.")
            parts.append(global_obs)
        return self.head(torch.cat(parts, -1))


def traffic_networks(signature: dict[str, Any]) -> tuple[TrafficActor, TrafficCritic]:
    """Fresh networks of the shape a traffic signature describes."""
    n = int(signature["action"]["n"])
    base, _ = make_networks(ModelConfig(**signature["model"]), n)
    block = signature["traffic"]
    n_own = own_size("target" in block)
    return (TrafficActor(base, n, int(block["hidden"]), n_own),
            TrafficCritic(n, int(block["hidden"]), block["critic"] == "mappo", n_own))


def traffic_signature(base: dict[str, Any], cfg: TrafficConfig, sim: SimulateConfig,
                      hidden: int) -> dict[str, Any]:
    """The base policy's signature plus what the traffic networks and env need."""
    n = int(base["action"]["n"])
    target = cfg.target.enabled
    block = {
        "observation": OBS_LAYOUT, "n_obs": obs_size(n, target), "n_actions": 2 * n + 1,
        "hidden": hidden, "critic": cfg.critic, "hold_s": cfg.hold_s,
        "slow_fraction": cfg.slow_fraction, "horizon_s": list(cfg.horizon_s),
        "runway_lookahead_s": cfg.runway_lookahead_s, "max_taxi_s": cfg.max_taxi_s,
        "shield": cfg.shield, "separation_m": sim.separation_m}
    if target:  # only then: the signatures of policies without targets stay as they were
        block["target"] = section_dict(cfg.target)
    return {**base, "traffic": block}


def env_config(block: dict[str, Any]) -> TrafficConfig:
    """The ``traffic`` section a trained policy was trained with (its signature's block)."""
    from pipeline.config import TargetTimeConfig

    cfg = TrafficConfig().model_copy(update={k: block[k] for k in (
        "hold_s", "slow_fraction", "horizon_s", "runway_lookahead_s", "max_taxi_s", "shield")
        if k in block})
    if "target" in block:
        cfg = cfg.model_copy(update={"target": TargetTimeConfig(**block["target"])})
    return cfg


# --------------------------------------------------------------------------- training

def draw_pools(graph: StateGraph, cfg: Config, seed: int) -> list[Any]:
    """One traffic sample set per curriculum stage (``simulate.pairs``, ``n_agents`` each)."""
    from pipeline.router import RouteTable
    from pipeline.traffic.experiment import draw_traffic

    routes = RouteTable(graph)
    t = cfg.traffic
    out = []
    for k, stage in enumerate(t.stages):
        sim = cfg.simulate.model_copy(update={
            "horizon_s": t.n_agents * 3600.0 / stage.per_hour})
        out.append(draw_traffic(routes, t.n_agents, t.pool_samples, sim, seed=seed + 1000 * k))
    return out


def traffic_destinations(traffics: list[Any]) -> np.ndarray:
    """Every destination node of some traffic samples, sorted (the rows the tables need)."""
    return np.unique(np.concatenate([tr.destination.ravel() for tr in traffics]))


def make_pools(world: World, traffics: list[Any], cfg: Config, seed: int) -> list[Pool]:
    stages = cfg.traffic.stages
    n_seg = world.graph.net.n_segments
    return [Pool.of(tr, n_seg, st.start_delay_mean_s, st.speed_deviation, seed + k,
                    target=cfg.traffic.target)
            for k, (tr, st) in enumerate(zip(traffics, stages, strict=True))]


def traffic_loop(cfg: Config, world: World, pools: list[Pool], actor: TrafficActor,
                 critic: TrafficCritic, eval_pool: Pool, *,
                 progress: ProgressCallback = no_progress) -> list[dict[str, float]]:
    """Multi-agent PPO over the curriculum; updates the networks in place (module doc)."""
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.modules import MaskedCategorical, ProbabilisticActor, ValueOperator

    from pipeline.rl import train as single
    from pipeline.traffic.multi_train import make_multi_actor, per_aircraft

    single.seed_everything(cfg)
    t = cfg.traffic
    env = TrafficEnv(world, pools, t, t.num_envs, seed=cfg.train.seed)
    logits = TensorDictModule(actor, in_keys=["observation"], out_keys=["logits"])
    flat_actor = ProbabilisticActor(logits, in_keys={"logits": "logits", "mask": "action_mask"},
                                    out_keys=["action"], distribution_class=MaskedCategorical,
                                    return_log_prob=True)
    keys = ["observation", "global_obs"] if t.critic == "mappo" else ["observation"]
    value = ValueOperator(critic, in_keys=keys)
    loss_module, _ = single.make_loss(flat_actor, value, cfg)
    optimizer = single.make_optimizer(actor, critic, cfg)
    per_step = t.num_envs * env.n_agents
    steps = max(1, math.ceil(cfg.collector.frames_per_batch / per_step))
    ends = np.cumsum([s.frames for s in t.stages])
    batches = max(1, math.ceil(int(ends[-1]) / (steps * per_step)))
    collector = Collector(env, make_multi_actor(actor, True),
                          frames_per_batch=steps * t.num_envs,
                          total_frames=batches * steps * t.num_envs,
                          auto_register_policy_transforms=False)
    size = steps * per_step
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(size),
                                    sampler=SamplerWithoutReplacement(drop_last=False),
                                    batch_size=min(cfg.loss.mini_batch_size, size))
    key = loss_module.tensor_keys.sample_log_prob
    rows: list[dict[str, float]] = []
    frames, start = 0, time.perf_counter()
    try:
        for batch, data in enumerate(collector, start=1):
            flat, live = per_aircraft(data, key)
            with torch.no_grad():
                decision_gae(flat, value, cfg.loss.gamma, cfg.loss.lmbda)
            decided = live & flat["deciding"][..., 0]
            frames += int(live.sum())
            row = batch_metrics(data, env)
            if decided.any():  # forced steps train the critic; their actor gradient is 0
                row.update(single.ppo_update(flat[live], loss_module, lambda td: td,
                                             optimizer, buffer, cfg))
            collector.update_policy_weights_()
            wall = time.perf_counter() - start
            row.update({"frames": float(frames), "batch": float(batch),
                        "train/stage": float(env.stage),
                        "train/per_hour": t.stages[env.stage].per_hour,
                        "train/decisions": float(decided.sum()), "time/wall_s": wall,
                        "time/frames_per_s": frames / max(wall, 1e-9)})
            if batch == batches:
                row.update({f"eval/{k}": v for k, v in
                            evaluate(actor, world, eval_pool, t, cfg.simulate).items()})
            rows.append(row)
            env.set_stage(int(np.searchsorted(ends, frames, side="right").clip(
                max=len(ends) - 1)))
            progress("train-traffic", frames, int(ends[-1]), stage=env.stage)
            if batch >= batches:
                break
    finally:
        collector.shutdown()
    return rows


@torch.no_grad()
def decision_gae(flat: Any, value: Any, gamma: float, lmbda: float) -> None:
    """GAE with discounting per decision: ``advantage`` and ``value_target`` of ``[B, T]``.

    A step where the aircraft did not decide (one allowed action) passes the
    future on undiscounted (gamma = lambda = 1), so an aircraft's horizon counts
    its own decisions, not the events of the others. Done steps cut the future.
    """
    value(flat)
    value(flat["next"])
    v, v_next = flat["state_value"][..., 0], flat["next", "state_value"][..., 0]
    r = flat["next", "reward"][..., 0]
    done = flat["next", "done"][..., 0].float()
    dec = flat["deciding"][..., 0]
    g = torch.where(dec, torch.full_like(v, gamma), torch.ones_like(v))
    gl = torch.where(dec, torch.full_like(v, gamma * lmbda), torch.ones_like(v))
    delta = r + g * (1 - done) * v_next - v
    adv = torch.zeros_like(v)
    running = torch.zeros_like(v[:, 0])
    for t in range(v.shape[1] - 1, -1, -1):
        running = delta[:, t] + gl[:, t] * (1 - done[:, t]) * running
        adv[:, t] = running
    flat["advantage"] = adv[..., None]
    flat["value_target"] = (adv + v)[..., None]


def batch_metrics(data: Any, env: TrafficEnv) -> dict[str, float]:
    """Per batch: reward, hold and slow shares of decisions, finished aircraft's outcomes."""
    agents, nxt = data[AGENTS], data["next", AGENTS]
    decided = agents["deciding"][..., 0]
    action = agents["action"]
    k = env.n_max
    out = {"train/reward_per_step": float(nxt["reward"].mean())}
    if decided.any():
        a = action[decided]
        out["train/hold_share"] = float((a == 2 * k).float().mean())
        out["train/slow_share"] = float(((a < 2 * k) & (a % 2 == 1)).float().mean())
    ended = nxt["done"][..., 0] & ~agents["done"][..., 0]
    if ended.any():
        out["train/arrived_share"] = float(nxt["terminated"][..., 0][ended].float().mean())
        out["train/episode_reward"] = float(nxt["episode_reward"][..., 0][ended].mean())
    return out


# ----------------------------------------------------------------------------- flying

@torch.no_grad()
def fly(actor: nn.Module, world: World, pool: Pool, cfg: TrafficConfig, samples: np.ndarray,
        greedy: bool = True, count_losses: bool = True) -> tuple[list[Any], TrafficEnv, float]:
    """Fly ``samples`` of ``pool`` (one episode each, batched); their trajectories.

    The forced decisions are taken inside the env (``skip_forced``), the policy is asked
    only where it has a choice. ``count_losses``: False skips the env's own separation
    check (its ``encounters``; the trajectories are judged by the exact detector).

    Returns the trajectories per sample, the env (its counters) and the wall seconds.
    Flown on one thread (:func:`pipeline.rl.policy.one_thread`): the env's tensors are
    small, and two threads on a busy 2-core machine were 8x slower.
    """
    samples = np.asarray(samples, np.int64)
    env = TrafficEnv(world, [pool], cfg, len(samples), record=True, observe_all=False,
                     skip_forced=True, count_losses=count_losses)
    tic = time.perf_counter()
    with one_thread():
        env.start_samples(torch.ones(len(samples), dtype=torch.bool), torch.from_numpy(samples))
        td = env._out(None)
        while not bool(td["done"].all()):
            obs, mask = td[AGENTS, "observation"], td[AGENTS, "action_mask"]
            logits = actor(obs).masked_fill(~mask, float("-inf"))
            if greedy:
                action = logits.argmax(-1)
            else:
                action = torch.distributions.Categorical(logits=logits).sample()
            td = env.step(td.set((AGENTS, "action"), action))["next"]
    seconds = time.perf_counter() - tic
    return [env.trajectories(e, int(s)) for e, s in enumerate(samples)], env, seconds


def sample_rows(actor: nn.Module, world: World, pool: Pool, cfg: TrafficConfig,
                sim: SimulateConfig) -> tuple[Any, TrafficEnv, float]:
    """Greedy flights of every sample of ``pool``: the planners' table figures per sample
    (a DataFrame), the env (its counters) and the seconds of flying."""
    import pandas as pd

    from pipeline.traffic.zone_experiment import sample_figures
    from pipeline.traffic.zone_search import TimeModel, free_flow_s

    samples = np.arange(pool.traffic.n_samples)
    trajs, env, seconds = fly(actor, world, pool, cfg, samples)
    model = TimeModel(world.graph, sim)
    tr = pool.traffic
    rows = [sample_figures(world.zones, traj, free_flow_s(model, tr.origin[s], tr.destination[s]),
                           seconds / len(samples), sim, tr.ops(world.zones, int(s), sim),
                           tr.destination[s])
            for s, traj in zip(samples, trajs, strict=True)]
    return pd.DataFrame(rows), env, seconds


def evaluate(actor: nn.Module, world: World, pool: Pool, cfg: TrafficConfig,
             sim: SimulateConfig) -> dict[str, float]:
    """Greedy flights of every sample of ``pool``: the planners' table figures, averaged."""
    actor.eval()
    rows, _, _ = sample_rows(actor, world, pool, cfg, sim)
    actor.train()
    return {k: float(v) for k, v in rows.mean().items()}


@dataclass
class TrafficAgent:
    """A trained traffic policy ready to fly traffic samples of a graph (``simulate``)."""

    actor: nn.Module
    signature: dict[str, Any]
    max_taxi_s: float | None = None  # fly with this traffic.max_taxi_s (default: as trained)
    shield_mode: str = "chain"  # the traffic.shield of flights asked to be shielded

    def slots_for(self, graph: StateGraph) -> int:
        """Slots on ``graph``: the signature's, or all a node needs (the networks score
        each slot alone, as the single-aircraft candidate scorer)."""
        from pipeline.rl.slots import candidates_needed

        n = int(self.signature["action"]["n"])
        if self.signature["model"]["kind"] != "candidate_scorer":
            return n
        return max(n, int(candidates_needed(graph).max(initial=1)))

    def fly_sample(self, zones: Any, traffic: Any, s: int, sim: SimulateConfig,
                   noise: NoiseConfig | None = None, *, shield: bool | None = None
                   ) -> tuple[Any, float, np.ndarray]:
        """Sample ``s`` of ``traffic`` flown greedily (under ``noise``): trajectories,
        seconds, the aircraft removed from a wait cycle (:meth:`fly_samples`)."""
        trajs, seconds, removed = self.fly_samples(zones, traffic, np.array([s]), sim, noise,
                                                   shield=shield)
        return trajs[0], seconds, removed[0]

    def fly_samples(self, zones: Any, traffic: Any, samples: np.ndarray, sim: SimulateConfig,
                    noise: NoiseConfig | None = None, *, shield: bool | None = None
                    ) -> tuple[list[Any], float, list[np.ndarray]]:
        """Samples ``samples`` of ``traffic`` flown together (one episode each), greedily.

        The noise is ``simulate.noise``'s draw for (seed, sample, aircraft), the one every
        other method flies (paired). ``shield``: True flies through the reactive layer's
        claims (``traffic.shield``: :attr:`shield_mode`, chain by default), False
        without; default: as trained.
        Returns the trajectories (``sample`` set), the seconds of flying (world building
        excluded) and per sample the aircraft the shield removed from a wait cycle
        (bool [N]).
        """
        from dataclasses import replace

        samples = np.asarray(samples, np.int64)
        cfg = env_config(self.signature["traffic"])
        if shield is not None:
            cfg = cfg.model_copy(update={"shield": self.shield_mode if shield else "off"})
        if self.max_taxi_s is not None:
            cfg = cfg.model_copy(update={"max_taxi_s": self.max_taxi_s})
        part = Traffic(traffic.origin[samples], traffic.destination[samples],
                       traffic.scheduled_s[samples],
                       None if traffic.role is None else traffic.role[samples],
                       None if traffic.runway is None else traffic.runway[samples],
                       traffic.runways, traffic.refs)
        world = World.build("simulate", zones.graph, zones, part.destination.ravel(), part.refs,
                            sim, self.slots_for(zones.graph),
                            float(self.signature["observation"].get("power", 1.0)))
        noise = noise or NoiseConfig(start_delay_mean_s=0.0, speed_deviation=0.0)
        pool = Pool.of(part, zones.graph.net.n_segments, noise.start_delay_mean_s,
                       noise.speed_deviation, noise.seed, samples, target=cfg.target)
        trajs, env, seconds = fly(self.actor, world, pool, cfg, np.arange(len(samples)),
                                  count_losses=False)  # the table's detector judges them
        return ([replace(t, sample=np.full(t.n_aircraft, int(s)))
                 for t, s in zip(trajs, samples, strict=True)], seconds,
                [env.deadlocked[e].numpy().copy() for e in range(len(samples))])


def as_agent(policy: Any) -> TrafficAgent | None:
    """The :class:`TrafficAgent` of a loaded traffic policy; None for any other policy."""
    if policy is None or "traffic" not in getattr(policy, "signature", {}):
        return None
    return TrafficAgent(policy.actor_net, policy.signature)


# ------------------------------------------------------------------------------ stage

def run_train_traffic(store: ArtifactStore, cfg: Config, *, policy_ref: str | None = None,
                      graph_ref: str = "latest", force: bool = False,
                      progress: ProgressCallback = no_progress) -> StageResult:
    """Continue a single-aircraft policy as a traffic-aware one; write a ``train`` artifact.

    Raises
    ------
    ArtifactError
        Missing graph or policy.
    UsageError
        The graph is of an airport the policy was not trained on (unless
        ``traffic.other_airport``), or the policy is already a traffic policy.
    TrainingError
        The graph does not fit the policy's signature, or has no runway traffic.
    """
    import pandas as pd

    from pipeline.rl import train as single
    from pipeline.rl.policy import (
        CURVES_FILE,
        POLICY_FILE,
        SIGNATURE_FILE,
        load_policy,
    )
    from pipeline.traffic.multi_train import as_trained, refuse_other_airport
    from pipeline.traffic.zones import zones_for

    t = cfg.traffic
    ref = policy_ref or t.policy
    found = store.resolve(TRAIN, ref)
    parent = found.summary.get("started_from") if found.summary.get("task") == "traffic" \
        else None
    if ref == "latest" and parent:  # latest is a traffic policy: continue what it started from
        log.info("The latest policy %s is a traffic policy; continuing %s, the single-aircraft "
                 "policy it started from.", found.id, parent)
        ref = parent
    policy = load_policy(store, ref)
    if "traffic" in policy.signature:
        raise UsageError(f"{policy.name} is already a traffic policy; start from a "
                         "single-aircraft one (--set traffic.policy=<train id>).")
    net, graph_art = load_network(store, graph_ref)
    refuse_other_airport(policy, graph_art, t.other_airport, "traffic.other_airport")
    sig = policy.signature
    cfg = as_trained(cfg, sig, masked=True)  # the traffic actor always masks
    read = {name: section_dict(getattr(cfg, name)) for name in
            ("traffic", "simulate", "collector", "loss", "optim", "train", "model", "route")}
    inputs = [graph_art] + ([policy.artifact] if policy.artifact is not None else [])
    writer, done = store.begin(TRAIN, graph_art.label, config={"train_traffic": read},
                               inputs=inputs, force=force)
    if done is not None:
        return done
    graph = single.env_graph(net, graph_art.label, cfg)
    sim = cfg.simulate
    zones = zones_for(graph, sim.separation_m, piece_m=cfg.zones.piece_m,
                      strip_half_width_m=cfg.zones.strip_half_width_m)
    traffics = draw_pools(graph, cfg, cfg.train.seed)
    held = draw_pools(graph, cfg.model_copy(update={"traffic": t.model_copy(update={
        "pool_samples": t.eval_samples})}), cfg.train.seed + 7919)[-1]
    world = World.build(graph_art.label, graph, zones,
                        traffic_destinations([*traffics, held]), traffics[0].refs, sim,
                        cfg.env.n_max, cfg.env.obs_power)
    pools = make_pools(world, traffics, cfg, cfg.simulate.noise.seed)
    last = t.stages[-1]
    eval_pool = Pool.of(held, graph.net.n_segments, last.start_delay_mean_s,
                        last.speed_deviation, cfg.simulate.noise.seed + 99, target=t.target)
    hidden = max(16, cfg.model.hidden)
    signature = traffic_signature(sig, t, sim, hidden)
    actor, critic = traffic_networks(signature)
    actor.base.load_state_dict(policy.actor_net.state_dict())
    rows = traffic_loop(cfg, world, pools, actor, critic, eval_pool, progress=progress)
    final = rows[-1]
    with writer:
        torch.save({"actor": actor.state_dict(), "critic": critic.state_dict()},
                   writer.path / POLICY_FILE)
        writer.write_json(SIGNATURE_FILE, signature)
        writer.write_table(CURVES_FILE, pd.DataFrame(rows))
        result = store.finish(writer, {
            "airports": [graph_art.label], "task": "traffic",
            "started_from": policy.artifact.id if policy.artifact else None,
            "traffic_agents": t.n_agents, "critic": t.critic,
            "env_steps": int(final["frames"]), "batches": len(rows),
            "wall_s": round(final["time/wall_s"], 3),
            **{k.replace("/", "_"): round(v, 4) for k, v in final.items()
               if k.startswith("eval/")},
            "model_kind": cfg.model.kind, "seed": cfg.train.seed})
    log.info("Trained traffic policy from %s: %s aircraft-steps", result.summary["started_from"],
             f"{int(final['frames']):,}")
    return result

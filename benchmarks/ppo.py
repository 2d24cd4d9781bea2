"""CPU seconds of one PPO update of ``configs/paper.yaml``, as a ratio to a bare-torch update.

    python benchmarks/ppo.py [--config configs/paper.yaml] [--airport LFPO] [--repeat 3]
        [--write-results | --check-results]

One batch is collected at the airport (graph built in memory from the OSM
mirror, ../shared/osm or $AIRGROUND_OSM_MIRROR) with the config's env, models
and collector. In the same process, interleaved, min of ``--repeat`` CPU times,
each run from the same initial networks:

- ``update``: :func:`pipeline.rl.train.ppo_update` as training runs it (TorchRL
  GAE, replay buffer, ClipPPOLoss, Adam);
- ``bare``: the floor, plain torch on the same networks, data, epochs,
  minibatch size, clip, critic loss and Adam settings: a batched GAE over the
  batch's time axis, then per minibatch a log-softmax, the clipped surrogate,
  the critic loss, backward, gradient clipping and an Adam step
  (``optimizer.zero_grad``, ``nn.utils.clip_grad_norm_``, ``optimizer.step``);
- ``bare, lean optimiser``: the same loop with the gradients set to None and
  clipping and Adam as :mod:`pipeline.rl.lean_optim` (what ``ppo_update`` calls),
  to show what the rest of the update costs against plain torch.

Target: update / bare <= 1.3.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path

import torch
from results import add_arguments, publish
from torch import nn

from pipeline.annotate_segments import graph_from_osm
from pipeline.config import Config, load_config
from pipeline.rl import train as tr
from pipeline.rl.lean_optim import AdamSteps, clip_grad_norm
from pipeline.rl.models import Permuted

REPO = Path(__file__).resolve().parents[1]
MIRROR = Path(os.environ.get("AIRGROUND_OSM_MIRROR", REPO.parent / "shared" / "osm"))


def collect(cfg: Config, airport: str):
    """One batch and the networks that collected it."""
    graph = tr.env_graph(graph_from_osm(MIRROR / f"{airport}.osm"), airport, cfg)
    tables = tr.make_tables([(airport, graph)], cfg)
    tr.seed_everything(cfg)
    actor_net, critic_net, actor, _ = tr.make_models(cfg)
    env = tr.make_env(tables, cfg, cfg.curriculum.alpha_start)
    collector = tr.make_collector(env, actor, cfg, tr.frames_per_batch(cfg))
    data = next(iter(collector))
    collector.shutdown()
    return data, actor_net, critic_net


def library_update(cfg: Config, data, actor_state, critic_state) -> float:
    actor_net, critic_net, actor, critic = tr.make_models(cfg)
    actor_net.load_state_dict(actor_state)
    critic_net.load_state_dict(critic_state)
    loss, gae = tr.make_loss(actor, critic, cfg)
    optim = tr.make_optimizer(actor_net, critic_net, cfg)
    fpb = tr.frames_per_batch(cfg)
    buffer = tr.TensorDictReplayBuffer(
        storage=tr.LazyTensorStorage(fpb), sampler=tr.SamplerWithoutReplacement(drop_last=False),
        batch_size=min(cfg.loss.mini_batch_size, fpb))
    batch = data.clone()
    tic = time.process_time()
    tr.ppo_update(batch, loss, gae, optim, buffer, cfg)
    return time.process_time() - tic


def bare_update(cfg: Config, data, actor_state, critic_state, lean_optim: bool = False
                ) -> float:
    actor_net, critic_net = tr.models.make_networks(cfg.model, cfg.env.n_max)
    actor_net.load_state_dict(actor_state)
    critic_net.load_state_dict(critic_state)
    policy = Permuted(actor_net) if cfg.model.shuffle_slots else None
    lc = cfg.loss
    obs, nxt = data["observation"], data["next", "observation"]
    perm, action = data["slot_perm"], data["action"]
    old_logp = data["action_log_prob"]
    reward = data["next", "reward"][..., 0]
    term = data["next", "terminated"][..., 0].float()
    done = data["next", "done"][..., 0].float()
    optim = tr.make_optimizer(actor_net, critic_net, cfg)
    params = list(actor_net.parameters()) + list(critic_net.parameters())
    adam = AdamSteps(optim)
    tic = time.process_time()
    with torch.no_grad():  # batched GAE over the time axis
        value, next_value = critic_net(obs)[..., 0], critic_net(nxt)[..., 0]
        delta = reward + lc.gamma * next_value * (1 - term) - value
        adv = torch.zeros_like(delta)
        running = torch.zeros_like(delta[:, 0])
        for t in range(delta.shape[1] - 1, -1, -1):
            running = delta[:, t] + lc.gamma * lc.lmbda * (1 - done[:, t]) * running
            adv[:, t] = running
        target = (adv + value).reshape(-1, 1)
    obs, perm, action = obs.reshape(-1, obs.shape[-1]), perm.reshape(-1, perm.shape[-1]), \
        action.reshape(-1)
    old_logp, adv = old_logp.reshape(-1), adv.reshape(-1)
    lo = torch.log(torch.tensor(1 - lc.clip_epsilon))
    hi = torch.log(torch.tensor(1 + lc.clip_epsilon))
    n, mini = len(obs), min(lc.mini_batch_size, len(obs))
    for _ in range(lc.ppo_epochs):
        order = torch.randperm(n)
        for k in range(0, n, mini):
            i = order[k:k + mini]
            logits = policy(obs[i], perm[i]) if policy is not None else actor_net(obs[i])
            logp_all = torch.log_softmax(logits, -1)
            logp = logp_all.gather(-1, action[i, None])[:, 0]
            a = adv[i]
            if lc.normalize_advantage:
                a = (a - a.mean()) / a.std().clamp_min(1e-6)
            lw = logp - old_logp[i]
            gain = torch.minimum(lw.exp() * a, lw.clamp(lo, hi).exp() * a)
            loss = -gain.mean()
            crit = nn.functional.smooth_l1_loss if lc.critic_loss == "smooth_l1" else \
                nn.functional.mse_loss
            loss = loss + lc.critic_coef * crit(critic_net(obs[i]), target[i])
            if lc.entropy_coef > 0:
                loss = loss + lc.entropy_coef * (logp_all.exp() * logp_all).sum(-1).mean()
            if lean_optim:
                for p in params:
                    p.grad = None
                loss.backward()
                clip_grad_norm(params, cfg.optim.max_grad_norm)
                adam.step()
            else:
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, cfg.optim.max_grad_norm)
                optim.step()
    return time.process_time() - tic


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "paper.yaml")
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--repeat", type=int, default=3)
    add_arguments(parser)
    args = parser.parse_args()
    cfg = load_config(args.config)
    torch.set_num_threads(cfg.train.torch_threads)
    data, actor_net, critic_net = collect(cfg, args.airport)
    states = copy.deepcopy(actor_net.state_dict()), copy.deepcopy(critic_net.state_dict())
    times: dict[str, list[float]] = {"update": [], "bare": [], "bare_lean": []}
    for _ in range(args.repeat):
        times["update"].append(library_update(cfg, data, *states))
        times["bare"].append(bare_update(cfg, data, *states))
        times["bare_lean"].append(bare_update(cfg, data, *states, lean_optim=True))
    best = {k: min(v) for k, v in times.items()}
    lc = cfg.loss
    steps = lc.ppo_epochs * -(-data.numel() // lc.mini_batch_size)
    ratio = best["update"] / best["bare"]
    lean_ratio = best["update"] / best["bare_lean"]
    print(f"{args.config.name} at {args.airport}: {data.numel():,} frames, {lc.ppo_epochs} epochs "
          f"of minibatches of {lc.mini_batch_size} ({steps} Adam steps); min of {args.repeat} "
          f"CPU times, torch threads {cfg.train.torch_threads}")
    print(f"  update {best['update']:.3f} CPU-s ({1e3 * best['update'] / steps:.2f} ms/step)  "
          f"bare torch {best['bare']:.3f} CPU-s  ratio {ratio:.2f} (target <= 1.3)")
    print(f"  bare torch with the lean optimiser {best['bare_lean']:.3f} CPU-s  "
          f"ratio {lean_ratio:.2f}")
    rows = [{"config": args.config.name, "airport": args.airport, "frames": data.numel(),
             "epochs": lc.ppo_epochs, "minibatch": lc.mini_batch_size, "adam steps": steps,
             "update CPU s": f"{best['update']:.3f}", "bare torch CPU s": f"{best['bare']:.3f}",
             "update / bare": f"{ratio:.2f}",
             "bare, lean optimiser CPU s": f"{best['bare_lean']:.3f}",
             "update / bare, lean optimiser": f"{lean_ratio:.2f}"}]
    publish(args, "ppo", rows, list(rows[0]),
            stable=("config", "airport", "frames", "epochs", "minibatch", "adam steps"),
            note=f"Min of {args.repeat} CPU times, interleaved in one process. "
                 "Target: update / bare <= 1.3. The update clips and steps Adam with "
                 "pipeline/rl/lean_optim (bit-identical to the stock calls); the last two "
                 "columns give the floor the same optimiser calls.")


if __name__ == "__main__":
    main()

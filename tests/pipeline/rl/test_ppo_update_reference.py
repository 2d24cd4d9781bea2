"""The PPO update gives the figures and weights of the update as it was (issue 14).

``ppo_update`` now runs ClipPPOLoss on the modules' own parameters
(``functional=False``), with torch.distributions' argument checks off, and sums its
diagnostics once at the end. The reference below is the update before those
changes (a functional ClipPPOLoss, checks on, a float per minibatch); both start
from the same networks, batch and RNG state and must end with equal diagnostics
and bit-equal parameters and Adam state, in paper mode (MLP, shuffled slots, no
entropy) and masked mode (candidate scorer, entropy bonus). The update's minibatches
are now plain tensors gathered with the buffer sampler's indices, the loss run on
them (``LeanClipPPOLoss.forward_tensors``), and clipping and Adam run as
``pipeline.rl.lean_optim``: the test checks those paths are the ones taken, and that
both updates leave the torch RNG in the same state (the next collection's).
"""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from pipeline.config import load_config
from pipeline.rl import train as tr
from pipeline.rl.lean_optim import AdamSteps
from pipeline.rl.scenarios import build_tables
from tests.pipeline.rl.nets import grid_graph

SETS = {
    "paper": ["model.kind=paper_mlp", "model.shuffle_slots=true", "env.masked=false",
              "loss.entropy_coef=0"],
    "masked": ["model.kind=candidate_scorer", "env.masked=true", "loss.entropy_coef=0.01"],
}


def _reference_update(data, actor, critic, optimizer, cfg) -> dict[str, float]:
    lc = cfg.loss
    gae = GAE(gamma=lc.gamma, lmbda=lc.lmbda, value_network=critic, average_gae=False)
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=lc.clip_epsilon,
                              entropy_bonus=lc.entropy_coef > 0, entropy_coeff=lc.entropy_coef,
                              critic_coeff=lc.critic_coef, loss_critic_type=lc.critic_loss,
                              normalize_advantage=lc.normalize_advantage,
                              log_explained_variance=False)
    fpb = tr.frames_per_batch(cfg)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(fpb),
                                    sampler=SamplerWithoutReplacement(drop_last=False),
                                    batch_size=min(lc.mini_batch_size, fpb))
    with torch.no_grad():
        gae(data)
    flat = data.reshape(-1)
    buffer.extend(flat.select(*tr.loss_keys(loss_module, flat)))
    params = [p for group in optimizer.param_groups for p in group["params"]]
    sums: dict[str, float] = {}
    for _ in range(lc.ppo_epochs):
        for batch in buffer:
            out = loss_module(batch)
            loss = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(params, cfg.optim.max_grad_norm)
            optimizer.step()
            for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy",
                        "kl_approx", "clip_fraction"):
                if key in out:
                    sums[key] = sums.get(key, 0.0) + float(out[key].detach())
    return sums


@pytest.mark.parametrize("path", ["tensors", "tensordicts"])
@pytest.mark.parametrize("kind", sorted(SETS))
def test_ppo_update_equals_the_reference_update(kind: str, path: str) -> None:
    # path "tensordicts": a loss the tensor path does not take (the stock ClipPPOLoss,
    # not functional), so the buffer's TensorDict minibatches run, with the lean optimiser
    cfg = load_config(overrides=["env.num_aircraft=64", "collector.frames_per_batch=640",
                                 "loss.mini_batch_size=100", "loss.ppo_epochs=3",
                                 "env.n_max=5", *SETS[kind]])
    tables = build_tables([("GRID", grid_graph(4, 4))], 5, departures_per_destination=8)
    tr.seed_everything(cfg)
    actor_net, critic_net, actor, critic = tr.make_models(cfg)
    env = tr.make_env(tables, cfg, 3.0)
    collector = tr.make_collector(env, actor, cfg, tr.frames_per_batch(cfg))
    data = next(iter(collector))
    collector.shutdown()
    start = copy.deepcopy(actor_net.state_dict()), copy.deepcopy(critic_net.state_dict())
    rng = torch.get_rng_state()
    runs = []
    for fast in (True, False):
        actor_net, critic_net, actor, critic = tr.make_models(cfg)
        actor_net.load_state_dict(start[0])
        critic_net.load_state_dict(start[1])
        optimizer = tr.make_optimizer(actor_net, critic_net, cfg)
        torch.set_rng_state(rng)  # the sampler's permutations
        if fast:
            loss_module, gae = tr.make_loss(actor, critic, cfg)
            if path == "tensordicts":
                lc = cfg.loss
                loss_module = ClipPPOLoss(
                    actor, critic, clip_epsilon=lc.clip_epsilon,
                    entropy_bonus=lc.entropy_coef > 0, entropy_coeff=lc.entropy_coef,
                    critic_coeff=lc.critic_coef, loss_critic_type=lc.critic_loss,
                    normalize_advantage=lc.normalize_advantage, log_explained_variance=False,
                    functional=False)
            buffer = TensorDictReplayBuffer(
                storage=LazyTensorStorage(tr.frames_per_batch(cfg)),
                sampler=SamplerWithoutReplacement(drop_last=False),
                batch_size=cfg.loss.mini_batch_size)
            batch = data.clone()
            result = tr.ppo_update(batch, loss_module, gae, optimizer, buffer, cfg)
            flat = batch.reshape(-1)  # which minibatches ran
            minibatches = tr.tensor_minibatches(
                flat.select(*tr.loss_keys(loss_module, flat)), loss_module, buffer)
            assert (minibatches is not None) == (path == "tensors")
            assert AdamSteps(optimizer).plain  # and the lean Adam step
        else:
            result = _reference_update(data.clone(), actor, critic, optimizer, cfg)
        params = [p.detach().clone() for p in [*actor_net.parameters(),
                                               *critic_net.parameters()]]
        runs.append((result, params, optimizer.state_dict()["state"], torch.get_rng_state()))
    (fast_out, fast_params, fast_adam, fast_rng), (ref_sums, ref_params, ref_adam, ref_rng) = runs
    assert torch.equal(fast_rng, ref_rng)  # the same permutations drawn (the next batch's RNG)
    steps = 3 * -(-640 // 100)
    names = {"kl_approx": "approx_kl", "loss_objective": "objective", "loss_critic": "critic",
             "loss_entropy": "entropy_bonus"}
    expected = {f"loss/{names.get(k, k)}": v / steps for k, v in ref_sums.items()}
    assert {k: fast_out[k] for k in expected} == expected
    assert ("loss/entropy" in expected) == (kind == "masked")
    for a, b in zip(fast_params, ref_params, strict=True):
        assert torch.equal(a, b)
    assert any(not torch.equal(a, b) for a, b in zip(fast_params,
               [*start[0].values(), *start[1].values()], strict=True))  # it did learn
    for k in ref_adam:
        for name in ref_adam[k]:
            assert torch.equal(torch.as_tensor(fast_adam[k][name]),
                               torch.as_tensor(ref_adam[k][name]))

"""The PPO update copies only the keys the loss reads (issue 14): same loss, same gradients."""

from __future__ import annotations

import pytest
import torch

from pipeline.config import load_config
from pipeline.rl import train as tr
from pipeline.rl.scenarios import build_tables
from tests.pipeline.rl.nets import grid_graph

SETS = {
    "paper": ["model.kind=paper_mlp", "model.shuffle_slots=true", "env.masked=false",
              "loss.entropy_coef=0"],
    "masked": ["model.kind=candidate_scorer", "env.masked=true", "loss.entropy_coef=0.01"],
}


def _loss_and_grads(loss_module, params, batch) -> tuple[dict, list[torch.Tensor]]:
    out = loss_module(batch)
    total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
    grads = torch.autograd.grad(total, params)
    return {k: v.detach() for k, v in out.items()}, list(grads)


@pytest.mark.parametrize("kind", sorted(SETS))
def test_the_selected_keys_give_the_full_batch_loss(kind: str) -> None:
    cfg = load_config(overrides=["env.num_aircraft=64", "collector.frames_per_batch=512",
                                 "env.n_max=5", *SETS[kind]])
    tables = build_tables([("GRID", grid_graph(4, 4))], 5, departures_per_destination=8)
    tr.seed_everything(cfg)
    actor_net, critic_net, actor, critic = tr.make_models(cfg)
    env = tr.make_env(tables, cfg, 3.0)
    collector = tr.make_collector(env, actor, cfg, tr.frames_per_batch(cfg))
    data = next(iter(collector))
    collector.shutdown()
    loss_module, gae = tr.make_loss(actor, critic, cfg)
    with torch.no_grad():
        gae(data)
    flat = data.reshape(-1)
    keys = tr.loss_keys(loss_module, flat)
    assert len(keys) < len(list(flat.keys(include_nested=True, leaves_only=True)))
    params = [*actor_net.parameters(), *critic_net.parameters()]
    full, full_grads = _loss_and_grads(loss_module, params, flat[:128])
    small, small_grads = _loss_and_grads(loss_module, params, flat.select(*keys)[:128])
    assert set(full) == set(small)
    for name in full:
        assert torch.equal(full[name], small[name]), name
    for a, b in zip(full_grads, small_grads, strict=True):
        assert torch.equal(a, b)
    assert any(g.abs().sum() > 0 for g in full_grads)

"""Lean Adam steps and gradient clipping equal the stock calls bit for bit (issue 14)."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from pipeline.rl.lean_optim import AdamSteps, clip_grad_norm


def _nets() -> tuple[nn.Module, nn.Module]:
    torch.manual_seed(3)
    return (nn.Sequential(nn.Linear(5, 15), nn.ReLU(), nn.Linear(15, 5)),
            nn.Sequential(nn.Linear(5, 15), nn.ReLU(), nn.Linear(15, 1)))


def _adam(actor: nn.Module, critic: nn.Module, **kw) -> torch.optim.Adam:
    return torch.optim.Adam([{"params": actor.parameters(), "lr": 3e-3},
                             {"params": critic.parameters(), "lr": 1e-3}], foreach=True, **kw)


def _train(lean: bool, steps: int, max_norm: float, **kw) -> tuple[list, dict, AdamSteps | None]:
    actor, critic = _nets()
    optimizer = _adam(actor, critic, **kw)
    params = [*actor.parameters(), *critic.parameters()]
    adam = AdamSteps(optimizer) if lean else None
    gen = torch.Generator().manual_seed(7)
    for _ in range(steps):
        x = torch.randn(64, 5, generator=gen) * 4
        loss = actor(x).pow(2).mean() + (critic(x) - x.sum(-1, keepdim=True)).pow(2).mean()
        for p in params:
            p.grad = None
        loss.backward()
        if lean:
            clip_grad_norm(params, max_norm)
            adam.step()
        else:
            nn.utils.clip_grad_norm_(params, max_norm)
            optimizer.step()
    return ([p.detach().clone() for p in params], copy.deepcopy(optimizer.state_dict()), adam)


@pytest.mark.parametrize("max_norm", [0.5, 1e6])  # clipping on every step, and never
def test_lean_steps_equal_the_stock_steps(max_norm: float) -> None:
    lean_params, lean_state, adam = _train(True, 25, max_norm)
    ref_params, ref_state, _ = _train(False, 25, max_norm)
    assert adam is not None and adam.plain and adam.ready  # the lean step ran
    for a, b in zip(lean_params, ref_params, strict=True):
        assert torch.equal(a, b)
    assert lean_state["param_groups"] == ref_state["param_groups"]
    for k, state in ref_state["state"].items():
        for name, value in state.items():
            assert torch.equal(lean_state["state"][k][name], value), (k, name)
    start = [p.detach() for net in _nets() for p in net.parameters()]
    assert all(not torch.equal(a, b) for a, b in zip(lean_params, start, strict=True))


def test_clip_grad_norm_scales_as_the_stock_call() -> None:
    actor, critic = _nets()
    params = [*actor.parameters(), *critic.parameters()]
    x = torch.randn(32, 5) * 10
    (actor(x).pow(2).mean() + critic(x).pow(2).mean()).backward()
    grads = [p.grad.clone() for p in params]
    clip_grad_norm(params, 0.1)
    lean = [p.grad.clone() for p in params]
    for p, g in zip(params, grads, strict=True):
        p.grad = g.clone()
    total = nn.utils.clip_grad_norm_(params, 0.1)
    assert total > 0.1  # it did clip
    for a, p in zip(lean, params, strict=True):
        assert torch.equal(a, p.grad)


@pytest.mark.parametrize("kw", [{"amsgrad": True}, {"weight_decay": 0.01}, {"maximize": True}])
def test_other_configurations_take_the_stock_step(kw: dict) -> None:
    lean_params, _, adam = _train(True, 5, 0.5, **kw)
    ref_params, _, _ = _train(False, 5, 0.5, **kw)
    assert adam is not None and not adam.plain
    for a, b in zip(lean_params, ref_params, strict=True):
        assert torch.equal(a, b)

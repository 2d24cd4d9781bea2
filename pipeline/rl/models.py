"""Actor and critic networks (docs/design.md §6), wrapped as TorchRL modules.

``model.kind``:

- ``paper_mlp`` (the paper): actor ``n_max -> hidden (ReLU) -> n_max`` logits, critic
  ``n_max -> hidden (ReLU) -> 1`` on the raw observation vector.
- ``candidate_scorer``: one small MLP applied to each slot's features
  ``(obs_i, valid_i, obs_i - max_j obs_j)`` (valid: not -1) gives that slot's logit, so the actor is
  permutation-equivariant and works for any ``n_max``; the critic is a small MLP on the
  observation sorted in decreasing order (permutation-invariant).

In masked mode the actor's distribution is ``MaskedCategorical`` over
``action_mask``; otherwise a plain ``Categorical`` (paper mode: invalid slots are
learned from the -5 reward).
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import Categorical
from torchrl.modules import MaskedCategorical, ProbabilisticActor, ValueOperator

from pipeline.config import ModelConfig
from pipeline.errors import ConfigError
from pipeline.rl.env import valid_slots

KINDS = ("paper_mlp", "candidate_scorer")


def slot_features(obs: torch.Tensor) -> torch.Tensor:
    """``[..., n_max, 3]``: the slot observation, its valid flag, its gap to the best slot."""
    valid = valid_slots(obs).to(obs.dtype)
    best = obs.max(dim=-1, keepdim=True).values
    return torch.stack([obs, valid, obs - best], dim=-1)


class SlotScorer(nn.Module):
    """The same MLP on every slot: logits ``[..., n_max]`` from per-slot features."""

    def __init__(self, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(3, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(slot_features(obs))[..., 0]


class SortedCritic(nn.Module):
    """A value MLP on the observation sorted in decreasing order (slot order does not matter)."""

    def __init__(self, n_max: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(n_max, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.sort(obs, dim=-1, descending=True).values)


def mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    """One hidden ReLU layer, linear output (the paper's 5-15-5 / 5-15-1 shape)."""
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, n_out))


def make_networks(cfg: ModelConfig, n_max: int) -> tuple[nn.Module, nn.Module]:
    """Plain ``(actor logits net, critic value net)`` for a model kind.

    Raises
    ------
    ConfigError
        Unknown ``model.kind`` (names the allowed ones).
    """
    if cfg.kind == "paper_mlp":
        return mlp(n_max, cfg.hidden, n_max), mlp(n_max, cfg.hidden, 1)
    if cfg.kind == "candidate_scorer":
        return SlotScorer(cfg.hidden), SortedCritic(n_max, cfg.hidden)
    raise ConfigError(f"model.kind {cfg.kind!r} is unknown; use one of {', '.join(KINDS)}.")


class Permuted(nn.Module):
    """``net`` applied to the slots in ``perm`` order, logits mapped back to slot order."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, perm: torch.Tensor) -> torch.Tensor:
        scores = self.net(obs.gather(-1, perm))
        return torch.empty_like(scores).scatter_(-1, perm, scores)


def make_actor(net: nn.Module, masked: bool, shuffle: bool = False) -> ProbabilisticActor:
    """A ProbabilisticActor over slot indices (MaskedCategorical in masked mode).

    ``shuffle``: training augmentation: ``net`` sees the slots in the env's random
    ``slot_perm`` order (see :class:`pipeline.rl.env.TaxiEnv`); ``net`` itself is unchanged.
    """
    if shuffle:
        logits = TensorDictModule(Permuted(net), in_keys=["observation", "slot_perm"],
                                  out_keys=["logits"])
    else:
        logits = TensorDictModule(net, in_keys=["observation"], out_keys=["logits"])
    if masked:
        return ProbabilisticActor(logits, in_keys={"logits": "logits", "mask": "action_mask"},
                                  out_keys=["action"], distribution_class=MaskedCategorical,
                                  return_log_prob=True)
    return ProbabilisticActor(logits, in_keys=["logits"], out_keys=["action"],
                              distribution_class=Categorical, return_log_prob=True)


def make_critic(net: nn.Module) -> ValueOperator:
    """The state-value module (``state_value`` from ``observation``)."""
    return ValueOperator(net, in_keys=["observation"])


def action_logits(actor_net: nn.Module, obs: torch.Tensor, masked: bool) -> torch.Tensor:
    """The actor's logits ``[B, n_max]``; invalid slots at -inf in masked mode."""
    logits = actor_net(obs)
    if masked:
        logits = logits.masked_fill(~valid_slots(obs), float("-inf"))
    return logits


def greedy_action(actor_net: nn.Module, obs: torch.Tensor, masked: bool) -> torch.Tensor:
    """Arg-max slot of :func:`action_logits` (the first one on ties)."""
    return action_logits(actor_net, obs, masked).argmax(dim=-1)

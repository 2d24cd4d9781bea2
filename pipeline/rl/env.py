"""The batched single-aircraft taxi environment (docs/design.md §5) as a TorchRL ``EnvBase``.

Observation (normalisation ``ctg_ratio_v1``)
-------------------------------------------
For an aircraft in state ``a`` heading to destination ``d``, slot ``i`` holds a
candidate next state ``b_i`` with transition cost ``c_i`` (see
:mod:`pipeline.rl.scenarios` for the slot order and the departure states). With
``q_i = c_i + ctg(b_i)`` and ``ctg(a) = min_i q_i``::

    obs_i = ctg(a) / q_i  in [0, 1]     (exactly 1.0 for an optimal slot)
    obs_i = -1                          reverse segment, forbidden turn, dead end that
                                        cannot reach d (ctg inf), empty slot

The ratio does not depend on the airport's size or units, so a policy trained
at one airport runs at another unchanged. ``env.obs_power`` (p, default 1)
sharpens it: ``obs_i = (ctg(a) / q_i) ** p``, still 1.0 for optimal slots, so
that a flat MLP separates a 1 %-worse slot (0.99 ** 10 = 0.90) more easily.

A slot is valid when its ``q_i`` is finite (the slot table and the cost-to-go
say so), and ``action_mask`` is exactly that. A valid slot's observation may be
0: ``ctg(a) = 0`` (a zero-length segment onto the destination) makes every
other slot 0, and a far-off slot's ``ratio ** p`` underflows to 0 in float32
(0.01 ** 30). So validity is never read from ``obs > 0``: an invalid slot is
the exact value -1 (``obs >= 0`` is the same test), and :func:`observe_slots`
returns the mask beside the observation.

Rewards (paper Table 1, values from ``env.reward_*``): optimal (obs within
1e-6 of the best) -0.5; the worst viable slot, when at least two are viable and
it is not optimal, -1.5; any other viable slot -1.0; an invalid slot -5 and the
aircraft stays where it is (paper mode; masked mode never samples one).

Episode: starts at a departure state of a training pair; ``terminated`` when
the aircraft stands at the destination node; ``truncated`` after
``ceil(alpha * SP_nodes)`` steps, SP_nodes being the node count of the optimal
route and alpha the curriculum's difficulty coefficient (:meth:`TaxiEnv.set_alpha`).
Finished aircraft are reset by TorchRL's partial reset (``_reset`` with a
``"_reset"`` mask, done by the collector), all on tensors.

The pure functions :func:`observe` and :func:`transition` are what a
multi-aircraft env reuses with the same :class:`TaxiTables`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from pipeline.rl.episode import Episodes
from pipeline.rl.scenarios import TaxiTables

OBS_NORMALISATION = "ctg_ratio_v1"
OPTIMAL_TOL = 1e-6


@dataclass(frozen=True)
class Rewards:
    """Reward per decision class (paper Table 1)."""

    optimal: float = -0.5
    viable: float = -1.0
    worst: float = -1.5
    invalid: float = -5.0


INVALID_OBS = -1.0


def observe_slots(tables: TaxiTables, state: torch.Tensor, dest: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Observation ``[B, n_max]`` (``ctg_ratio_v1``) and valid slots ``[B, n_max]`` (bool).

    For aircraft in ``state`` going to ``dest`` (destination rows of the tables, not node
    indices). A slot is valid when ``q_i = cost_i + ctg(b_i)`` is finite.
    """
    nxt = tables.slots[state]                                   # [B, n]
    ok = nxt >= 0
    idx = tables.flat_index(dest[:, None], nxt.clamp(min=0))
    idx = torch.where(ok, idx, tables.dest_base[dest][:, None])
    total = tables.slot_cost[state] + tables.ctg[idx]           # inf where invalid
    valid = ok & torch.isfinite(total)
    best = total.min(dim=-1, keepdim=True).values
    ratio = torch.where(total > 0, best / total, 1.0)
    if tables.obs_power != 1.0:
        ratio = ratio.pow(tables.obs_power)
    return torch.where(valid, ratio, INVALID_OBS), valid


def observe(tables: TaxiTables, state: torch.Tensor, dest: torch.Tensor) -> torch.Tensor:
    """The observation of :func:`observe_slots` alone (invalid slots are exactly -1)."""
    return observe_slots(tables, state, dest)[0]


def valid_slots(obs: torch.Tensor) -> torch.Tensor:
    """The valid slots of an observation: every slot not marked -1 (``obs >= 0``)."""
    return obs >= 0


def transition(tables: TaxiTables, state: torch.Tensor, obs: torch.Tensor,
               action: torch.Tensor, rewards: Rewards, viable: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Apply slot ``action`` [B]; returns ``(new_state, reward [B], valid [B])``.

    ``viable`` is the valid-slot mask of :func:`observe_slots` (default
    :func:`valid_slots` of ``obs``, the same thing). An invalid slot leaves the
    aircraft where it is.
    """
    if viable is None:
        viable = valid_slots(obs)
    chosen = obs.gather(1, action[:, None])[:, 0]
    valid = viable.gather(1, action[:, None])[:, 0]
    best = obs.masked_fill(~viable, -2.0).amax(dim=-1)
    worst = obs.masked_fill(~viable, 2.0).amin(dim=-1)
    optimal = chosen >= best - OPTIMAL_TOL
    is_worst = (viable.sum(-1) >= 2) & ~optimal & (chosen <= worst + OPTIMAL_TOL)
    reward = torch.where(is_worst, rewards.worst, rewards.viable)
    reward = torch.where(optimal, rewards.optimal, reward)
    reward = torch.where(valid, reward, rewards.invalid)
    nxt = tables.slots[state].gather(1, action[:, None])[:, 0]
    return torch.where(valid, nxt, state), reward, valid


class TaxiEnv(EnvBase):
    """Many aircraft taxiing at once, one independent episode each (batch size ``[B]``).

    Parameters
    ----------
    tables
        From :func:`pipeline.rl.scenarios.build_tables` (with a training pair pool).
    num_aircraft
        Batch size B. The env is the same in paper and masked mode: it always
        publishes ``action_mask`` and the policy decides whether to use it.
    rewards, alpha, seed
        Reward values, initial difficulty coefficient, seed of the scenario draws.
    shuffle_slots
        Publish a fresh random permutation per aircraft and step as ``slot_perm`` (a
        training augmentation for order-sensitive models); otherwise the identity.
    """

    def __init__(self, tables: TaxiTables, num_aircraft: int, *, rewards: Rewards | None = None,
                 alpha: float = 1.0, seed: int = 0, shuffle_slots: bool = False):
        super().__init__(batch_size=torch.Size([num_aircraft]), device="cpu")
        if tables.n_pairs == 0:
            raise ValueError("TaxiEnv needs tables with a training pair pool.")
        self.tables = tables
        self.rewards = rewards or Rewards()
        self.shuffle_slots = shuffle_slots
        self.alpha = float(alpha)
        self.n_max = tables.n_max
        self.rng = torch.Generator().manual_seed(seed)
        b, n = num_aircraft, tables.n_max
        self.episodes = Episodes.empty((b,))
        self._rows = torch.arange(b)
        self._obs = torch.zeros(b, n)
        self._valid = torch.zeros(b, n, dtype=torch.bool)
        self.observation_spec = Composite(
            observation=Bounded(-1.0, 1.0, shape=(b, n), dtype=torch.float32),
            action_mask=Categorical(2, shape=(b, n), dtype=torch.bool),
            sp_nodes=Unbounded(shape=(b, 1), dtype=torch.int64),
            step_count=Unbounded(shape=(b, 1), dtype=torch.int64),
            episode_reward=Unbounded(shape=(b, 1), dtype=torch.float32),
            clock_s=Unbounded(shape=(b, 1), dtype=torch.float64),
            slot_perm=Bounded(0, n - 1, shape=(b, n), dtype=torch.int64),
            shape=(b,))
        self._identity = torch.arange(n).expand(b, n)
        self.action_spec = Categorical(n, shape=(b,), dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(b, 1), dtype=torch.float32)
        flag = Categorical(2, shape=(b, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(),
                                   shape=(b,))

    def set_alpha(self, alpha: float) -> None:
        """Set the difficulty coefficient; applies to running episodes at once."""
        self.alpha = float(alpha)
        self.episodes.set_alpha(self.alpha)

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed or 0))

    def _draw(self, which: torch.Tensor) -> None:
        k = int(which.sum())
        if k == 0:
            return
        pick = torch.randint(self.tables.n_pairs, (k,), generator=self.rng)
        state, dest = self.tables.pair_state[pick], self.tables.pair_dest[pick]
        self.episodes.start(which, self.tables, state, dest, self.alpha,
                            self.tables.pair_sp_nodes[pick])
        self._obs[which], self._valid[which] = observe_slots(self.tables, state, dest)

    def _out(self) -> dict[str, torch.Tensor]:
        ep = self.episodes
        return {"observation": self._obs.clone(), "action_mask": self._valid.clone(),
                "sp_nodes": ep.sp_nodes[:, None].clone(), "step_count": ep.steps[:, None].clone(),
                "episode_reward": ep.reward[:, None].clone(),
                "clock_s": ep.clock_s[:, None].clone(), "slot_perm": self._perm()}

    def _perm(self) -> torch.Tensor:
        if not self.shuffle_slots:
            return self._identity.clone()
        return torch.argsort(torch.rand(self._identity.shape, generator=self.rng), dim=-1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        which = torch.ones(self.batch_size, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict:
            which = tensordict["_reset"].reshape(self.batch_size)
        self._draw(which)
        done = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        return TensorDict({**self._out(), "done": done, "terminated": done.clone(),
                           "truncated": done.clone()}, batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].reshape(-1)
        ep = self.episodes
        state, reward, valid = transition(self.tables, ep.state, self._obs, action, self.rewards,
                                          self._valid)
        ep.advance(self._rows, self.tables, action, state, reward, valid)
        self._obs, self._valid = observe_slots(self.tables, state, ep.dest)
        terminated = ep.arrived(self.tables)
        truncated = ep.out_of_steps() & ~terminated
        return TensorDict({**self._out(), "reward": reward[:, None],
                           "terminated": terminated[:, None], "truncated": truncated[:, None],
                           "done": (terminated | truncated)[:, None]},
                          batch_size=self.batch_size)

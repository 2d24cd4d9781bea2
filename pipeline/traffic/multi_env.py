"""The multi-aircraft taxi environment (the study's multi-agent part) in TorchRL's conventions.

``E`` independent airport episodes (batch size ``[E]``), each with ``N``
aircraft (``multi.n_agents``, default 5) that share one policy. Per-aircraft
data lives under the ``"agents"`` group (shape ``[E, N]``), as in TorchRL's
MARL tutorials:

- ``("agents", "observation")`` ``[E, N, n_max]``: the single-aircraft
  observation (:func:`pipeline.rl.env.observe`, ``ctg_ratio_v1``), and
  ``("agents", "action_mask")`` (every slot for a done aircraft),
  ``("agents", "state")`` (global state index: where the aircraft is),
  ``("agents", "step_count")``,
  ``("agents", "episode_reward")``;
- ``("agents", "action")`` ``[E, N]``: a slot per aircraft;
- ``("agents", "reward")`` ``[E, N, 1]``: the paper's Table 1 reward
  (:func:`pipeline.rl.env.transition`), 0 once the aircraft is done;
- ``("agents", "done" | "terminated" | "truncated")`` ``[E, N, 1]``: an
  aircraft terminates on reaching its destination and is truncated after
  ``ceil(alpha * SP_nodes)`` steps. A done aircraft stays where it is (the
  study: "it does not move and remains in this position") and ignores its
  actions;
- root ``done`` / ``terminated`` / ``truncated`` ``[E, 1]``: every aircraft of
  the episode is done; the episode is then reset as a whole (TorchRL only
  uses the root ``_reset`` when one exists).

Each aircraft has its own departure and destination, drawn from the tables'
training pair pool. As in the study the observation does not see the other
aircraft, so training here is the single-aircraft task with N aircraft per
episode; separation is measured by timing the routes
(:mod:`pipeline.traffic.trajectory`, :mod:`pipeline.traffic.separation`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from pipeline.rl.env import Rewards, observe, transition, valid_slots
from pipeline.rl.episode import Episodes
from pipeline.rl.scenarios import TaxiTables

AGENTS = "agents"


def set_agent_specs(env: EnvBase, agents: Composite, n_actions: int) -> None:
    """The multi-agent specs of an env of batch ``[E]`` with ``N`` aircraft (``agents`` is
    the ``[E, N]`` observation group): one categorical action of ``n_actions`` per aircraft,
    a reward and done / terminated / truncated per aircraft, and the root flags."""
    e, n = agents.shape
    env.observation_spec = Composite({AGENTS: agents}, shape=(e,))
    env.action_spec = Composite(
        {AGENTS: Composite(action=Categorical(n_actions, shape=(e, n), dtype=torch.int64),
                           shape=(e, n))}, shape=(e,))
    env.reward_spec = Composite(
        {AGENTS: Composite(reward=Unbounded(shape=(e, n, 1), dtype=torch.float32),
                           shape=(e, n))}, shape=(e,))
    flag = Categorical(2, shape=(e, 1), dtype=torch.bool)
    agent_flag = Categorical(2, shape=(e, n, 1), dtype=torch.bool)
    env.done_spec = Composite(
        done=flag, terminated=flag.clone(), truncated=flag.clone(),
        **{AGENTS: Composite(done=agent_flag, terminated=agent_flag.clone(),
                             truncated=agent_flag.clone(), shape=(e, n))},
        shape=(e,))


class MultiTaxiEnv(EnvBase):
    """N aircraft per episode sharing one policy (see the module doc).

    Parameters
    ----------
    tables
        From :func:`pipeline.rl.scenarios.build_tables`, with a training pair pool.
    n_agents
        Aircraft per episode.
    num_envs
        Independent episodes stepped together (batch size ``[num_envs]``).
    rewards, alpha, seed
        Reward values, difficulty coefficient, seed of the pair draws.
    """

    def __init__(self, tables: TaxiTables, n_agents: int = 5, num_envs: int = 1, *,
                 rewards: Rewards | None = None, alpha: float = 1.0, seed: int = 0):
        super().__init__(batch_size=torch.Size([num_envs]), device="cpu")
        if tables.n_pairs == 0:
            raise ValueError("MultiTaxiEnv needs tables with a training pair pool.")
        if n_agents < 1:
            raise ValueError(f"n_agents={n_agents}: expected at least 1 aircraft.")
        self.tables, self.n_agents = tables, n_agents
        self.rewards = rewards or Rewards()
        self.alpha = float(alpha)
        self.rng = torch.Generator().manual_seed(seed)
        e, n, k = num_envs, n_agents, tables.n_max
        shape = (e, n)
        self.episodes = Episodes.empty(shape)
        self._terminated = torch.zeros(shape, dtype=torch.bool)
        self._truncated = torch.zeros(shape, dtype=torch.bool)
        self._obs = torch.zeros(e, n, k)
        self._make_specs(e, n, k)

    def _make_specs(self, e: int, n: int, k: int) -> None:
        agents = Composite(
            observation=Bounded(-1.0, 1.0, shape=(e, n, k), dtype=torch.float32),
            action_mask=Categorical(2, shape=(e, n, k), dtype=torch.bool),
            state=Unbounded(shape=(e, n, 1), dtype=torch.int64),
            step_count=Unbounded(shape=(e, n, 1), dtype=torch.int64),
            episode_reward=Unbounded(shape=(e, n, 1), dtype=torch.float32),
            clock_s=Unbounded(shape=(e, n, 1), dtype=torch.float64),
            shape=(e, n))
        set_agent_specs(self, agents, k)

    def set_alpha(self, alpha: float) -> None:
        """Set the difficulty coefficient (applies to running episodes)."""
        self.alpha = float(alpha)
        self.episodes.set_alpha(self.alpha)

    def set_pairs(self, states: torch.Tensor, dests: torch.Tensor) -> TensorDictBase:
        """Start every episode on given ``[E, N]`` departure states and destination rows."""
        self._start(torch.ones(self.batch_size, dtype=torch.bool), states, dests)
        return self._reset_out()

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed or 0))

    def _draw(self, which: torch.Tensor) -> None:
        k = int(which.sum())
        if k == 0:
            return
        pick = torch.randint(self.tables.n_pairs, (k, self.n_agents), generator=self.rng)
        self._start(which, self.tables.pair_state[pick], self.tables.pair_dest[pick])

    def _start(self, which: torch.Tensor, states: torch.Tensor, dests: torch.Tensor) -> None:
        self.episodes.start(which, self.tables, states, dests, self.alpha)
        self._terminated[which] = False
        self._truncated[which] = False
        n_max = self.tables.n_max
        obs = observe(self.tables, states.reshape(-1), dests.reshape(-1))
        self._obs[which] = obs.reshape(-1, self.n_agents, n_max)

    def _agents(self, reward: torch.Tensor | None = None) -> TensorDict:
        done = self._terminated | self._truncated
        mask = valid_slots(self._obs)  # a viable slot may observe 0 (obs_power underflow)
        # a done aircraft (or one with no valid slot) ignores its action: let it pick any slot,
        # so a masked distribution never sees an empty mask
        mask = mask | (done | ~mask.any(dim=-1))[..., None]
        fields = {"observation": self._obs.clone(), "action_mask": mask,
                  "state": self.episodes.state[..., None].clone(),
                  "step_count": self.episodes.steps[..., None].clone(),
                  "episode_reward": self.episodes.reward[..., None].clone(),
                  "clock_s": self.episodes.clock_s[..., None].clone(),
                  "done": done[..., None], "terminated": self._terminated[..., None].clone(),
                  "truncated": self._truncated[..., None].clone()}
        if reward is not None:
            fields["reward"] = reward[..., None]
        return TensorDict(fields, batch_size=(*self.batch_size, self.n_agents))

    def _root(self, agents: TensorDict) -> dict[str, torch.Tensor]:
        done = agents["done"].all(dim=1)
        return {"done": done, "terminated": agents["terminated"].all(dim=1),
                "truncated": done & ~agents["terminated"].all(dim=1)}

    def _reset_out(self) -> TensorDictBase:
        agents = self._agents()
        return TensorDict({AGENTS: agents, **self._root(agents)}, batch_size=self.batch_size)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        which = torch.ones(self.batch_size, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict:
            which = tensordict["_reset"].reshape(self.batch_size)
        self._draw(which)
        return self._reset_out()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        ep = self.episodes
        action = tensordict[AGENTS, "action"].reshape(ep.state.shape)
        active = ~(self._terminated | self._truncated)
        rows = torch.nonzero(active.reshape(-1))[:, 0]
        obs_flat = self._obs.reshape(-1, self.tables.n_max)
        moves = action.reshape(-1)[rows]
        new, r, valid = transition(self.tables, ep.state.reshape(-1)[rows], obs_flat[rows],
                                   moves, self.rewards)
        ep.advance(rows, self.tables, moves, new, r, valid)
        reward = torch.zeros(active.numel())
        reward[rows] = r
        reward = reward.reshape(active.shape)
        obs_flat = obs_flat.clone()
        obs_flat[rows] = observe(self.tables, new, ep.dest.reshape(-1)[rows])
        self._obs = obs_flat.reshape(self._obs.shape)
        arrived = ep.arrived(self.tables)
        self._terminated |= active & arrived
        self._truncated |= active & ~arrived & ep.out_of_steps()
        agents = self._agents(reward)
        return TensorDict({AGENTS: agents, **self._root(agents)}, batch_size=self.batch_size)

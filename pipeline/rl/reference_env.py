"""A plain single-aircraft taxi env written straight from DESIGN §5 (no tensors).

It is the yardstick of the batched :class:`pipeline.rl.env.TaxiEnv`: the
equivalence test drives both with the same actions and compares every
observation, reward and ending, and ``benchmarks/env.py`` measures the speed-up.
Observation normalisation ``ctg_ratio_v1`` (see :mod:`pipeline.rl.env`).
"""

from __future__ import annotations

import math

from pipeline.cost_model import StateGraph
from pipeline.rl.env import OPTIMAL_TOL, Rewards
from pipeline.router import cost_to_go, route_from_cost_to_go


class ReferenceTaxiEnv:
    """One aircraft, one episode at a time, Python lists and loops."""

    def __init__(self, graph: StateGraph, n_max: int = 5, rewards: Rewards | None = None,
                 obs_power: float = 1.0):
        self.graph = graph
        self.obs_power = obs_power
        self.n_max = n_max
        self.rewards = rewards or Rewards()
        self.slot_state, self.slot_cost = graph.candidates(n_max)
        self.dep_state, self.dep_cost, self.fits = graph.departure_candidates(n_max)
        self.state: int | None = None
        self.node = -1
        self.destination = -1
        self.steps = 0
        self.limit = 0
        self.sp_nodes = 0

    def reset(self, departure: int, destination: int, alpha: float = 1.0) -> list[float]:
        """Start at dense node ``departure`` (no incoming segment) towards ``destination``."""
        self.ctg = cost_to_go(self.graph, destination)
        self.sp_nodes = route_from_cost_to_go(self.graph, self.ctg, departure,
                                              destination=destination).n_nodes
        self.state, self.node, self.destination = None, departure, destination
        self.steps = 0
        self.limit = math.ceil(alpha * self.sp_nodes - 1e-9)
        return self.observation()

    def _slots(self) -> list[tuple[int, float]]:
        if self.state is None:
            states, costs = self.dep_state[self.node], self.dep_cost[self.node]
        else:
            states, costs = self.slot_state[self.state], self.slot_cost[self.state]
        return [(int(s), float(c)) for s, c in zip(states, costs, strict=True)]

    def totals(self) -> list[float]:
        """``q_i = cost_i + ctg(b_i)`` per slot, inf for an invalid slot."""
        totals = []
        for nxt, cost in self._slots():
            ok = nxt >= 0 and math.isfinite(cost) and math.isfinite(self.ctg[nxt])
            totals.append(cost + float(self.ctg[nxt]) if ok else math.inf)
        return totals

    def valid(self) -> list[bool]:
        """A slot is valid when its q is finite (never read from the observation)."""
        return [math.isfinite(t) for t in self.totals()]

    def observation(self) -> list[float]:
        """(ctg(a) / (cost_i + ctg(b_i))) ** power for viable slots, -1 otherwise."""
        totals = self.totals()
        best = min(totals)
        return [(best / t if t > 0 else 1.0) ** self.obs_power if math.isfinite(t) else -1.0
                for t in totals]

    def step(self, action: int) -> tuple[list[float], float, bool, bool]:
        """Take slot ``action``; returns ``(observation, reward, terminated, truncated)``."""
        obs, valid = self.observation(), self.valid()
        viable = [o for o, ok in zip(obs, valid, strict=True) if ok]
        chosen = obs[action]
        if not valid[action]:
            reward = self.rewards.invalid
        elif chosen >= max(viable) - OPTIMAL_TOL:
            reward = self.rewards.optimal
        elif len(viable) >= 2 and chosen <= min(viable) + OPTIMAL_TOL:
            reward = self.rewards.worst
        else:
            reward = self.rewards.viable
        if valid[action]:
            self.state = self._slots()[action][0]
            self.node = int(self.graph.head[self.state])
        self.steps += 1
        terminated = self.node == self.destination
        truncated = not terminated and self.steps >= self.limit
        return self.observation(), reward, terminated, truncated

"""The multi-aircraft env: TorchRL specs, aircraft that stay put, shared-policy rollouts."""

from __future__ import annotations

import torch
from torchrl.envs.utils import check_env_specs

from pipeline.rl.scenarios import build_tables
from pipeline.traffic.multi_env import MultiTaxiEnv
from tests.pipeline.traffic.layouts import grid


def tables():
    g = grid()
    return build_tables([("GRID", g)], 5, destinations_per_airport=16,
                        departures_per_destination=8, seed=0)


def oracle(td):
    obs = td["agents", "observation"]
    td["agents", "action"] = obs.argmax(dim=-1)
    return td


def test_specs_pass_check_env_specs():
    env = MultiTaxiEnv(tables(), n_agents=5, num_envs=3, seed=1)
    check_env_specs(env)
    td = env.reset()
    assert td["agents", "observation"].shape == (3, 5, 5)
    assert td["done"].shape == (3, 1)
    assert td["agents", "done"].shape == (3, 5, 1)


def test_arrived_aircraft_stay_put_until_all_are_done():
    env = MultiTaxiEnv(tables(), n_agents=5, num_envs=2, seed=3)
    td = env.reset()
    seen_partial = False
    for _ in range(40):
        before = td["agents", "state"].clone()
        was_done = td["agents", "done"].clone()
        td = env.step(oracle(td))["next"]
        still = td["agents", "state"] == before
        assert still[was_done].all()  # a done aircraft never moves
        assert (td["agents", "reward"][was_done] == 0).all()
        done = td["agents", "done"][..., 0]
        assert td["agents", "action_mask"][done].all()  # never an empty mask to sample from
        partial = td["agents", "done"].any(dim=1) & ~td["agents", "done"].all(dim=1)
        seen_partial |= bool(partial.any())
        if td["done"].all():
            break
    assert seen_partial
    assert td["done"].all() and td["terminated"].all()  # the oracle reaches every destination
    per_agent = td["agents", "episode_reward"][..., 0]
    steps = td["agents", "step_count"][..., 0].float()
    assert torch.allclose(per_agent, -0.5 * steps)  # every move optimal


def test_rollout_with_auto_reset_runs_episodes_back_to_back():
    env = MultiTaxiEnv(tables(), n_agents=3, num_envs=2, seed=0)
    data = env.rollout(60, oracle, break_when_any_done=False)
    assert data["next", "agents", "reward"].shape == (2, 60, 3, 1)
    assert int(data["next", "done"].sum()) >= 2

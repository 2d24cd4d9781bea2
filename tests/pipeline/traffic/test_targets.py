"""Target times at the destination (issue 11, item 4): draws, observation, reward, training.

The expected target of an aircraft is computed here from the router's free-flow time
(``free_flow_s`` on a ``TimeModel``), not from the env's own table, and the penalty
from the arrival the trajectories record.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import (
    Config,
    SimulateConfig,
    TargetTimeConfig,
    TrafficConfig,
    TrafficStage,
    load_config,
)
from pipeline.errors import ConfigError
from pipeline.traffic.experiment import Traffic
from pipeline.traffic.operations import ARRIVAL, DEPARTURE
from pipeline.traffic.targets import draw_slack, target_figures
from pipeline.traffic.traffic_env import N_OWN, N_SLOT, Pool, TrafficEnv, World, obs_size
from pipeline.traffic.traffic_train import (
    TrafficActor,
    TrafficCritic,
    draw_pools,
    env_config,
    fly,
    make_pools,
    split_obs,
    traffic_destinations,
    traffic_loop,
    traffic_networks,
    traffic_signature,
)
from pipeline.traffic.zone_search import TimeModel, free_flow_s
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic.layouts import grid
from tests.pipeline.traffic.test_traffic_env import LINE_NODES, LINE_SEGMENTS, Best, _graph

SIM = SimulateConfig()
N_MAX = 5
N_OWN_T = N_OWN + 2
SLACK = 200.0


def _cfg(enabled: bool = True, **target) -> TrafficConfig:
    spec = {"enabled": enabled, "roles": "all", "slack_s": (SLACK, SLACK), **target}
    return TrafficConfig(target=TargetTimeConfig(**spec))


class GateHold(torch.nn.Module):
    """Go on the best slot; with ``wait``, hold where allowed while the spare time is
    over ``-late_s`` (0: until it is on time)."""

    def __init__(self, wait: bool, late_s: float = 0.0):
        super().__init__()
        self.wait, self.late_s = wait, late_s

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        slots, own = split_obs(obs, N_MAX, N_OWN_T)
        best = slots[..., 0].argmax(-1)
        out = torch.full((*obs.shape[:-1], 2 * N_MAX + 1), -10.0)
        out.scatter_(-1, (2 * best)[..., None], 0.0)
        spare = own[..., -1] * 600.0
        hold = self.wait & (own[..., 2] > 0.5) & (own[..., N_OWN] > 0.5) & (spare > -self.late_s)
        out[..., 2 * N_MAX] = torch.where(hold, 5.0, -20.0)
        return out


def _line_flight(cfg: TrafficConfig, actor: torch.nn.Module, role=None):
    graph = _graph(LINE_NODES, LINE_SEGMENTS)
    o, d = (int(np.flatnonzero(graph.net.node_ids == k)[0]) for k in (1, 3))
    traffic = Traffic(np.array([[o]]), np.array([[d]]), np.array([[10.0]]),
                      None if role is None else np.array([[role]], np.int8), None, (), ())
    zones = ConflictZones.build(graph, SIM.separation_m)
    world = World.build("LINE", graph, zones, traffic.destination.ravel(), (), SIM, N_MAX)
    pool = Pool.of(traffic, graph.net.n_segments, 0.0, 0.0, 0, target=cfg.target)
    trajs, env, _ = fly(actor, world, pool, cfg, np.array([0]))
    free = float(free_flow_s(TimeModel(graph, SIM), [o], [d])[0])
    return trajs[0], env, free


def test_slack_is_paired_by_sample_and_aircraft_and_follows_roles() -> None:
    cfg = TargetTimeConfig(enabled=True, slack_s=(30.0, 90.0), seed=3)
    role = np.array([[DEPARTURE, ARRIVAL, DEPARTURE], [ARRIVAL, DEPARTURE, DEPARTURE]])
    whole = draw_slack(cfg, [4, 5], role, 3)
    part = draw_slack(cfg, [5], role[1:], 3)
    np.testing.assert_array_equal(whole[1], part[0])
    assert np.isnan(whole[role == ARRIVAL]).all()
    dep = whole[role == DEPARTURE]
    assert ((dep >= 30.0) & (dep <= 90.0)).all() and len(set(dep.tolist())) == len(dep)
    every = draw_slack(cfg.model_copy(update={"roles": "all"}), [4, 5], role, 3)
    np.testing.assert_array_equal(every[role == DEPARTURE], dep)
    assert np.isfinite(every).all()
    assert np.isnan(draw_slack(cfg.model_copy(update={"enabled": False}), [4], None, 3)).all()
    other = draw_slack(cfg.model_copy(update={"seed": 4}), [4, 5], role, 3)
    assert not np.array_equal(np.nan_to_num(other), np.nan_to_num(whole))


def test_a_slack_range_upside_down_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="slack_s"):
        load_config(None, ["traffic.target.slack_s=[300, 100]"])


def test_figures_count_early_late_and_missing() -> None:
    f = target_figures(np.array([0.0, 100.0, 300.0, np.nan]),
                       np.array([100.0, 130.0, 100.0, 100.0]), 60.0)
    assert f["targets"] == 4.0
    assert f["early_share"] == pytest.approx(0.25)       # 100 s early
    assert f["within_share"] == pytest.approx(0.25)      # 30 s early
    assert f["late_share"] == pytest.approx(0.5)         # 200 s late, never arrived
    assert f["abs_dev_mean_s"] == pytest.approx((100 + 30 + 200) / 3)


EARLY = 2.0 * (SLACK - 60.0) / 60.0   # the target penalty of leaving at once when ready


def test_the_target_is_seen_and_leaving_at_once_is_the_reference() -> None:
    cfg = _cfg()
    go, env_go, free = _line_flight(cfg, GateHold(wait=False))
    target = 10.0 + free + SLACK
    assert float(env_go.target[0, 0]) == pytest.approx(target, abs=1e-6)
    assert env_go._obs.shape[-1] == obs_size(N_MAX, target=True) == N_SLOT * N_MAX + N_OWN_T
    arrival = float(go.arrival_s[0])
    assert arrival == pytest.approx(10.0 + free, abs=1e-6)          # it went at once
    # the penalty is paid as it grows from leaving at once when ready: going at once, the
    # return is that of the same flight without a target
    plain, env_plain, _ = _line_flight(_cfg(enabled=False), _blind())
    assert float(plain.arrival_s[0]) == pytest.approx(arrival, abs=1e-6)
    assert float(env_go.episode_reward[0, 0]) == pytest.approx(
        float(env_plain.episode_reward[0, 0]), abs=1e-4)


def test_holding_at_the_gate_meets_the_target_at_no_cost() -> None:
    cfg = _cfg()
    held, env_held, free = _line_flight(cfg, GateHold(wait=True))
    target = 10.0 + free + SLACK
    arrival = float(held.arrival_s[0])
    assert abs(arrival - target) <= cfg.hold_s + 1e-6                 # holds of 5 s
    assert held.wait_s[held.first_leg[0]] == pytest.approx(arrival - 10.0 - free, abs=1e-6)
    # the gate hold is not charged, and it removes the early arrival's penalty
    _, env_plain, _ = _line_flight(_cfg(enabled=False), _blind())
    assert float(env_held.episode_reward[0, 0]) == pytest.approx(
        float(env_plain.episode_reward[0, 0]) + EARLY, abs=1e-4)
    # an aircraft without a target (roles: departures, no roles here) is charged and
    # has no target to see: the flag and the spare time are 0
    _, env_none, _ = _line_flight(_cfg(roles="departures"), GateHold(wait=True))
    assert bool(torch.isnan(env_none.target).all())
    assert float(env_none.episode_reward[0, 0]) == pytest.approx(
        float(env_plain.episode_reward[0, 0]), abs=1e-4)


def test_holding_at_the_gate_past_the_on_time_off_block_is_delay() -> None:
    # held 100 s longer than on time: charged those 100 s, and late by them
    cfg = _cfg()
    late, env_late, free = _line_flight(cfg, GateHold(wait=True, late_s=100.0))
    arrival = float(late.arrival_s[0])
    over = arrival - (10.0 + free + SLACK)
    assert 100.0 - 1e-6 <= over <= 100.0 + cfg.hold_s + 1e-6
    _, env_plain, _ = _line_flight(_cfg(enabled=False), _blind())
    expected = float(env_plain.episode_reward[0, 0]) + EARLY - over / 60.0 \
        - 2.0 * (over - 60.0) / 60.0
    assert float(env_late.episode_reward[0, 0]) == pytest.approx(expected, abs=1e-4)


def _blind() -> torch.nn.Module:
    """The blind policy, going on the best slot (observations without target features)."""
    return TrafficActor(Best(), N_MAX, 16)


def test_a_departure_has_a_target_and_an_arrival_does_not() -> None:
    cfg = _cfg(roles="departures")
    _, env_dep, free = _line_flight(cfg, GateHold(wait=True), role=DEPARTURE)
    assert float(env_dep.target[0, 0]) == pytest.approx(10.0 + free + SLACK, abs=1e-6)
    _, env_arr, _ = _line_flight(cfg, GateHold(wait=True), role=ARRIVAL)
    assert bool(torch.isnan(env_arr.target).all())


def test_a_target_policy_trains_records_its_target_and_flies_with_it() -> None:
    cfg = Config()
    target = TargetTimeConfig(enabled=True, roles="all", slack_s=(0.0, 120.0))
    cfg = cfg.model_copy(update={
        "simulate": cfg.simulate.model_copy(update={"pairs": "random"}),
        "traffic": cfg.traffic.model_copy(update={
            "n_agents": 4, "num_envs": 4, "pool_samples": 8, "critic": "mappo",
            "target": target, "stages": [TrafficStage(frames=2_000, per_hour=120.0)]}),
        "collector": cfg.collector.model_copy(update={"frames_per_batch": 512}),
        "loss": cfg.loss.model_copy(update={"mini_batch_size": 256, "ppo_epochs": 1})})
    graph = grid(3, 200.0)
    zones = ConflictZones.build(graph, SIM.separation_m)
    pools = draw_pools(graph, cfg, 0)
    world = World.build("GRID", graph, zones, traffic_destinations(pools), (), cfg.simulate,
                        N_MAX)
    base = {"action": {"n": N_MAX}, "model": {"kind": "candidate_scorer"}}
    sig = traffic_signature(base, cfg.traffic, cfg.simulate, 16)
    assert sig["traffic"]["n_obs"] == obs_size(N_MAX, True)
    assert env_config(sig["traffic"]).target == target
    plain = traffic_signature(base, cfg.traffic.model_copy(update={
        "target": TargetTimeConfig()}), cfg.simulate, 16)
    assert "target" not in plain["traffic"]          # old signatures stay as they were
    actor = TrafficActor(Best(), N_MAX, 16, N_OWN_T)
    critic = TrafficCritic(N_MAX, 16, central=True, n_own=N_OWN_T)
    eval_pool = Pool.of(pools[0], graph.net.n_segments, 0.0, 0.0, 1, target=target)
    rows = traffic_loop(cfg, world, make_pools(world, pools, cfg, 0), actor, critic, eval_pool)
    assert len(rows) >= 2 and all(np.isfinite(r["loss/critic"]) for r in rows)
    trajs, env, _ = fly(actor, world, eval_pool, cfg.traffic, np.arange(8))
    assert np.isfinite(env.target.numpy()).all()
    assert all(t.n_aircraft == 4 for t in trajs)
    # a pool without the target draws is refused, not flown blind to its targets
    with pytest.raises(ValueError, match="target"):
        TrafficEnv(world, [Pool.of(pools[0], graph.net.n_segments, 0.0, 0.0, 1)], cfg.traffic, 1)
    nets = traffic_networks({**base, "traffic": sig["traffic"]} | {"model": {
        "kind": "candidate_scorer", "hidden": 16}})
    assert nets[0].n_own == N_OWN_T and nets[1].n_own == N_OWN_T


def test_a_hold_while_early_earns_at_once_and_a_slow_move_while_late_costs_at_once() -> None:
    from pipeline.traffic.traffic_env import AGENTS

    graph = _graph(LINE_NODES, LINE_SEGMENTS)
    o, d = (int(np.flatnonzero(graph.net.node_ids == k)[0]) for k in (1, 3))
    cfg = _cfg()
    zones = ConflictZones.build(graph, SIM.separation_m)

    def first_step(action: int, slack: float, tolerance: float = 60.0) -> float:
        traffic = Traffic(np.array([[o]]), np.array([[d]]), np.array([[10.0]]), None, None,
                          (), ())
        world = World.build("LINE", graph, zones, traffic.destination.ravel(), (), SIM, N_MAX)
        c = cfg.model_copy(update={"target": cfg.target.model_copy(update={
            "slack_s": (slack, slack), "tolerance_s": tolerance})})
        env = TrafficEnv(world, [Pool.of(traffic, graph.net.n_segments, 0.0, 0.0, 0,
                                         target=c.target)], c, 1)
        env.start_samples(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.long))
        td = env._out(None)
        mask = td[AGENTS, "action_mask"][0, 0]
        assert bool(mask[action])
        td = env.step(td.set((AGENTS, "action"), torch.full((1, 1), action)))["next"]
        return float(td[AGENTS, "reward"][0, 0, 0])

    hold, slow = 2 * N_MAX, 1            # slot 0, slow: the only way on from the gate
    assert first_step(hold, SLACK) == pytest.approx(2.0 * cfg.hold_s / 60.0, abs=1e-5)
    # with no slack nor tolerance it is late as soon as it holds: charged its time (1 per
    # minute) and the lateness it adds (2 per minute)
    assert first_step(hold, 0.0, 0.0) == pytest.approx(-3.0 * cfg.hold_s / 60.0, abs=1e-5)
    # a slow first leg costs more with the target than without (by its extra lateness)
    with_target = first_step(slow, 0.0, 0.0) - first_step(0, 0.0, 0.0)
    tolerant = first_step(slow, 0.0, 1e4) - first_step(0, 0.0, 1e4)
    assert with_target < tolerant - 0.1

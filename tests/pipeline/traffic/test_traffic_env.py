"""The traffic-aware env (pipeline/traffic/traffic_env.py) on hand-made graphs.

Judged from outside: the flown legs go through ``build_trajectories`` and the
exact detector (``detect_encounters``), and the runway mask is read from the
env's ``action_mask`` against a landing window set by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import Config, SimulateConfig, TrafficConfig, TrafficStage
from pipeline.cost_model import StateGraph
from pipeline.network import Network
from pipeline.rl.slots import departure_ok
from pipeline.traffic.experiment import Traffic
from pipeline.traffic.operations import ARRIVAL, NONE
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.traffic_env import AGENTS, Pool, TrafficEnv, World
from pipeline.traffic.traffic_train import (
    TrafficActor,
    TrafficCritic,
    draw_pools,
    fly,
    make_pools,
    split_obs,
    traffic_destinations,
    traffic_loop,
)
from pipeline.traffic.zone_search import TimeModel, free_flow_s
from pipeline.traffic.zones import ConflictZones, waiting_allowed
from tests.graphs import make_frames
from tests.pipeline.traffic.layouts import grid

SIM = SimulateConfig()
CFG = TrafficConfig()
N_MAX = 5


class Best(torch.nn.Module):
    """A base scorer that prefers the optimal slot (the cost-to-go ratio, sharpened)."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs * 10.0


class Rule(torch.nn.Module):
    """Go on the best slot; hold where allowed while going would come within separation."""

    def __init__(self, react: bool):
        super().__init__()
        self.react = react

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        slots, own = split_obs(obs, N_MAX)
        best = slots[..., 0].argmax(-1)
        far = slots[..., 2].gather(-1, best[..., None])[..., 0]      # approach if it goes
        out = torch.full((*obs.shape[:-1], 2 * N_MAX + 1), -10.0)
        out.scatter_(-1, (2 * best)[..., None], 0.0)
        hold = self.react & (own[..., 2] > 0.5) & (far < 0.5)
        out[..., 2 * N_MAX] = torch.where(hold, 5.0, -20.0)
        return out


def _graph(nodes: dict, segments: list, runway: tuple[int, ...] = (), ref: str = "09/27"
           ) -> StateGraph:
    node_frame, seg_frame = make_frames(nodes, segments)
    for k in runway:
        seg_frame.loc[k, "aeroway"] = "runway"
        seg_frame.loc[k, "ref"] = ref
    return StateGraph.build(Network.from_frames(node_frame, seg_frame))


def _dense(graph: StateGraph, node_id: int) -> int:
    return int(np.flatnonzero(graph.net.node_ids == node_id)[0])


def _traffic(graph: StateGraph, pairs: list[tuple[int, int, float]], role=None, runway=None,
             refs: tuple[str, ...] = ()) -> Traffic:
    o = np.array([[_dense(graph, a) for a, _, _ in pairs]])
    d = np.array([[_dense(graph, b) for _, b, _ in pairs]])
    t = np.array([[s for _, _, s in pairs]], float)
    return Traffic(o, d, t, None if role is None else np.array([role], np.int8),
                   None if runway is None else np.array([runway], np.int64), refs, refs)


def _fly(graph: StateGraph, traffic: Traffic, actor: torch.nn.Module):
    zones = ConflictZones.build(graph, SIM.separation_m)
    world = World.build("HAND", graph, zones, traffic.destination.ravel(), traffic.refs, SIM,
                        N_MAX)
    pool = Pool.of(traffic, graph.net.n_segments, 0.0, 0.0, 0)
    trajs, env, _ = fly(actor, world, pool, CFG, np.array([0]))
    return zones, trajs[0], env


def test_env_clock_is_the_trajectories_clock() -> None:
    # one aircraft across the grid: the env's arrival is the trajectories' and free flow's
    graph = grid(4, 200.0)
    traffic = _traffic(graph, [(1, 16, 10.0)])
    _, traj, env = _fly(graph, traffic, TrafficActor(Best(), N_MAX, 16))
    free = free_flow_s(TimeModel(graph, SIM), traffic.origin[0], traffic.destination[0])
    assert bool(env.terminated.all())
    assert traj.arrival_s[0] == pytest.approx(float(env.arrived_at[0, 0]), abs=1e-6)
    assert traj.arrival_s[0] - 10.0 == pytest.approx(free[0], abs=1e-6)
    assert traj.delay_s[0] == pytest.approx(0.0, abs=1e-9)


# A single 900 m taxiway A - M - B (M a plain node, clear of everything else).
LINE_NODES = {1: (0.0, 0.0), 2: (0.0, 450.0), 3: (0.0, 900.0)}
LINE_SEGMENTS = [(1, 2), (2, 3)]


def test_head_on_on_a_single_taxiway_resolves_by_a_hold_at_the_gate() -> None:
    graph = _graph(LINE_NODES, LINE_SEGMENTS)
    # A -> B leaves at 0; B -> A is ready at 20 s, while the first is still on the taxiway
    traffic = _traffic(graph, [(1, 3, 0.0), (3, 1, 20.0)])
    zones, blind, _ = _fly(graph, traffic, Rule(react=False))
    found = detect_encounters(zones, blind)
    assert len(found) >= 1 and set(found["kind"]) & {"head_on", "at_node"}
    zones, held, env = _fly(graph, traffic, Rule(react=True))
    assert len(detect_encounters(zones, held)) == 0
    assert bool(env.terminated.all())
    # the second one waited at its gate (the first leg's wait) until the first had arrived
    first = held.first_leg[1]
    assert held.wait_s[first] > 0
    assert held.t_enter[first] >= held.arrival_s[0] - 1e-6


def test_a_crossing_without_a_node_is_a_loss_the_env_sees() -> None:
    # two taxiways crossing at (0, 0) without a shared node; the second leaves its gate
    # 10 s after the first, 150 m closer: both reach (0, 0) together
    nodes = {1: (-600.0, 0.0), 2: (600.0, 0.0), 3: (0.0, -450.0), 4: (0.0, 600.0)}
    graph = _graph(nodes, [(1, 2), (3, 4)])
    speed = 1200.0 / free_flow_s(TimeModel(graph, SIM), [0], [1])[0]
    traffic = _traffic(graph, [(1, 2, 0.0), (3, 4, 150.0 / speed)])
    zones, blind, env = _fly(graph, traffic, Rule(react=False))
    found = detect_encounters(zones, blind)
    assert list(found["kind"]) == ["crossing"]
    assert env.encounters[0].tolist() == [1, 1]
    zones, held, env = _fly(graph, traffic, Rule(react=True))
    assert len(detect_encounters(zones, held)) == 0
    assert env.encounters[0].tolist() == [0, 0]


def test_a_runway_crossing_is_masked_while_the_runway_is_occupied() -> None:
    # runway W(-1500, 0) - X(0, 0) - E(1500, 0); a taxiway S(0, -400) - X - N(0, 400) crosses it
    nodes = {1: (-1500.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0), 4: (0.0, -400.0),
             5: (0.0, 400.0)}
    graph = _graph(nodes, [(1, 2), (2, 3), (4, 2), (2, 5)], runway=(0, 1))
    assert waiting_allowed(ConflictZones.build(graph, SIM.separation_m))[_dense(graph, 4)]
    # aircraft 0 crosses S -> N from 100 s; aircraft 1 lands and leaves the runway at E at 200 s
    traffic = _traffic(graph, [(4, 5, 100.0), (3, 1, 200.0)], role=[NONE, ARRIVAL],
                       runway=[0, 0], refs=("09/27",))
    zones = ConflictZones.build(graph, SIM.separation_m)
    world = World.build("HAND", graph, zones, traffic.destination.ravel(), traffic.refs, SIM,
                        N_MAX)
    env = TrafficEnv(world, [Pool.of(traffic, graph.net.n_segments, 0.0, 0.0, 0)], CFG, 1,
                     record=True)
    env.start_samples(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    td = env._out(None)
    masks = []
    while not bool(td[AGENTS, "deciding"][0, 0, 0]):
        td = env.step(td.set((AGENTS, "action"), torch.full((1, 2), 2 * N_MAX)))["next"]
    while bool(td[AGENTS, "deciding"][0, 0, 0]):
        mask = td[AGENTS, "action_mask"][0, 0]
        masks.append((float(env.clock[0]), bool(mask[:2 * N_MAX].any()), bool(mask[-1])))
        action = torch.tensor([[2 * N_MAX if not mask[:2 * N_MAX].any()
                                else int(torch.nonzero(mask[:2 * N_MAX])[0, 0]), 2 * N_MAX]])
        td = env.step(td.set((AGENTS, "action"), action))["next"]
    # at 100 s the landing window [200 - 110, 200] is on: only holding; the move is allowed
    # once the window has ended, and the crossing starts then
    window = SIM.final_approach_s + SIM.landing_s
    assert 200.0 - window < 100.0
    assert masks[0][0] == pytest.approx(100.0) and masks[0][1:] == (False, True)
    assert all(not move for t, move, _ in masks if t < 200.0 - 1e-6)
    assert masks[-1][1] and masks[-1][0] >= 200.0 - 1e-6
    assert len(masks) > 1
    flown = env.trajectories(0, 0)
    assert flown.t_enter[flown.first_leg[0]] >= 200.0 - 1e-6


@pytest.mark.long
def test_a_small_traffic_policy_beats_the_blind_one_on_a_grid() -> None:
    # PPO on a 4 x 4 grid (random pairs, 6 aircraft per episode at 120 / h): fewer
    # encounters by the exact detector than the blind policy on held-out samples
    cfg = Config()
    cfg = cfg.model_copy(update={
        "simulate": cfg.simulate.model_copy(update={"pairs": "random"}),
        "traffic": cfg.traffic.model_copy(update={
            "n_agents": 6, "num_envs": 16, "pool_samples": 64,
            "stages": [TrafficStage(frames=60_000, per_hour=120.0)]}),
        "collector": cfg.collector.model_copy(update={"frames_per_batch": 4096}),
        "loss": cfg.loss.model_copy(update={"gamma": 0.99, "mini_batch_size": 1024}),
        "optim": cfg.optim.model_copy(update={"lr_actor": 0.003})})
    graph = grid(4, 200.0)
    assert departure_ok(graph).all()
    zones = ConflictZones.build(graph, SIM.separation_m)
    pools = draw_pools(graph, cfg, 0)
    held = draw_pools(graph, cfg, 99)[-1]
    world = World.build("GRID", graph, zones, traffic_destinations([*pools, held]), (),
                        cfg.simulate, N_MAX)
    evaluation = Pool.of(held, graph.net.n_segments, 0.0, 0.0, 1)

    def encounters(actor: torch.nn.Module) -> float:
        trajs, _, _ = fly(actor, world, evaluation, cfg.traffic, np.arange(held.n_samples))
        return sum(len(detect_encounters(zones, t)) for t in trajs) / held.n_samples

    blind = encounters(TrafficActor(Best(), N_MAX, 16))
    actor = TrafficActor(Best(), N_MAX, 16)
    rows = traffic_loop(cfg, world, make_pools(world, pools, cfg, 0), actor,
                        TrafficCritic(N_MAX, 16), evaluation)
    assert rows[-1]["eval/reached_share"] == 1.0
    assert blind > 0.5
    assert encounters(actor) < 0.8 * blind


@pytest.mark.parametrize("critic, shield", [("ippo", "off"), ("mappo", "off"),
                                            ("ippo", "chain")])
def test_ppo_runs_with_either_critic(critic: str, shield: str) -> None:
    # a few PPO batches on the grid: rows with the PPO losses, and the centralised critic
    # reads the episode's features (global_obs) through the same per-aircraft layout;
    # shielded, the episodes run through the claims and keep separation
    cfg = Config()
    cfg = cfg.model_copy(update={
        "simulate": cfg.simulate.model_copy(update={"pairs": "random"}),
        "traffic": cfg.traffic.model_copy(update={
            "n_agents": 4, "num_envs": 4, "pool_samples": 8, "critic": critic,
            "shield": shield,
            "stages": [TrafficStage(frames=2_000, per_hour=120.0)]}),
        "collector": cfg.collector.model_copy(update={"frames_per_batch": 512}),
        "loss": cfg.loss.model_copy(update={"mini_batch_size": 256, "ppo_epochs": 1})})
    graph = grid(3, 200.0)
    zones = ConflictZones.build(graph, SIM.separation_m)
    pools = draw_pools(graph, cfg, 0)
    world = World.build("GRID", graph, zones, traffic_destinations(pools), (), cfg.simulate, N_MAX)
    critic_net = TrafficCritic(N_MAX, 16, central=critic == "mappo")
    before = [p.detach().clone() for p in critic_net.parameters()]
    rows = traffic_loop(cfg, world, make_pools(world, pools, cfg, 0),
                        TrafficActor(Best(), N_MAX, 16), critic_net,
                        Pool.of(pools[0], graph.net.n_segments, 0.0, 0.0, 1))
    assert len(rows) >= 2
    assert all("loss/critic" in r and np.isfinite(r["loss/critic"]) for r in rows)
    assert any(not torch.equal(a, b) for a, b in zip(before, critic_net.parameters(),
                                                       strict=True))
    if shield != "off":
        assert rows[-1]["eval/encounters_per_100"] == 0.0

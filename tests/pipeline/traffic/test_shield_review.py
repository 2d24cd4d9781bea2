"""Adversarial review of the traffic env's shield (``traffic.shield``): ways "any policy
keeps 60 m" can break.

Every flight is judged from outside, by the exact detector and by the brute-force
sampled checker (sampled_separation.py), runway use by the sampled runway checker.
The holes the review found are fixed and their demonstrations are regression tests
(truncation inside a leg, an arrival held at its runway exit; turn delays are
refused): the final assertion is the safety claim, and a scenario that is not what
it says raises :class:`ScenarioError` instead. The other tests are adversarial
flights that found no hole and stay as coverage: random policies on a grid with
waiting points (cycles removed), decisions at the same instant, episodes restarted
on the same sample under other noise.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import NoiseConfig, SimulateConfig, TrafficConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import UsageError
from pipeline.rl.policy import one_thread
from pipeline.rl.slots import candidates_needed
from pipeline.router import RouteTable
from pipeline.traffic.experiment import Traffic, draw_traffic
from pipeline.traffic.operations import ARRIVAL, DEPARTURE, NONE
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.traffic_env import AGENTS, Pool, TrafficEnv, World
from pipeline.traffic.traffic_train import TrafficActor, fly
from pipeline.traffic.trajectory import Trajectories
from pipeline.traffic.zone_search import TimeModel, free_flow_s
from pipeline.traffic.zones import ConflictZones, waiting_allowed
from tests.pipeline.traffic.layouts import cross
from tests.pipeline.traffic.sampled_runways import runway_violations
from tests.pipeline.traffic.sampled_separation import sampled_encounters
from tests.pipeline.traffic.test_reactive import bad_waits
from tests.pipeline.traffic.test_traffic_env import (
    N_MAX,
    SIM,
    Best,
    Rule,
    _dense,
    _graph,
    _traffic,
)

PROJECTION_M = 0.02  # the sampled checker's projection error over a few km


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():  # the env's tensors are small (as fly flies them)
        yield


class ScenarioError(RuntimeError):
    """The hand-made scenario is not the one the test describes."""


def _require(condition: bool, what: str) -> None:
    if not condition:
        raise ScenarioError(what)


class Uniform(torch.nn.Module):
    """A random policy: every allowed action alike (sampled)."""

    def __init__(self, n_max: int = N_MAX):
        super().__init__()
        self.n_max = n_max

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros((*obs.shape[:-1], 2 * self.n_max + 1))


def _fly(graph: StateGraph, traffic: Traffic, actor: torch.nn.Module, cfg: TrafficConfig,
         sim: SimulateConfig = SIM, noise: NoiseConfig | None = None, greedy: bool = True,
         n_max: int = N_MAX) -> tuple[ConflictZones, list[Trajectories], TrafficEnv]:
    zones = ConflictZones.build(graph, sim.separation_m)
    world = World.build("REVIEW", graph, zones, traffic.destination.ravel(), traffic.refs, sim,
                        n_max)
    noise = noise or NoiseConfig(start_delay_mean_s=0.0, speed_deviation=0.0)
    pool = Pool.of(traffic, graph.net.n_segments, noise.start_delay_mean_s,
                   noise.speed_deviation, noise.seed)
    trajs, env, _ = fly(actor, world, pool, cfg, np.arange(traffic.n_samples), greedy=greedy)
    return zones, trajs, env


def _losses(graph: StateGraph, zones: ConflictZones, traj: Trajectories,
            sim: SimulateConfig = SIM) -> tuple[int, int]:
    """Encounters under separation: (exact detector, sampled checker)."""
    exact = detect_encounters(zones, traj)
    found = sampled_encounters(traj.legs_frame(graph), graph.net.segments, sim.separation_m,
                               dt=0.1)
    sampled = found[found["min_distance_m"] < sim.separation_m - PROJECTION_M]
    return len(exact), len(sampled)


def _runway_bad(graph: StateGraph, zones: ConflictZones, traffic: Traffic, s: int,
                traj: Trajectories, sim: SimulateConfig = SIM):
    """The sampled runway checker's ticks (an arrival lands when its trajectory starts)."""
    ops = traffic.ops(zones, s, sim)
    _require(ops is not None, "runway traffic")
    return runway_violations(traj.legs_frame(graph), graph.net.segments, ops.role,
                             [ops.ref_of(i) for i in range(traffic.n_aircraft)],
                             traj.start_s.copy(), takeoff_s=sim.takeoff_s,
                             landing_s=sim.landing_s, final_approach_s=sim.final_approach_s)


# ----------------------------------------------------------------------------- holes

def test_a_truncation_mid_leg_frees_the_claims_of_a_leg_the_trajectory_still_drives() -> None:
    # a 900 m taxiway 1 - M(2) - P(4) - 3, P 70 m north of M: A drives 1 -> 3 (one chain)
    # from 0 s and is truncated 20 s after it was ready, 2/3 along its first 450 m leg; B is
    # ready at P at 21 s for P -> M, finds the claims free and meets the rest of A's
    # recorded leg head-on at M
    nodes = {1: (0.0, 0.0), 2: (0.0, 450.0), 3: (0.0, 900.0), 4: (0.0, 520.0)}
    graph = _graph(nodes, [(1, 2), (2, 4), (4, 3)])
    traffic = _traffic(graph, [(1, 3, 0.0), (4, 2, 21.0)])
    zones, trajs, env = _fly(graph, traffic, Rule(react=False),
                             TrafficConfig(shield="chain", max_taxi_s=20.0))
    first_leg_s = free_flow_s(TimeModel(graph, SIM), [_dense(graph, 1)], [_dense(graph, 2)])[0]
    _require(bool(env.truncated[0, 0]) and first_leg_s > 21.0,
             "A is truncated inside its first leg, which ends after B is ready")
    _require(bool(env.terminated[0, 1]), "B arrives (it is not truncated)")
    assert _losses(graph, zones, trajs[0]) == (0, 0)


def test_at_lfpo_a_departure_truncated_on_its_last_leg_keeps_its_runway(lfpo_graph) -> None:
    graph = lfpo_graph
    sim = SimulateConfig(pairs="operational", horizon_s=900.0)
    traffic = draw_traffic(RouteTable(graph), 20, 3, sim, seed=12)
    noise = NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.1, seed=2)
    n_max = int(candidates_needed(graph).max(initial=1))
    torch.manual_seed(2)
    # a short traffic.max_taxi_s: the random policy's departures are cut, some as they line up
    zones, trajs, env = _fly(graph, traffic, Uniform(n_max),
                             TrafficConfig(shield="chain", max_taxi_s=420.0), sim, noise,
                             greedy=False, n_max=n_max)
    lined_up = 0
    for s, traj in enumerate(trajs):
        dest = traffic.destination[s]
        departures = np.flatnonzero(traffic.role[s] == DEPARTURE)
        cut = [int(i) for i in departures if env.truncated[s, i]]
        lined_up += sum(int(traj.destination[i] == dest[i]) for i in cut)
        _require(_losses(graph, zones, traj, sim) == (0, 0), "60 m separation itself holds")
        bad = _runway_bad(graph, zones, traffic, s, traj, sim)
        # a departure truncated elsewhere never lined up: the checker would take the end of
        # its last leg for a take-off (the checker's blind spot, not the shield's)
        never = [i for i in cut if traj.destination[i] != dest[i]]
        bad = bad[~bad["user"].isin(never)]
        assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])
    _require(lined_up > 0, "a departure is truncated on the leg that lines it up")


def test_at_lfpo_random_policies_truncated_mid_leg_keep_separation(lfpo_graph) -> None:
    graph = lfpo_graph
    sim = SimulateConfig(pairs="operational", horizon_s=600.0)
    traffic = draw_traffic(RouteTable(graph), 20, 1, sim, seed=45)
    noise = NoiseConfig(start_delay_mean_s=30.0, speed_deviation=0.15, seed=5)
    n_max = int(candidates_needed(graph).max(initial=1))
    torch.manual_seed(5)
    zones, trajs, env = _fly(graph, traffic, Uniform(n_max), TrafficConfig(shield="stretch"),
                             sim, noise, greedy=False, n_max=n_max)
    traj = trajs[0]
    last = traj.first_leg + traj.n_legs - 1
    deadline = env.ready[0].numpy() + TrafficConfig().max_taxi_s
    cut = env.truncated[0].numpy() & (traj.n_legs > 0) & (traj.t_exit[last] > deadline)
    found = detect_encounters(zones, traj)
    pair = cut[found["a"].to_numpy()] | cut[found["b"].to_numpy()]
    _require(bool(pair.all()), "each loss has an aircraft truncated inside its last recorded leg")
    assert _losses(graph, zones, traj, sim) == (0, 0)


def _turning_pair(turn_delay_s: float) -> list[tuple[int, int, int]]:
    """A turns at the centre of the cross (W -> C -> N), B crosses it straight (E -> C -> W)
    ready 0 .. 30 s after A; the losses (exact, sampled) of each flight."""
    graph, sim = cross(), SimulateConfig(turn_delay_s=turn_delay_s)
    out = []
    for ready in np.arange(0.0, 30.0, 1.0):
        traffic = _traffic(graph, [(1, 5, 0.0), (3, 1, float(ready))])
        zones, trajs, env = _fly(graph, traffic, Rule(react=False), TrafficConfig(shield="chain"),
                                 sim)
        traj = trajs[0]
        _require(bool(env.terminated.all()), "both arrive")
        _require(traj.wait_s[traj.first_leg[0] + 1] == pytest.approx(turn_delay_s),
                 "A's turn at C is a turn over the threshold (the trajectory waits there)")
        out.append((int(ready), *_losses(graph, zones, traj, sim)))
    return out


def test_a_turning_and_a_crossing_aircraft_keep_separation() -> None:
    flights = _turning_pair(0.0)
    assert [f for f in flights if f[1:] != (0, 0)] == []


def test_turn_delays_are_refused() -> None:
    # the env's clock and the shield's claims leave out simulate.turn_delay_s, which the
    # trajectories add before each turn (the reviewed hole): refused with one line
    with pytest.raises(UsageError, match=r"simulate\.turn_delay_s=0"):
        _turning_pair(5.0)


def _held_arrival() -> tuple[StateGraph, ConflictZones, Traffic, Trajectories]:
    # runway W(1) - X(2) - E(3); the arrival A leaves it at X at 200 s for S(5) by J(4);
    # C drives S -> J -> P(6) from 190 s, head-on on A's stretch: A is held at its exit.
    # The departure D from its gate G(8), 150 m south of W, lines up at W: the runway mask
    # holds it until A's landing window [90, 200] is over, then it goes with its take-off
    # claim on the whole runway (210 - 250 s), which keeps A at its exit until then.
    nodes = {1: (-1500.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0), 4: (0.0, -200.0),
             5: (0.0, -600.0), 6: (-400.0, -200.0), 8: (-1500.0, -150.0)}
    graph = _graph(nodes, [(1, 2), (2, 3), (2, 4), (4, 5), (6, 4), (8, 1)], runway=(0, 1))
    traffic = _traffic(graph, [(8, 1, 180.0), (2, 5, 200.0), (5, 6, 190.0)],
                       role=[DEPARTURE, ARRIVAL, NONE], runway=[0, 0, 0], refs=("09/27",))
    zones, trajs, env = _fly(graph, traffic, Rule(react=False), TrafficConfig(shield="chain"))
    _require(bool(env.terminated.all()), "all arrive")
    return graph, zones, traffic, trajs[0]


def test_an_arrival_held_at_its_exit_keeps_the_runway_clear_of_others() -> None:
    graph, zones, traffic, traj = _held_arrival()
    _require(float(traj.start_s[1]) > 205.0, "A is held at its exit (longer than a hold)")
    _require(_losses(graph, zones, traj) == (0, 0), "60 m separation itself holds")
    bad = _runway_bad(graph, zones, traffic, 0, traj)
    assert bad.empty, bad.head().to_dict("records")


def _crossed_then_held(shield: str = "chain"
                       ) -> tuple[StateGraph, ConflictZones, Traffic, Trajectories]:
    # runway W(1) - Y(11) - X(2) - E(3); the arrival A leaves it at X at 200 s for S(5) by
    # J(4). K, ready at 60 s at N(9), drives N - Q(12) - R(13) - Y - M(10) across the
    # runway at Y (R is a junction with a spur to T(14): no waiting there). It waits at
    # Q, 700 m north of the runway, until its chain across is clear of A's landing window
    # [90, 200], so it commits it before 200 s and crosses a little after. C drives
    # S -> J -> P(6) from 190 s, 1 km head-on on A's stretch: A is held at its exit until
    # C has passed, and its moved landing window would cover K's crossing: A may leave
    # its exit only a window after K has crossed.
    nodes = {1: (-1500.0, 0.0), 11: (-700.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0),
             4: (0.0, -200.0), 5: (0.0, -1200.0), 6: (-400.0, -200.0), 9: (-700.0, 1500.0),
             12: (-700.0, 700.0), 13: (-700.0, 300.0), 14: (-1000.0, 300.0),
             10: (-700.0, -400.0)}
    graph = _graph(nodes, [(1, 11), (11, 2), (2, 3), (2, 4), (4, 5), (6, 4), (9, 12),
                           (12, 13), (13, 11), (13, 14), (11, 10)], runway=(0, 1, 2))
    traffic = _traffic(graph, [(9, 10, 60.0), (2, 5, 200.0), (5, 6, 190.0)],
                       role=[NONE, ARRIVAL, NONE], runway=[0, 0, 0], refs=("09/27",))
    zones, trajs, env = _fly(graph, traffic, Rule(react=False), TrafficConfig(shield=shield))
    _require(bool(env.terminated.all()), "all arrive")
    return graph, zones, traffic, trajs[0]


@pytest.mark.parametrize("shield", ["chain", "book"])
def test_an_arrival_held_after_a_crossing_was_committed_lands_after_it(shield) -> None:
    graph, zones, traffic, traj = _crossed_then_held(shield)
    legs = traj.legs_frame(graph)
    k = legs[legs["aircraft"] == 0].reset_index(drop=True)
    _require(float(k["t_exit_s"][0]) < float(k["t_enter_s"][1]) < 200.0 < float(k["t_exit_s"][2]),
             "K waited at Q, committed its crossing before 200 s and crosses after it")
    _require(float(traj.start_s[1]) > 240.0, "A is held at its exit until C has passed")
    _require(_losses(graph, zones, traj) == (0, 0), "60 m separation itself holds")
    bad = _runway_bad(graph, zones, traffic, 0, traj)
    assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])


# ------------------------------------------------------------------ adversarial coverage

def mid_grid(n: int = 4, step: float = 300.0) -> StateGraph:
    """An n x n street grid with a node at the middle of every cell edge: the junctions
    are no waiting points, the middles and the corners are."""
    nodes = {1 + i * n + j: (j * step, i * step) for i in range(n) for j in range(n)}
    edges = [(1 + i * n + j, 1 + i * n + j + 1) for i in range(n) for j in range(n - 1)]
    edges += [(1 + i * n + j, 1 + (i + 1) * n + j) for i in range(n - 1) for j in range(n)]
    segments = []
    for k, (a, b) in enumerate(edges):
        mid = n * n + 1 + k
        nodes[mid] = ((nodes[a][0] + nodes[b][0]) / 2, (nodes[a][1] + nodes[b][1]) / 2)
        segments += [(a, mid), (mid, b)]
    return _graph(nodes, segments)


def test_random_policies_shielded_keep_separation_on_a_grid_with_waiting_points() -> None:
    """Uniformly random and untrained policies (sampled: go, slow, hold), 12 aircraft in
    300 s on a 4 x 4 grid under start delays and speed noise, stretch, chain and book: no loss
    by either checker, no wait where waiting is not allowed; the stretch rule's wait
    cycles are removed on the way (the removal is exercised)."""
    graph = mid_grid()
    wait = waiting_allowed(ConflictZones.build(graph, SIM.separation_m))
    assert 0 < wait.sum() < len(wait)
    sim = SimulateConfig(pairs="random", horizon_s=300.0)
    removed, flown = 0, 0
    for seed, actor in [(0, Uniform()), (1, Uniform()), (2, TrafficActor(Best(), N_MAX, 16))]:
        traffic = draw_traffic(RouteTable(graph), 12, 2, sim, seed=seed)
        noise = NoiseConfig(start_delay_mean_s=20.0, speed_deviation=0.15, seed=seed)
        for shield in ("stretch", "chain", "book"):
            torch.manual_seed(seed)
            zones, trajs, env = _fly(graph, traffic, actor, TrafficConfig(shield=shield), sim,
                                     noise, greedy=False)
            for traj in trajs:
                assert _losses(graph, zones, traj) == (0, 0)
                assert bad_waits(zones, traj) == 0
            removed += int(env.deadlocked.sum())
            flown += int(env.terminated.sum())
    assert removed > 0
    assert flown > 0.8 * 3 * 2 * 3 * 12


def _random_step(td, gen: torch.Generator) -> torch.Tensor:
    """Random allowed actions, holding a quarter as likely as each move (shorter episodes)."""
    mask = td[AGENTS, "action_mask"]
    weights = mask.float()
    weights[..., -1] *= 0.25
    weights = weights + 1e-12 * (~mask).float()
    flat = torch.multinomial(weights.reshape(-1, mask.shape[-1]), 1, generator=gen)
    return flat.reshape(mask.shape[:-1])


def test_decisions_at_the_same_instant_commit_one_after_the_other() -> None:
    """No noise, every aircraft ready on a 20 s grid (holds of 5 s end on it too): many
    decide at the same instant; the shield commits them in aircraft order, re-checking
    each against the ones before, and a random policy keeps separation."""
    graph = mid_grid(3)
    sim = SimulateConfig(pairs="random", horizon_s=120.0)
    zones = ConflictZones.build(graph, SIM.separation_m)
    together = 0
    for seed, shield in [(0, "stretch"), (1, "chain"), (2, "chain"), (3, "book")]:
        traffic = draw_traffic(RouteTable(graph), 10, 2, sim, seed=seed)
        traffic.scheduled_s[:] = np.round(traffic.scheduled_s / 20.0) * 20.0
        world = World.build("REVIEW", graph, zones, traffic.destination.ravel(), (), sim, N_MAX)
        env = TrafficEnv(world, [Pool.of(traffic, graph.net.n_segments, 0.0, 0.0, 0)],
                         TrafficConfig(shield=shield), 2, record=True, observe_all=False)
        env.start_samples(torch.ones(2, dtype=torch.bool), torch.tensor([0, 1]))
        td, gen = env._out(None), torch.Generator().manual_seed(seed)
        while not bool(td["done"].all()):
            deciding = td[AGENTS, "deciding"][..., 0]
            together += int((deciding.sum(1) > 1).sum())
            td = env.step(td.set((AGENTS, "action"), _random_step(td, gen)))["next"]
        for e in range(2):
            assert _losses(graph, zones, env.trajectories(e, e)) == (0, 0)
    assert together > 20


def test_restarts_on_the_same_sample_under_other_noise_keep_separation() -> None:
    """Episodes restarted one at a time (as a collector does) on the same traffic sample
    but another pool's noise: nothing the shield cached for the episode before (the
    stretches made at a node, the options, the chain left) leaks into the next one."""
    graph = mid_grid(3)
    sim = SimulateConfig(pairs="random", horizon_s=120.0)
    traffic = draw_traffic(RouteTable(graph), 8, 2, sim, seed=5)
    zones = ConflictZones.build(graph, SIM.separation_m)
    world = World.build("REVIEW", graph, zones, traffic.destination.ravel(), (), sim, N_MAX)
    pools = [Pool.of(traffic, graph.net.n_segments, 10.0 * k, 0.1 + 0.1 * k, k)
             for k in range(2)]
    env = TrafficEnv(world, pools, TrafficConfig(shield="chain"), 2, record=True,
                     observe_all=False)
    gen = torch.Generator().manual_seed(0)
    env.start_samples(torch.ones(2, dtype=torch.bool), torch.tensor([0, 1]))
    td = env._out(None)
    judged = 0
    while judged < 6:
        td = env.step(td.set((AGENTS, "action"), _random_step(td, gen)))["next"]
        done = td["done"][:, 0]
        if not bool(done.any()):
            continue
        for e in torch.nonzero(done)[:, 0].tolist():
            traj = env.trajectories(e, int(env.sample[e]))
            assert _losses(graph, zones, traj) == (0, 0)
            judged += 1
        env.set_stage(judged % 2)      # the other noise, the same samples
        env.start_samples(done, env.sample[done].clone())
        td = env._out(None)
    assert judged >= 6


def test_the_held_arrival_scenario_keeps_60_m() -> None:
    # the scenario of the runway hole above: separation between the two holds (the hole
    # is the runway's, not the pair's), and the arrival does wait at its exit
    graph, zones, _, traj = _held_arrival()
    assert _losses(graph, zones, traj) == (0, 0)
    assert float(traj.start_s[1]) > 205.0
    assert _dense(graph, 2) == int(traj.origin[1])

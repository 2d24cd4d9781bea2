"""The traffic env's shield (``traffic.shield``): any policy's moves through the reactive
layer's claims keep separation.

The flights are judged by the exact detector and by the brute-force sampled
checker (sampled_separation.py, written apart from the zones the claims are made
on), for waits where :func:`~pipeline.traffic.zones.waiting_allowed` is False, and
for runway use by the sampled runway checker. The same policies unshielded do lose
separation on the same traffic, so the checks can fail.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import NoiseConfig, SimulateConfig, TrafficConfig
from pipeline.cost_model import StateGraph
from pipeline.rl.slots import candidates_needed
from pipeline.router import RouteTable
from pipeline.traffic.experiment import Traffic, draw_traffic
from pipeline.traffic.operations import ARRIVAL, DEPARTURE
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.traffic_env import Pool, World
from pipeline.traffic.traffic_train import TrafficActor, fly
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic.sampled_runways import runway_violations
from tests.pipeline.traffic.sampled_separation import sampled_encounters
from tests.pipeline.traffic.test_reactive import bad_waits
from tests.pipeline.traffic.test_traffic_env import (
    LINE_NODES,
    LINE_SEGMENTS,
    N_MAX,
    SIM,
    Best,
    Rule,
    _graph,
    _traffic,
)

SHIELD = TrafficConfig(shield="chain")
PROJECTION_M = 0.02


def _fly(graph: StateGraph, traffic: Traffic, actor: torch.nn.Module, cfg: TrafficConfig,
         n_max: int = N_MAX, noise: NoiseConfig | None = None, greedy: bool = True):
    zones = ConflictZones.build(graph, SIM.separation_m)
    world = World.build("T", graph, zones, traffic.destination.ravel(), traffic.refs, SIM, n_max)
    noise = noise or NoiseConfig(start_delay_mean_s=0.0, speed_deviation=0.0)
    pool = Pool.of(traffic, graph.net.n_segments, noise.start_delay_mean_s,
                   noise.speed_deviation, noise.seed)
    trajs, env, _ = fly(actor, world, pool, cfg, np.arange(traffic.n_samples), greedy=greedy)
    return zones, trajs, env


def _separated(graph: StateGraph, zones: ConflictZones, traj) -> bool:
    found = sampled_encounters(traj.legs_frame(graph), graph.net.segments, SIM.separation_m,
                               dt=0.1)
    return detect_encounters(zones, traj).empty and bool(
        (found["min_distance_m"] >= SIM.separation_m - PROJECTION_M).all())


def test_a_blind_policy_shielded_holds_the_head_on_at_the_gate() -> None:
    graph = _graph(LINE_NODES, LINE_SEGMENTS)
    traffic = _traffic(graph, [(1, 3, 0.0), (3, 1, 20.0)])
    blind = Rule(react=False)   # always goes, on the best slot
    zones, trajs, _ = _fly(graph, traffic, blind, TrafficConfig())
    assert not _separated(graph, zones, trajs[0])
    zones, trajs, env = _fly(graph, traffic, blind, SHIELD)
    traj = trajs[0]
    assert _separated(graph, zones, traj)
    assert bool(env.terminated.all()) and not bool(env.deadlocked.any())
    # the second waited at its gate until the first had left the taxiway (no 5 s polling:
    # the shield holds it until the claims say the stretch is free)
    first = traj.first_leg[1]
    assert traj.t_enter[first] >= traj.arrival_s[0] - 1e-6
    assert traj.t_enter[first] - traj.arrival_s[0] < 1.0


@pytest.mark.parametrize("mode", ["chain", "book"])
def test_any_policy_shielded_keeps_separation_at_lfpo_under_noise(lfpo_graph, mode) -> None:
    """An untrained traffic actor (random go / slow / hold, sampled) on operational LFPO
    traffic at 80 movements per hour under noise: 0 encounters shielded, by both
    checkers; waits only where allowed; no runway overlap. Unshielded it loses
    separation on the same traffic."""
    graph = lfpo_graph
    sim = SimulateConfig(pairs="operational", horizon_s=900.0)
    traffic = draw_traffic(RouteTable(graph), 20, 2, sim, seed=3)
    noise = NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.1, seed=1)
    n_max = int(candidates_needed(graph).max(initial=1))
    flown = {}
    for shield in (False, True):
        torch.manual_seed(0)
        actor = TrafficActor(Best(), n_max, 16)
        cfg = TrafficConfig(shield=mode if shield else "off")
        flown[shield] = _fly(graph, traffic, actor, cfg, n_max, noise, greedy=False)
    zones, blind, _ = flown[False]
    assert sum(len(detect_encounters(zones, t)) for t in blind) > 0
    zones, shielded, env = flown[True]
    for s, traj in enumerate(shielded):
        assert _separated(graph, zones, traj)
        assert bad_waits(zones, traj) == 0
        ops = traffic.ops(zones, s, sim)
        assert ops is not None
        refs = [ops.ref_of(i) for i in range(traffic.n_aircraft)]
        # an arrival lands at its (noisy) start: its landing window moves with it
        landed = traj.start_s.copy()
        bad = runway_violations(traj.legs_frame(graph), graph.net.segments, ops.role, refs,
                                landed, takeoff_s=sim.takeoff_s, landing_s=sim.landing_s,
                                final_approach_s=sim.final_approach_s)
        assert bad.empty, bad.head()
    # not vacuous: most aircraft got home (the untrained one's random holds and slow legs
    # leave some past traffic.max_taxi_s), departures among them
    assert float(env.terminated.float().mean()) > 0.5
    departures = torch.from_numpy(traffic.role == DEPARTURE)
    assert bool(env.terminated[departures].any())


def _runway_beside_taxiway(link: tuple[int, int]):
    """Runway W(1) - X(2) - E(3), the link ``link`` between X and G(4) 300 m south, and
    a taxiway P(5) - Q(6) 40 m south of the runway: graph, zones, time model and the
    dense index of node ids."""
    from pipeline.traffic.zone_search import TimeModel

    nodes = {1: (-1500.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0), 4: (0.0, -300.0),
             5: (300.0, -40.0), 6: (1200.0, -40.0)}
    graph = _graph(nodes, [(1, 2), (2, 3), link, (5, 6)], runway=(0, 1))
    zones = ConflictZones.build(graph, SIM.separation_m)

    def dense(*ids: int) -> list[int]:
        return [int(np.flatnonzero(graph.net.node_ids == k)[0]) for k in ids]

    return graph, zones, TimeModel(graph, SIM), dense


def test_an_arrival_removed_before_it_left_its_exit_does_not_land() -> None:
    # runway W(1) - X(2) - E(3); the arrival A, scheduled to leave X at 200 s, was removed
    # from a wait cycle while held in the air (no trajectory: start NaN); T taxis 40 m south
    # of the runway during its scheduled window: no landing, so no incursion by T
    from pipeline.traffic.operations import RunwayOps, runway_incursions
    from pipeline.traffic.trajectory import build_trajectories

    graph, zones, model, dense = _runway_beside_taxiway((2, 4))
    x, g, p, q = dense(2, 4, 5, 6)
    ops = RunwayOps.of(zones, np.array([ARRIVAL, 0], np.int8), np.array([0, -1]),
                       ("09/27",), np.array([200.0, 150.0]), SIM)
    both = build_trajectories(graph, [model.fastest_route(x, g), model.fastest_route(p, q)],
                              np.array([200.0, 150.0]), SIM, origins=np.array([x, p]))
    assert not runway_incursions(zones, both, ops).empty  # T is inside A's landing window
    removed = build_trajectories(graph, [[], model.fastest_route(p, q)],
                                 np.array([200.0, 150.0]), SIM, origins=np.array([x, p]))
    assert np.isnan(removed.start_s[0])
    assert ops.uses(removed.start_s, removed.arrival_s)["kind"].tolist() == []
    assert runway_incursions(zones, removed, ops).empty


def test_a_departure_that_never_lines_up_does_not_take_off() -> None:
    # runway W(1) - X(2) - E(3); D leaves its gate G(4) south of X for the line-up at W,
    # but its trajectory ends at X (removed there, or cut short); T drives P(5) -> Q(6), a
    # taxiway 40 m south of the runway, meanwhile. D never took off: no incursion by T into
    # D's take-off roll, once the planned destinations say D did not reach its entry
    from pipeline.traffic.operations import RunwayOps, runway_incursions
    from pipeline.traffic.trajectory import build_trajectories

    graph, zones, model, dense = _runway_beside_taxiway((4, 2))
    g, w, x, p, q = dense(4, 1, 2, 5, 6)
    traj = build_trajectories(graph, [model.fastest_route(g, x), model.fastest_route(p, q)],
                              np.array([0.0, 10.0]), SIM, origins=np.array([g, p]))
    ops = RunwayOps.of(zones, np.array([DEPARTURE, 0], np.int8), np.array([0, -1]),
                       ("09/27",), np.array([0.0, 10.0]), SIM)
    assert not runway_incursions(zones, traj, ops).empty   # taken for a take-off at X
    assert runway_incursions(zones, traj, ops, np.array([w, q])).empty

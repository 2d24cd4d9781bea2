"""Execution noise (pipeline/traffic/noise.py): seeded, paired per aircraft, the plan when zero.

The LFPO test flies first-come-first-served plans open loop under noise and
counts their losses of separation with both the exact detector and the
brute-force sampled checker (tests/pipeline/traffic/sampled_separation.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import NoiseConfig, SimulateConfig, load_config, section_dict, to_yaml
from pipeline.errors import ConfigError
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.noise import (
    draw_noise,
    execute_open_loop,
    sample_noise,
    trajectory_noise,
    within_sample,
)
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import build_trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic.layouts import GRID_SIDE, grid
from tests.pipeline.traffic.sampled_separation import sampled_encounters

NOISE = NoiseConfig(start_delay_mean_s=30.0, speed_deviation=0.2, seed=4)
PROJECTION_M = 0.02  # the sampled checker's projection differs from the zones' by less


def test_noise_config_is_a_nested_simulate_section():
    cfg = load_config(overrides=["simulate.noise.speed_deviation=0.1",
                                 "simulate.noise.start_delay_mean_s=45"])
    assert cfg.simulate.noise == NoiseConfig(start_delay_mean_s=45.0, speed_deviation=0.1)
    assert section_dict(cfg.simulate)["noise"] == {"start_delay_mean_s": 45.0,
                                                   "speed_deviation": 0.1, "seed": 0}
    assert "  noise:" in to_yaml(cfg) and "    speed_deviation: 0.1" in to_yaml(cfg)
    with pytest.raises(ConfigError, match=r"simulate\.noise\.speed_deviation"):
        load_config(overrides=["simulate.noise.speed_deviation=1.0"])
    with pytest.raises(ConfigError, match="did you mean 'seed'"):
        load_config(overrides=["simulate.noise.sed=1"])


def test_noise_is_seeded_and_each_aircraft_has_its_own():
    a = sample_noise(NOISE, 50, sample=3, n_aircraft=10)
    b = sample_noise(NOISE, 50, sample=3, n_aircraft=10)
    assert (a.start_delay_s == b.start_delay_s).all()
    assert (a.segment_factor == b.segment_factor).all()
    # aircraft k's noise does not depend on how many others the sample has
    few = sample_noise(NOISE, 50, sample=3, n_aircraft=4)
    assert (few.segment_factor == a.segment_factor[:4]).all()
    assert (few.start_delay_s == a.start_delay_s[:4]).all()
    # another seed, another sample, another aircraft: other draws
    other_seed = sample_noise(NoiseConfig(start_delay_mean_s=30.0, speed_deviation=0.2, seed=5),
                              50, sample=3, n_aircraft=10)
    other_sample = sample_noise(NOISE, 50, sample=4, n_aircraft=10)
    for other in (other_seed, other_sample):
        assert not np.isclose(other.segment_factor, a.segment_factor).any()
        assert not np.isclose(other.start_delay_s, a.start_delay_s).any()
    assert not np.isclose(a.segment_factor[0], a.segment_factor[1]).any()


def test_draws_follow_their_laws_and_share_their_uniforms():
    n, segs = 4000, 3
    noise = draw_noise(NOISE, segs, np.zeros(n), np.arange(n))
    # exponential start delays: mean 30 s, standard error 30 / sqrt(n)
    assert abs(noise.start_delay_s.mean() - 30.0) < 5 * 30.0 / np.sqrt(n)
    assert (noise.start_delay_s >= 0).all()
    # U(0.8, 1.2) factors: inside the bounds, mean 1 (standard error 0.2 / sqrt(3 n segs))
    f = noise.segment_factor
    assert f.min() >= 0.8 and f.max() <= 1.2
    assert abs(f.mean() - 1.0) < 5 * 0.2 / np.sqrt(3 * n * segs)
    assert (f < 0.9).mean() == pytest.approx(0.25, abs=5 * np.sqrt(0.25 * 0.75 / (n * segs)))
    # common random numbers: half the deviation scales the same deviations by one half
    half = draw_noise(NoiseConfig(start_delay_mean_s=15.0, speed_deviation=0.1, seed=4), segs,
                      np.zeros(n), np.arange(n))
    assert np.allclose(half.segment_factor - 1.0, (f - 1.0) / 2, atol=1e-15)
    assert np.allclose(half.start_delay_s, noise.start_delay_s / 2, rtol=1e-12)
    none = draw_noise(NoiseConfig(seed=4), segs, np.zeros(n), np.arange(n))
    assert (none.segment_factor == 1.0).all() and (none.start_delay_s == 0.0).all()


def test_within_sample_counts_aircraft_per_sample():
    assert within_sample(np.array([2, 2, 0, 2, 0])).tolist() == [0, 1, 0, 2, 1]


def grid_plan(sim: SimulateConfig):
    """FCFS plans of 6 aircraft crossing the 4 x 4 street grid (they do wait for each other)."""
    graph = grid()
    zones = ConflictZones.build(graph, 60.0)
    model = TimeModel(graph, sim)
    corners = [1, GRID_SIDE, GRID_SIDE * GRID_SIDE, GRID_SIDE * (GRID_SIDE - 1) + 1]
    idx = [graph.net.node_index(c) for c in corners]
    o, d = [idx[0], idx[1], idx[2], idx[3], idx[0], idx[2]], [idx[2], idx[3], idx[0], idx[1],
                                                              idx[2], idx[0]]
    return graph, zones, plan_fcfs(zones, model, o, d, [0.0, 5.0, 10.0, 15.0, 20.0, 25.0])


@pytest.mark.parametrize("turn_delay_s", [0.0, 5.0])
def test_zero_noise_flies_the_plan(turn_delay_s):
    sim = SimulateConfig(turn_delay_s=turn_delay_s)
    graph, zones, plan = grid_plan(sim)
    assert plan.traj.delay_s.sum() > 0  # the plan holds waits to keep
    flown = execute_open_loop(graph, plan.traj, NoiseConfig(seed=9), sim)
    if turn_delay_s == 0.0:
        assert (flown.t_enter == plan.traj.t_enter).all()
        assert (flown.t_exit == plan.traj.t_exit).all()
    else:  # the turn delays come out and go back in: the last bits may move
        assert np.allclose(flown.t_enter, plan.traj.t_enter, rtol=0, atol=1e-9)
        assert np.allclose(flown.t_exit, plan.traj.t_exit, rtol=0, atol=1e-9)
    assert (flown.state == plan.traj.state).all()
    assert detect_encounters(zones, flown).empty


def test_open_loop_keeps_routes_and_waits_and_adds_the_noise():
    sim = SimulateConfig()
    graph, _, plan = grid_plan(sim)
    flown = execute_open_loop(graph, plan.traj, NOISE, sim)
    start, factors = trajectory_noise(NOISE, graph, plan.traj)
    plan_t, fly_t = plan.traj, flown
    assert (fly_t.state == plan_t.state).all()
    first = plan_t.first_leg
    assert np.allclose(fly_t.wait_s[first], plan_t.wait_s[first] + start, atol=1e-12)
    en_route = np.ones(len(plan_t.state), bool)
    en_route[first] = False
    assert (fly_t.wait_s[en_route] == plan_t.wait_s[en_route]).all()
    leg_factor = np.concatenate(factors)
    assert np.allclose(fly_t.speed_m_s, plan_t.speed_m_s * leg_factor, rtol=1e-15)
    assert np.allclose(fly_t.t_exit - fly_t.t_enter,
                       (plan_t.t_exit - plan_t.t_enter) / leg_factor, rtol=1e-12)
    assert (start > 0).all() and not np.allclose(leg_factor, 1.0)


def test_an_aircraft_gets_the_same_noise_on_any_route():
    graph = grid()
    a, b = (graph.net.node_index(i) for i in (1, GRID_SIDE * GRID_SIDE))
    routes = RouteTable(graph)
    best = routes.routes(np.array([a]), np.array([b]))[0]
    # another route between the same corners: one block east, north to the top row, east
    n = GRID_SIDE
    nodes = [graph.net.node_index(i) for i in [1, *range(2, n * n, n), n * n - 1, n * n]]
    other = []
    for u, v in zip(nodes[:-1], nodes[1:], strict=True):
        states = np.flatnonzero((graph.tail == u) & (graph.head == v))
        other.append(int(states[0]))
    assert list(best) != other
    trajs = [build_trajectories(graph, [np.zeros(0, np.int64), r], [0.0, 0.0],
                                sample=[6, 6], origins=[a, a]) for r in (best, other)]
    got = [trajectory_noise(NOISE, graph, t) for t in trajs]
    assert got[0][0][1] == got[1][0][1] > 0  # the same start delay for aircraft 1
    by_segment = [dict(zip((np.asarray(r) // 2).tolist(), f[1].tolist(), strict=True))
                  for r, (_, f) in zip((best, other), got, strict=True)]
    shared = set(by_segment[0]) & set(by_segment[1])
    assert shared  # the two routes share their first segments
    assert all(by_segment[0][k] == by_segment[1][k] for k in shared)
    assert len(set(by_segment[1].values())) == len(by_segment[1])  # one draw per segment


@pytest.mark.airports
def test_lfpo_open_loop_plans_meet_under_noise_by_both_checkers(lfpo_graph):
    # 70 movements in an hour (Orly's declared capacity), stands <-> runways
    sim = SimulateConfig(pairs="operational",
                         noise=NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.1, seed=1))
    zones = ConflictZones.build(lfpo_graph, sim.separation_m)
    model = TimeModel(lfpo_graph, sim)
    traffic = draw_traffic(RouteTable(lfpo_graph), 70, 1, sim, seed=5)
    plan = plan_fcfs(zones, model, traffic.origin[0], traffic.destination[0],
                     traffic.scheduled_s[0])
    assert detect_encounters(zones, plan.traj).empty  # the plan itself is separated
    flown = execute_open_loop(lfpo_graph, plan.traj, sim=sim)
    exact = detect_encounters(zones, flown)
    sampled = sampled_encounters(flown.legs_frame(lfpo_graph), lfpo_graph.net.segments,
                                 sim.separation_m, dt=0.1)
    assert len(exact) > 0 and len(sampled) > 0
    exact_pairs = set(zip(exact["a"], exact["b"], strict=True))
    deep = sampled[sampled["min_distance_m"] < sim.separation_m - PROJECTION_M]
    assert set(zip(deep["a"], deep["b"], strict=True)) <= exact_pairs
    assert len(deep) > 0

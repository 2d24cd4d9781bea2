"""The rule-based reactive layer (pipeline/traffic/reactive.py): hand-made layouts, then LFPO.

Every flight is checked by the exact detector and, on LFPO and the deadlock
layout, by the brute-force sampled checker (sampled_separation.py, written apart
from the zones the layer reserves on), and for waits where
:func:`~pipeline.traffic.zones.waiting_allowed` is False.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import NoiseConfig, SimulateConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import RoutingError
from pipeline.geo import EARTH_RADIUS_M
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.noise import execute_open_loop, sample_noise
from pipeline.traffic.operations import runway_incursions
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.reactive import fly_reactive
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import Trajectories, positions_at
from pipeline.traffic.zone_search import EPS, TimeModel, free_flow_s
from pipeline.traffic.zones import ConflictZones, piece_distance, waiting_allowed
from tests.graphs import M_PER_DEG_LAT, make_network
from tests.pipeline.traffic.sampled_separation import sampled_encounters

F = EARTH_RADIUS_M * math.pi / 180.0 / M_PER_DEG_LAT
V30 = 30 * KNOT_M_S
SIM = SimulateConfig()
PROJECTION_M = 0.02


def setup(nodes, segments, sim: SimulateConfig = SIM):
    graph = StateGraph.build(make_network(nodes, segments))
    return graph, ConflictZones.build(graph, 60.0), TimeModel(graph, sim)


def dense(graph: StateGraph, *ids: int) -> list[int]:
    return [graph.net.node_index(i) for i in ids]


def fly(zones, model, origins, destinations, scheduled, **kw):
    routes = [model.fastest_route(o, d) for o, d in zip(origins, destinations, strict=True)]
    return fly_reactive(zones, model, routes, scheduled, **kw)


def bad_waits(zones: ConflictZones, traj: Trajectories, turn_delay_s: float = 0.0) -> int:
    """En-route waits (not the gate delay, not a turn delay) where waiting is not allowed."""
    return int((en_route_waits(zones, traj, turn_delay_s)
                & ~waiting_allowed(zones)[traj.tail]).sum())


def en_route_waits(zones: ConflictZones, traj: Trajectories, turn_delay_s: float = 0.0
                   ) -> np.ndarray:
    en_route = np.ones(len(traj.state), bool)
    en_route[traj.first_leg[traj.moved]] = False
    turn = np.where(traj.theta_deg > zones.graph.params.turn_threshold_deg, turn_delay_s, 0.0)
    return (traj.wait_s - turn > 1e-9) & en_route


def test_head_on_the_second_waits_at_its_gate_as_fcfs_plans_it():
    graph, zones, model = setup({1: (0, -250), 2: (0, 250)}, [(1, 2)])
    o, d = dense(graph, 1, 2), dense(graph, 2, 1)
    res = fly(zones, model, o, d, [0.0, 0.0])
    plan = plan_fcfs(zones, model, o, d, [0.0, 0.0])
    assert res.traj.wait_s[1] == pytest.approx(500 / V30 + EPS, abs=1e-9)
    assert res.traj.wait_s.tolist() == pytest.approx(plan.traj.wait_s.tolist(), abs=1e-9)
    assert not res.deadlocked.any() and res.deadlocks == 0
    assert detect_encounters(zones, res.traj).empty


def test_a_follower_goes_when_the_leader_is_one_separation_ahead():
    graph, zones, model = setup({2: (0, 0), 3: (600, 0)}, [(2, 3)])
    res = fly(zones, model, dense(graph, 2, 2), dense(graph, 3, 3), [0.0, 0.0])
    # as the FCFS plan: the follower enters when the leader leaves piece 7 (70 F m > 60 m)
    assert res.traj.wait_s[1] == pytest.approx(80 / V30 + EPS, abs=1e-9)
    assert detect_encounters(zones, res.traj).empty


def test_it_holds_at_the_allowed_node_before_the_junction_never_inside():
    # x axis: 1 (-300, 0) - 3 (0, 0) - 2 (300, 0); y axis: 8 (0, -350) - 9 (0, -150) - 3 - 4
    nodes = {1: (-300, 0), 3: (0, 0), 2: (300, 0), 8: (0, -350), 9: (0, -150), 4: (0, 200)}
    graph, zones, model = setup(nodes, [(1, 3), (3, 2), (8, 9), (9, 3), (3, 4)])
    allowed = dict(zip(graph.net.node_ids.tolist(), waiting_allowed(zones).tolist(),
                       strict=True))
    assert allowed[9] and not allowed[3]
    res = fly(zones, model, dense(graph, 1, 8), dense(graph, 2, 4), [0.0, 0.0])
    # aircraft 1 (northbound) would cross 50 / v behind aircraft 0, 35 m apart: it drives
    # to node 9 (its first stretch is free), holds there, then crosses at least
    # 60 sqrt(2) / (v F) behind, within two pieces of that
    exact = 60 * math.sqrt(2) / (V30 * F) - 50 / V30
    legs = slice(res.traj.first_leg[1], None)
    wait_at = dict(zip(graph.net.node_ids[res.traj.tail[legs]].tolist(),
                       res.traj.wait_s[legs].tolist(), strict=True))
    assert wait_at[8] == 0.0 and wait_at[3] == 0.0
    assert exact <= wait_at[9] <= exact + 2 * 10 / V30 + 2 * EPS
    assert res.traj.wait_s[0] == 0.0
    assert bad_waits(zones, res.traj) == 0
    assert detect_encounters(zones, res.traj).empty


def chain():
    """0 (0, -300) - 1 (0, 0) - 2 (0, 300) - 3 (0, 600) - 4 (0, 900): nodes 1, 2 and 3 are
    waiting points."""
    nodes = {0: (0, -300), 1: (0, 0), 2: (0, 300), 3: (0, 600), 4: (0, 900)}
    return setup(nodes, [(0, 1), (1, 2), (2, 3), (3, 4)])


def test_head_on_at_two_waiting_points_is_a_deadlock_counted_and_removed():
    graph, zones, model = chain()
    assert waiting_allowed(zones, dense(graph, 1, 2, 3)).all()
    # A 1 -> 4 and B 4 -> 1 leave at 0; each reaches its waiting point (A at 2, B at 3) at
    # 300 / v, where the next stretch runs into the other: a cycle of two. C (1 -> 4 at
    # 100 s) would wait behind A for ever; once A and B are removed it flies free.
    res = fly(zones, model, dense(graph, 1, 4, 1), dense(graph, 4, 1, 4), [0.0, 0.0, 100.0])
    assert res.deadlocked.tolist() == [True, True, False] and res.deadlocks == 1
    traj = res.traj
    assert traj.n_legs.tolist() == [1, 1, 3]
    assert graph.net.node_ids[traj.destination].tolist() == [2, 3, 4]
    assert traj.arrival_s.tolist() == pytest.approx([300 / V30, 300 / V30, 100 + 900 / V30])
    assert traj.wait_s.tolist() == [0.0] * 5
    assert detect_encounters(zones, traj).empty
    assert sampled_encounters(traj.legs_frame(graph), graph.net.segments).empty
    # B a minute later: A is through before B leaves, nobody is stuck
    late = fly(zones, model, dense(graph, 1, 4), dense(graph, 4, 1), [0.0, 60.0])
    assert not late.deadlocked.any() and late.deadlocks == 0
    assert late.traj.n_legs.tolist() == [3, 3]


def test_an_aircraft_stuck_behind_a_deadlock_goes_on_once_it_is_removed():
    graph, zones, model = chain()
    # A 1 -> 4 at 0 reaches 2 at 300 / v and is stuck behind B (4 -> 1 at 5 s), which is on
    # its way to 3; C 0 -> 4 at 0 reaches 1 at 300 / v and is stuck behind A. When B reaches
    # 3 (5 + 300 / v) the cycle A <-> B closes and is removed; C, stuck but on no cycle,
    # leaves node 1 then, 5 s late, and flies through.
    res = fly(zones, model, dense(graph, 1, 4, 0), dense(graph, 4, 1, 4), [0.0, 5.0, 0.0])
    assert res.deadlocked.tolist() == [True, True, False] and res.deadlocks == 1
    traj = res.traj
    assert traj.n_legs.tolist() == [1, 1, 4]
    legs = slice(traj.first_leg[2], None)
    wait_at = dict(zip(graph.net.node_ids[traj.tail[legs]].tolist(),
                       traj.wait_s[legs].tolist(), strict=True))
    assert wait_at == pytest.approx({0: 0.0, 1: 5.0, 2: 0.0, 3: 0.0}, abs=1e-9)
    assert traj.arrival_s[2] == pytest.approx(5.0 + 1200 / V30)
    assert bad_waits(zones, traj) == 0
    assert detect_encounters(zones, traj).empty


def line():
    return setup({1: (0, 0), 2: (0, 600)}, [(1, 2)])


def test_fixed_blocks_keep_aircraft_a_separation_away():
    graph, zones, model = line()
    last = int(zones.seg_piece_ptr[1]) - 1  # the piece at node 2
    res = fly(zones, model, dense(graph, 1), dense(graph, 2), [0.0],
              fixed_blocks=(np.array([last]), np.array([0.0]), np.array([100.0])))
    traj = res.traj
    # it enters the first piece close to the occupied one just as the block ends
    close = zones.close_idx[zones.close_ptr[last]:zones.close_ptr[last + 1]]
    total = float(zones.piece_s1[int(zones.seg_piece_ptr[1]) - 1])
    reach = traj.t_enter[0] + zones.piece_s0[close].min() / total * (traj.t_exit[0]
                                                                       - traj.t_enter[0])
    assert reach == pytest.approx(100.0 + EPS, abs=1e-9)
    assert traj.wait_s[0] > 0
    # and at 100 s it is a separation away from the occupied piece, in metres
    at = positions_at(traj, zones.lines, 100.0)[["x", "y"]].to_numpy()
    gap = piece_distance(at, at, zones.piece_p0[[last]], zones.piece_p1[[last]])[0]
    assert 60.0 <= gap <= 60.0 + 2 * zones.piece_m
    with pytest.raises(RoutingError, match="finite"):
        fly(zones, model, dense(graph, 1), dense(graph, 2), [0.0],
            fixed_blocks=(np.array([last]), np.array([0.0]), np.array([np.inf])))


def test_after_arrival_keeps_the_pieces_occupied_that_long():
    graph, zones, model = line()
    last = int(zones.seg_piece_ptr[1]) - 1
    o, d = dense(graph, 1, 2), dense(graph, 2, 1)
    t_a = 600 / V30
    free = fly(zones, model, o, d, [0.0, t_a + 1.0])
    assert free.traj.wait_s[1] == 0.0  # A has vacated node 2 when B leaves it
    roll = fly(zones, model, o, d, [0.0, t_a + 1.0],
               after_arrival=[(np.array([last]), 50.0), None])
    assert roll.traj.arrival_s[0] == pytest.approx(t_a)
    assert roll.traj.wait_s[1] == pytest.approx(49.0 + EPS, abs=1e-9)
    assert detect_encounters(zones, roll.traj).empty


def test_noise_is_the_aircrafts_own():
    graph, zones, model = line()
    noise = NoiseConfig(start_delay_mean_s=20.0, speed_deviation=0.2, seed=3)
    res = fly(zones, model, dense(graph, 1, 1), dense(graph, 2, 2), [0.0, 500.0], noise=noise,
              sample=7)
    drawn = sample_noise(noise, graph.net.n_segments, 7, 2)
    assert res.start_delay_s.tolist() == drawn.start_delay_s.tolist()
    assert res.traj.start_s.tolist() == pytest.approx([drawn.start_delay_s[0],
                                                       500.0 + drawn.start_delay_s[1]])
    assert res.traj.speed_m_s.tolist() == pytest.approx(
        (V30 * drawn.segment_factor[:, 0]).tolist(), rel=1e-12)
    assert (res.traj.sample == 7).all()


# --- LFPO at 70 movements per hour, under noise ------------------------------------------

@pytest.mark.airports
@pytest.mark.parametrize("mode", ["stretch", "chain", "book"])
def test_lfpo_reactive_flight_under_noise_is_separated_and_waits_only_where_allowed(
        lfpo_graph, caplog, mode):
    sim = SimulateConfig(pairs="operational",
                         noise=NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.1, seed=1))
    graph = lfpo_graph
    zones = ConflictZones.build(graph, sim.separation_m)
    model = TimeModel(graph, sim)
    traffic = draw_traffic(RouteTable(graph), 70, 1, sim, seed=5)
    o, d, t = traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0]
    plan = plan_fcfs(zones, model, o, d, t)
    open_loop = execute_open_loop(graph, plan.traj, sim=sim)
    assert len(detect_encounters(zones, open_loop)) > 0  # the noise does break the plan
    res = fly(zones, model, o, d, t, chain=mode == "chain", book=mode == "book")
    assert "still holding" not in caplog.text  # every deadlock was a cycle, found as it closed
    traj = res.traj
    assert detect_encounters(zones, traj).empty
    found = sampled_encounters(traj.legs_frame(graph), graph.net.segments, sim.separation_m,
                               dt=0.1)
    assert (found["min_distance_m"] >= sim.separation_m - PROJECTION_M).all()
    assert bad_waits(zones, traj) == 0
    if mode == "book":  # every chain booked whole from the gate: no stop en route
        assert en_route_waits(zones, traj).sum() == 0 and (traj.start_s > t + 1e-6).any()
    else:
        assert en_route_waits(zones, traj).sum() > 0  # it does hold en route (where allowed)
    # the same noise as the open-loop flight: same start delays, same speed on every leg
    done = ~res.deadlocked
    assert (traj.destination[done] == d[done]).all()
    assert (traj.start_s >= t + res.start_delay_s - 1e-9).all()
    same = np.repeat(done, traj.n_legs)
    assert np.allclose(traj.speed_m_s[same], open_loop.speed_m_s[np.repeat(done,
                                                                           open_loop.n_legs)],
                       rtol=1e-15)
    # a deadlocked aircraft stands where waiting is allowed
    assert waiting_allowed(zones, traj.destination[res.deadlocked]).all()
    assert res.deadlocks <= res.deadlocked.sum() / 2


@pytest.mark.airports
def test_lfpo_booking_whole_chains_beats_holding_en_route_under_noise(lfpo_graph):
    # runway use and noise, 3 seeded samples at 70/h: booking the whole taxi at the gate
    # keeps 60 m and the runways, and delays less than the chained rule's holds en route
    sim = SimulateConfig(pairs="operational",
                         noise=NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.1))
    graph = lfpo_graph
    zones = ConflictZones.build(graph, sim.separation_m)
    model = TimeModel(graph, sim)
    traffic = draw_traffic(RouteTable(graph), 70, 3, sim, seed=2)
    delay = {}
    for mode in ("chain", "book"):
        got = []
        for s in range(traffic.n_samples):
            o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
            ops = traffic.ops(zones, s, sim)
            res = fly(zones, model, o, d, t, sample=s, ops=ops, chain=mode == "chain",
                      book=mode == "book")
            assert not res.deadlocked.any()
            assert detect_encounters(zones, res.traj).empty
            assert runway_incursions(zones, res.traj, ops, d).empty
            got.append(res.traj.arrival_s - t - free_flow_s(model, o, d))
        delay[mode] = float(np.concatenate(got).mean())
    assert delay["book"] < 0.7 * delay["chain"]

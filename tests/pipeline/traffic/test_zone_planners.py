"""Zone planners: hand-made graphs with hand-computed delays, then seeded LFPO schedules.

Every plan is checked by :func:`pipeline.traffic.separation.detect_encounters`
(the exact detector, a different computation from the reservation table the
planners use) and for waits outside :func:`pipeline.traffic.zones.waiting_allowed`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import SimulateConfig, ZonesConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.geo import EARTH_RADIUS_M
from pipeline.router import RouteTable, astar
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_pbs import plan_pbs
from pipeline.traffic.plan_priority import plan_best_of_k, priority_orders
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import EPS, TimeModel, delays_s, free_flow_s, plan_in_order
from pipeline.traffic.zones import ConflictZones, waiting_allowed
from tests.graphs import M_PER_DEG_LAT, make_network

F = EARTH_RADIUS_M * math.pi / 180.0 / M_PER_DEG_LAT
V30 = 30 * KNOT_M_S
SIM = SimulateConfig()


def setup(nodes, segments):
    graph = StateGraph.build(make_network(nodes, segments))
    return graph, ConflictZones.build(graph, 60.0), TimeModel(graph, SIM)


def dense(graph: StateGraph, *ids: int) -> list[int]:
    return [graph.net.node_index(i) for i in ids]


def bad_waits(zones: ConflictZones, traj: Trajectories, turn_delay_s: float = 0.0) -> int:
    """En-route waits (not the gate delay, not a turn delay) where waiting is not allowed."""
    en_route = np.ones(len(traj.state), bool)
    en_route[traj.first_leg[traj.moved]] = False
    turn = np.where(traj.theta_deg > zones.graph.params.turn_threshold_deg, turn_delay_s, 0.0)
    waited = traj.wait_s - turn > 1e-9
    return int((waited & en_route & ~waiting_allowed(zones)[traj.tail]).sum())


@pytest.mark.parametrize("planner", [plan_fcfs, plan_sipp, plan_pbs])
def test_head_on_the_second_aircraft_waits_at_its_gate_until_the_first_vacates(planner):
    graph, zones, model = setup({1: (0, -250), 2: (0, 250)}, [(1, 2)])
    o, d = dense(graph, 1, 2), dense(graph, 2, 1)
    res = planner(zones, model, o, d, [0.0, 0.0])
    # aircraft 0 (first served; PBS: the first of the encounter's pair before the other)
    # drives 500 m in 500 / v and vacates node 2, where 1 appears
    assert res.traj.wait_s[0] == 0.0
    assert res.traj.wait_s[1] == pytest.approx(500 / V30 + EPS, abs=1e-9)
    assert res.delay_s.tolist() == pytest.approx([0.0, 500 / V30 + EPS], abs=1e-9)
    assert detect_encounters(zones, res.traj).empty


def test_following_from_one_gate_is_separated_to_the_piece():
    graph, zones, model = setup({2: (0, 0), 3: (600, 0)}, [(2, 3)])
    o, d = dense(graph, 2, 2), dense(graph, 3, 3)
    res = plan_fcfs(zones, model, o, d, [0.0, 0.0])
    # pieces are 10 F long; piece k is 60 m or more from piece 0 only from k = 8 (7 x 10 F =
    # 69.9 m, 6 x 10 F = 59.93 m < 60): the follower enters when the leader leaves piece 7
    assert res.traj.wait_s[1] == pytest.approx(80 / V30 + EPS, abs=1e-9)
    assert res.traj.wait_s[1] >= 60 / (V30 * F)  # never below the exact 60 m gap
    enc = detect_encounters(zones, res.traj)
    assert enc.empty


def test_crossing_without_a_shared_node_delays_the_second_by_about_the_exact_gap():
    graph, zones, model = setup({1: (-200, 0), 2: (200, 0), 3: (0, -200), 4: (0, 200)},
                                [(1, 2), (3, 4)])
    res = plan_fcfs(zones, model, dense(graph, 1, 3), dense(graph, 2, 4), [0.0, 0.0])
    exact = 60 * math.sqrt(2) / (V30 * F)  # closest approach v dt F / sqrt(2) = 60 m
    assert exact <= res.traj.wait_s[1] <= exact + 2 * 10 / V30 + 2 * EPS
    assert detect_encounters(zones, res.traj).empty
    # and the detector does see the encounter a plan 1 s shorter would have
    tight = build_trajectories(graph, res.traj.routes(), [0.0, 0.0],
                               waits=[np.array([0.0]), np.array([exact - 1.0])])
    assert len(detect_encounters(zones, tight)) == 1


def test_waits_happen_only_where_allowed_never_at_the_junction():
    # x axis: 1 (-300, 0) - 3 (0, 0) - 2 (300, 0); y axis: 8 (0, -350) - 9 (0, -150) - 3 - 4
    nodes = {1: (-300, 0), 3: (0, 0), 2: (300, 0), 8: (0, -350), 9: (0, -150), 4: (0, 200)}
    segs = [(1, 3), (3, 2), (8, 9), (9, 3), (3, 4)]
    graph, zones, model = setup(nodes, segs)
    allowed = dict(zip(graph.net.node_ids.tolist(), waiting_allowed(zones).tolist(),
                       strict=True))
    assert allowed[9] and not allowed[3]
    # aircraft 0 (served first) crosses the junction eastbound at 300 / v; aircraft 1
    # (northbound) would cross 50 / v = 3.24 s later, 50 / sqrt(2) = 35 m apart: it must fall
    # back to 60 sqrt(2) / (v F) = 5.50 s behind, waiting at its gate or at node 9
    exact = 60 * math.sqrt(2) / (V30 * F) - 50 / V30
    for planner in (plan_fcfs, plan_sipp):
        res = planner(zones, model, dense(graph, 1, 8), dense(graph, 2, 4), [0.0, 0.0])
        assert res.delay_s[0] == 0.0
        assert exact <= res.delay_s[1] <= exact + 2 * 10 / V30 + 2 * EPS
        assert bad_waits(zones, res.traj) == 0
        assert detect_encounters(zones, res.traj).empty
        legs = slice(res.traj.first_leg[1], None)
        wait_at = dict(zip(graph.net.node_ids[res.traj.tail[legs]].tolist(),
                           res.traj.wait_s[legs].tolist(), strict=True))
        assert wait_at[3] == 0.0  # never at the junction
        assert wait_at[8] + wait_at[9] == pytest.approx(res.delay_s[1], abs=1e-9)


def test_free_flow_is_the_fastest_route_not_the_cheapest():
    # A: 1 -> 2 -> 4, a 25 deg bend at 2 (under the 30 deg threshold: no slow-down, but
    # 2.5 s of turn penalty), 2 x 512.14 m; B: 1 -> 4 in one segment bent 28.1 deg
    # (no slow-down, no penalty), 2 x 515.39 m
    b = 500 * math.tan(math.radians(12.5))
    nodes = {1: (0, 0), 2: (b, 500), 4: (0, 1000)}
    graph, _, model = setup(nodes, [(1, 2), (2, 4), (1, 4, [(-125, 500)])])
    o, d = dense(graph, 1, 4)
    time_a, time_b = 2 * math.hypot(b, 500) / V30, 2 * math.hypot(125, 500) / V30
    assert time_a < time_b < time_a + 2.5  # 66.37 s, 66.79 s: B is cheaper, A is faster
    assert astar(graph, o, d).states.tolist() == [4]
    assert model.fastest_route(o, d) == [0, 2]
    assert model.fastest_s(o, d) == pytest.approx(time_a, rel=1e-12)
    assert build_trajectories(graph, [[0, 2]]).taxi_time_s[0] == pytest.approx(time_a)


# --- seeded LFPO schedules --------------------------------------------------------------

@pytest.fixture(scope="module")
def lfpo(lfpo_graph):
    zones = ConflictZones.build(lfpo_graph, 60.0)
    return lfpo_graph, zones, RouteTable(lfpo_graph)


def check_plan(zones: ConflictZones, res, traffic, s: int, turn_delay_s: float = 0.0) -> None:
    traj = res.traj
    assert traj.moved.all()
    assert detect_encounters(zones, traj).empty
    assert bad_waits(zones, traj, turn_delay_s) == 0
    assert (res.delay_s >= 0).all()
    assert (traj.start_s >= traffic.scheduled_s[s] - 1e-9).all()
    assert (traj.destination == traffic.destination[s]).all()
    assert (traj.origin == traffic.origin[s]).all()


@pytest.mark.airports
@pytest.mark.parametrize("pairs", ["random", "operational"])
def test_lfpo_plans_have_no_encounter_and_no_forbidden_wait(lfpo, pairs):
    graph, zones, routes = lfpo
    sim = SimulateConfig(pairs=pairs)
    model = TimeModel(graph, sim)
    traffic = draw_traffic(routes, 30, 2, sim, seed=7)
    shared = build_trajectories(graph, routes.routes(traffic.origin[0], traffic.destination[0]),
                                traffic.scheduled_s[0])
    assert len(detect_encounters(zones, shared)) > 0  # the schedule does hold conflicts
    cfg = ZonesConfig(best_of_k=3)
    for s in range(traffic.n_samples):
        args = (zones, model, traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s])
        fcfs = plan_fcfs(*args, sample=s)
        sipp = plan_sipp(*args, sample=s)
        best, tried = plan_best_of_k(*args, sample=s, cfg=cfg)
        pbs = plan_pbs(*args, sample=s, cfg=ZonesConfig(pbs_time_limit_s=120))
        assert pbs is not None
        for res in (fcfs, sipp, best, pbs):
            check_plan(zones, res, traffic, s)
        # FCFS keeps the fastest routes; best-of-K tries FCFS first, so it is never worse
        assert [r.tolist() for r in fcfs.traj.routes()] == [
            model.fastest_route(int(o), int(d))
            for o, d in zip(traffic.origin[s], traffic.destination[s], strict=True)]
        assert tried[0]["order"] == "fcfs"
        assert tried[0]["total_delay_s"] == pytest.approx(sipp.total_delay_s)
        assert best.total_delay_s == pytest.approx(
            min(t["total_delay_s"] for t in tried if t["total_delay_s"] is not None))


@pytest.mark.airports
def test_lfpo_best_of_k_stopping_orders_early_keeps_the_plan_every_order_to_the_end_gives(lfpo):
    # the oracle plans every order to the end (no bound) and keeps the least total delay
    graph, zones, routes = lfpo
    sim = SimulateConfig(pairs="operational")
    model = TimeModel(graph, sim)
    traffic = draw_traffic(routes, 40, 2, sim, seed=3)
    cfg = ZonesConfig(best_of_k=6)
    stopped = 0
    for s in range(traffic.n_samples):
        o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
        ops = traffic.ops(zones, s, sim)
        best, tried = plan_best_of_k(zones, model, o, d, t, sample=s, seed=11, cfg=cfg, ops=ops)
        free = free_flow_s(model, o, d)
        totals = []
        for _, order in priority_orders(t, free, cfg.best_of_k, 11 + s):
            traj, _, _ = plan_in_order(zones, model, o, d, t, order, sample=s, ops=ops)
            totals.append((float(delays_s(traj, free).sum()), traj))
        want = min(range(len(totals)), key=lambda k: (totals[k][0], k))
        assert np.array_equal(best.traj.arrival_s, totals[want][1].arrival_s)
        assert [r.tolist() for r in best.traj.routes()] == [
            r.tolist() for r in totals[want][1].routes()]
        for k, row in enumerate(tried):
            if row["total_delay_s"] is None:  # stopped: it could not have been kept
                stopped += 1
                assert totals[k][0] >= best.total_delay_s
            else:
                assert row["total_delay_s"] == pytest.approx(totals[k][0])
    assert stopped > 0  # the seeds do exercise the early stop


@pytest.mark.airports
def test_lfpo_plans_with_turn_delays_have_no_encounter(lfpo):
    # Nottingham's 5 s before each turn: a stop at the node that the planners must time
    graph, zones, routes = lfpo
    sim = SimulateConfig(pairs="operational", turn_delay_s=5.0)
    model = TimeModel(graph, sim)
    traffic = draw_traffic(routes, 30, 1, sim, seed=11)
    args = (zones, model, traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0])
    for res in (plan_fcfs(*args), plan_sipp(*args)):
        check_plan(zones, res, traffic, 0, turn_delay_s=5.0)
        assert (res.traj.wait_s[res.traj.theta_deg > 30.0] >= 5.0).all()


@pytest.mark.airports
def test_lfpo_one_aircraft_alone_flies_free_flow(lfpo):
    graph, zones, routes = lfpo
    model = TimeModel(graph, SIM)
    traffic = draw_traffic(routes, 30, 1, SIM, seed=3)
    for o, d, t in zip(traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0],
                       strict=True):
        res = plan_sipp(zones, model, [o], [d], [t])
        assert res.delay_s[0] == 0.0
        assert res.traj.taxi_time_s[0] == pytest.approx(model.fastest_s(int(o), int(d)))
        # never slower than the cost-optimal route (the free flow is the fastest)
        cheapest = build_trajectories(graph, routes.routes(np.array([o]), np.array([d])))
        assert res.traj.taxi_time_s[0] <= cheapest.taxi_time_s[0] + 1e-9


def test_priority_orders_are_permutations():
    orders = priority_orders([3.0, 1.0, 2.0], np.array([10.0, 30.0, 20.0]), 7, seed=5)
    names = [n for n, _ in orders]
    assert names[:4] == ["fcfs", "shortest_first", "longest_first", "latest_first"]
    got = {n: o.tolist() for n, o in orders}
    assert got["fcfs"] == [1, 2, 0] and got["shortest_first"] == [0, 2, 1]
    assert got["longest_first"] == [1, 2, 0] and got["latest_first"] == [0, 2, 1]
    assert all(sorted(o.tolist()) == [0, 1, 2] for _, o in orders)


def test_zone_table_pairs_every_method_on_the_same_traffic():
    from pipeline.traffic.experiment import Traffic
    from pipeline.traffic.zone_experiment import zone_table

    graph, zones, _ = setup({1: (0, -250), 2: (0, 250)}, [(1, 2)])
    o, d = dense(graph, 1, 2), dense(graph, 2, 1)
    traffic = Traffic(np.array([o]), np.array([d]), np.zeros((1, 2)))
    table = zone_table(zones, RouteTable(graph), traffic, SIM, ZonesConfig()).set_index("method")
    assert list(table.index) == ["shared", "fcfs", "sipp", "best_of_k", "pbs", "fcfs_open_loop",
                                 "reactive", "reactive_chain", "reactive_book"]
    # unplanned: the head-on encounter (1 per 2 movements), both aircraft in it, 0 m apart
    assert table.loc["shared", "encounters_per_100"] == 50.0
    assert table.loc["shared", "loss_share"] == 1.0
    assert table.loc["shared", "min_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert table.loc["shared", "delay_mean_s"] == 0.0
    wait = 500 / V30 + EPS  # the second waits at its gate until the first vacates
    # without noise (SIM's) the FCFS plan executed open loop is the plan itself
    for method in ("fcfs", "sipp", "best_of_k", "pbs", "fcfs_open_loop"):
        row = table.loc[method]
        assert row["encounters_per_100"] == 0.0 and row["unsolved"] == 0
        assert row["delay_mean_s"] == pytest.approx(wait / 2, abs=1e-9)
        assert row["makespan_s"] == pytest.approx(wait + 500 / V30, abs=1e-9)
        assert row["stops_per_aircraft"] == 0.0  # a gate delay is not a stop
        assert row["forbidden_waits"] == 0.0
    # the reactive layer holds the second at its gate until the first has vacated too,
    # chained or booked too (one stretch here)
    for method in ("reactive", "reactive_chain", "reactive_book"):
        row = table.loc[method]
        assert row["encounters_per_100"] == 0.0 and row["deadlocked_share"] == 0.0
        assert row["delay_mean_s"] >= wait / 2 - 1e-6 and row["forbidden_waits"] == 0.0

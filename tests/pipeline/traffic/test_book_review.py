"""Adversarial review of the booked reactive rule and the shield's held arrivals: ways
"60 m and the runways are kept" can break (``reactive_book``, ``traffic.shield: book``,
:meth:`~pipeline.traffic.reactive.Claims.hold_landing`).

Every flight is judged from outside, by the exact detector and the brute-force sampled
checker (sampled_separation.py), runway use by the sampled runway checker
(sampled_runways.py, an arrival landing when it leaves its exit: its trajectory's
start), waits by :func:`bad_waits`. A scenario that is not what it says raises
``ScenarioError`` (test_shield_review's :func:`_require`) rather than passing. Of the
three holes found, all are fixed (an arrival beaten at its exit by a same-instant commit,
a held arrival forgetting pruned runway use, an arrival crossing its own runway later
inside the next landing window) and their tests are regression tests. The other tests
found no hole and stay as coverage.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import NoiseConfig, SimulateConfig, TrafficConfig, ZonesConfig
from pipeline.cost_model import StateGraph
from pipeline.network import Network
from pipeline.rl.slots import candidates_needed
from pipeline.router import RouteTable
from pipeline.traffic.experiment import Traffic, draw_traffic
from pipeline.traffic.operations import ARRIVAL, DEPARTURE, NONE, runway_incursions
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_pbs import plan_pbs
from pipeline.traffic.plan_priority import plan_best_of_k
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.reactive import fly_reactive
from pipeline.traffic.traffic_env import AGENTS, Pool, TrafficEnv, World
from pipeline.traffic.traffic_env import HOLD as ENV_HOLD
from pipeline.traffic.zone_search import TimeModel, fan_out
from pipeline.traffic.zone_search import _layout as zones_layout
from pipeline.traffic.zones import ConflictZones
from tests.graphs import make_frames, make_network
from tests.pipeline.traffic.sampled_runways import runway_violations
from tests.pipeline.traffic.test_reactive import bad_waits, en_route_waits
from tests.pipeline.traffic.test_shield_review import (
    _fly,
    _losses,
    _require,
    _runway_bad,
    mid_grid,
)
from tests.pipeline.traffic.test_traffic_env import N_MAX, SIM, Rule, _graph, _traffic


@pytest.fixture(autouse=True)
def _one_thread():
    from pipeline.rl.policy import one_thread

    with one_thread():
        yield


# ----------------------------------------------------------------------------- holes

def _beaten_at_its_exit(shield: str, with_b: bool = True):
    # runway W(1) - Y(11) - X(2) - E(3); the arrival A (index 1) leaves it at X at 200 s
    # for S(5) by the junction J(4). B (index 0) is ready at its gate P(6) at 200 s too and
    # crosses J west to east to M(7), reaching J as A would: both see their moves free at
    # 200 s, B commits first and A's re-check in _shield_act fails. K is ready at 181 s at
    # N(9) for N - Q(12) - Y - Z(10) across the runway 700 m west of X: its chain is free
    # of A's landing window [90, 200] and it comes within 60 m of the runway at ~202 s.
    nodes = {1: (-1500.0, 0.0), 11: (-700.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0),
             4: (0.0, -200.0), 5: (0.0, -600.0), 6: (-200.0, -200.0), 7: (400.0, -200.0),
             9: (-700.0, 400.0), 12: (-700.0, 100.0), 10: (-700.0, -400.0)}
    graph = _graph(nodes, [(1, 11), (11, 2), (2, 3), (2, 4), (4, 5), (6, 4), (4, 7), (9, 12),
                           (12, 11), (11, 10)], runway=(0, 1, 2))
    b = (6, 7, 200.0) if with_b else (6, 7, 400.0)
    traffic = _traffic(graph, [b, (2, 5, 200.0), (9, 10, 181.0)],
                       role=[NONE, ARRIVAL, NONE], runway=[0, 0, 0], refs=("09/27",))
    zones, trajs, env = _fly(graph, traffic, Rule(react=False), TrafficConfig(shield=shield))
    _require(bool(env.terminated.all()), "all arrive")
    return graph, zones, traffic, trajs[0], env


@pytest.mark.parametrize("shield", ["stretch", "chain", "book"])
def test_an_arrival_beaten_at_its_exit_by_a_same_instant_commit_keeps_its_runway(shield):
    graph, zones, traffic, traj, _ = _beaten_at_its_exit(shield)
    # (as reviewed: A leaves at 200 s + traffic.hold_s, never put in env._in_air)
    _require(float(traj.start_s[1]) > 200.0, "A is beaten: it does not leave at 200 s")
    _require(_losses(graph, zones, traj) == (0, 0), "60 m separation itself holds")
    legs = traj.legs_frame(graph)
    k = legs[legs["aircraft"] == 2]
    _require(float(k["t_enter_s"].min()) < 200.0 < float(k["t_exit_s"].max()),
             "K crosses the runway just after A's scheduled landing")
    # the control: without B, A leaves at 200 s and K's crossing is clear of its window
    c_graph, c_zones, c_traffic, c_traj, _ = _beaten_at_its_exit(shield, with_b=False)
    _require(float(c_traj.start_s[1]) == pytest.approx(200.0), "unbeaten, A leaves at 200 s")
    _require(_runway_bad(c_graph, c_zones, c_traffic, 0, c_traj).empty,
             "unbeaten, nobody is on the runway in A's window")
    bad = _runway_bad(graph, zones, traffic, 0, traj)
    assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])


def _pruned_behind_a_truncation(filler_ready_s: float):
    # runway W(1) - Y(11) - X(2) - X3(22) - E(3). The arrival A (index 1) leaves it at X at
    # 200 s for S(5) by J(4); B (index 0) drives S -> J -> P(6) from 190 s, head-on on A's
    # stretch, so A is held in the air at 200 s. C (index 3, ready 75 s) drives from G(13)
    # 2 km north to the holding position H(14), 55 m north of the runway at X3, and waits
    # there open-ended (its crossing H - X3 - T(15) - T2(16) is blocked by D, index 4,
    # head-on on T2 - T): while C's open-ended claim lies on the runway, hold_landing
    # claims nothing (inf) and A asks again later. K (index 2) crosses the runway at Y
    # from 181 s, committed against A's old landing window [90, 200] (nothing of A is
    # claimed meanwhile). C is truncated (traffic.max_taxi_s = 160 s) at 235 s and its
    # claims end then; L (index 5), far away, decides at ``filler_ready_s``: its
    # Claims.earliest prunes every batch that ended before (K's crossing, C's cut
    # claim). A asks again at ~246 s, when B has passed.
    nodes = {1: (-1500.0, 0.0), 11: (-700.0, 0.0), 2: (0.0, 0.0), 22: (700.0, 0.0),
             3: (1500.0, 0.0), 4: (0.0, -200.0), 5: (0.0, -1200.0), 6: (-400.0, -200.0),
             9: (-700.0, 400.0), 12: (-700.0, 100.0), 10: (-700.0, -100.0),
             13: (700.0, 2000.0), 21: (700.0, 72.0), 14: (700.0, 55.0), 15: (700.0, -200.0),
             16: (700.0, -2000.0), 17: (700.0, -3700.0), 18: (1100.0, -200.0),
             19: (-2500.0, -1500.0), 20: (-2500.0, -2500.0)}
    segments = [(1, 11), (11, 2), (2, 22), (22, 3), (2, 4), (4, 5), (4, 6), (9, 12), (12, 11),
                (11, 10), (13, 21), (21, 14), (14, 22), (22, 15), (15, 16), (16, 17), (15, 18),
                (19, 20)]
    node_frame, seg_frame = make_frames(nodes, segments)
    seg_frame.loc[[0, 1, 2, 3], "aeroway"] = "runway"
    seg_frame.loc[[0, 1, 2, 3], "ref"] = "09/27"
    node_frame.loc[node_frame["node_id"] == 14, "kind"] = "holding_position"
    graph = StateGraph.build(Network.from_frames(node_frame, seg_frame))
    traffic = _traffic(graph, [(5, 6, 190.0), (2, 5, 200.0), (9, 10, 181.0), (13, 16, 75.0),
                               (17, 18, 70.0), (19, 20, filler_ready_s)],
                       role=[NONE, ARRIVAL, NONE, NONE, NONE, NONE], runway=[0] * 6,
                       refs=("09/27",))
    zones, trajs, env = _fly(graph, traffic, Rule(react=False),
                             TrafficConfig(shield="chain", max_taxi_s=160.0))
    return graph, zones, traffic, trajs[0], env


def test_a_held_arrival_remembers_who_used_its_runway_while_it_waited() -> None:
    graph, zones, traffic, traj, env = _pruned_behind_a_truncation(240.0)
    _require(1 in env._in_air[0], "A is held in the air")
    _require(bool(env.truncated[0, 3]) and int(traj.n_legs[3]) == 2
             and int(graph.net.node_ids[traj.destination[3]]) == 14,
             "C waited at H until truncated")
    legs = traj.legs_frame(graph)
    k = legs[legs["aircraft"] == 2]
    _require(200.0 < float(k["t_exit_s"].max()) < 235.0, "K crossed after 200 s, before 235 s")
    # (as reviewed: A leaves its exit at ~246 s, just after L decided, and arrives)
    _require(not float(traj.start_s[1]) <= 235.0, "A was held in the air while C waited")
    _require(_losses(graph, zones, traj) == (0, 0), "60 m separation itself holds")
    # the control: L deciding after A asks again prunes nothing A needs: A lands after C's
    # truncation, clear of K's crossing
    c = _pruned_behind_a_truncation(400.0)
    _require(float(c[3].start_s[1]) > 235.0 + TrafficConfig().hold_s, "no prune: A lands later")
    _require(_runway_bad(c[0], c[1], c[2], 0, c[3]).empty, "no prune: the runway is kept")
    bad = _runway_bad(graph, zones, traffic, 0, traj)
    assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])


# ------------------------------------------------------------------ adversarial coverage

def _random_step(td, gen: torch.Generator, slow: float, hold: float) -> torch.Tensor:
    """Random allowed actions: each go move weight 1, each slow move ``slow``, the hold
    ``hold`` (the last action)."""
    mask = td[AGENTS, "action_mask"]
    weights = mask.float()
    weights[..., 1:-1:2] *= slow
    weights[..., -1] *= hold
    weights = weights + 1e-12 * (~mask).float()
    flat = torch.multinomial(weights.reshape(-1, mask.shape[-1]), 1, generator=gen)
    return flat.reshape(mask.shape[:-1])


def _fly_counting(graph: StateGraph, traffic: Traffic, cfg: TrafficConfig, noise: NoiseConfig,
                  seed: int, slow: float, hold: float, sim: SimulateConfig = SIM,
                  n_max: int = N_MAX) -> tuple[ConflictZones, TrafficEnv, Pool, dict[str, int]]:
    """Every sample of ``traffic`` flown at once by a random policy; counts of what the
    booking did: ``holds`` (steps an aircraft held for a booked chain), ``cut`` (aircraft
    truncated with a booked chain still ahead: during its booked hold or inside it),
    ``together`` (steps with several aircraft of an episode deciding)."""
    zones = ConflictZones.build(graph, sim.separation_m)
    world = World.build("REVIEW", graph, zones, traffic.destination.ravel(), traffic.refs, sim,
                        n_max)
    pool = Pool.of(traffic, graph.net.n_segments, noise.start_delay_mean_s,
                   noise.speed_deviation, noise.seed)
    n_env = traffic.n_samples
    env = TrafficEnv(world, [pool], cfg, n_env, record=True, observe_all=False)
    env.start_samples(torch.ones(n_env, dtype=torch.bool), torch.arange(n_env))
    td, gen = env._out(None), torch.Generator().manual_seed(seed)
    counts = {"holds": 0, "cut": 0, "together": 0}
    while not bool(td["done"].all()):
        ahead = {(e, i) for e in range(n_env) for i in range(traffic.n_aircraft)
                 if env._left[e][i]}
        counts["together"] += int((td[AGENTS, "deciding"][..., 0].sum(1) > 1).sum())
        td = env.step(td.set((AGENTS, "action"), _random_step(td, gen, slow, hold)))["next"]
        for e, i in ahead:
            if bool(env.truncated[e, i]) and not bool(env.deadlocked[e, i]):
                counts["cut"] += 1
        counts["holds"] += sum(1 for e in range(n_env) for i in range(traffic.n_aircraft)
                               if env._left[e][i] and int(env.phase[e, i]) == ENV_HOLD)
    return zones, env, pool, counts


def _judge(graph: StateGraph, zones: ConflictZones, env: TrafficEnv, pool: Pool,
           sim: SimulateConfig = SIM, runways: bool = False) -> None:
    """Every episode: no loss by either checker, no wait where waiting is not allowed, no
    start before the scheduled time plus the start delay, the arrived at their destination
    (and, ``runways``, the runway checker's ticks empty)."""
    traffic = pool.traffic
    for e in range(traffic.n_samples):
        traj = env.trajectories(e, e)
        assert _losses(graph, zones, traj, sim) == (0, 0)
        assert bad_waits(zones, traj) == 0
        ready = traffic.scheduled_s[e] + pool.start_delay_s[e].numpy()
        moved = traj.moved
        assert (traj.start_s[moved] >= ready[moved] - 1e-6).all()
        done = env.terminated[e].numpy()
        assert (traj.destination[done] == traffic.destination[e][done]).all()
        if runways:
            bad = _runway_bad(graph, zones, traffic, e, traj, sim)
            cut = env.truncated[e].numpy() | env.deadlocked[e].numpy()
            # a departure cut before it lined up never took off (the checker's blind spot)
            never = [i for i in np.flatnonzero(cut) if traj.destination[i]
                     != traffic.destination[e][i]]
            bad = bad[~bad["user"].isin(never)]
            assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_policies_booking_on_a_grid_truncated_mid_booking_keep_separation(seed) -> None:
    """Book mode, random policies that often go slow or hold (``slow`` weight 2, hold 1)
    on the 4 x 4 grid with waiting points, 14 aircraft in 240 s under start delays and
    speed noise, ``traffic.max_taxi_s`` short enough to cut booked aircraft during their
    booked hold or inside their chain (claims released): no loss, no wait where waiting
    is not allowed, nobody starts before it is ready."""
    graph = mid_grid()
    sim = SimulateConfig(pairs="random", horizon_s=240.0)
    traffic = draw_traffic(RouteTable(graph), 14, 3, sim, seed=10 + seed)
    noise = NoiseConfig(start_delay_mean_s=20.0, speed_deviation=0.15, seed=seed)
    zones, env, pool, counts = _fly_counting(
        graph, traffic, TrafficConfig(shield="book", max_taxi_s=110.0), noise, seed,
        slow=2.0, hold=1.0)
    _require(counts["holds"] > 0, "some aircraft hold for a booked chain")
    _require(counts["cut"] > 0, "some are truncated with a booked chain ahead")
    _judge(graph, zones, env, pool)


def _runway_layout() -> StateGraph:
    # runway W(1) - Y(11) - X(2) - E(3), its exit X to J(4) (S(5) south, P(6) west, M(7)
    # east), a crossing N(9) - Q(12) - Y - Z(10) and a departure gate G(8) south of W
    nodes = {1: (-1500.0, 0.0), 11: (-700.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0),
             4: (0.0, -200.0), 5: (0.0, -600.0), 6: (-200.0, -200.0), 7: (400.0, -200.0),
             9: (-700.0, 400.0), 12: (-700.0, 100.0), 10: (-700.0, -400.0),
             8: (-1500.0, -150.0)}
    return _graph(nodes, [(1, 11), (11, 2), (2, 3), (2, 4), (4, 5), (6, 4), (4, 7), (9, 12),
                          (12, 11), (11, 10), (8, 1)], runway=(0, 1, 2))


@pytest.mark.parametrize("mode", ["stretch", "chain", "book"])
def test_reactive_arrivals_deciding_at_their_window_keep_the_runway_on_a_small_layout(mode):
    """The reactive layer with runway use (arrivals decide at their landing window's
    start, departures take off, aircraft cross the runway and the exit's junction), 7
    aircraft within 160 s, random times and noise, 12 draws: no loss, no runway use
    inside another's occupancy (the sampled runway checker, an arrival's window ending
    at its trajectory's start), nobody starts before it is ready, no wait where waiting
    is not allowed; some arrivals are held in the air."""
    graph = _runway_layout()
    zones = ConflictZones.build(graph, SIM.separation_m)
    model = TimeModel(graph, SIM)
    pairs = [(6, 7), (2, 5), (9, 10), (8, 1), (5, 6), (2, 6), (10, 9)]
    role = [NONE, ARRIVAL, NONE, DEPARTURE, NONE, ARRIVAL, NONE]
    rng = np.random.default_rng(0)
    held = 0
    for trial in range(12):
        t = rng.uniform(100.0, 260.0, len(pairs))
        traffic = _traffic(graph, [(a, b, float(s)) for (a, b), s in zip(pairs, t, strict=True)],
                           role=role, runway=[0] * len(pairs), refs=("09/27",))
        ops = traffic.ops(zones, 0, SIM)
        routes = [model.fastest_route(o, d) for o, d in zip(traffic.origin[0],
                                                             traffic.destination[0], strict=True)]
        noise = NoiseConfig(start_delay_mean_s=float(rng.choice([0.0, 20.0])),
                            speed_deviation=float(rng.choice([0.0, 0.15])), seed=trial)
        res = fly_reactive(zones, model, routes, traffic.scheduled_s[0], noise, ops=ops,
                           chain=mode == "chain", book=mode == "book")
        traj = res.traj
        ready = traffic.scheduled_s[0] + res.start_delay_s
        held += int((traj.start_s[[1, 5]] > ready[[1, 5]] + 1e-6).sum())
        assert not res.deadlocked.any()
        assert _losses(graph, zones, traj) == (0, 0)
        assert _runway_bad(graph, zones, traffic, 0, traj).empty
        assert (traj.start_s >= ready - 1e-9).all()
        assert bad_waits(zones, traj) == 0
    _require(held > 0, "some arrivals are held in the air")


def test_booking_at_two_waiting_points_head_on_books_past_the_deadlock() -> None:
    # test_reactive's chain (0 - 1 - 2 - 3 - 4, waiting points 1, 2, 3): A 1 -> 4 and
    # B 4 -> 1 leave at 0 and deadlock at 2 and 3 under the stretch rule; booked, B's
    # whole chain is booked after A's: nobody is removed, B waits at its gate only
    graph = StateGraph.build(make_network({0: (0, -300), 1: (0, 0), 2: (0, 300),
                                           3: (0, 600), 4: (0, 900)},
                                          [(0, 1), (1, 2), (2, 3), (3, 4)]))
    zones, model = ConflictZones.build(graph, 60.0), TimeModel(graph, SIM)
    o = [graph.net.node_index(i) for i in (1, 4, 1)]
    d = [graph.net.node_index(i) for i in (4, 1, 4)]
    routes = [model.fastest_route(a, b) for a, b in zip(o, d, strict=True)]
    stretch = fly_reactive(zones, model, routes, [0.0, 0.0, 100.0])
    _require(stretch.deadlocked.tolist() == [True, True, False], "the stretch rule deadlocks")
    res = fly_reactive(zones, model, routes, [0.0, 0.0, 100.0], book=True)
    traj = res.traj
    assert not res.deadlocked.any() and res.deadlocks == 0
    assert traj.n_legs.tolist() == [3, 3, 3]
    assert traj.start_s[1] >= traj.arrival_s[0] - 1e-6  # B books after A has arrived
    assert _losses(graph, zones, traj) == (0, 0)
    assert en_route_waits(zones, traj).sum() == 0  # booked whole: no stop en route
    assert bad_waits(zones, traj) == 0


@pytest.mark.airports
@pytest.mark.parametrize("mode", ["chain", "book"])
def test_lfpo_reactive_with_runway_use_at_300_per_hour_keeps_separation_and_runways(
        lfpo_graph, caplog, mode):
    """LFPO, 100 movements in 20 minutes (300/h), runway use, start delays (mean 60 s)
    and speed noise 0.15: both checkers, the sampled runway checker, no early start,
    waits only where allowed, nobody left holding."""
    graph = lfpo_graph
    sim = SimulateConfig(pairs="operational", horizon_s=1200.0,
                         noise=NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.15, seed=7))
    zones, model = ConflictZones.build(graph, sim.separation_m), TimeModel(graph, sim)
    traffic = draw_traffic(RouteTable(graph), 100, 1, sim, seed=11)
    o, d, t = traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0]
    ops = traffic.ops(zones, 0, sim)
    routes = [model.fastest_route(a, b) for a, b in zip(o, d, strict=True)]
    res = fly_reactive(zones, model, routes, t, ops=ops, chain=mode == "chain",
                       book=mode == "book")
    traj = res.traj
    assert "still holding" not in caplog.text
    _require(bool((traj.start_s > t + res.start_delay_s + 1.0).any()), "some are held")
    assert _losses(graph, zones, traj, sim) == (0, 0)
    assert _runway_bad(graph, zones, traffic, 0, traj, sim).empty
    assert (traj.start_s >= t + res.start_delay_s - 1e-9).all()
    assert bad_waits(zones, traj) == 0
    assert not res.deadlocked.any()


@pytest.mark.airports
def test_lfpo_random_policies_booking_with_runway_use_keep_separation_and_runways(lfpo_graph):
    """The env's book shield at LFPO, 30 movements in 15 minutes (120/h) with runway use,
    start delays and speed noise, a random policy that goes slow and holds often, and
    ``traffic.max_taxi_s`` cutting some: both checkers, the runway checker, no early start,
    waits only where allowed."""
    graph = lfpo_graph
    sim = SimulateConfig(pairs="operational", horizon_s=900.0)
    traffic = draw_traffic(RouteTable(graph), 30, 2, sim, seed=202)
    noise = NoiseConfig(start_delay_mean_s=30.0, speed_deviation=0.1, seed=2)
    n_max = int(candidates_needed(graph).max(initial=1))
    zones, env, pool, counts = _fly_counting(graph, traffic,
                                             TrafficConfig(shield="book", max_taxi_s=600.0),
                                             noise, 2, slow=1.0, hold=1.0, sim=sim, n_max=n_max)
    _require(counts["holds"] > 0, "some aircraft hold for a booked chain")
    _require(sum(len(s) for s in env._in_air) > 0, "some arrivals are held in the air")
    _judge(graph, zones, env, pool, sim, runways=True)


# ------------------------------------------- a hole of rule and checker alike, now closed

def _crossing_its_own_runway(mode: str):
    # runway W(1) - Y(11) - X(2) - E(3); two arrivals on it leave at X: J (index 0) at
    # 200 s for N(9), south to J(4), west to P(6), then north across its own runway at Y,
    # 700 m west of X (~377 - 392 s); I (index 1) at 420 s for S(5): its landing window
    # [310, 420] covers J's crossing. Same-runway arrivals used to ignore each other's
    # claims and their runway's landing windows for their whole route; now only while
    # they vacate it (operations.vacating_legs: J's first leg, X-J, is clear of it).
    nodes = {1: (-1500.0, 0.0), 11: (-700.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0),
             4: (0.0, -200.0), 5: (0.0, -600.0), 6: (-700.0, -200.0), 12: (-700.0, 100.0),
             9: (-700.0, 400.0)}
    graph = _graph(nodes, [(1, 11), (11, 2), (2, 3), (2, 4), (4, 5), (4, 6), (6, 11), (11, 12),
                           (12, 9)], runway=(0, 1, 2))
    zones = ConflictZones.build(graph, SIM.separation_m)
    traffic = _traffic(graph, [(2, 9, 200.0), (2, 5, 420.0)], role=[ARRIVAL, ARRIVAL],
                       runway=[0, 0], refs=("09/27",))
    if mode.startswith("env-"):
        _, trajs, _ = _fly(graph, traffic, Rule(react=False), TrafficConfig(shield=mode[4:]))
        return graph, zones, traffic, trajs[0]
    model = TimeModel(graph, SIM)
    routes = [model.fastest_route(o, d) for o, d in zip(traffic.origin[0],
                                                         traffic.destination[0], strict=True)]
    ops = traffic.ops(zones, 0, SIM)
    res = fly_reactive(zones, model, routes, traffic.scheduled_s[0], ops=ops,
                       chain=mode == "chain", book=mode == "book")
    return graph, zones, traffic, res.traj


@pytest.mark.parametrize("mode", ["stretch", "chain", "book", "env-chain", "env-book"])
def test_an_arrival_crossing_its_own_runway_later_stays_out_of_the_next_landing(mode) -> None:
    """J, once clear of its runway, crosses it again only outside I's landing window
    (it waits at P, or lands later when it books its whole chain), by the sampled runway
    checker (arrivals of the runway excepted only while they vacate), by its intruder
    test with J as a plain aircraft, and by the product's counter."""
    graph, zones, traffic, traj = _crossing_its_own_runway(mode)
    assert traj.start_s[1] == pytest.approx(420.0)  # I lands on time
    _require(bool(traj.start_s[0] >= 200.0 - 1e-9), "J lands no earlier than scheduled")
    assert _losses(graph, zones, traj) == (0, 0)
    bad = _runway_bad(graph, zones, traffic, 0, traj)
    assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])
    legs = traj.legs_frame(graph)
    j = legs[legs["aircraft"] == 0]
    _require(len(j) == 5, "J drives its whole route, across its runway at Y")
    at_y = float(j["t_exit_s"].iloc[2])
    assert not 310.0 - 1e-6 < at_y < 420.0, "J reaches the runway at Y outside I's window"
    # the checker's intruder test with J as a plain aircraft (its own window unchecked)
    bad = runway_violations(legs, graph.net.segments, np.array([NONE, ARRIVAL]),
                            ["09/27", "09/27"], traj.start_s.copy(), takeoff_s=SIM.takeoff_s,
                            landing_s=SIM.landing_s, final_approach_s=SIM.final_approach_s)
    assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])
    assert runway_incursions(zones, traj, traffic.ops(zones, 0, SIM)).empty


@pytest.mark.parametrize("planner", ["fcfs", "sipp", "best_of_k", "pbs"])
def test_planned_arrival_crossing_its_own_runway_later_stays_out_of_the_next_landing(
        planner) -> None:
    """The planners' rule is the same: J's legs once clear of its runway are planned
    with its runway's landing windows reserved (they used to be planned without them
    all the way: J crossed at Y inside I's window)."""
    graph, zones, traffic, _ = _crossing_its_own_runway("stretch")
    model = TimeModel(graph, SIM)
    ops = traffic.ops(zones, 0, SIM)
    args = (zones, model, traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0])
    if planner == "fcfs":
        plan = plan_fcfs(*args, ops=ops)
    elif planner == "sipp":
        plan = plan_sipp(*args, ops=ops)
    elif planner == "best_of_k":
        plan, _ = plan_best_of_k(*args, ops=ops)
    else:
        found = plan_pbs(*args, ops=ops)
        assert found is not None
        plan = found
    traj = plan.traj
    assert _losses(graph, zones, traj) == (0, 0)
    bad = _runway_bad(graph, zones, traffic, 0, traj)
    assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])
    assert runway_incursions(zones, traj, ops).empty
    j = traj.legs_frame(graph).query("aircraft == 0")
    _require(len(j) == 5, "J drives its whole route, across its runway at Y")
    assert not 310.0 - 1e-6 < float(j["t_exit_s"].iloc[2]) < 420.0


@pytest.mark.airports
@pytest.mark.parametrize("method", ["fcfs", "reactive_book"])
def test_eham_arrivals_crossing_their_runway_later_wait_for_its_landings(eham_graph, method):
    """EHAM 40/h, samples 0 and 2 of seed 0 (the planners' table's): some arrivals' fastest
    routes come back within 60 m of the runway they landed on after clearing it. Before
    the vacating rule FCFS put one of them inside the next landing window in each sample
    (and reactive_book too); the sampled runway checker judges the flights."""
    graph = eham_graph
    sim, zcfg = SimulateConfig(pairs="operational", seed=0, horizon_s=3600.0), ZonesConfig()
    zones = ConflictZones.build(graph, sim.separation_m, piece_m=zcfg.piece_m,
                                strip_half_width_m=zcfg.strip_half_width_m)
    model = TimeModel(graph, sim)
    traffic = draw_traffic(RouteTable(graph), 40, 5, sim, seed=0)
    pieces = zones_layout(zones)[0]
    for s in (0, 2):
        o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
        ops = traffic.ops(zones, s, sim)
        routes = [model.fastest_route(int(a), int(b)) for a, b in zip(o, d, strict=True)]
        back = [i for i, r in enumerate(routes) if ops.role[i] == ARRIVAL and any(
            _near_runway(zones, ops, i, pieces[st]) for st in r[ops.vacating(i, r):])]
        _require(bool(back), f"sample {s}: an arrival comes back to its runway")
        if method == "fcfs":
            traj = plan_fcfs(zones, model, o, d, t, sample=s, cfg=zcfg, ops=ops).traj
        else:
            traj = fly_reactive(zones, model, routes, t, sim.noise, sample=s, ops=ops,
                                book=True).traj
        refs = [traffic.refs[int(r)] if r >= 0 else None for r in traffic.runway[s]]
        bad = runway_violations(traj.legs_frame(graph), graph.net.segments, traffic.role[s],
                                refs, traj.start_s.copy(),
                                takeoff_s=sim.takeoff_s, landing_s=sim.landing_s,
                                final_approach_s=sim.final_approach_s)
        assert bad.empty, bad.groupby(["user", "intruder"])["t_s"].agg(["min", "max"])
        assert runway_incursions(zones, traj, ops).empty


def _near_runway(zones, ops, i: int, state_pieces: np.ndarray) -> bool:
    """Whether one of these pieces is within separation of arrival i's runway's pieces."""
    runway = ops.pieces[int(ops.runway[i])]
    near = fan_out(zones, runway, np.zeros(len(runway)), np.zeros(len(runway)))[0]
    return bool(np.isin(state_pieces, near).any())

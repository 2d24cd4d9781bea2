"""The one episode record and its clock, on a hand-made graph with hand-checked seconds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.network import Network
from pipeline.rl.env import TaxiEnv
from pipeline.rl.episode import Episodes, step_limit
from pipeline.rl.policy import oracle_act, run_batch
from pipeline.rl.scenarios import build_tables
from pipeline.traffic.multi_env import MultiTaxiEnv
from pipeline.traffic.trajectory import build_trajectories
from tests.graphs import make_network

# 1 (0, 0) -> 2 (0, 100) straight north, then east to 3 (100, 100) on a 5 kt stand link.
NODES = {1: (0, 0), 2: (0, 100), 3: (100, 100)}
SEGMENTS = [(1, 2), (2, 3)]
# hand-checked: 100 m at 30 kt, then 100 m at min(10 kt turn speed, 5 kt limit)
DRIVE_S = 100 / (30 * KNOT_M_S) + 100 / (5 * KNOT_M_S)
COST_S = DRIVE_S + 0.1 * 90  # the 90-degree turn penalty is cost, not time


def graph() -> StateGraph:
    net = make_network(NODES, SEGMENTS)
    net.segments["speed_limit_kt"] = [30.0, 5.0]
    return StateGraph.build(Network.from_frames(net.nodes, net.segments))


def tables_to(node_id: int):
    g = graph()
    return g, build_tables([("L", g)], 5, destinations=[np.array([g.net.node_index(node_id)])],
                           departures_per_destination=4)


def test_the_clock_counts_driving_seconds_of_the_speed_rule() -> None:
    g, tables = tables_to(3)
    ap = tables.airports[0]
    start = torch.as_tensor(ap.departure_state([g.net.node_index(1)]))
    run = run_batch(oracle_act, tables, start, torch.tensor([0]))
    assert run.reached.tolist() == [True]
    assert run.clock_s[0] == pytest.approx(DRIVE_S)
    assert run.cost[0] == pytest.approx(COST_S)
    states = run.moved[0][run.moved[0] >= 0] - ap.state_offset
    timed = build_trajectories(g, [states])  # simulate's clock: the same seconds
    assert timed.taxi_time_s[0] == pytest.approx(DRIVE_S)


def test_invalid_actions_and_waits_leave_the_aircraft_in_place() -> None:
    _, tables = tables_to(3)
    ep = Episodes.empty((2,))
    start = torch.as_tensor(tables.airports[0].departure_state([0, 0]))
    ep.start(slice(None), tables, start, torch.tensor([0, 0]), alpha=2.0)
    assert ep.sp_nodes.tolist() == [3, 3] and ep.limit.tolist() == [6, 6]
    rows = torch.tensor([0, 1])
    nxt = tables.slots[start, 0]
    ep.advance(rows, tables, torch.tensor([0, 0]), torch.stack([nxt[0], start[1]]),
               torch.tensor([-0.5, -5.0]), torch.tensor([True, False]))
    assert ep.state.tolist() == [int(nxt[0]), int(start[1])]
    assert ep.clock_s[0] == pytest.approx(100 / (30 * KNOT_M_S)) and ep.clock_s[1] == 0
    assert ep.invalid.tolist() == [0, 1] and ep.steps.tolist() == [1, 1]
    ep.wait(torch.tensor([1]), 5.0)
    assert ep.clock_s[1] == 5.0 and ep.state[1] == start[1]


def test_step_limit_and_alpha() -> None:
    assert step_limit(torch.tensor([3, 7]), 1.0).tolist() == [3, 7]
    ep = Episodes.empty((1,))
    ep.sp_nodes[:] = 10
    ep.set_alpha(2.5)
    assert ep.limit.tolist() == [25]


def test_single_and_multi_aircraft_envs_publish_the_clock() -> None:
    _, tables = tables_to(3)
    env = TaxiEnv(tables, 4, seed=0)
    td = env.reset()
    assert (td["clock_s"] == 0).all()
    td["action"] = td["observation"].argmax(-1)
    out = env.step(td)["next"]
    assert (out["clock_s"] > 0).all()
    assert torch.equal(out["clock_s"][:, 0], env.episodes.clock_s)
    multi = MultiTaxiEnv(tables, n_agents=2, num_envs=2, seed=0)
    td = multi.reset()
    td["agents", "action"] = td["agents", "observation"].argmax(-1)
    out = multi.step(td)["next"]
    assert out["agents", "clock_s"].shape == (2, 2, 1)
    assert (out["agents", "clock_s"] > 0).all()

"""The batched taxi env: specs, a hand-checked scripted walk, agreement with the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import GraphError, TrainingError
from pipeline.rl.env import TaxiEnv
from pipeline.rl.reference_env import ReferenceTaxiEnv
from pipeline.rl.scenarios import build_tables
from tests.graphs import make_network
from tests.pipeline.rl.nets import grid_graph, loop_graph

STRAIGHT = 100 / (30 * KNOT_M_S)          # 100 m at 30 kt
TURN = 100 / (10 * KNOT_M_S) + 0.1 * 90   # 100 m at 10 kt after a 90 degree turn


def _loop_env(alpha: float = 1.0) -> TaxiEnv:
    graph = loop_graph()
    tables = build_tables([("LOOP", graph)], 5, destinations=[np.array([4])],
                          departures_per_destination=0)
    tables = tables.with_pairs([tables.airports[0].departure_state(0)], [0])
    return TaxiEnv(tables, 1, alpha=alpha)


def _step(env: TaxiEnv, td, action: int):
    td["action"] = torch.tensor([action])
    return env.step(td)["next"]


def test_specs_hold_for_a_batch() -> None:
    tables = build_tables([("GRID", grid_graph())], 5, departures_per_destination=8)
    check_env_specs(TaxiEnv(tables, 7, alpha=2.0, seed=3))


def test_scripted_walk_value_by_value() -> None:
    env = _loop_env()
    td = env.reset()
    # At node 1 (no incoming segment): one departure, north to node 2.
    assert td["observation"].tolist() == [[1.0, -1.0, -1.0, -1.0, -1.0]]
    assert td["sp_nodes"].item() == 4          # 1, 2, 3, 5
    td = _step(env, td, 0)
    assert td["reward"].item() == -0.5
    # At node 2 heading north: straight on to 3 (optimal), right to 4, the reverse.
    ctg = STRAIGHT + TURN
    expected = [1.0, ctg / (TURN + TURN), -1.0, -1.0, -1.0]
    np.testing.assert_allclose(td["observation"][0].numpy(), expected, rtol=1e-6)
    assert td["action_mask"][0].tolist() == [True, True, False, False, False]
    td = _step(env, td, 2)                      # the reverse: invalid, the aircraft stays
    assert td["reward"].item() == -5.0
    np.testing.assert_allclose(td["observation"][0].numpy(), expected, rtol=1e-6)
    assert not td["done"].item()
    td = _step(env, td, 1)                      # the worst of two viable slots
    assert td["reward"].item() == -1.5
    assert td["observation"][0].tolist() == [1.0, -1.0, -1.0, -1.0, -1.0]
    td = _step(env, td, 0)                      # node 5: arrived on step 4 = ceil(1 * 4)
    assert td["reward"].item() == -0.5
    assert td["terminated"].item() and not td["truncated"].item()
    assert td["episode_reward"].item() == pytest.approx(-7.5)
    assert td["step_count"].item() == 4


def test_truncated_after_alpha_times_sp_nodes() -> None:
    env = _loop_env(alpha=1.5)                  # ceil(1.5 * 4) = 6 steps
    td = env.reset()
    for k in range(6):
        td = _step(env, td, 4)                  # always an empty slot
        assert td["reward"].item() == -5.0
        assert td["truncated"].item() == (k == 5)
    assert not td["terminated"].item()


def _agree_step_by_step(graph: StateGraph, tables, n: int, power: float, steps: int = 12
                        ) -> int:
    """Drive the batched env and n reference envs with the same actions; episodes ended."""
    env = TaxiEnv(tables, n, alpha=1.5, seed=5)
    td = env.reset()
    refs = []
    for i in range(n):
        ref = ReferenceTaxiEnv(graph, tables.n_max, obs_power=power)
        departure = int(env.episodes.state[i]) - graph.n_states
        destination = int(tables.dest_node[env.episodes.dest[i]])
        obs = ref.reset(departure, destination, alpha=1.5)
        np.testing.assert_allclose(td["observation"][i].numpy(), obs, rtol=1e-5)
        assert td["action_mask"][i].tolist() == ref.valid()
        assert ref.sp_nodes == td["sp_nodes"][i].item()
        refs.append(ref)
    gen = torch.Generator().manual_seed(0)
    alive = np.ones(n, bool)
    for _ in range(steps):
        # Mostly valid actions, some invalid ones.
        mask = td["action_mask"].float() + 0.15
        td["action"] = torch.multinomial(mask, 1, generator=gen)[:, 0]
        out = env.step(td)["next"]
        for i in np.flatnonzero(alive):
            obs, reward, term, trunc = refs[i].step(int(td["action"][i]))
            assert out["reward"][i].item() == reward
            assert (out["terminated"][i].item(), out["truncated"][i].item()) == (term, trunc)
            np.testing.assert_allclose(out["observation"][i].numpy(), obs, rtol=1e-5, atol=1e-6)
            if not (term or trunc):
                assert out["action_mask"][i].tolist() == refs[i].valid()
            alive[i] = not (term or trunc)
        td = out
    return int((~alive).sum())


@pytest.mark.parametrize("power", [1.0, 8.0])
def test_batched_env_agrees_with_the_reference_step_by_step(power: float) -> None:
    graph = grid_graph(4, 5)
    tables = build_tables([("GRID", graph)], 5, departures_per_destination=6, seed=2,
                          obs_power=power)
    assert _agree_step_by_step(graph, tables, 32, power) > 0


def test_batched_env_agrees_with_the_reference_with_closed_and_one_way_refs() -> None:
    """route.closed and route.oneway overrides: both envs follow them (the reference env
    applies them on its own, from the refs and the config)."""
    from pipeline.config import RouteConfig
    from pipeline.network import Network
    from tests.pipeline.rl.nets import grid_frames

    nodes, segments = grid_frames(4, 5)
    segments["way_forward"] = segments["segment_id"] % 3 != 0
    refs = segments["ref"].tolist()
    config = RouteConfig(closed=[refs[4], refs[11]],
                         oneway={refs[2]: "forward", refs[7]: "backward", refs[9]: "backward"})
    graph = StateGraph.build(Network.from_frames(nodes, segments), config)
    assert (~graph.enabled).sum() == 2 * 2 + 3  # two closed segments, three one-way
    tables = build_tables([("GRID", graph)], 5, departures_per_destination=6, seed=2)
    assert _agree_step_by_step(graph, tables, 32, 1.0) > 0


def _star_with_a_one_way_spoke() -> StateGraph:
    """Centre 0 with spokes to 1..6 at bearings 50, 125, 185, 240, 300, 0 (no tied turns),
    a ring 1-2-...-6-1 round them, and the spoke 6 -> 0 one-way into the centre."""
    bearings = dict(zip(range(1, 7), (50, 125, 185, 240, 300, 0), strict=True))
    spokes = {k: (100 * np.sin(np.radians(b)), 100 * np.cos(np.radians(b)))
              for k, b in bearings.items()}
    ring = [(k, k % 6 + 1) for k in range(1, 7)]
    return StateGraph.build(make_network({0: (0, 0), **spokes},
                                         [(k, 0) for k in range(1, 7)] + ring, oneway=[5]))


def test_reference_slots_by_hand_with_a_one_way_segment_into_the_departure() -> None:
    graph = _star_with_a_one_way_spoke()
    ref = ReferenceTaxiEnv(graph, 5)
    ref.reset(graph.net.node_index(0), graph.net.node_index(5))
    # Departures from the centre by bearing 50, 125, 185, 240, 300 (segment k-1 driven
    # 0 -> k is state 2k - 1); 0 -> 6 (bearing 0) drives the one-way spoke backwards and takes
    # no slot, so the departure to 5 keeps its slot (a packer that kept 0 -> 6 lost it).
    assert [s for s, _ in ref.slots()] == [1, 3, 5, 7, 9]
    assert ref.observation()[4] == 1.0
    # Arrived at the centre from 1 (heading 230): to 4 turns 10 degrees, to 3 45, to 5 70,
    # to 2 105 (forbidden), to 6 130 (forbidden, one-way backwards too), back to 1 180 (the
    # reverse, sixth: it falls off).
    ref.state, ref.node = 0, graph.net.node_index(0)
    assert [s for s, _ in ref.slots()] == [7, 5, 9, 3, 11]
    assert [math.isfinite(c) for _, c in ref.slots()] == [True, True, True, False, False]
    tables = build_tables([("STAR", graph)], 5, departures_per_destination=0)
    np.testing.assert_array_equal(tables.slots[0].numpy(), [7, 5, 9, 3, 11])
    centre = tables.airports[0].departure_state(graph.net.node_index(0))
    np.testing.assert_array_equal(tables.slots[centre].numpy(), [1, 3, 5, 7, 9])


def test_batched_env_agrees_with_the_reference_on_a_one_way_star() -> None:
    graph = _star_with_a_one_way_spoke()
    tables = build_tables([("STAR", graph)], 5, departures_per_destination=6, seed=1)
    ap = tables.airports[0]
    centre = int(ap.departure_state(graph.net.node_index(0)))
    # Every destination the centre can reach, plus the pool.
    rows = [r for r in range(tables.n_destinations)
            if int(tables.dest_node[r]) != graph.net.node_index(0)
            and tables.sp_nodes(torch.tensor(r), torch.tensor(centre)) > 0]
    assert len(rows) >= 4
    tables = tables.with_pairs(np.r_[[centre] * len(rows), tables.pair_state.numpy()],
                               np.r_[rows, tables.pair_dest.numpy()])
    assert _agree_step_by_step(graph, tables, 48, 1.0, steps=10) > 0


def test_n_max_too_small_is_named() -> None:
    with pytest.raises(GraphError, match=r"GRID: .*set env.n_max to at least 3"):
        build_tables([("GRID", grid_graph())], 2)


def test_graph_without_reachable_pairs() -> None:
    # Two nodes, one one-way segment 1 -> 2: the only pair is 1 -> 2; with node 1 as the
    # only destination nothing can reach it.
    net = make_network({1: (0, 0), 2: (0, 100)}, [(1, 2)], oneway=[0])
    graph = StateGraph.build(net)
    tables = build_tables([("ONE", graph)], 5, departures_per_destination=4)
    assert tables.n_pairs == 1                 # 1 -> 2 is the only pair
    with pytest.raises(TrainingError, match="no reachable departure/destination pair"):
        build_tables([("ONE", graph)], 5, destinations=[np.array([0])],
                     departures_per_destination=4)


def test_oversize_drop_removes_the_fan_and_keeps_the_rest() -> None:
    from pipeline.config import RouteConfig
    from pipeline.rl.slots import candidates_needed, fit_graph

    # A line 1 - 2 - 3 - 4 - 5 east and, at node 5, a fan of six stands ahead (> n_max = 5).
    fan = {k + 10: (400 + 100 * np.sin(np.radians(a)), 100 * np.cos(np.radians(a)))
           for k, a in enumerate(range(15, 166, 30))}
    nodes = {k: (100 * (k - 1), 0) for k in range(1, 6)} | fan
    net = make_network(nodes, [(k, k + 1) for k in range(1, 5)] + [(5, k) for k in fan])
    assert int(candidates_needed(StateGraph.build(net)).max()) == 7     # departures at 5
    with pytest.raises(GraphError, match=r"node 5 has 6 candidate segments.*at least 6"):
        build_tables([("FAN", StateGraph.build(net))], 5)
    graph = fit_graph(net, RouteConfig(), 5, "drop", "FAN")
    assert list(graph.net.segments["orig_segment_id"]) == [0, 1, 2]
    assert build_tables([("FAN", graph)], 5).n_pairs > 0


def test_two_airports_share_one_table() -> None:
    grid, loop = grid_graph(3, 4), loop_graph()
    tables = build_tables([("GRID", grid), ("LOOP", loop)], 5, departures_per_destination=4)
    first, second = tables.airports
    assert second.state_offset == grid.n_states + grid.net.n_nodes
    assert second.node_offset == grid.net.n_nodes
    assert tables.n_states == first.n_states + second.n_states
    # Every pair stays inside its airport: departure state and destination node agree.
    airport = (tables.pair_state.numpy() >= second.state_offset).astype(int)
    dest_airport = (tables.dest_node.numpy()[tables.pair_dest.numpy()] >= grid.net.n_nodes)
    assert (airport == dest_airport).all() and set(airport) == {0, 1}
    env = TaxiEnv(tables, 64, alpha=3.0)
    check_env_specs(env)
    td = env.rollout(30, break_when_any_done=False)
    assert td["next", "terminated"].any()


def _one_aircraft(graph: StateGraph, departure: int, destination: int, power: float = 1.0
                  ) -> TaxiEnv:
    """A one-aircraft env from OSM node ``departure`` to ``destination``."""
    dep, dest = graph.net.node_index(departure), graph.net.node_index(destination)
    tables = build_tables([("HAND", graph)], 5, destinations=[np.array([dest])],
                          departures_per_destination=0, obs_power=power)
    tables = tables.with_pairs([tables.airports[0].departure_state(dep)], [0])
    return TaxiEnv(tables, 1)


def test_a_far_off_slot_whose_power_underflows_stays_valid() -> None:
    # From 1: north to the destination 2 (100 m), or east to 3 and back by a 40 km loop.
    # (6.48 / 7,800) ** 30 underflows to 0 in float32; the slot is still a valid move.
    nodes = {1: (0, 0), 2: (0, 100), 3: (100, 0)}
    loop = [(20_000, 0), (20_000, 100)]
    graph = StateGraph.build(make_network(nodes, [(1, 2), (1, 3), (3, 2, loop)]))
    env = _one_aircraft(graph, 1, 2, power=30.0)
    td = env.reset()
    assert td["observation"][0].tolist() == [1.0, 0.0, -1.0, -1.0, -1.0]
    assert td["action_mask"][0].tolist() == [True, True, False, False, False]
    td = _step(env, td, 1)
    assert td["reward"].item() == -1.5          # the worst of two viable slots, and it moves
    assert int(env.episodes.state[0]) == 2              # state 2 drives segment 1 (1 -> 3)
    assert td["observation"][0].tolist() == [1.0, -1.0, -1.0, -1.0, -1.0]   # loop, reverse


def test_a_zero_length_segment_onto_the_destination_keeps_the_others_valid() -> None:
    # 1 -> 2 north; at 2 a zero-length segment to the destination 3 (q = 0, so every other
    # slot observes 0 / q = 0), or east to 4 and round by 5, 6 back to 3.
    nodes = {1: (0, 0), 2: (0, 100), 3: (0, 100), 4: (100, 100), 5: (100, 200),
             6: (0, 200)}
    segments = [(1, 2), (2, 3), (2, 4), (4, 5), (5, 6), (6, 3)]
    graph = StateGraph.build(make_network(nodes, segments))
    env = _one_aircraft(graph, 1, 3)
    td = _step(env, env.reset(), 0)
    obs, mask = td["observation"][0].tolist(), td["action_mask"][0].tolist()
    assert obs[:2] == [1.0, 0.0] and mask[:2] == [True, True]
    assert obs[2:] == [-1.0] * 3 and mask[2:] == [False] * 3
    td = _step(env, td, 1)                      # east to 4: a valid, worst move
    assert td["reward"].item() == -1.5
    assert graph.net.node_ids[graph.head[env.episodes.state[0]]] == 4


def test_slots_needed_count_forbidden_slots_ahead_of_allowed_ones() -> None:
    from pipeline.config import RouteConfig
    from pipeline.rl.slots import candidates_needed, fit_graph

    # Arriving at 0 from the south (1): two one-way spokes into 0 straight ahead (bearings
    # 0 and 10, driven backwards: forbidden) take slots 0 and 1, so the allowed ways to 4
    # (bearing 25) and 5 (335) sit in slots 2 and 3: 4 slots, though only 2 moves are
    # allowed and 3 states depart from 0 (to 1, 4, 5).
    at = {2: 0, 3: 10, 4: 25, 5: 335}
    nodes = {0: (0, 0), 1: (0, -100)} | {
        k: (100 * np.sin(np.radians(b)), 100 * np.cos(np.radians(b))) for k, b in at.items()}
    net = make_network(nodes, [(1, 0), (2, 0), (3, 0), (0, 4), (0, 5)], oneway=[1, 2])
    graph = StateGraph.build(net)
    assert candidates_needed(graph)[graph.net.node_index(0)] == 4
    with pytest.raises(GraphError, match=r"set env\.n_max to at least 4"):
        build_tables([("ONEWAY", graph)], 3)
    # oversize: drop now removes node 0's segments (all five) instead of keeping a node
    # that build_tables refuses.
    assert fit_graph(net, RouteConfig(), 3, "drop", "ONEWAY").net.n_segments == 0

"""The reservation baseline: hand-checked waits, and no conflict by the detector."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.config import SimulateConfig
from pipeline.cost_model import KNOT_M_S
from pipeline.router import astar, cost_to_go
from pipeline.traffic.conflicts import detect_conflicts
from pipeline.traffic.reservation import Reservations, plan_aircraft, reserve_routes
from tests.pipeline.traffic.layouts import cross, grid, line, merge

V30, V10 = 30 * KNOT_M_S, 10 * KNOT_M_S


def test_alone_it_takes_the_optimal_route_without_delay():
    g = grid()
    traj = reserve_routes(g, [0], [15], [0.0])
    best = astar(g, 0, 15)
    assert g.route_cost(traj.state) == pytest.approx(best.cost_s)
    assert traj.delay_s.tolist() == [0.0]
    assert traj.taxi_time_s[0] == pytest.approx(best.taxi_time_s)


def test_crossing_aircraft_waits_until_the_node_is_clear():
    g = cross()
    traj = reserve_routes(g, [0, 3], [2, 4], [0.0, 2.0])  # W->E, then S->N 2 s later
    assert detect_conflicts(g, traj).empty
    # A holds C until 300 / V30 + 60 / V30; B may reach C only then: it is held at its gate
    assert traj.delay_s[0] == 0.0
    expected_wait = (300 + 60) / V30 - 300 / V30 - 2.0
    assert traj.delay_s[1] == pytest.approx(expected_wait, abs=1e-3)


def test_opposite_direction_waits_for_the_segment():
    g = line()
    traj = reserve_routes(g, [0, 1], [1, 0], [0.0, 10.0])
    assert detect_conflicts(g, traj).empty
    # B may enter only when A has left the segment and is 60 m past node 2
    assert traj.start_s[1] == pytest.approx(600 / V30 + 60 / V30, abs=1e-3)


def test_fast_follower_is_held_back_so_it_does_not_close():
    g = merge()
    t_lead_in = 300 * 2 ** 0.5 / V30
    traj = reserve_routes(g, [3, 0], [2, 2], [0.0, t_lead_in + 20 - 300 / V30])
    assert detect_conflicts(g, traj).empty
    # the follower enters C->N no earlier than (leader exit) - (600 - 60) / V30
    leader_exit = t_lead_in + 600 / V10
    enter = traj.t_enter[traj.first_leg[1] + 1]
    assert enter >= leader_exit - 540 / V30 - 1e-6
    assert traj.delay_s[1] > 0


def test_stay_mode_refuses_a_route_through_a_parked_aircraft():
    g = line()
    sim = SimulateConfig(after_arrival="stay")
    res = Reservations(sim)
    first = reserve_routes(g, [0], [1], [0.0], sim=sim)
    res.add(first)
    with pytest.raises(Exception, match="no reservation-respecting route"):
        plan_aircraft(g, res, 1, 0, 100.0, cost_to_go(g, 0))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 12),
       st.sampled_from([0.0, 5.0]), st.sampled_from(["vacate", "stay"]))
def test_random_schedules_on_a_grid_are_conflict_free(seed, n, delay, after):
    g = grid()
    rng = np.random.default_rng(seed)
    origins = rng.choice(16, n)
    dests = (origins + rng.integers(1, 16, n)) % 16
    starts = rng.uniform(0, 120, n)
    sim = SimulateConfig(turn_delay_s=delay, after_arrival=after)
    unrouted: dict[int, str] = {}
    traj = reserve_routes(g, origins, dests, starts, sim=sim, unrouted=unrouted)
    moved = traj.moved
    # only stay mode can block an aircraft (one parked on its only way); vacate routes all
    assert sorted(unrouted) == np.flatnonzero(~moved).tolist()
    assert after == "stay" or not unrouted
    assert all(r.startswith("no reservation-respecting route") for r in unrouted.values())
    assert detect_conflicts(g, traj, sim, locate=False).empty
    assert (traj.start_s[moved] >= starts[moved] - 1e-9).all()
    assert (traj.destination[moved] == dests[moved]).all()
    assert (traj.destination[~moved] == origins[~moved]).all()  # it never left


def brute_force_counts(traj, sim):
    """Every pair of holds and legs checked one by one (the definitions, no sorting)."""
    from pipeline.traffic.conflicts import node_holds

    holds = node_holds(traj, sim)
    counts = {"node": 0, "head_on": 0, "closing": 0}
    n = len(holds.node)
    for i in range(n):
        for j in range(i + 1, n):
            if (holds.aircraft[i] != holds.aircraft[j] and holds.node[i] == holds.node[j]
                    and holds.t0[i] < holds.t1[j] and holds.t0[j] < holds.t1[i]):
                counts["node"] += 1
    d = sim.separation_m
    for i in range(len(traj.state)):
        for j in range(i + 1, len(traj.state)):
            if (traj.leg_aircraft[i] == traj.leg_aircraft[j] or traj.segment[i] != traj.segment[j]
                    or not (traj.t_enter[i] < traj.t_exit[j] and traj.t_enter[j] < traj.t_exit[i])):
                continue
            if traj.forward[i] != traj.forward[j]:
                counts["head_on"] += 1
                continue
            lead, foll = (i, j) if traj.t_enter[i] <= traj.t_enter[j] else (j, i)
            vl, vf = traj.speed_m_s[lead], traj.speed_m_s[foll]
            t_end = min(traj.t_exit[lead], traj.t_exit[foll])
            gap0 = vl * (traj.t_enter[foll] - traj.t_enter[lead])
            gap1 = (min(vl * (t_end - traj.t_enter[lead]), traj.length_m[lead])
                    - vf * (t_end - traj.t_enter[foll]))
            counts["closing"] += int(gap0 >= d and gap1 < d and vf > vl)
    return counts


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 10), st.sampled_from(["vacate", "stay"]))
def test_sorted_detection_equals_brute_force(seed, n, after):
    g = grid()
    rng = np.random.default_rng(seed)
    origins = rng.choice(16, n)
    dests = (origins + rng.integers(1, 16, n)) % 16
    routes = [astar(g, int(o), int(d)).states for o, d in zip(origins, dests, strict=True)]
    sim = SimulateConfig(after_arrival=after)
    from pipeline.traffic.trajectory import build_trajectories

    traj = build_trajectories(g, routes, rng.uniform(0, 60, n), sim)
    found = detect_conflicts(g, traj, sim, locate=False)
    counts = found["type"].value_counts().to_dict()
    assert {k: counts.get(k, 0) for k in ("node", "head_on", "closing")} == \
        brute_force_counts(traj, sim)

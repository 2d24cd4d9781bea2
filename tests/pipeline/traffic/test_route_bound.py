"""The fixed-route search drops hopeless labels and keeps its plans (issue 17, item 5).

:func:`pipeline.traffic.zone_search.plan_one` on a fixed route (FCFS) no longer expands
the labels its route bound (``_RouteBound``) shows cannot arrive by the best goal
pushed so far. The oracle is the frozen search before it (``zone_search_unbounded.py``):
on seeded LFPO schedules (operational traffic, from light to far over the runways'
capacity, and random pairs without runways) and on a hand-made grid where every
aircraft queues, both must give the same states, waits and times, aircraft by
aircraft (in a long queue with far fewer labels expanded); the plans have no
encounter by the exact detector and no runway incursion.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import SimulateConfig
from pipeline.router import RouteTable
from pipeline.traffic import zone_search as new
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.operations import runway_incursions
from pipeline.traffic.plan_fcfs import fcfs_order
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic import zone_search_unbounded as old
from tests.pipeline.traffic.layouts import grid

FIELDS = ("leg_aircraft", "state", "t_enter", "t_exit", "wait_s", "start_s", "arrival_s")


@pytest.fixture(scope="module")
def lfpo(lfpo_graph):
    return lfpo_graph, ConflictZones.build(lfpo_graph, 60.0), RouteTable(lfpo_graph)


def plan_both(zones, sim, o, d, t, ops=None):
    return [module.plan_in_order(zones, module.TimeModel(zones.graph, sim), o, d, t,
                                 fcfs_order(t), fixed_routes=True, ops=ops)
            for module in (new, old)]


def assert_same_plans(zones, got, want, ops=None) -> tuple[int, int]:
    (traj, expansions, fallbacks), (want_traj, want_exp, want_fb) = got, want
    for field in FIELDS:
        assert np.array_equal(getattr(traj, field), getattr(want_traj, field)), field
    assert np.array_equal(fallbacks, want_fb)
    assert detect_encounters(zones, traj).empty
    assert runway_incursions(zones, traj, ops).empty
    return int(expansions.sum()), int(want_exp.sum())


@pytest.mark.airports
@pytest.mark.parametrize(("n", "horizon_s", "seed", "pairs"), [
    (60, 1800.0, 0, "operational"), (120, 3600.0, 2, "operational"),
    (40, 0.0, 3, "operational"), (80, 1800.0, 4, "random"),
    (250, 3600.0, 5, "operational"),  # far over the runways' capacity: hours of queue
])
def test_fcfs_plans_equal_the_unbounded_search(lfpo, n, horizon_s, seed, pairs):
    _, zones, routes = lfpo
    sim = SimulateConfig(n_aircraft=n, horizon_s=horizon_s, seed=seed, pairs=pairs)
    traffic = draw_traffic(routes, n, 1, sim)
    ops = traffic.ops(zones, 0, sim)
    assert (ops is None) == (pairs == "random")
    o, d, t = traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0]
    got, want = plan_both(zones, sim, o, d, t, ops)
    expanded, before = assert_same_plans(zones, got, want, ops)
    if n == 250:  # the queue is long, and the labels expanded in it are few
        assert (got[0].start_s - got[0].scheduled_s).max() > 3600.0
        assert expanded * 5 < before


def test_a_queue_on_a_hand_made_grid_plans_as_the_unbounded_search():
    graph = grid(4, 200.0)
    zones = ConflictZones.build(graph, 60.0)
    sim = SimulateConfig()
    rng = np.random.default_rng(11)
    corners = [graph.net.node_index(i) for i in (1, 4, 13, 16)]
    o = rng.choice(corners, 40)
    d = np.array([rng.choice([c for c in corners if c != x]) for x in o])
    t = np.round(rng.uniform(0.0, 120.0, 40), 1)
    got, want = plan_both(zones, sim, o, d, t)
    assert_same_plans(zones, got, want)
    assert (got[0].start_s - got[0].scheduled_s).max() > 60.0  # they do queue

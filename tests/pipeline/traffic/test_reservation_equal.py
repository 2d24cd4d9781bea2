"""The reservation planner gives the plans of its reference copy (issue 14's speed-up).

``reservation_reference.py`` is the planner as it was before the speed-up, kept
only as this test's independent check: same states, waits, times and cost on
seeded schedules, on a grid (ties, stay mode, turn delays) and at LFPO.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic import reservation
from pipeline.traffic.conflicts import detect_conflicts
from pipeline.traffic.experiment import draw_traffic
from tests.pipeline.traffic import reservation_reference as reference
from tests.pipeline.traffic.test_reservation import grid


def assert_same(graph: StateGraph, origins, dests, starts, sim: SimulateConfig) -> int:
    """Both planners on one sample; returns how many aircraft waited somewhere."""
    got_blocked: dict[int, str] = {}
    want_blocked: dict[int, str] = {}
    got = reservation.reserve_routes(graph, origins, dests, starts, sim=sim,
                                     unrouted=got_blocked)
    want = reference.reserve_routes(graph, origins, dests, starts, sim=sim,
                                    unrouted=want_blocked)
    assert got_blocked == want_blocked
    for name in ("state", "wait_s", "t_enter", "t_exit", "speed_m_s", "n_legs", "destination"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert detect_conflicts(graph, got, sim, locate=False).empty
    turns = reservation.turn_delay_s(graph, got.theta_deg, sim)
    return len(np.unique(got.leg_aircraft[got.wait_s - turns > 0]))


@pytest.mark.parametrize("after", ["vacate", "stay"])
@pytest.mark.parametrize("delay", [0.0, 5.0])
def test_grid_schedules_give_the_reference_plans(after, delay):
    g, waited = grid(), 0
    sim = SimulateConfig(turn_delay_s=delay, after_arrival=after)
    for seed in range(30):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 14))
        origins = rng.choice(16, n)
        dests = (origins + rng.integers(1, 16, n)) % 16
        waited += assert_same(g, origins, dests, rng.uniform(0, 120, n), sim)
    assert waited > 10  # the schedules are busy enough to make aircraft wait


@pytest.mark.parametrize("after", ["vacate", "stay"])
def test_lfpo_50_per_hour_gives_the_reference_plans(lfpo_graph, after):
    sim = SimulateConfig(after_arrival=after)
    routes = RouteTable(lfpo_graph)
    traffic = draw_traffic(routes, 50, 3, sim, seed=sim.seed + 50)
    waited = sum(assert_same(lfpo_graph, traffic.origin[s], traffic.destination[s],
                             traffic.scheduled_s[s], sim) for s in range(traffic.n_samples))
    assert waited > 0

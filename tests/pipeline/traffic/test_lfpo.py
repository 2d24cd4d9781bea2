"""Many aircraft on the real LFPO graph: the study's 5-aircraft result and the baseline."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.traffic.conflicts import detect_conflicts
from pipeline.traffic.experiment import (
    RouteTable,
    draw_traffic,
    fly_reservation,
    fly_shared,
    traffic_experiment,
)
from pipeline.traffic.simulate import simulate_traffic

pytestmark = pytest.mark.airports


@pytest.fixture(scope="module")
def routes(lfpo_graph: StateGraph) -> RouteTable:
    return RouteTable(lfpo_graph)


def test_five_aircraft_reach_their_destinations_on_optimal_routes(lfpo_graph, routes):
    sim = SimulateConfig(horizon_s=0.0)  # the study: all five start together
    flight = simulate_traffic(lfpo_graph, draw_traffic(routes, 5, 1, sim), routes, sim)
    table = flight.aircraft
    assert table["reached"].all()
    assert (table["delta"] == 100.0).all()
    assert np.allclose(table["cost_s"], table["cost_optimal_s"])
    assert flight.summary["reservation_conflicts"] == 0


@pytest.mark.parametrize(("n", "after"), [(20, "vacate"), (50, "vacate"), (20, "stay")])
def test_reservation_schedules_have_no_conflict(lfpo_graph, routes, n, after):
    sim = SimulateConfig(after_arrival=after, turn_delay_s=5.0 if n == 20 else 0.0)
    traffic = draw_traffic(routes, n, 3, sim, seed=n)
    try:
        booked = fly_reservation(lfpo_graph, traffic, routes, sim)
    except Exception as exc:  # a parked aircraft can block a later one's only way
        assert after == "stay" and "no reservation-respecting route" in str(exc)
        return
    assert detect_conflicts(lfpo_graph, booked, sim, locate=False).empty
    assert (booked.destination == traffic.destination.ravel()).all()
    assert (booked.start_s >= traffic.scheduled_s.ravel() - 1e-9).all()
    shared = fly_shared(lfpo_graph, traffic, routes.routes, sim)
    # cost model + waiting: never below the optimal cost (a route may be quicker in time)
    booked_cost = np.array([lfpo_graph.route_cost(r) for r in booked.routes()]) + booked.delay_s
    best_cost = np.array([lfpo_graph.route_cost(r) for r in shared.routes()])
    assert (booked_cost >= best_cost - 1e-6).all()


def test_experiment_table_has_both_methods_and_zero_baseline_conflicts(lfpo_graph, routes):
    table = traffic_experiment(lfpo_graph, SimulateConfig(), sizes=[5, 20], samples=20,
                               routes=routes)
    assert list(zip(table["aircraft"], table["method"], strict=True)) == [
        (5, "shared"), (5, "reservation"), (20, "shared"), (20, "reservation")]
    booked = table[table["method"] == "reservation"]
    assert (booked["conflicts"] == 0).all()
    assert (booked["delay_mean_s"] >= 0).all()
    shared = table[table["method"] == "shared"].set_index("aircraft")
    assert shared.loc[20, "conflicts_per_100"] > shared.loc[5, "conflicts_per_100"]


def test_operational_pairs_join_stands_and_the_runway_side(lfpo_graph, routes):
    sim = SimulateConfig(pairs="operational")
    traffic = draw_traffic(routes, 10, 20, sim)
    kinds = lfpo_graph.net.nodes["kind"].to_numpy()
    origin, dest = kinds[traffic.origin], kinds[traffic.destination]
    gate, runway = {"stand", "gate"}, {"holding_position", "runway_end"}
    out = np.isin(origin, list(gate)) & np.isin(dest, list(runway))
    back = np.isin(origin, list(runway)) & np.isin(dest, list(gate))
    assert (out | back).all()
    assert out.any() and back.any()
    assert np.isfinite(routes.reach_cost[traffic.origin, traffic.destination]).all()

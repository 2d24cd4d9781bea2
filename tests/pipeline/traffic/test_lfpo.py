"""Many aircraft on the real LFPO graph: the study's 5-aircraft result and the baseline."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import SimulateConfig, load_config
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic.conflicts import detect_conflicts
from pipeline.traffic.experiment import (
    draw_traffic,
    fly_reservation,
    fly_shared,
    traffic_experiment,
)
from pipeline.traffic.simulate import run_simulate, simulate_traffic

pytestmark = pytest.mark.airports


@pytest.fixture(scope="module")
def routes(lfpo_graph: StateGraph) -> RouteTable:
    return RouteTable(lfpo_graph)


def test_five_aircraft_flown_by_a_trained_policy_reach_on_optimal_routes(lfpo_trained_root):
    """configs/ppo.yaml trained at LFPO: the study's five aircraft starting together."""
    store = ArtifactStore(lfpo_trained_root)
    policy = store.resolve("train", "latest")
    cfg = load_config(overrides=["simulate.horizon_s=0"])
    art = run_simulate(store, cfg, policy.id, n_aircraft=5, seed=0).artifact
    table = art.read_table("aircraft.parquet")
    assert art.summary["routes_from"] == f"policy:{policy.id}"
    assert table["reached"].all() and not table["no_move"].any()
    assert (table["delta"] == 100.0).all()  # as few nodes as the optimal route
    assert np.allclose(table["cost_s"], table["cost_optimal_s"])
    assert (table["scheduled_s"] == 0).all()
    assert art.summary["reservation_conflicts"] == 0


@pytest.mark.parametrize(("n", "after", "blocked"),
                         [(20, "vacate", False), (50, "vacate", False), (20, "stay", True)])
def test_reservation_schedules_have_no_conflict(lfpo_graph, routes, n, after, blocked):
    sim = SimulateConfig(after_arrival=after, turn_delay_s=5.0 if n == 20 else 0.0)
    traffic = draw_traffic(routes, n, 3, sim, seed=n)
    booked = fly_reservation(lfpo_graph, traffic, routes, sim)
    # stay: an aircraft parked on another's only way blocks it; it is not routable, the
    # others are still routed without conflict
    moved = booked.moved
    # vacate never blocks; stay blocked 7 (before the speed limits), 5, then 10 with the
    # runway rules: the count follows the cost model, the rule is that some are blocked
    assert bool((~moved).any()) == blocked
    assert booked.n_aircraft == 3 * n and (booked.n_legs[~moved] == 0).all()
    assert detect_conflicts(lfpo_graph, booked, sim, locate=False).empty
    assert (booked.destination[moved] == traffic.destination.ravel()[moved]).all()
    assert (booked.start_s[moved] >= traffic.scheduled_s.ravel()[moved] - 1e-9).all()
    shared = fly_shared(lfpo_graph, traffic, routes.routes, sim)
    # cost model + waiting: never below the optimal cost (a route may be quicker in time)
    booked_cost = (np.array([lfpo_graph.route_cost(r) for r in booked.routes() if len(r)])
                   + booked.delay_s[moved])
    best_cost = np.array([lfpo_graph.route_cost(r) for r in shared.routes()])[moved]
    assert (booked_cost >= best_cost - 1e-6).all()


def test_stay_mode_records_why_an_aircraft_is_not_routable(lfpo_graph, routes):
    sim = SimulateConfig(after_arrival="stay", turn_delay_s=5.0)
    traffic = draw_traffic(routes, 20, 1, sim, seed=20)
    flight = simulate_traffic(lfpo_graph, traffic, routes, sim)
    table = flight.aircraft
    blocked = table.index[~table["reservation_routed"]].tolist()
    assert len(blocked) >= 1  # seed 20: aircraft 1 (six of them before the speed limits)
    assert table.loc[blocked, "reservation_reason"].str.startswith(
        "no reservation-respecting route").all()
    assert table["reservation_reason"].isna().sum() == 20 - len(blocked)
    assert table.loc[blocked, "reservation_arrival_s"].isna().all()
    assert table.loc[table["reservation_routed"], "reservation_arrival_s"].notna().all()
    assert flight.summary["reservation_not_routable"] == len(blocked)
    assert flight.summary["reservation_conflicts"] == 0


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


def test_route_table_follows_the_table_as_the_router_does(lfpo_graph, routes):
    from pipeline.router import _padded_moves, route_from_cost_to_go

    traffic = draw_traffic(routes, 50, 4, SimulateConfig(), seed=7)
    origin, dest = traffic.origin.ravel(), traffic.destination.ravel()
    for states, o, d in zip(routes.routes(origin, dest), origin, dest, strict=True):
        one = route_from_cost_to_go(lfpo_graph, routes.ctg(int(d)), int(o), destination=int(d))
        assert states.tolist() == list(one.states)
    first, cost = lfpo_graph.departure_costs(int(origin[0]))
    moves = _padded_moves(lfpo_graph)
    assert moves["dep_state"][origin[0], :len(first)].tolist() == first.tolist()
    assert moves["dep_cost"][origin[0], :len(first)].tolist() == cost.tolist()
    assert np.isinf(moves["dep_cost"][origin[0], len(first):]).all()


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

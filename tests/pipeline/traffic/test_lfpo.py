"""Many aircraft on the real LFPO graph: the study's 5-aircraft result, the planner in simulate."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import Config, SimulateConfig, load_config
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.simulate import experiment_table, run_simulate, simulate_traffic
from pipeline.traffic.zones import ConflictZones

pytestmark = pytest.mark.airports


@pytest.fixture(scope="module")
def routes(lfpo_graph: StateGraph) -> RouteTable:
    return RouteTable(lfpo_graph)


@pytest.fixture(scope="module")
def zones(lfpo_graph: StateGraph) -> ConflictZones:
    return ConflictZones.build(lfpo_graph, 60.0)


def test_five_aircraft_flown_by_a_trained_policy_reach_on_optimal_routes(lfpo_trained_root):
    """configs/ppo.yaml trained at LFPO: the study's five aircraft starting together."""
    store = ArtifactStore(lfpo_trained_root)
    policy = store.resolve("train", "latest")
    cfg = load_config(overrides=["simulate.horizon_s=0", "simulate.pairs=random"])
    art = run_simulate(store, cfg, policy.id, n_aircraft=5, seed=0).artifact
    table = art.read_table("aircraft.parquet")
    assert art.summary["routes_from"] == f"policy:{policy.id}"
    assert table["reached"].all() and not table["no_move"].any()
    assert (table["delta"] == 100.0).all()  # as few nodes as the optimal route
    assert np.allclose(table["cost_s"], table["cost_optimal_s"])
    assert (table["scheduled_s"] == 0).all()
    assert art.summary["planner_encounters"] == 0


def test_seventy_operational_movements_planned_without_encounters(zones, routes):
    sim = SimulateConfig(n_aircraft=70)
    traffic = draw_traffic(routes, 70, 1, sim, seed=4)
    flight = simulate_traffic(zones, traffic, routes, sim)
    table, summary = flight.aircraft, flight.summary
    assert summary["encounters"] > 0 and summary["runway_incursions"] > 0  # unplanned
    assert summary["planner_encounters"] == 0 and summary["planner_runway_incursions"] == 0
    assert set(table["role"]) == {"departure", "arrival"}
    assert (table["planned_delay_s"] >= 0).all() and table["planned_delay_s"].max() > 0
    # the planner's delay is against the fastest route: the unplanned routes have none
    unplanned = table["arrival_s"] - table["scheduled_s"] - table["free_flow_s"]
    assert (unplanned > -1e-6).all()


def test_experiment_table_has_every_method_and_zero_planner_encounters(zones, routes):
    cfg = Config()
    sim = SimulateConfig(samples=3, sizes=[20, 50], methods=["shared", "fcfs", "sipp"])
    table = experiment_table(zones, routes, sim, cfg.zones, cfg)
    assert list(zip(table["aircraft"], table["method"], strict=True)) == [
        (20, "shared"), (20, "fcfs"), (20, "sipp"), (50, "shared"), (50, "fcfs"), (50, "sipp")]
    planned = table[table["method"] != "shared"]
    assert (planned["encounters_per_100"] == 0).all()
    assert (planned["runway_incursions"] == 0).all() and (planned["forbidden_waits"] == 0).all()
    shared = table[table["method"] == "shared"].set_index("aircraft")
    fcfs = table[table["method"] == "fcfs"].set_index("aircraft")
    assert (shared["encounters_per_100"] > 0).all()
    # the router's cheapest routes are a little slower than the fastest, never faster
    assert (shared["delay_mean_s"] >= 0).all()
    assert (shared["delay_mean_s"] < fcfs["delay_mean_s"]).all()
    assert (table["samples"] == 3).all()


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


def test_operational_pairs_join_stands_and_the_runways(lfpo_graph, routes):
    from pipeline.traffic.operations import ARRIVAL, DEPARTURE, runway_setup

    sim = SimulateConfig()
    setup = runway_setup(lfpo_graph, sim)
    traffic = draw_traffic(routes, 10, 20, sim)
    kinds = lfpo_graph.net.nodes["kind"].to_numpy()
    gate = np.isin(kinds, ["stand", "gate"])
    dep, arr = traffic.role == DEPARTURE, traffic.role == ARRIVAL
    assert (dep | arr).all() and dep.sum() == arr.sum() == 100
    assert gate[traffic.origin[dep]].all() and gate[traffic.destination[arr]].all()
    entry = np.array([setup.entry.get(int(r), -1) for r in traffic.runway[dep]])
    assert (traffic.destination[dep] == entry).all()
    assert all(int(o) in setup.exits[int(r)] for o, r in
               zip(traffic.origin[arr], traffic.runway[arr], strict=True))
    assert np.isfinite(routes.reach_cost[traffic.origin, traffic.destination]).all()
    for s in range(traffic.n_samples):  # one arrival on a runway at a time (landing_s apart)
        for r in np.unique(traffic.runway[s][arr[s]]):
            t = np.sort(traffic.scheduled_s[s][arr[s] & (traffic.runway[s] == r)])
            assert (np.diff(t) >= sim.landing_s - 1e-9).all()

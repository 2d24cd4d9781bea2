"""The exact detector (pipeline/traffic/separation.py) against the brute-force sampled checker.

On seeded LFPO and LFPG schedules (shared routes with no conflict management,
the same with seeded waits at nodes, and near-passes staged on segment pairs
that share no node), both must see the same losses of separation:

- every tick the checker finds under 60 m (less the projection tolerance) lies
  inside an encounter of that pair reported by the detector;
- every encounter the detector reports under ``60 m - tol`` and lasting ``dt`` or
  more holds a tick the checker finds under 60 m, and the closest such tick is
  within ``tol`` of the detector's exact minimum, never closer than it (less the
  projection tolerance). A shorter one may fall between two ticks; it can only be
  deep where an aircraft appears or leaves (an interior minimum ``m`` lasts at
  least ``(60 - m) / v_max`` seconds).

``tol = 2 v_max dt``: two aircraft driving at most ``v_max`` change their
distance by at most ``2 v_max`` per second, and a tick of the encounter lies
within ``dt`` of the exact minimum (``dt / 2`` when the minimum is inside the
encounter, up to ``dt`` when it is where an aircraft appears or leaves the
movement area, as a departure entering next to another). The projections differ
(the checker's own equirectangular around the bounding box centre):
``PROJECTION_M`` covers that over an airport.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.config import NoiseConfig, SimulateConfig, ZonesConfig
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic.experiment import Traffic, draw_traffic
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_pbs import plan_pbs
from pipeline.traffic.plan_priority import plan_best_of_k
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.reactive import fly_reactive
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic.sampled_runways import runway_violations
from tests.pipeline.traffic.sampled_separation import (
    Lines,
    close_samples,
    equal_pairs,
    sampled_encounters,
    sampled_positions,
)

pytestmark = pytest.mark.airports

SEPARATION_M, DT = 60.0, 0.1
PROJECTION_M = 0.02
TOUCH_S = 1e-6


@pytest.fixture(scope="module")
def graphs(lfpo_graph: StateGraph, lfpg_graph: StateGraph) -> dict[str, StateGraph]:
    return {"LFPO": lfpo_graph, "LFPG": lfpg_graph}


@pytest.fixture(scope="module")
def route_tables(graphs: dict[str, StateGraph]) -> dict[str, RouteTable]:
    return {name: RouteTable(graph) for name, graph in graphs.items()}


@pytest.fixture(scope="module")
def zones(graphs: dict[str, StateGraph]) -> dict[str, ConflictZones]:
    return {name: ConflictZones.build(graph, SEPARATION_M) for name, graph in graphs.items()}


# (airport, aircraft per sample, samples, horizon_s, pairs, seed): dense enough for encounters
SCHEDULES = [("LFPO", 40, 3, 1200.0, "random", 5), ("LFPG", 60, 3, 1200.0, "operational", 5)]


def compare(graph: StateGraph, zones: ConflictZones, traj: Trajectories) -> pd.DataFrame:
    """Assert the two agree on ``traj`` (module doc); returns the detector's encounters."""
    found = detect_encounters(zones, traj)
    lines = Lines.from_segments(graph.net.segments)
    ticks = close_samples(sampled_positions(traj.legs_frame(graph), lines, DT), SEPARATION_M)
    tol = 2 * float(traj.speed_m_s.max()) * DT + PROJECTION_M
    # each close tick inside a detector encounter of its pair
    sure = ticks[ticks["distance_m"] < SEPARATION_M - PROJECTION_M]
    inside = _ticks_inside(sure, found)
    assert inside.all(), ("ticks under 60 m the detector does not report:\n"
                          + sure.loc[~inside, ["sample", "a", "b", "t_s", "distance_m",
                                               "segment_id_a", "segment_id_b"]].to_string())
    # each detector encounter under 60 m - tol that lasts a tick or more seen by the checker,
    # its minimum within tol
    deep = found[(found["min_distance_m"] < SEPARATION_M - tol)
                 & (found["end_s"] - found["start_s"] >= DT)].reset_index(drop=True)
    seen = _closest_tick(ticks, deep)
    missed = ~np.isfinite(seen)
    assert not missed.any(), f"encounters the checker never sees:\n{deep[missed].to_string()}"
    far = seen > deep["min_distance_m"] + tol
    assert not far.any(), f"no tick within {tol:.2f} m of the minimum:\n{deep[far].to_string()}"
    under = seen < deep["min_distance_m"] - PROJECTION_M
    assert not under.any(), f"ticks closer than the exact minimum:\n{deep[under].to_string()}"
    return found


def _ticks_inside(ticks: pd.DataFrame, found: pd.DataFrame) -> np.ndarray:
    """For each close tick: is it within an encounter of the same sample and pair?"""
    key_t = _pair_key(ticks)
    key_f = _pair_key(found)
    i, j = equal_pairs(key_t, key_f)
    t = ticks["t_s"].to_numpy()[i]
    hit = ((found["start_s"].to_numpy()[j] - TOUCH_S <= t)
           & (t <= found["end_s"].to_numpy()[j] + TOUCH_S))
    return np.bincount(i[hit], minlength=len(ticks)) > 0


def _closest_tick(ticks: pd.DataFrame, found: pd.DataFrame) -> np.ndarray:
    """For each encounter: the smallest distance of a close tick of its pair inside it (inf)."""
    i, j = equal_pairs(_pair_key(found), _pair_key(ticks))
    t = ticks["t_s"].to_numpy()[j]
    hit = ((found["start_s"].to_numpy()[i] - TOUCH_S <= t)
           & (t <= found["end_s"].to_numpy()[i] + TOUCH_S))
    out = np.full(len(found), np.inf)
    np.minimum.at(out, i[hit], ticks["distance_m"].to_numpy()[j][hit])
    return out


def _pair_key(frame: pd.DataFrame) -> np.ndarray:
    a, b = frame["a"].to_numpy(np.int64), frame["b"].to_numpy(np.int64)
    return (frame["sample"].to_numpy(np.int64) * 1_000_000 + a) * 1_000_000 + b


def fly_shared(graph: StateGraph, traffic: Traffic, routes: RouteTable, sim: SimulateConfig,
               wait_seed: int | None = None) -> Trajectories:
    """Every aircraft of every sample on its optimal route; with ``wait_seed``, a seeded
    wait (exponential, mean 30 s) before 10 % of the legs, so that aircraft stand at nodes."""
    flown = routes.routes(traffic.origin.ravel(), traffic.destination.ravel())
    waits = None
    if wait_seed is not None:
        rng = np.random.default_rng(wait_seed)
        waits = [np.where(rng.random(len(r)) < 0.1, rng.exponential(30.0, len(r)), 0.0)
                 for r in flown]
    sample = np.repeat(np.arange(traffic.n_samples), traffic.n_aircraft)
    return build_trajectories(graph, flown, traffic.scheduled_s.ravel(), sim, waits=waits,
                              sample=sample)


@pytest.mark.parametrize("airport, n, samples, horizon, pairs, seed", SCHEDULES)
def test_detector_agrees_with_the_checker_on_seeded_schedules(
        graphs, route_tables, zones, airport, n, samples, horizon, pairs, seed):
    graph, routes = graphs[airport], route_tables[airport]
    sim = SimulateConfig(horizon_s=horizon, pairs=pairs, seed=seed)
    traffic = draw_traffic(routes, n, samples, sim)
    shared = compare(graph, zones[airport], fly_shared(graph, traffic, routes, sim))
    waiting = compare(graph, zones[airport], fly_shared(graph, traffic, routes, sim, seed))
    # not vacuous: many encounters, aircraft waiting at nodes among them
    assert len(shared) >= 40 and len(waiting) >= 20
    assert {"head_on", "converging", "at_node"} <= set(waiting["kind"]) | set(shared["kind"])


def near_passes(graph: StateGraph, lines: Lines, n: int, seed: int) -> pd.DataFrame:
    """``n`` seeded pairs of segments ``p < q`` sharing no node whose polylines pass within 20 m.

    Points every 5 m along each polyline, binned in 20 m cells (the checker's grid
    join); per pair, the fractions along ``p`` and ``q`` of its closest two points.
    """
    count = np.maximum(np.ceil(lines.length / 5.0).astype(np.int64), 1) + 1
    row = np.repeat(np.arange(len(count)), count)
    fraction = (np.arange(len(row)) - np.repeat(np.cumsum(count) - count, count)) / (
        count[row] - 1)
    xy = lines.point(row, fraction)
    cell = np.floor(xy / 20.0).astype(np.int64)
    cell -= cell.min(axis=0) - 1
    height = int(cell[:, 1].max()) + 2
    code = cell[:, 0] * height + cell[:, 1]
    parts = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            i, j = equal_pairs(code + dx * height + dy, code)
            gap = np.hypot(*(xy[i] - xy[j]).T)
            ok = (row[i] < row[j]) & (gap < 20.0)
            parts.append(pd.DataFrame({"p": row[i][ok], "q": row[j][ok], "f_p": fraction[i][ok],
                                       "f_q": fraction[j][ok], "gap": gap[ok]}))
    close = pd.concat(parts, ignore_index=True)
    close = close.loc[close.groupby(["p", "q"])["gap"].idxmin()]
    ends_p = np.column_stack([graph.net.seg_u[close["p"]], graph.net.seg_v[close["p"]]])
    ends_q = np.column_stack([graph.net.seg_u[close["q"]], graph.net.seg_v[close["q"]]])
    shared = (ends_p[:, :, None] == ends_q[:, None, :]).any(axis=(1, 2))
    apart = close[~shared].reset_index(drop=True)
    pick = np.random.default_rng(seed).choice(len(apart), size=min(n, len(apart)), replace=False)
    return apart.iloc[np.sort(pick)].reset_index(drop=True)


@pytest.mark.parametrize("airport", ["LFPO", "LFPG"])
def test_detector_agrees_on_near_passes_of_segments_without_a_shared_node(
        graphs, zones, airport):
    # one sample per segment pair: aircraft 2k drives segment p forward, 2k + 1 drives q
    # backward, both timed to reach their closest points at t = 300 s (crossings without a
    # node, parallel taxiways). A closest point at the end of a route is reached up to 1 s
    # later, one at its start up to 1 s earlier (at most half the leg), so that both are out
    # there at 300 s, less than 20 + 2 * 15.4 m apart, not only at the instant one leaves as
    # the other appears (no duration: the detector does not report it, a tick could).
    graph = graphs[airport]
    pairs = near_passes(graph, Lines.from_segments(graph.net.segments), 60, seed=11)
    routes = [[s] for p, q in zip(pairs["p"], pairs["q"], strict=True)
              for s in (2 * p, 2 * q + 1)]
    along = np.column_stack([pairs["f_p"], 1.0 - pairs["f_q"]]).ravel()
    sample = np.repeat(np.arange(len(pairs)), 2)
    flat = build_trajectories(graph, routes, sample=sample)
    there = flat.t_enter + along * (flat.t_exit - flat.t_enter)
    shift = np.minimum(1.0, (flat.t_exit - flat.t_enter) / 2)
    meet = 300.0 + np.where(along == 1.0, shift, 0.0) - np.where(along == 0.0, shift, 0.0)
    traj = build_trajectories(graph, routes, meet - there, sample=sample)
    found = compare(graph, zones[airport], traj)
    assert len(pairs) == 60
    assert found["sample"].nunique() == len(pairs)  # each staged pair comes within 20 m


PLANNERS = {
    "fcfs": lambda *args, s, ops: plan_fcfs(*args, sample=s, ops=ops),
    "sipp": lambda *args, s, ops: plan_sipp(*args, sample=s, ops=ops),
    "best_of_k": lambda *args, s, ops: plan_best_of_k(*args, sample=s, ops=ops,
                                                      cfg=ZonesConfig(best_of_k=3))[0],
    "pbs": lambda *args, s, ops: plan_pbs(*args, sample=s, ops=ops,
                                          cfg=ZonesConfig(pbs_time_limit_s=600)),
}


# (airport, aircraft, horizon_s, pairs, turn_delay_s, seed): LFPO 60/h random pairs, the
# same operational with Nottingham's 5 s stop before each turn, LFPG 120/h operational
PLANNED = [("LFPO", 30, 1800.0, "random", 0.0, 5), ("LFPO", 30, 1800.0, "operational", 5.0, 6),
           ("LFPG", 40, 1200.0, "operational", 0.0, 5)]


def runway_check(graph: StateGraph, traffic: Traffic, traj: Trajectories,
                 sim: SimulateConfig) -> pd.DataFrame:
    """The independent runway checker on one sample's trajectories."""
    refs = [traffic.refs[int(r)] if r >= 0 else None for r in traffic.runway[0]]
    return runway_violations(traj.legs_frame(graph), graph.net.segments, traffic.role[0], refs,
                             traffic.scheduled_s[0], takeoff_s=sim.takeoff_s,
                             landing_s=sim.landing_s, final_approach_s=sim.final_approach_s)


@pytest.mark.parametrize("airport, n, horizon, pairs, turn_delay, seed", PLANNED)
def test_every_planner_keeps_60_m_by_the_checker(graphs, route_tables, zones, airport, n,
                                                 horizon, pairs, turn_delay, seed):
    graph, routes = graphs[airport], route_tables[airport]
    sim = SimulateConfig(horizon_s=horizon, pairs=pairs, turn_delay_s=turn_delay, seed=seed)
    traffic = draw_traffic(routes, n, 1, sim)
    shared = fly_shared(graph, traffic, routes, sim)
    segments = graph.net.segments
    assert len(sampled_encounters(shared.legs_frame(graph), segments)) >= 5  # traffic conflicts
    ops = traffic.ops(zones[airport], 0, sim)
    if pairs == "operational":  # the runway checker finds the unplanned runway conflicts
        assert len(runway_check(graph, traffic, shared, sim)) > 0
    args = (zones[airport], TimeModel(graph, sim), traffic.origin[0], traffic.destination[0],
            traffic.scheduled_s[0])
    for name, planner in PLANNERS.items():
        plan = planner(*args, s=0, ops=ops)
        assert plan is not None, f"{name} found no plan"
        assert plan.traj.moved.all()
        found = sampled_encounters(plan.traj.legs_frame(graph), segments)
        assert found.empty, f"{name}: encounters under 60 m\n{found.to_string()}"
        assert compare(graph, zones[airport], plan.traj).empty
        if pairs == "operational":
            bad = runway_check(graph, traffic, plan.traj, sim)
            assert bad.empty, f"{name}: runway occupied\n{bad.head(20).to_string()}"
    # the reactive layer under noise, on the fastest routes: no encounter either
    noisy = sim.model_copy(update={"noise": NoiseConfig(start_delay_mean_s=60.0,
                                                        speed_deviation=0.1)})
    model = TimeModel(graph, noisy)
    fastest = [model.fastest_route(int(o), int(d))
               for o, d in zip(traffic.origin[0], traffic.destination[0], strict=True)]
    for chain, book in ((False, False), (True, False), (True, True)):
        react = fly_reactive(zones[airport], model, fastest, traffic.scheduled_s[0], sample=0,
                             ops=ops, chain=chain, book=book)
        assert sampled_encounters(react.traj.legs_frame(graph), segments).empty
        if pairs != "operational":
            continue
        # an arrival's landing window ends when it leaves its exit: later than its noisy
        # ETA when it was held in the air, and the moved window is free too
        exit_s = np.where(traffic.role[0] == 2, react.traj.start_s, traffic.scheduled_s[0])
        late = Traffic(traffic.origin, traffic.destination, exit_s[None, :], traffic.role,
                       traffic.runway, traffic.runways, traffic.refs)
        bad = runway_check(graph, late, react.traj, sim)
        assert bad.empty, f"reactive (chain {chain}, book {book}): runway occupied\n{bad}"
        eta = traffic.scheduled_s[0] + react.start_delay_s
        held = (traffic.role[0] == 2) & (react.traj.start_s > eta + 1e-6)
        if airport == "LFPG" and not chain:
            assert held.sum() >= 2  # the seed does hold arrivals in the air (the case checked)

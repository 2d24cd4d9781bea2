"""Where planned aircraft wait, over 100 seeded operational schedules (issue 10).

At LFPO 70 and LFPG 120 movements per hour (``simulate.pairs: operational``,
one hour each), the FCFS zone planner's plans (100 schedules per airport; the
route-free SIPP on 10) wait en route only where the rule allows, checked here
from the graph's geometry, not with :func:`pipeline.traffic.zones.waiting_allowed`:

- at a holding position, or at a node of degree <= 2 clear of every segment
  not incident to it by ``separation_m`` (so never at, or within 60 m of, a
  junction of three or more segments: an intersection's zone);
- never at a node of a runway segment, nor within ``strip_half_width_m`` of a
  runway centreline;
- an arrival never waits at its exit (on the runway): it may only be held in
  the air (start later), and no take-off roll or landing overlaps another
  aircraft on the runway (the independent runway checker on 10 schedules).

Long (about 10 min on two cores): ``make separation`` and CI run it; ``make test`` does not.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.config import SimulateConfig, ZonesConfig
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.trajectory import Trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic.sampled_runways import polyline_distance, runway_violations
from tests.pipeline.traffic.sampled_separation import Lines

pytestmark = [pytest.mark.airports, pytest.mark.long]

SEPARATION_M = 60.0


def forbidden_nodes(graph: StateGraph, strip_half_width_m: float) -> np.ndarray:
    """Per node: True where an en-route wait breaks the rule (see module doc)."""
    net = graph.net
    segments = net.segments
    lines = Lines.from_segments(segments)
    node_xy = lines.projection.xy(net.lon, net.lat)
    polylines = [lines.projection.xy(*np.asarray([list(p) for p in g], float).T)
                 for g in segments["geometry"]]
    degree = np.bincount(np.concatenate([net.seg_u, net.seg_v]), minlength=net.n_nodes)
    runway = (segments["aeroway"] == "runway").to_numpy()
    on_runway = np.zeros(net.n_nodes, bool)
    on_runway[net.seg_u[runway]] = on_runway[net.seg_v[runway]] = True
    strip = polyline_distance(node_xy, [polylines[k] for k in np.flatnonzero(runway)]) \
        < strip_half_width_m
    kind = net.nodes["kind"].astype(str).to_numpy()
    clear = np.ones(net.n_nodes, bool)
    for k, line in enumerate(polylines):
        near = polyline_distance(node_xy, [line]) < SEPARATION_M
        near[[net.seg_u[k], net.seg_v[k]]] = False  # its own segments do not count
        clear &= ~near
    allowed = (kind == "holding_position") | ((degree <= 2) & clear)
    return ~allowed | on_runway | strip


def en_route_waits(graph: StateGraph, traj: Trajectories, sim: SimulateConfig) -> pd.DataFrame:
    """Legs an aircraft waited before (gate delay and turn delays aside): aircraft, node, s."""
    first = np.zeros(len(traj.state), bool)
    first[traj.first_leg[traj.moved]] = True
    turn = np.where(traj.theta_deg > graph.params.turn_threshold_deg, sim.turn_delay_s, 0.0)
    waited = (traj.wait_s - turn > 1e-9) & ~first
    return pd.DataFrame({"aircraft": traj.leg_aircraft[waited], "node": traj.tail[waited],
                         "wait_s": (traj.wait_s - turn)[waited]})


@pytest.fixture(scope="module")
def setups(lfpo_graph: StateGraph, lfpg_graph: StateGraph) -> dict:
    out = {}
    for name, graph, per_hour in (("LFPO", lfpo_graph, 70), ("LFPG", lfpg_graph, 120)):
        zcfg = ZonesConfig()
        out[name] = (graph, per_hour, RouteTable(graph), ConflictZones.build(
            graph, SEPARATION_M, piece_m=zcfg.piece_m, strip_half_width_m=zcfg.strip_half_width_m),
            forbidden_nodes(graph, zcfg.strip_half_width_m))
    return out


@pytest.mark.parametrize("airport", ["LFPO", "LFPG"])
@pytest.mark.parametrize("planner, schedules", [("fcfs", 100), ("sipp", 10)])
def test_planned_waits_are_only_where_waiting_is_allowed(setups, airport, planner, schedules):
    graph, per_hour, routes, zones, forbidden = setups[airport]
    sim = SimulateConfig(seed=21)
    traffic = draw_traffic(routes, per_hour, schedules, sim)
    model = TimeModel(graph, sim)
    plan = plan_fcfs if planner == "fcfs" else plan_sipp
    waits = 0
    for s in range(schedules):
        ops = traffic.ops(zones, s, sim)
        res = plan(zones, model, traffic.origin[s], traffic.destination[s],
                   traffic.scheduled_s[s], sample=s, ops=ops)
        found = en_route_waits(graph, res.traj, sim)
        bad = found[forbidden[found["node"].to_numpy()]]
        assert bad.empty, f"sample {s}: waits where not allowed\n{bad.to_string()}"
        waits += len(found)
        if s < 10:
            refs = [traffic.refs[int(r)] if r >= 0 else None for r in traffic.runway[s]]
            late = res.traj.start_s - traffic.scheduled_s[s]
            starts = np.where((traffic.role[s] == 2) & (late > 1e-6), res.traj.start_s,
                              traffic.scheduled_s[s])  # an arrival held in the air lands later
            bad = runway_violations(res.traj.legs_frame(graph), graph.net.segments,
                                    traffic.role[s], refs, starts, takeoff_s=sim.takeoff_s,
                                    landing_s=sim.landing_s,
                                    final_approach_s=sim.final_approach_s)
            assert bad.empty, f"sample {s}: runway occupied\n{bad.head(20).to_string()}"
    assert waits > schedules  # not vacuous: the planner does make aircraft wait en route

"""Seconds to simulate and check 50 aircraft over one hour at the largest shared airport.

    python benchmarks/simulate.py [--airport LFPG] [--aircraft 50] [--repeat 5]
        [--write-results | --check-results]

The graph is built in memory from the OSM mirror (../shared/osm or
$AIRGROUND_OSM_MIRROR). Baseline, measured in the same process: the
single-aircraft validation of the same routes (exact cost-to-go per
destination and the optimal route of every pair, as ``validate`` does).
Measured: the multi-aircraft simulation of those routes (time-stamped
trajectories, the exact geometric detector of losses of separation, with the
conflict zones built beforehand and not timed) and the FCFS zone planner
(the reservation baseline: every aircraft through zone-time reservations,
then the same detector on its plan). Random pairs (no runway operations).
Target: under 5 s for simulate + check + baseline.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from results import add_arguments, mirror_graph, publish

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.router import cost_to_go, route_from_cost_to_go
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import build_trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones


def draw_pairs(graph: StateGraph, n: int, seed: int) -> np.ndarray:
    """n random reachable (origin, destination) pairs (not timed)."""
    rng = np.random.default_rng(seed)
    firsts = [graph.departure_costs(v) for v in range(graph.net.n_nodes)]
    pairs: list[tuple[int, int]] = []
    while len(pairs) < n:
        dest = int(rng.integers(graph.net.n_nodes))
        ctg = cost_to_go(graph, dest)
        reach = [v for v, (s, c) in enumerate(firsts)
                 if v != dest and len(s) and np.isfinite(c + ctg[s]).any()]
        if reach:
            pairs.append((int(rng.choice(reach)), dest))
    return np.array(pairs)


def validation(graph: StateGraph, pairs: np.ndarray):
    """The single-aircraft validation of the pairs' optimal routes (the baseline)."""
    ctgs = {int(d): cost_to_go(graph, int(d)) for d in np.unique(pairs[:, 1])}
    routes = [route_from_cost_to_go(graph, ctgs[int(d)], int(o), destination=int(d)).states
              for o, d in pairs]
    return routes, ctgs


def timed(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        tic = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - tic)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPG")
    parser.add_argument("--aircraft", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    add_arguments(parser)
    args = parser.parse_args()
    graph = mirror_graph(args.airport)
    sim = SimulateConfig(n_aircraft=args.aircraft)
    print(f"{args.airport}: {graph.net.n_nodes:,} nodes, {graph.net.n_segments:,} segments, "
          f"{args.aircraft} aircraft over {sim.horizon_s:.0f} s")
    pairs = draw_pairs(graph, args.aircraft, args.seed)
    t_val, (routes, _ctgs) = timed(lambda: validation(graph, pairs), args.repeat)
    start = np.random.default_rng(args.seed).uniform(0, sim.horizon_s, args.aircraft)

    zones = ConflictZones.build(graph, sim.separation_m)
    model = TimeModel(graph, sim)

    def simulate():
        traj = build_trajectories(graph, routes, start, sim)
        return detect_encounters(zones, traj)

    def reserve():
        plan = plan_fcfs(zones, model, pairs[:, 0], pairs[:, 1], start)
        return detect_encounters(zones, plan.traj)

    t_sim, found = timed(simulate, args.repeat)
    t_res, booked = timed(reserve, args.repeat)
    print(f"single-aircraft validation of the {args.aircraft} routes (baseline): {t_val:8.3f} s")
    print(f"simulate + check (trajectories, {len(found)} encounters):   {t_sim:8.3f} s"
          f"  ratio {t_sim / t_val:6.3f}")
    print(f"FCFS zone planner + check ({len(booked)} encounters):        {t_res:8.3f} s"
          f"  ratio {t_res / t_val:6.3f}")
    total = t_sim + t_res
    print(f"simulate + check + baseline:                              {total:8.3f} s"
          f"  ratio {total / t_val:6.3f}  (target < 5 s: {'met' if total < 5 else 'MISSED'})")
    rows = [{"airport": args.airport, "nodes": graph.net.n_nodes,
             "segments": graph.net.n_segments, "aircraft": args.aircraft,
             "validation s (baseline)": f"{t_val:.3f}", "simulate + check s": f"{t_sim:.3f}",
             "encounters": len(found), "fcfs + check s": f"{t_res:.3f}",
             "fcfs encounters": len(booked), "total s": f"{total:.3f}",
             "total / baseline": f"{total / t_val:.2f}"}]
    publish(args, "simulate", rows, list(rows[0]),
            stable=("airport", "nodes", "segments", "aircraft", "encounters",
                    "fcfs encounters"),
            note=f"Median of {args.repeat} runs, seed {args.seed}, one-hour schedule. "
                 "Target: simulate + check + baseline under 5 s.")


if __name__ == "__main__":
    main()

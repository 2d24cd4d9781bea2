"""How simulate's steps grow with the number of aircraft, 100 -> 10 000 (issue 17, item 5).

    python benchmarks/simulate_scaling.py [--airport LFPO] [--sizes 100 300 1000 3000 10000]
                                          [--budget-s 120]

The graph is built in memory from the OSM mirror (../shared/osm or
$AIRGROUND_OSM_MIRROR). Each size is drawn as ``simulate`` draws it
(``draw_traffic``, default config: one hour) and each step of
``simulate_traffic`` is timed on its own: optimal routes (``RouteTable``),
shared trajectories, the exact detector of losses of separation
(``detect_encounters``, conflict zones built once beforehand, not timed) and
the default planner (FCFS zone reservations with runway occupancy). The
figure per step is its growth against n log n from the smallest size,
measured in this process: ``(t(n) / t(n0)) / (n log n / (n0 log n0))``; 1 or
less is "no worse than n log n". A step whose time at the next size, predicted
from its last growth exponent, would pass ``--budget-s`` is not run there (and
printed as skipped with the prediction).
"""

from __future__ import annotations

import argparse
import math
import time

from results import mirror_graph

from pipeline.config import SimulateConfig
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import build_trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones

STEPS = ("routes", "trajectories", "encounters", "fcfs")


def run_step(step: str, zones: ConflictZones, routes: RouteTable, traffic,
             sim: SimulateConfig, cache: dict) -> float:
    graph = zones.graph
    origin, dest, start = traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0]
    tic = time.perf_counter()
    if step == "routes":
        cache["routes"] = routes.routes(origin, dest)
    elif step == "trajectories":
        cache["shared"] = build_trajectories(graph, cache["routes"], start, sim, origins=origin)
    elif step == "encounters":
        detect_encounters(zones, cache["shared"])
    else:
        plan_fcfs(zones, TimeModel(graph, sim), origin, dest, start, ops=traffic.ops(zones, 0, sim))
    return time.perf_counter() - tic


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 3000, 10000])
    parser.add_argument("--budget-s", type=float, default=120.0)
    args = parser.parse_args()
    graph = mirror_graph(args.airport)
    routes = RouteTable(graph)
    zones = ConflictZones.build(graph, SimulateConfig().separation_m)
    print(f"{args.airport}: {graph.net.n_nodes:,} nodes; growth = (t/t0) / (n log n / n0 log n0)")
    print(f"{'aircraft':>9} " + " ".join(f"{s:>22}" for s in STEPS))
    n0 = args.sizes[0]
    first: dict[str, float] = {}
    last: dict[str, tuple[int, float]] = {}
    exponent: dict[str, float] = {}
    for n in args.sizes:
        sim = SimulateConfig(n_aircraft=n)
        traffic = draw_traffic(routes, n, 1, sim)
        cache: dict = {}
        cells = []
        for step in STEPS:
            if step in last and step in exponent:
                predicted = last[step][1] * (n / last[step][0]) ** exponent[step]
                if predicted > args.budget_s:
                    cells.append(f"skip (~{predicted:,.0f} s)")
                    continue
            took = run_step(step, zones, routes, traffic, sim, cache)
            if step in last:
                exponent[step] = math.log(took / last[step][1]) / math.log(n / last[step][0])
            last[step] = (n, took)
            first.setdefault(step, took)
            growth = (took / first[step]) / ((n * math.log(n)) / (n0 * math.log(n0)))
            cells.append(f"{took:8.2f} s x{growth:6.2f}")
        print(f"{n:>9,} " + " ".join(f"{c:>22}" for c in cells), flush=True)
    print("exponents of the last two sizes run: "
          + ", ".join(f"{s} n^{exponent[s]:.2f}" for s in STEPS if s in exponent))


if __name__ == "__main__":
    main()

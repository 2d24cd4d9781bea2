"""How simulate's steps grow with the number of aircraft, 100 -> 10 000 (issue 17, item 5).

    python benchmarks/simulate_scaling.py [--airport LFPO] [--sizes 100 300 1000 3000 10000]
                                          [--regimes hour constant] [--rate-per-h 40]
                                          [--budget-s 300] [--write-results]

The graph is built in memory from the OSM mirror (../shared/osm or
$AIRGROUND_OSM_MIRROR). Each size is drawn as ``simulate`` draws it
(``draw_traffic``, operational traffic) in two regimes:

- ``hour``: the default horizon (one hour), what ``simulate --aircraft N`` does:
  the density grows with N, and past the runways' capacity the queue, so the
  delay of each aircraft, grows with N;
- ``constant``: the horizon scaled with N (``N / rate`` hours), the density
  held at ``--rate-per-h`` movements an hour.

Each step of ``simulate_traffic`` is timed on its own: optimal routes
(``RouteTable``), shared trajectories, the exact detector on them
(``detect_encounters``; conflict zones built once beforehand, not timed), the
default planner (FCFS zone reservations with runway occupancy) and the check of
its plan (the detector and the runway incursions; both must find none). The
detector's output is counted too (``shared_encounters``, the encounters of the
shared routes) with its time per reported encounter (``us_per_encounter``): flat
when the detector is output-bound. The figure per step is its growth against
n log n from the smallest size, in this process:
``(t(n) / t(n0)) / (n log n / (n0 log n0))``; 1 or less is no worse than n log n.
A step whose time at the next size, predicted from its last growth exponent,
would pass ``--budget-s`` is not run there (printed as skipped with the
prediction).
"""

from __future__ import annotations

import argparse
import math
import time

from results import add_arguments, mirror_graph, publish

from pipeline.config import SimulateConfig
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.operations import runway_incursions
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import build_trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones

STEPS = ("routes", "trajectories", "encounters", "fcfs", "check")
NEEDS = {"trajectories": "routes", "encounters": "shared", "check": "plan"}  # cache keys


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
        cache["encounters"] = len(detect_encounters(zones, cache["shared"]))
    elif step == "fcfs":
        cache["plan"] = plan_fcfs(zones, TimeModel(graph, sim), origin, dest, start,
                                  ops=traffic.ops(zones, 0, sim))
    else:
        plan = cache["plan"].traj
        cache["plan_encounters"] = len(detect_encounters(zones, plan))
        cache["incursions"] = len(runway_incursions(zones, plan, traffic.ops(zones, 0, sim)))
    return time.perf_counter() - tic


def measure(regime: str, sizes: list[int], rate: float, budget_s: float, zones: ConflictZones,
            routes: RouteTable) -> tuple[list[dict], str]:
    """One row per size (each step's seconds and growth, the plan's figures), and the
    growth exponents of the last two sizes run."""
    n0 = sizes[0]
    first: dict[str, float] = {}
    last: dict[str, tuple[int, float]] = {}
    exponent: dict[str, float] = {}
    rows = []
    print(f"{regime}: {'aircraft':>8} " + " ".join(f"{s:>20}" for s in STEPS)
          + "   delay_s  expanded  shared_enc  us/enc  enc  inc")
    for n in sizes:
        horizon = 3600.0 if regime == "hour" else 3600.0 * n / rate
        sim = SimulateConfig(n_aircraft=n, horizon_s=horizon)
        traffic = draw_traffic(routes, n, 1, sim)
        cache: dict = {}
        took_s: dict[str, float] = {}
        row: dict = {"regime": regime, "aircraft": f"{n:,}", "horizon_h": f"{horizon / 3600:.1f}"}
        for step in STEPS:
            predicted = (last[step][1] * (n / last[step][0]) ** exponent[step]
                         if step in last and step in exponent else 0.0)
            if predicted > budget_s or (step in NEEDS and NEEDS[step] not in cache):
                row[step] = f"skipped (~{predicted:,.0f} s)" if predicted else "skipped"
                continue
            took = took_s[step] = run_step(step, zones, routes, traffic, sim, cache)
            if step in last:
                exponent[step] = math.log(took / last[step][1]) / math.log(n / last[step][0])
            last[step] = (n, took)
            first.setdefault(step, took)
            growth = (took / first[step]) / ((n * math.log(n)) / (n0 * math.log(n0)))
            row[step] = f"{took:.2f} s (x{growth:.2f})"
        plan = cache.get("plan")
        row["delay_mean_s"] = f"{plan.delay_s.mean():.0f}" if plan else "-"
        row["expanded_per_aircraft"] = f"{plan.expansions.mean():.0f}" if plan else "-"
        found = cache.get("encounters")
        row["shared_encounters"] = f"{found:,}" if found is not None else "-"
        row["us_per_encounter"] = (f"{1e6 * took_s['encounters'] / found:.1f}" if found
                                   else "-")
        row["plan_encounters"] = cache.get("plan_encounters", "-")
        row["plan_incursions"] = cache.get("incursions", "-")
        print(f"{regime}: {n:>8,} " + " ".join(f"{row[s]:>20}" for s in STEPS)
              + f"   {row['delay_mean_s']:>7} {row['expanded_per_aircraft']:>9} "
              f"{row['shared_encounters']:>10} {row['us_per_encounter']:>6} "
              f"{row['plan_encounters']!s:>4} {row['plan_incursions']!s:>4}", flush=True)
        rows.append(row)
    exponents = ", ".join(f"{s} n^{exponent[s]:.2f}" for s in STEPS if s in exponent)
    print(f"{regime}: exponents of the last two sizes run: {exponents}")
    return rows, exponents


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 3000, 10000])
    parser.add_argument("--regimes", nargs="+", choices=["hour", "constant"],
                        default=["hour", "constant"])
    parser.add_argument("--rate-per-h", type=float, default=40.0,
                        help="Movements an hour of the constant regime.")
    parser.add_argument("--budget-s", type=float, default=300.0)
    add_arguments(parser)
    args = parser.parse_args()
    graph = mirror_graph(args.airport)
    routes = RouteTable(graph)
    zones = ConflictZones.build(graph, SimulateConfig().separation_m)
    print(f"{args.airport}: {graph.net.n_nodes:,} nodes; growth = (t/t0) / (n log n / n0 log n0)")
    rows, notes = [], []
    for regime in args.regimes:
        got, exponents = measure(regime, args.sizes, args.rate_per_h, args.budget_s, zones,
                                 routes)
        notes.append(f"{regime}: {exponents}")
        rows += got
    columns = ["regime", "aircraft", "horizon_h", *STEPS, "delay_mean_s",
               "expanded_per_aircraft", "shared_encounters", "us_per_encounter",
               "plan_encounters", "plan_incursions"]
    note = (f"{args.airport}, seed 0, operational traffic; hour: the default horizon "
            f"(`simulate --aircraft N`), constant: {args.rate_per_h:g} movements/h. Cells: "
            "seconds (growth against n log n from the first size; 1 or less is no worse); "
            "shared_encounters: found by the detector on the shared routes, us_per_encounter: "
            "its time per encounter found. "
            "Exponents of the last two sizes run: " + "; ".join(notes) + ".")
    publish(args, "simulate_scaling", rows, columns,
            stable=["regime", "aircraft", "horizon_h", "shared_encounters", "plan_encounters",
                    "plan_incursions"],
            note=note)


if __name__ == "__main__":
    main()

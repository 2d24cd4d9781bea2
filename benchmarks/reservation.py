"""Movements per CPU-second of the reservation baseline, against its pre-issue-14 reference
and against the conflict detector on the same schedules.

    python benchmarks/reservation.py [--airport LFPO] [--aircraft 50] [--samples 5]
        [--repeat 5] [--after-arrival vacate] [--write-results | --check-results]

The graph is built in memory from the OSM mirror (../shared/osm or
$AIRGROUND_OSM_MIRROR); the schedules are the traffic table's
(:func:`pipeline.traffic.experiment.draw_traffic`, one hour, seed
``simulate.seed + aircraft``). In the same process, A and B interleaved,
min of ``--repeat`` CPU times: the planner
(:func:`pipeline.traffic.reservation.reserve_routes`), its reference copy
(``tests/pipeline/traffic/reservation_reference.py``, the planner before the
speed-up) and the detector on the planner's schedules (the floor). The plans
are compared (states, waits, times) and must be identical.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from results import add_arguments, publish

from pipeline.annotate_segments import graph_from_osm
from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic import reservation
from pipeline.traffic.conflicts import detect_conflicts
from pipeline.traffic.experiment import draw_traffic

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from tests.pipeline.traffic import reservation_reference as reference  # noqa: E402

MIRROR = Path(os.environ.get("AIRGROUND_OSM_MIRROR", REPO.parent / "shared" / "osm"))


def cpu_s(fn: Callable[[], object]) -> tuple[float, object]:
    tic = time.process_time()
    out = fn()
    return time.process_time() - tic, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--aircraft", type=int, default=50)
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--after-arrival", default="vacate", choices=["vacate", "stay"])
    add_arguments(parser)
    args = parser.parse_args()
    graph = StateGraph.build(graph_from_osm(MIRROR / f"{args.airport}.osm"))
    sim = SimulateConfig(after_arrival=args.after_arrival)
    routes = RouteTable(graph)
    traffic = draw_traffic(routes, args.aircraft, args.samples, sim,
                           seed=sim.seed + args.aircraft)
    ctg = {d: routes.ctg(d) for d in np.unique(traffic.destination).tolist()}
    samples = range(traffic.n_samples)

    def plan(module) -> Callable[[], list]:
        return lambda: [module.reserve_routes(graph, traffic.origin[s], traffic.destination[s],
                                              traffic.scheduled_s[s], ctg, sim, sample=s)
                        for s in samples]

    times: dict[str, list[float]] = {"reference": [], "planner": [], "detector": []}
    for _ in range(args.repeat):
        t, want = cpu_s(plan(reference))
        times["reference"].append(t)
        t, got = cpu_s(plan(reservation))
        times["planner"].append(t)
        t, found = cpu_s(lambda got=got: [detect_conflicts(graph, g, sim) for g in got])
        times["detector"].append(t)
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for a, b in zip(got, want, strict=True)
               for k in ("state", "wait_s", "t_enter", "t_exit"))
    conflicts = sum(len(f) for f in found)
    moves = args.aircraft * traffic.n_samples
    best = {k: min(v) for k, v in times.items()}
    rate = {k: moves / v for k, v in best.items()}
    print(f"{args.airport}: {graph.net.n_nodes:,} nodes, {args.aircraft} aircraft/h, "
          f"{traffic.n_samples} samples, {args.after_arrival}; min of {args.repeat} CPU times")
    for k in times:
        print(f"  {k:9s} {best[k]:7.3f} CPU-s  {rate[k]:9,.0f} movements/s")
    print(f"  planner / reference speed-up {best['reference'] / best['planner']:.2f}x "
          f"(target >= 10x); planner / detector time {best['planner'] / best['detector']:.1f}x; "
          f"identical plans: {same}; conflicts: {conflicts}")
    if not same:
        raise SystemExit("the planner's plans differ from the reference's")
    rows = [{"airport": args.airport, "aircraft": args.aircraft, "samples": traffic.n_samples,
             "after_arrival": args.after_arrival, "identical plans": same,
             "conflicts": conflicts,
             "reference movements/s": f"{rate['reference']:.0f}",
             "planner movements/s": f"{rate['planner']:.0f}",
             "detector movements/s": f"{rate['detector']:.0f}",
             "speed-up": f"{best['reference'] / best['planner']:.2f}",
             "planner / detector": f"{best['planner'] / best['detector']:.1f}"}]
    publish(args, "reservation", rows, list(rows[0]),
            stable=("airport", "aircraft", "samples", "after_arrival", "identical plans",
                    "conflicts"),
            note=f"Min of {args.repeat} CPU times, planner, reference and detector interleaved "
                 "in one process. Target: speed-up >= 10x with identical plans.")


if __name__ == "__main__":
    main()

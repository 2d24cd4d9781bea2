"""Planning time per aircraft of each zone planner at LFPO, 50 movements per hour.

    python benchmarks/planners.py [--airport LFPO] [--aircraft 50] [--samples 3]
                                  [--pairs operational] [--k 8] [--seed 0]
                                  [--start-delay 60] [--speed-dev 0.1] [--noise-seed 0]

The graph is built in memory from the OSM mirror (../shared/osm or
$AIRGROUND_OSM_MIRROR). Measured on the same seeded samples (``--aircraft``
movements drawn over ``simulate.horizon_s`` = 1 h): the conflict-zone build,
then each planner (FCFS zone reservation on the fastest routes, SIPP,
best-of-K priority orders, priority-based search) with its planning time per
aircraft, total and maximum delay (over the samples it solved), and the
encounters the exact detector finds in its plans (must be 0). Under
execution noise (``--start-delay``, ``--speed-dev``, ``--noise-seed``): the
FCFS plans flown open loop (:func:`pipeline.traffic.noise.execute_open_loop`)
and the rule-based reactive layer (:func:`pipeline.traffic.reactive.fly_reactive`
on the fastest routes: one stretch, chained, booked), with their flying time
per aircraft, encounters and deadlocked aircraft. Every planner and the
reactive layer respect runway occupancy (operational pairs). Floor, measured
in the same process: the exact detector
(:func:`pipeline.traffic.separation.detect_encounters`) on the sample's unplanned
trajectories, the cost of looking at a schedule once.
Ratios are planner time / floor time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from results import mirror_graph

from pipeline.config import NoiseConfig, SimulateConfig, ZonesConfig
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.noise import execute_open_loop
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.plan_pbs import plan_pbs
from pipeline.traffic.plan_priority import plan_best_of_k
from pipeline.traffic.plan_sipp import plan_sipp
from pipeline.traffic.reactive import fly_reactive
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.trajectory import build_trajectories
from pipeline.traffic.zone_search import TimeModel
from pipeline.traffic.zones import ConflictZones

# the reactive layer's rules (pipeline.traffic.zone_experiment's reactive methods)
REACTIVE = {"reactive": {}, "reactive_chain": {"chain": True}, "reactive_book": {"book": True}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--aircraft", type=int, default=50)
    parser.add_argument("--samples", type=int, default=3)
    parser.add_argument("--pairs", default="operational", choices=["random", "operational"])
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pbs-limit", type=float, default=60.0,
                        help="PBS time limit per sample, seconds")
    parser.add_argument("--start-delay", type=float, default=60.0,
                        help="noise: mean start delay, seconds")
    parser.add_argument("--speed-dev", type=float, default=0.1,
                        help="noise: speed deviation (fraction)")
    parser.add_argument("--noise-seed", type=int, default=0)
    args = parser.parse_args()
    graph = mirror_graph(args.airport)
    noise = NoiseConfig(start_delay_mean_s=args.start_delay, speed_deviation=args.speed_dev,
                        seed=args.noise_seed)
    sim = SimulateConfig(pairs=args.pairs, seed=args.seed, noise=noise)
    cfg = ZonesConfig(best_of_k=args.k, pbs_time_limit_s=args.pbs_limit)
    tic = time.perf_counter()
    zones = ConflictZones.build(graph, sim.separation_m, piece_m=cfg.piece_m,
                                strip_half_width_m=cfg.strip_half_width_m)
    t_zones = time.perf_counter() - tic
    counts = zones.counts()
    print(f"{args.airport}: {graph.net.n_nodes:,} nodes, {graph.net.n_segments:,} segments; "
          f"zones built in {t_zones:.2f} s")
    print("  " + ", ".join(f"{k} {v:,}" for k, v in counts.items()))
    routes = RouteTable(graph)
    traffic = draw_traffic(routes, args.aircraft, args.samples, sim, seed=args.seed)
    model = TimeModel(graph, sim)
    shared = build_trajectories(
        graph, routes.routes(traffic.origin.ravel(), traffic.destination.ravel()),
        traffic.scheduled_s.ravel(), sim,
        sample=np.repeat(np.arange(traffic.n_samples), traffic.n_aircraft))
    print(f"{args.samples} samples x {args.aircraft} movements over {sim.horizon_s:.0f} s "
          f"({args.pairs} pairs); unplanned (optimal routes, no control): "
          f"{len(detect_encounters(zones, shared))} encounters")

    rows = {}
    noisy = {name: {"s": 0.0, "enc": 0, "dead": 0, "cycles": 0}
             for name in ("fcfs_open_loop", *REACTIVE)}
    floor_s, floor_enc = 0.0, 0
    for s in range(args.samples):
        o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
        ops = traffic.ops(zones, s, sim)
        unplanned = build_trajectories(graph, routes.routes(o, d), t, sim)
        tic = time.perf_counter()
        floor_enc += len(detect_encounters(zones, unplanned))
        floor_s += time.perf_counter() - tic
        args_s = (zones, model, o, d, t)
        plans = {
            "fcfs": (plan_fcfs, {}),
            "sipp": (plan_sipp, {}),
            f"best_of_{args.k}": (plan_best_of_k, {"seed": sim.seed}),
            "pbs": (plan_pbs, {}),
        }
        for name, (planner, extra) in plans.items():
            tic = time.perf_counter()
            res = planner(*args_s, sample=s, cfg=cfg, ops=ops, **extra)
            res = res[0] if isinstance(res, tuple) else res
            acc = rows.setdefault(name, {"s": 0.0, "enc": 0, "delay": 0.0, "max": 0.0,
                                         "fallbacks": 0, "timeouts": 0, "solved": 0})
            if res is None:  # PBS past its time limit: counted, its time included
                acc["timeouts"] += 1
                acc["s"] += time.perf_counter() - tic
                continue
            acc["fallbacks"] += int(res.fallbacks.sum())
            acc["solved"] += 1
            acc["s"] += res.seconds
            acc["enc"] += len(detect_encounters(zones, res.traj))
            acc["delay"] += res.total_delay_s
            acc["max"] = max(acc["max"], float(res.delay_s.max()))
            if name == "fcfs":
                tic = time.perf_counter()
                flown = execute_open_loop(graph, res.traj, noise, sim)
                noisy["fcfs_open_loop"]["s"] += time.perf_counter() - tic
                noisy["fcfs_open_loop"]["enc"] += len(detect_encounters(zones, flown))
        fastest = [model.fastest_route(int(a), int(b)) for a, b in zip(o, d, strict=True)]
        for name, mode in REACTIVE.items():
            react = fly_reactive(zones, model, fastest, t, noise, sample=s, ops=ops, **mode)
            acc = noisy[name]
            acc["s"] += react.seconds
            acc["enc"] += len(detect_encounters(zones, react.traj))
            acc["dead"] += int(react.deadlocked.sum())
            acc["cycles"] += react.deadlocks
    n = args.aircraft * args.samples
    floor_ms = 1000 * floor_s / n
    print(f"{'planner':<22}{'ms/aircraft':>12}{'ratio':>8}{'delay/sample s':>16}"
          f"{'max delay s':>13}{'encounters':>12}{'fallbacks':>11}{'timeouts':>10}")
    print(f"{'detector (floor)':<22}{floor_ms:>12.2f}{1.0:>8.2f}"
          f"{'-':>16}{'':>13}{floor_enc:>12}")
    for name, acc in rows.items():
        ms = 1000 * acc["s"] / n
        solved = acc["solved"] > 0
        per_sample = f"{acc['delay'] / acc['solved']:.1f}" if solved else "-"
        worst = f"{acc['max']:.1f}" if solved else "-"
        print(f"{name:<22}{ms:>12.1f}{ms / floor_ms:>8.2f}{per_sample:>16}"
              f"{worst:>13}{acc['enc']:>12}{acc['fallbacks']:>11}{acc['timeouts']:>10}")
    print(f"zone planners' encounters: {sum(a['enc'] for a in rows.values())} (must be 0)")
    print(f"under noise (start delay mean {args.start_delay:.0f} s, speed +/- "
          f"{100 * args.speed_dev:.0f} %, noise seed {args.noise_seed}):")
    print(f"{'flight':<22}{'ms/aircraft':>12}{'ratio':>8}{'encounters':>12}"
          f"{'deadlocked':>12}{'cycles':>8}")
    for name, acc in noisy.items():
        ms = 1000 * acc["s"] / n
        print(f"{name:<22}{ms:>12.1f}{ms / floor_ms:>8.2f}{acc['enc']:>12}{acc['dead']:>12}"
              f"{acc['cycles']:>8}")
    print(f"reactive encounters: {sum(noisy[name]['enc'] for name in REACTIVE)} (must be 0)")
    assert np.isfinite(floor_ms)


if __name__ == "__main__":
    main()

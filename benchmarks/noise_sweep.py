"""Open loop against the reactive layer over noise levels, on the same traffic and noise.

    python benchmarks/noise_sweep.py [--airport LFPO] [--aircraft 70] [--samples 10]
                                     [--seed 0] [--noise-seed 0]

The graph is built in memory from the OSM mirror (../shared/osm or
$AIRGROUND_OSM_MIRROR). Seeded operational samples (``--aircraft`` movements
over ``simulate.horizon_s`` = 1 h) are planned once first come first served
(:func:`pipeline.traffic.plan_fcfs.plan_fcfs`, no noise). At each noise level
(start delay mean, speed deviation) the plans are flown open loop
(:func:`pipeline.traffic.noise.execute_open_loop`) and the fastest routes are
flown by the reactive layer (:func:`pipeline.traffic.reactive.fly_reactive`),
both under the same draws. Printed: encounters per 100 movements by the exact
detector (the reactive layer's must be 0), deadlocked aircraft, the reactive
layer's mean delay beyond its start delay (arrival - scheduled - free flow -
start delay, completed taxis only) and its flying milliseconds per aircraft,
beside the FCFS planning milliseconds per aircraft (floor, same process).
"""

from __future__ import annotations

import argparse

import numpy as np
from results import mirror_graph

from pipeline.config import NoiseConfig, SimulateConfig
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.noise import execute_open_loop
from pipeline.traffic.plan_fcfs import plan_fcfs
from pipeline.traffic.reactive import fly_reactive
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.zone_search import TimeModel, free_flow_s
from pipeline.traffic.zones import ConflictZones

LEVELS = ((0.0, 0.0), (30.0, 0.05), (60.0, 0.1), (120.0, 0.2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--aircraft", type=int, default=70)
    parser.add_argument("--samples", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise-seed", type=int, default=0)
    args = parser.parse_args()
    graph = mirror_graph(args.airport)
    sim = SimulateConfig(pairs="operational", seed=args.seed)
    zones = ConflictZones.build(graph, sim.separation_m)
    model = TimeModel(graph, sim)
    traffic = draw_traffic(RouteTable(graph), args.aircraft, args.samples, sim, seed=args.seed)
    plans, routes, free = [], [], []
    for s in range(traffic.n_samples):
        o, d, t = traffic.origin[s], traffic.destination[s], traffic.scheduled_s[s]
        plans.append(plan_fcfs(zones, model, o, d, t, sample=s))
        routes.append([model.fastest_route(int(a), int(b)) for a, b in zip(o, d, strict=True)])
        free.append(free_flow_s(model, o, d))
    n = args.aircraft * args.samples
    plan_ms = 1000 * sum(p.seconds for p in plans) / n
    print(f"{args.airport}: {args.samples} samples x {args.aircraft} movements (operational), "
          f"FCFS planning {plan_ms:.1f} ms/aircraft (floor)")
    print(f"{'start delay s':>14}{'speed +/- %':>12}{'open loop enc/100':>19}"
          f"{'reactive enc':>14}{'deadlocked %':>14}{'delay s':>9}{'ms/aircraft':>13}"
          f"{'ratio':>7}")
    for mean, dev in LEVELS:
        noise = NoiseConfig(start_delay_mean_s=mean, speed_deviation=dev, seed=args.noise_seed)
        open_enc = react_enc = dead = 0
        seconds, delays = 0.0, []
        for s in range(traffic.n_samples):
            flown = execute_open_loop(graph, plans[s].traj, noise, sim)
            open_enc += len(detect_encounters(zones, flown))
            res = fly_reactive(zones, model, routes[s], traffic.scheduled_s[s], noise, sample=s)
            seconds += res.seconds
            react_enc += len(detect_encounters(zones, res.traj))
            dead += int(res.deadlocked.sum())
            done = ~res.deadlocked
            delays.append((res.traj.arrival_s - res.traj.scheduled_s - free[s]
                           - res.start_delay_s)[done])
        ms = 1000 * seconds / n
        print(f"{mean:>14.0f}{100 * dev:>12.0f}{100 * open_enc / n:>19.1f}{react_enc:>14}"
              f"{100 * dead / n:>14.1f}{np.mean(np.concatenate(delays)):>9.1f}{ms:>13.1f}"
              f"{ms / plan_ms:>7.2f}")


if __name__ == "__main__":
    main()

"""The zone planners' table (encounters, delay, makespan, stops, planning time) at one density.

    python benchmarks/zone_table.py [--airport LFPO] [--per-hour 50] [--samples 20]
                                    [--pairs operational] [--seed 0] [--pbs-limit 30]
                                    [--methods shared,fcfs,sipp,best_of_k,pbs]
                                    [--policy artifacts/train/LFPO-...]  (traffic policy rows)

Seeded samples of ``--per-hour`` movements over one hour, every method on the
same samples (:func:`pipeline.traffic.zone_experiment.zone_table`), all
judged by the exact detector. Prints the table and a check line: the zone
planners' encounters, en-route waits where waiting is not allowed and runway
incursions (all must be 0; the noise methods fcfs_open_loop and reactive are
not planners and are left out of it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
from results import add_arguments, mirror_graph, publish

from pipeline.config import NoiseConfig, SimulateConfig, ZonesConfig
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.zone_experiment import METHODS, zone_table
from pipeline.traffic.zones import ConflictZones


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--per-hour", type=int, default=50)
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--pairs", default="operational", choices=["random", "operational"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pbs-limit", type=float, default=30.0)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--start-delay", type=float, default=60.0,
                        help="simulate.noise.start_delay_mean_s of the noise methods")
    parser.add_argument("--speed-dev", type=float, default=0.1,
                        help="simulate.noise.speed_deviation of the noise methods")
    parser.add_argument("--policy", default=None,
                        help="a traffic policy (train artifact folder): adds its rows "
                             "traffic_policy[_shield][_noise] (those listed in --methods, or "
                             "all four); every method then flies the graph as the policy "
                             "prepares it")
    parser.add_argument("--max-taxi", type=float, default=None,
                        help="fly the traffic policy with this traffic.max_taxi_s (seconds "
                             "after ready before an aircraft is cut; default: as trained)")
    parser.add_argument("--shield-mode", default="chain", choices=["stretch", "chain", "book"],
                        help="the traffic.shield of the traffic_policy_shield* rows")
    parser.add_argument("--out", default=None, help="also write the table as CSV here")
    parser.add_argument("--block", default="traffic",
                        help="docs/results.md block to write or check (traffic, traffic_lfpg, ...)")
    add_arguments(parser)
    args = parser.parse_args()
    graph = mirror_graph(args.airport)
    agent, methods = None, args.methods.split(",")
    if args.policy:
        from pathlib import Path

        from pipeline.artifacts import ArtifactStore
        from pipeline.rl.policy import load_policy
        from pipeline.traffic.traffic_train import as_agent
        from pipeline.traffic.zone_experiment import with_agent_methods

        folder = Path(args.policy).resolve()
        policy = load_policy(ArtifactStore(folder.parents[1]), str(folder))
        agent = as_agent(policy)
        if agent is None:
            parser.error(f"{folder} is not a traffic policy (airground train "
                         "configs/traffic.yaml writes one)")
        agent.max_taxi_s = args.max_taxi
        agent.shield_mode = args.shield_mode
        graph = policy.prepare_graph(graph.net, label=args.airport)
        methods = with_agent_methods(methods)
    sim = SimulateConfig(pairs=args.pairs, seed=args.seed, horizon_s=3600.0, noise=NoiseConfig(
        start_delay_mean_s=args.start_delay, speed_deviation=args.speed_dev))
    cfg = ZonesConfig(pbs_time_limit_s=args.pbs_limit)
    zones = ConflictZones.build(graph, sim.separation_m, piece_m=cfg.piece_m,
                                strip_half_width_m=cfg.strip_half_width_m)
    routes = RouteTable(graph)
    traffic = draw_traffic(routes, args.per_hour, args.samples, sim, seed=args.seed)
    tic = time.perf_counter()
    table = zone_table(zones, routes, traffic, sim, cfg, methods, agent=agent)
    pd.set_option("display.width", 250)
    print(f"{args.airport} {args.per_hour}/h, {args.samples} samples ({args.pairs}, seed "
          f"{args.seed}), {time.perf_counter() - tic:.0f} s")
    print(table.round(2).to_string(index=False))
    if args.out:
        table.assign(airport=args.airport, per_hour=args.per_hour).to_csv(args.out, index=False)
    rows = [{"airport": args.airport, "movements / h": args.per_hour, "method": r["method"],
             "samples": int(r["samples"]), "unsolved": int(r["unsolved"]),
             "encounters / 100": f"{r['encounters_per_100']:.2f} ± "
                                 f"{r.get('encounters_per_100_ci', float('nan')):.2f}",
             "in a loss": f"{100 * r['loss_share']:.1f} %",
             "reached": f"{100 * r.get('reached_share', float('nan')):.1f} %",
             "min m": "-" if pd.isna(r["min_distance_m"]) else f"{r['min_distance_m']:.1f}",
             "delay mean s": f"{r['delay_mean_s']:.1f} ± {r['delay_mean_s_ci']:.1f}",
             "delay p95 s": f"{r['delay_p95_s']:.0f}",
             "makespan s": f"{r['makespan_s']:.0f}",
             "stops / aircraft": f"{r['stops_per_aircraft']:.2f}",
             "forbidden waits": f"{r['forbidden_waits']:.2f}",
             "runway incursions": f"{r.get('runway_incursions', float('nan')):.2f}",
             "runway busy": f"{100 * r.get('runway_occupancy', float('nan')):.0f} %",
             "arrivals held": f"{r.get('arrival_holds', float('nan')):.2f}",
             "deadlocked": "-" if pd.isna(r.get("deadlocked_share", float("nan")))
                           else f"{100 * r['deadlocked_share']:.1f} %",
             "plan ms / aircraft": f"{r['plan_ms_per_aircraft']:.1f}"}
            for r in table.to_dict("records")]
    if agent is not None:
        for row in rows:
            if str(row["method"]).startswith("traffic_policy"):
                row["method"] = f"{row['method']} ({folder.name})"
    publish(args, "traffic" if args.block == "traffic" else args.block, rows, list(rows[0]),
            stable=("airport", "movements / h", "method", "samples", "unsolved"),
            note=f"Means per sample over {args.samples} seeded samples (95 % half-widths "
                 "after ±); every method on the same traffic; encounters by the exact "
                 "detector; fcfs_open_loop, reactive[_chain|_book] and traffic_policy*_noise "
                 "under noise (start delay mean "
                 f"{args.start_delay:g} s, speed ±{100 * args.speed_dev:g} %).")
    planned = table[table["method"].isin(["fcfs", "sipp", "best_of_k", "pbs"])]
    print(f"zone planners: {float(np.nansum(planned['encounters_per_100'])):g} encounters "
          f"per 100 movements, {float(np.nansum(planned['forbidden_waits'])):g} forbidden "
          f"waits and {float(np.nansum(planned.get('runway_incursions', 0))):g} runway "
          "incursions per sample (all must be 0)")


if __name__ == "__main__":
    main()

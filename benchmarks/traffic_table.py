"""The many-aircraft table: conflicts per 100 movements (shared routes, no conflict
management) and taxi time / delay of the reservation baseline, at 5, 20 and 50 aircraft.

    python benchmarks/traffic_table.py [--artifacts DIR] [--graph latest] [--policy router]
        [--samples 1000] [--out table.csv] [--write-results | --check-results]

Uses ``simulate`` defaults (one-hour schedule, 60 m separation, seed 0). With
``--policy`` a train artifact id, the shared rows fly the policy's greedy routes.
"""

from __future__ import annotations

import argparse
import logging
import time

import pandas as pd
from results import add_arguments, publish

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.cost_model import StateGraph
from pipeline.network import load_network
from pipeline.router import RouteTable
from pipeline.traffic.experiment import traffic_experiment
from pipeline.traffic.simulate import ROUTER, departure_mask, route_function, route_source_name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", default="artifacts")
    parser.add_argument("--graph", default="latest")
    parser.add_argument("--policy", default=ROUTER)
    parser.add_argument("--samples", type=int, default=None)
    parser.add_argument("--out", default=None)
    parser.add_argument("--set", action="append", default=[], dest="sets")
    add_arguments(parser)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cfg = load_config(overrides=args.sets)
    store = ArtifactStore(args.artifacts)
    net, art = load_network(store, args.graph)
    graph = StateGraph.build(net, cfg.route)
    policy = None
    if args.policy != ROUTER:
        from pipeline.rl.policy import load_policy
        policy = load_policy(store, args.policy)
    tic = time.perf_counter()
    routes = RouteTable(graph)
    table = traffic_experiment(graph, cfg.simulate, samples=args.samples,
                               route_fn=route_function(graph, policy, routes,
                                                       cfg.simulate.step_limit_alpha),
                               route_source=route_source_name(policy), routes=routes,
                               departure_ok=departure_mask(graph, policy))
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 30)
    shown = ["aircraft", "method", "route_source", "samples", "movements", "conflicts",
             "node_per_100", "head_on_per_100", "closing_per_100", "conflicts_per_100",
             "conflicting_pairs", "taxi_time_mean_s", "taxi_time_total_s_per_sample",
             "delay_mean_s", "delay_total_s_per_sample", "delayed_share", "seconds"]
    print(f"graph {art.label} {art.id}: {net.n_nodes} nodes, {net.n_segments} segments")
    print(table[shown].round(3).to_string(index=False))
    print(f"total {time.perf_counter() - tic:.1f} s")
    if args.out:
        table.to_csv(args.out, index=False)
    rows = [{c: (f"{v:.3f}" if isinstance(v, float) else v) for c, v in row.items()}
            for row in table[shown].to_dict("records")]
    publish(args, "traffic", rows, shown, stable=[c for c in shown if c != "seconds"],
            note=f"Graph {art.label} {art.id} ({net.n_nodes} nodes, {net.n_segments} "
                 "segments); conflicts per 100 movements for the shared routes (no conflict "
                 "management), taxi time and delay for the reservation baseline.")


if __name__ == "__main__":
    main()

"""Taxi env throughput: the batched TorchRL env through a Collector, policy in the loop,
against the plain Python reference env (one aircraft) measured in the same process.

    python benchmarks/env.py [--artifacts DIR] [--aircraft 4096] [--batches 20]
        [--write-results | --check-results]

Uses the latest LFPO graph of the artifact store when there is one, else a 30 x 30 grid.
Prints aircraft-steps per second of both and their ratio.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from results import add_arguments, publish
from torchrl.collectors import Collector

from pipeline.artifacts import ArtifactStore
from pipeline.config import ModelConfig, RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import AirgroundError
from pipeline.network import Network, load_network
from pipeline.rl.env import TaxiEnv
from pipeline.rl.models import make_actor, make_networks
from pipeline.rl.reference_env import ReferenceTaxiEnv
from pipeline.rl.scenarios import build_tables
from pipeline.rl.slots import fit_graph


def load_graph(artifacts: Path, airport: str = "LFPO") -> tuple[str, StateGraph]:
    try:
        net, art = load_network(ArtifactStore(artifacts), label=airport)
        return art.label, fit_graph(net, RouteConfig(), 5, "drop", art.label)
    except AirgroundError:
        return "GRID30", grid(30)


def grid(n: int, spacing: float = 100.0) -> StateGraph:
    """An n x n grid with slightly uneven spacing (no graph artifact needed)."""
    nodes = {i * n + j: (spacing * j + 7.0 * (i % 2) * j, spacing * i + 5.0 * (j % 3) * i)
             for i in range(n) for j in range(n)}
    segments = [(a, a + 1) for a in nodes if a % n < n - 1]
    segments += [(a, a + n) for a in nodes if a < n * (n - 1)]
    return StateGraph.build(Network.from_frames(*_frames(nodes, segments)))


def _frames(nodes: dict, segments: list) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows, lat0 = [], 48.7
    k = 111_320.0
    lat = {i: lat0 + y / k for i, (x, y) in nodes.items()}
    lon = {i: 2.3 + x / (k * math.cos(math.radians(lat0))) for i, (x, y) in nodes.items()}
    for sid, (u, v) in enumerate(segments):
        (x0, y0), (x1, y1) = nodes[u], nodes[v]
        bearing = math.degrees(math.atan2(x1 - x0, y1 - y0)) % 360.0
        rows.append({"segment_id": sid, "u": u, "v": v, "length_m": math.dist((x0, y0), (x1, y1)),
                     "bearing_start_deg": bearing, "bearing_end_deg": bearing,
                     "curvature_deg": 0.0})
    node_frame = pd.DataFrame({"node_id": list(nodes), "lat": [lat[i] for i in nodes],
                               "lon": [lon[i] for i in nodes]})
    return node_frame, pd.DataFrame(rows)


def reference_rate(graph: StateGraph, tables, seconds: float = 3.0) -> float:
    env = ReferenceTaxiEnv(graph, 5)
    rng = np.random.default_rng(0)
    ap = tables.airports[0]
    pairs = tables.pair_state.numpy() - ap.state_offset - graph.n_states
    dests = ap.destinations[tables.pair_dest.numpy() - ap.dest_offset]
    steps, done, start = 0, True, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if done:
            k = rng.integers(len(pairs))
            env.reset(int(pairs[k]), int(dests[k]), alpha=2.0)
        valid = [i for i, ok in enumerate(env.valid()) if ok]
        _, _, term, trunc = env.step(int(rng.choice(valid)))
        done = term or trunc
        steps += 1
    return steps / (time.perf_counter() - start)


def collector_rate(tables, aircraft: int, batches: int) -> float:
    env = TaxiEnv(tables, aircraft, alpha=2.0, seed=0)
    actor_net, _ = make_networks(ModelConfig(kind="candidate_scorer", hidden=16), 5)
    actor = make_actor(actor_net, masked=True)
    collector = Collector(env, actor, frames_per_batch=aircraft * 16,
                          total_frames=aircraft * 16 * (batches + 1),
                          auto_register_policy_transforms=False)
    frames, start = 0, None
    for i, data in enumerate(collector):
        if i == 0:
            start = time.perf_counter()   # the first batch warms up
            continue
        frames += data.numel()
    collector.shutdown()
    return frames / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--aircraft", type=int, default=4096)
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    add_arguments(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    label, graph = load_graph(args.artifacts)
    tables = build_tables([(label, graph)], 5, destinations_per_airport=256,
                          departures_per_destination=32)
    ref = reference_rate(graph, tables)
    batched = collector_rate(tables, args.aircraft, args.batches)
    print(f"graph {label}: {graph.net.n_nodes:,} nodes, {graph.n_states:,} states; "
          f"torch threads {args.threads}")
    print(f"reference env (1 aircraft, Python):        {ref:12,.0f} aircraft-steps/s")
    print(f"TaxiEnv x {args.aircraft} via Collector + policy: {batched:12,.0f} aircraft-steps/s")
    print(f"ratio: {batched / ref:,.0f}x")
    rows = [{"graph": label, "nodes": graph.net.n_nodes, "states": graph.n_states,
             "torch threads": args.threads, "aircraft": args.aircraft,
             "TaxiEnv aircraft-steps/s": f"{batched:,.0f}",
             "reference env aircraft-steps/s": f"{ref:,.0f}", "ratio": f"{batched / ref:,.0f}x"}]
    publish(args, "env", rows, list(rows[0]), stable=("graph", "nodes", "states", "aircraft"),
            note="TaxiEnv through TorchRL's Collector with a masked candidate-scorer policy in "
                 "the loop, against the plain Python reference env (one aircraft, random valid "
                 "actions) in the same process.")


if __name__ == "__main__":
    main()

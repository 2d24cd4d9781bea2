"""Router timings per airport, as ratios to networkx's plain Dijkstra on the same graph.

    python benchmarks/route.py [--mirror ../shared/osm] [--queries 20] [AIRPORT ...]
        [--write-results | --check-results]

For each extract (graph built in memory with the default config, not timed),
in the same process:

- baseline: ``networkx.single_source_dijkstra_path_length`` by length on the
  undirected graph of the plain route (median over ``--queries`` sources);
- ``astar``: one A* query (median over random reachable pairs);
- ``ctg``: one cost-to-go vector, :func:`pipeline.router.cost_to_go`
  (reversed line graph built each time, included);
- ``table``: the all-destinations table (every node), once, and its memory.

It also prints the share of the test's 200 random pairs whose plain shortest
path turns by more than ``max_turn_deg`` (and by more than ``max_turn_deg`` +
0.5°, which leaves out the near-perpendicular stand and gate links).
Targets: ``ctg`` within 2x of one plain Dijkstra; the table of the largest
airport under 5 s.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import networkx as nx
import numpy as np
from results import add_arguments, publish

from pipeline.annotate_segments import graph_from_osm
from pipeline.cost_model import StateGraph
from pipeline.plain_route import plain_graph, plain_routes
from pipeline.router import astar, cost_to_go, cost_to_go_table

REPO = Path(__file__).resolve().parents[1]
PAIRS, SEED = 200, 20240611  # the same pairs as tests/test_airports_route.py


def airport_graph(mirror: Path, icao: str) -> StateGraph:
    return StateGraph.build(graph_from_osm(mirror / f"{icao}.osm"))


def random_pairs(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(SEED)
    origins = rng.integers(0, n_nodes, PAIRS)
    return origins, (origins + rng.integers(1, n_nodes, PAIRS)) % n_nodes


def median_s(fn: Callable[[int], object], args: list[int]) -> float:
    times = []
    for a in args:
        start = time.perf_counter()
        fn(a)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(mirror: Path, icao: str, queries: int) -> dict[str, float]:
    graph = airport_graph(mirror, icao)
    n = graph.net.n_nodes
    rng = np.random.default_rng(0)
    sources = rng.integers(0, n, queries).tolist()
    g = plain_graph(graph)
    base = median_s(lambda s: nx.single_source_dijkstra_path_length(g, s, weight="length_m"),
                    sources)
    ctg = median_s(lambda d: cost_to_go(graph, d), sources)
    pairs = []
    for d in sources:
        c = cost_to_go(graph, d)
        ok = [o for o in rng.permutation(n)[:50].tolist()
              if o != d and np.isfinite(np.min(c[graph.leaving(o)], initial=np.inf))]
        pairs += [(o, d) for o in ok[:1]]
    a_star = median_s(lambda i: astar(graph, *pairs[i]), list(range(len(pairs))))
    start = time.perf_counter()
    table = cost_to_go_table(graph, np.arange(n))
    all_s = time.perf_counter() - start
    origins, destinations = random_pairs(n)
    plain = [r for r in plain_routes(graph, origins, destinations) if r is not None]
    limit = graph.params.max_turn_deg
    sharp = np.mean([(r.theta_deg[1:] > limit + 1e-9).any() for r in plain])
    clear = np.mean([(r.theta_deg[1:] > limit + 0.5).any() for r in plain])
    return {"nodes": n, "states": graph.n_states, "nx_ms": base * 1e3, "astar_x": a_star / base,
            "ctg_x": ctg / base, "table_s": all_s, "table_x": all_s / base,
            "table_mib": table.nbytes / 2**20, "sharp": sharp, "sharp_05": clear}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("airports", nargs="*")
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--queries", type=int, default=20)
    add_arguments(parser)
    args = parser.parse_args()
    airports = args.airports or sorted(p.stem for p in args.mirror.glob("*.osm"))
    print(f"{'airport':8} {'nodes':>6} {'states':>6} {'nx ms':>7} {'A* x':>6} {'ctg x':>6} "
          f"{'table s':>8} {'table x':>8} {'MiB':>6} {'>90°':>6} {'>90.5°':>7}")
    rows = []
    for icao in airports:
        m = measure(args.mirror, icao, args.queries)
        rows.append({"airport": icao, "nodes": m["nodes"], "states": m["states"],
                     "nx Dijkstra ms": f"{m['nx_ms']:.2f}", "A* x": f"{m['astar_x']:.2f}",
                     "cost-to-go x": f"{m['ctg_x']:.2f}", "table s": f"{m['table_s']:.3f}",
                     "table x": f"{m['table_x']:.0f}", "table MiB": f"{m['table_mib']:.1f}",
                     "plain > 90°": f"{m['sharp']:.1%}", "plain > 90.5°": f"{m['sharp_05']:.1%}"})
        print(f"{icao:8} {m['nodes']:6,} {m['states']:6,} {m['nx_ms']:7.2f} {m['astar_x']:6.2f} "
              f"{m['ctg_x']:6.2f} {m['table_s']:8.3f} {m['table_x']:8.0f} {m['table_mib']:6.1f} "
              f"{m['sharp']:6.1%} {m['sharp_05']:7.1%}", flush=True)
    publish(args, "route", rows, list(rows[0]) if rows else [],
            stable=("airport", "nodes", "states", "plain > 90°", "plain > 90.5°"),
            note=f"Ratios to one networkx Dijkstra by length on the same graph (median of "
                 f"{args.queries} queries); 'plain > 90°': share of the test's {PAIRS} random "
                 f"pairs whose plain shortest path turns by more than max_turn_deg.")


if __name__ == "__main__":
    main()

"""Seconds per 400-scenario validation, as a ratio to routing the same pairs with the router alone.

    python benchmarks/validate.py [--mirror ../shared/osm] [--policy PATH] [--scenarios 400]
                                  [--repeat 3] [AIRPORT ...]   (default: LFPG, the largest)
                                  [--write-results | --check-results]

For each airport (graph built in memory with the default config, not timed),
in the same process, best of ``--repeat`` CPU times (torch runs on one thread;
``router`` and ``validate``, the two figures of the ratio, interleaved):

- baseline ``router``: the same pairs routed with the router alone, the fast
  way: :func:`pipeline.router.cost_to_go_table` for the distinct destinations
  plus :func:`pipeline.router.route_from_cost_to_go` per pair; and ``astar``,
  one :func:`pipeline.router.astar` per pair;
- ``validate``: :func:`pipeline.validate.validate_airport` end to end (draw the
  scenarios, exact optimal routes, the batched policy rollout, the plain
  baseline, scoring), and its phases.

The policy is ``--policy`` (a train artifact folder), else a candidate scorer
whose weights are set by hand to pick the best observation (an "oracle"
written through the RL API into a temporary store): its routes are as long as
a well-trained policy's. Targets: under 2 s on the largest airport, and within 2x the
router alone there.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from results import add_arguments, publish

from pipeline.annotate_segments import graph_from_osm
from pipeline.artifacts import ArtifactStore
from pipeline.config import Config, ModelConfig, RouteConfig, section_dict
from pipeline.cost_model import StateGraph
from pipeline.network import Network
from pipeline.rl.models import make_networks
from pipeline.rl.policy import (
    CURVES_FILE,
    POLICY_FILE,
    SIGNATURE_FILE,
    Policy,
    load_policy,
    make_signature,
    policy_bytes,
)
from pipeline.router import astar, cost_to_go_table, route_from_cost_to_go
from pipeline.validate import (
    agent_routes,
    draw_scenarios,
    optimal_routes,
    plain_routes,
    validate_airport,
)

REPO = Path(__file__).resolve().parents[1]


def airport_network(mirror: Path, icao: str) -> Network:
    return graph_from_osm(mirror / f"{icao}.osm")


def oracle_policy(root: Path) -> Policy:
    """A candidate scorer scoring ``valid + 10 * gap to the best`` (picks the best slot)."""
    model = ModelConfig(kind="candidate_scorer", hidden=1)
    actor, critic = make_networks(model, 5)
    with torch.no_grad():
        actor.net[0].weight[:] = torch.tensor([[0.0, 1.0, 10.0]])
        actor.net[0].bias.zero_()
        actor.net[2].weight.fill_(1.0)
        actor.net[2].bias.zero_()
    store = ArtifactStore(root)
    writer = store.writer("train", "ORACLE", stage_version=1, schema_version=1,
                          config={"hand_set": "oracle"})
    with writer:
        (writer.path / POLICY_FILE).write_bytes(policy_bytes(actor, critic))
        writer.write_json(SIGNATURE_FILE, make_signature(5, False, model,
                                                         section_dict(RouteConfig())))
        writer.write_table(CURVES_FILE, pd.DataFrame({"frames": [0.0]}))
        art = writer.commit()
    return load_policy(store, str(art.path))


def best_s(fn: Callable[[], object], repeat: int) -> float:
    """Best CPU seconds of ``repeat`` runs (steadier than wall seconds on a shared machine)."""
    times = []
    for _ in range(repeat):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return min(times)


def best_interleaved(fns: list[Callable[[], object]], repeat: int) -> list[float]:
    """Best CPU seconds of each function, the functions run in turn ``repeat`` times."""
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for fn, out in zip(fns, times, strict=True):
            start = time.process_time()
            fn()
            out.append(time.process_time() - start)
    return [min(t) for t in times]


def router_alone(graph: StateGraph, pairs: np.ndarray) -> None:
    dests, row = np.unique(pairs[:, 1], return_inverse=True)
    table = cost_to_go_table(graph, dests)
    for (origin, dest), k in zip(pairs.tolist(), row.tolist(), strict=True):
        route_from_cost_to_go(graph, table[k], origin, destination=dest)


def bench(label: str, net: Network, policy: Policy, cfg: Config, repeat: int) -> dict:
    graph = policy.prepare_graph(net, cfg.route, label)
    pool = cfg.validate.destination_pool
    scen = draw_scenarios(graph, label, cfg.validate.scenarios, cfg.validate.seed,
                          policy.slots_for(graph), pool)
    pairs = scen.pairs
    kw = {"label": label, "greedy": True, "alpha": cfg.validate.step_limit_alpha, "seed": 0,
          "optimal": optimal_routes(graph, scen)}
    # the two figures of the ratio interleaved (A, B, A, B, ...): the same load on both
    router_s, validate_s = best_interleaved(
        [lambda: router_alone(graph, pairs), lambda: validate_airport(label, graph, policy, cfg)],
        repeat)
    row = {
        "airport": label, "nodes": net.n_nodes, "states": graph.n_states,
        "scenarios": len(pairs),
        "router_s": router_s,
        "astar_s": best_s(lambda: [astar(graph, int(a), int(b)) for a, b in pairs], 1),
        "draw_s": best_s(lambda: draw_scenarios(graph, label, len(pairs), cfg.validate.seed,
                                                policy.slots_for(graph), pool), repeat),
        "optimal_s": best_s(lambda: optimal_routes(graph, scen), repeat),
        "rollout_s": best_s(lambda: agent_routes(graph, policy, scen, **kw), repeat),
        "plain_s": best_s(lambda: plain_routes(graph, pairs), repeat),
        "validate_s": validate_s,
    }
    row["ratio_to_router"] = row["validate_s"] / row["router_s"]
    row["ratio_to_astar"] = row["validate_s"] / row["astar_s"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("airports", nargs="*", default=["LFPG"])
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--policy", type=Path, default=None, help="A train artifact folder.")
    parser.add_argument("--scenarios", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads.")
    parser.add_argument("--pool", type=int, default=100,
                        help="validate.destination_pool (0: one destination per scenario).")
    add_arguments(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = Config().model_copy(update={"validate": Config().validate.model_copy(
        update={"scenarios": args.scenarios, "destination_pool": args.pool or None})})
    with tempfile.TemporaryDirectory() as tmp:
        if args.policy:
            policy = load_policy(ArtifactStore(args.policy.parent.parent), str(args.policy))
        else:
            policy = oracle_policy(Path(tmp))
        policy_name = f"{policy.name} ({policy.signature['model']['kind']})"
        print(f"policy: {policy.name} ({policy.signature['model']['kind']}); "
              f"torch threads {args.threads}; destination pool {args.pool or 'none'}")
        rows = [bench(icao, airport_network(args.mirror, icao), policy, cfg, args.repeat)
                for icao in args.airports]
    frame = pd.DataFrame(rows)
    with pd.option_context("display.width", 200, "display.max_columns", 30,
                           "display.float_format", "{:.3f}".format):
        print(frame.to_string(index=False))
    for row in rows:
        verdict = "meets" if row["validate_s"] < 2.0 else "misses"
        verdict += " / " + ("meets" if row["ratio_to_router"] <= 2.0 else "misses")
        print(f"{row['airport']}: {row['scenarios']} scenarios validated in "
              f"{row['validate_s']:.2f} s = {row['ratio_to_router']:.1f} x the router alone "
              f"({row['router_s']:.2f} s), {row['ratio_to_astar']:.2f} x one A* per pair "
              f"({row['astar_s']:.2f} s); {verdict} the 2 s / 2x targets (CPU s)")
    shown = [{k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in row.items()}
             for row in rows]
    publish(args, "validate", shown, list(shown[0]) if shown else [],
            stable=("airport", "nodes", "states", "scenarios"),
            note=f"Measured with the {policy_name}; best of {args.repeat} (astar_s: one run). "
                 "Targets: under 2 s on the largest airport, within 2x the router alone.")


if __name__ == "__main__":
    main()

"""The traffic-aware env (issue 11): aircraft-steps per second and decision time per aircraft.

    python benchmarks/traffic_env.py [--airport LFPO] [--envs 32] [--agents 8] [--steps 200]
                                     [--per-hour 70] [--write-results | --check-results]

In one process, on the mirror graph (fitted to 5 slots, stand fans dropped, as
training does):

- ``TrafficEnv``: ``--envs`` episodes of ``--agents`` operational aircraft at
  ``--per-hour``, stepped with the blind traffic actor (the best slot, going)
  for ``--steps`` steps: aircraft-steps per second (every aircraft of the batch
  per env step, as the collector counts them) and decisions per second;
- ``TaxiEnv`` (the single-aircraft env) on the same graph with the same number
  of aircraft (``envs * agents``), the same actor kind (the best slot): its
  aircraft-steps per second, the floor a multi-aircraft env is compared with;
- flying (``fly``, what ``simulate`` runs: only the deciding aircraft observed):
  wall milliseconds per decision, observation and network included.

Prints both rates, their ratio and the decision time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from results import add_arguments, mirror_graph, publish

from pipeline.config import Config, RouteConfig
from pipeline.rl.env import TaxiEnv
from pipeline.rl.scenarios import build_tables
from pipeline.rl.slots import fit_graph
from pipeline.traffic.traffic_env import AGENTS, Pool, TrafficEnv, World
from pipeline.traffic.traffic_train import TrafficActor, draw_pools, fly, traffic_destinations
from pipeline.traffic.zones import zones_for


class Best(torch.nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs * 10.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--agents", type=int, default=8)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--per-hour", type=float, default=70.0)
    add_arguments(parser)
    args = parser.parse_args()
    torch.set_num_threads(1)
    net = mirror_graph(args.airport).net
    graph = fit_graph(net, RouteConfig(), 5, "drop", args.airport)
    cfg = Config()
    cfg = cfg.model_copy(update={"traffic": cfg.traffic.model_copy(update={
        "n_agents": args.agents, "pool_samples": 64,
        "stages": [cfg.traffic.stages[-1].model_copy(update={"per_hour": args.per_hour})]})})
    sim = cfg.simulate
    zones = zones_for(graph, sim.separation_m)
    traffic = draw_pools(graph, cfg, 0)
    world = World.build(args.airport, graph, zones, traffic_destinations(traffic),
                        traffic[0].refs, sim, 5)
    pool = Pool.of(traffic[0], graph.net.n_segments, 0.0, 0.0, 0)
    actor = TrafficActor(Best(), 5, 16)

    env = TrafficEnv(world, [pool], cfg.traffic, args.envs)
    td = env.reset()
    decisions, tic = 0, time.perf_counter()
    with torch.no_grad():
        for _ in range(args.steps):
            obs, mask = td[AGENTS, "observation"], td[AGENTS, "action_mask"]
            decisions += int(td[AGENTS, "deciding"].sum())
            action = actor(obs).masked_fill(~mask, float("-inf")).argmax(-1)
            td = env.step(td.set((AGENTS, "action"), action))["next"]
            done = td["done"][:, 0]
            if done.any():
                td = env.reset(td.set("_reset", td["done"].clone()))
    traffic_s = time.perf_counter() - tic
    traffic_rate = args.steps * args.envs * args.agents / traffic_s

    tables = build_tables([(args.airport, graph)], 5, destinations_per_airport=256)
    single = TaxiEnv(tables, args.envs * args.agents)
    std = single.reset()
    tic = time.perf_counter()
    with torch.no_grad():
        for _ in range(args.steps):
            action = (std["observation"] * 10).masked_fill(~std["action_mask"], -1e9).argmax(-1)
            std = single.step(std.set("action", action))["next"]
            if std["done"].any():
                std = single.reset(std.set("_reset", std["done"].clone()))
    single_s = time.perf_counter() - tic
    single_rate = args.steps * args.envs * args.agents / single_s

    samples = np.arange(min(8, pool.traffic.n_samples))
    _, flown, seconds = fly(actor, world, pool, cfg.traffic, samples)
    decision_ms = 1000.0 * seconds / max(int(flown.decisions.sum()), 1)
    rows = [{"airport": args.airport, "episodes": args.envs, "aircraft per episode": args.agents,
             "movements / h": f"{args.per_hour:g}",
             "traffic env aircraft-steps / s": f"{traffic_rate:,.0f}",
             "decisions / s": f"{decisions / traffic_s:,.0f}",
             "single env aircraft-steps / s": f"{single_rate:,.0f}",
             "ratio": f"{single_rate / traffic_rate:.1f}x",
             "ms / decision (flying)": f"{decision_ms:.2f}"}]
    print(rows[0])
    publish(args, "traffic_env", rows, list(rows[0]),
            stable=("airport", "episodes", "aircraft per episode", "movements / h"),
            note="The single-aircraft env steps every aircraft at every step; the traffic env "
                 "counts every aircraft of an episode per event (most wait for others' "
                 "events), so decisions / s is the comparable rate of choices made. "
                 "ms / decision: fly() over 8 samples, observation and network included, "
                 "divided by its decisions (moves and holds).")


if __name__ == "__main__":
    main()

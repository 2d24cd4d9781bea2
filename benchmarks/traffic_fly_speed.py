"""Flying a traffic policy: the env's fast paths against the env as it was, same process.

    python benchmarks/traffic_fly_speed.py --policy /tmp/t11-art/train/LFPO-b2bc876ed6
        [--airport LFPG] [--per-hour 120] [--samples 2] [--shield book] [--noise]
        [--max-taxi 14400] [--repeat 1]

Flies the same seeded samples greedily (batched, one episode each, as
:func:`pipeline.traffic.traffic_train.fly`) with :class:`TrafficEnv` (``skip_forced``:
forced decisions taken inside the env, only the decisions with a choice observed) and
with the frozen reference env of ``tests/pipeline/traffic/traffic_env_before.py``
(every decision returned to the policy, every deciding aircraft observed), interleaved
``--repeat`` times; checks that both fly the same legs at the same times, and prints
the seconds of each, the milliseconds per aircraft and per decision, and the ratio
old / new (the floor is the reference, measured in the same process).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from results import add_arguments, mirror_graph, publish

from pipeline.artifacts import ArtifactStore
from pipeline.config import NoiseConfig, SimulateConfig
from pipeline.rl.policy import load_policy, one_thread
from pipeline.router import RouteTable
from pipeline.traffic import traffic_env as new
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.multi_env import AGENTS
from pipeline.traffic.traffic_train import as_agent, env_config, fly
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic import traffic_env_before as old

FIELDS = ("state", "wait_s", "speed_m_s", "t_enter", "t_exit", "destination", "n_legs")


def fly_reference(actor, world, pool, cfg, n: int) -> tuple[list, object, float]:
    """traffic_train.fly as it was, on the frozen env."""
    env = old.TrafficEnv(world, [pool], cfg, n, record=True, observe_all=False)
    tic = time.perf_counter()
    with one_thread(), torch.no_grad():
        env.start_samples(torch.ones(n, dtype=torch.bool), torch.arange(n))
        td = env._out(None)
        while not bool(td["done"].all()):
            logits = actor(td[AGENTS, "observation"]).masked_fill(
                ~td[AGENTS, "action_mask"], float("-inf"))
            td = env.step(td.set((AGENTS, "action"), logits.argmax(-1)))["next"]
    seconds = time.perf_counter() - tic
    return [env.trajectories(e, e) for e in range(n)], env, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True, help="a traffic policy (train artifact)")
    parser.add_argument("--airport", default="LFPG")
    parser.add_argument("--per-hour", type=int, default=120)
    parser.add_argument("--samples", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--shield", default="book", choices=["off", "stretch", "chain", "book"])
    parser.add_argument("--noise", action="store_true", help="under simulate.noise (60 s, 10 %%)")
    parser.add_argument("--max-taxi", type=float, default=14400.0)
    parser.add_argument("--repeat", type=int, default=1)
    add_arguments(parser)
    args = parser.parse_args()
    folder = Path(args.policy).resolve()
    policy = load_policy(ArtifactStore(folder.parents[1]), str(folder))
    agent = as_agent(policy)
    if agent is None:
        parser.error(f"{folder} is not a traffic policy")
    graph = policy.prepare_graph(mirror_graph(args.airport).net, label=args.airport)
    sim = SimulateConfig(pairs="operational", seed=args.seed, horizon_s=3600.0)
    zones = ConflictZones.build(graph, sim.separation_m)
    traffic = draw_traffic(RouteTable(graph), args.per_hour, args.samples, sim, seed=args.seed)
    cfg = env_config(agent.signature["traffic"]).model_copy(
        update={"shield": args.shield, "max_taxi_s": args.max_taxi})
    noise = (NoiseConfig(start_delay_mean_s=60.0, speed_deviation=0.1) if args.noise
             else NoiseConfig(start_delay_mean_s=0.0, speed_deviation=0.0))
    n = traffic.n_samples
    power = float(agent.signature["observation"].get("power", 1.0))
    built = {}
    for name, mod in (("new", new), ("old", old)):
        world = mod.World.build("bench", graph, zones, traffic.destination.ravel(),
                                traffic.refs, sim, agent.slots_for(graph), power)
        pool = mod.Pool.of(traffic, graph.net.n_segments, noise.start_delay_mean_s,
                           noise.speed_deviation, noise.seed, np.arange(n))
        built[name] = (world, pool)
    seconds: dict[str, list[float]] = {"new": [], "old": []}
    cpu: dict[str, list[float]] = {"new": [], "old": []}
    for _ in range(args.repeat):
        tic = time.process_time()
        trajs_old, env_old, s_old = fly_reference(agent.actor, *built["old"], cfg, n)
        cpu["old"].append(time.process_time() - tic)
        tic = time.process_time()
        trajs_new, env_new, s_new = fly(agent.actor, *built["new"], cfg, np.arange(n),
                                        count_losses=False)  # as the table flies
        cpu["new"].append(time.process_time() - tic)
        seconds["old"].append(s_old)
        seconds["new"].append(s_new)
        for a, b in zip(trajs_new, trajs_old, strict=True):
            for field in FIELDS:
                if not np.array_equal(np.asarray(getattr(a, field)),
                                      np.asarray(getattr(b, field)), equal_nan=True):
                    raise SystemExit(f"the flights differ ({field}): the fast paths are wrong")
        for field in ("decisions", "choices", "stops", "deadlocked"):
            if not torch.equal(getattr(env_new, field), getattr(env_old, field)):
                raise SystemExit(f"the env counters differ ({field})")
    aircraft = n * traffic.n_aircraft
    decisions = int(env_old.decisions.sum())
    s_old, s_new = statistics.median(seconds["old"]), statistics.median(seconds["new"])
    c_old, c_new = statistics.median(cpu["old"]), statistics.median(cpu["new"])
    print(f"{args.airport} {args.per_hour}/h, {n} samples, shield {args.shield}, "
          f"{'noise' if args.noise else 'no noise'}: {aircraft} aircraft, {decisions} "
          f"decisions ({int(env_old.choices.sum())} with a choice); identical flights")
    for name, s, c in (("reference", s_old, c_old), ("fast", s_new, c_new)):
        print(f"  {name:9s} {s:8.2f} s wall ({c:8.2f} s CPU)  {1000 * s / aircraft:8.1f} ms / "
              f"aircraft  {1000 * s / decisions:7.3f} ms / decision")
    print(f"  ratio reference / fast: {s_old / s_new:.1f}x wall, {c_old / c_new:.1f}x CPU "
          f"(runs, wall s: old {[round(x, 2) for x in seconds['old']]}, new "
          f"{[round(x, 2) for x in seconds['new']]})")
    row = {"airport": args.airport, "movements / h": args.per_hour, "samples": n,
           "shield": args.shield, "noise": "yes" if args.noise else "no",
           "decisions": decisions, "with a choice": int(env_old.choices.sum()),
           "identical flights": "yes", "reference ms / aircraft": f"{1000 * s_old / aircraft:.1f}",
           "fast ms / aircraft": f"{1000 * s_new / aircraft:.1f}",
           "ratio (wall)": f"{s_old / s_new:.1f}x", "ratio (CPU)": f"{c_old / c_new:.1f}x"}
    publish(args, "traffic_fly_speed", [row], list(row),
            stable=("airport", "movements / h", "samples", "shield", "noise", "decisions",
                    "with a choice", "identical flights"),
            note="Greedy flights of the same samples, the reference env (frozen, "
                 "tests/pipeline/traffic/traffic_env_before.py) and the fast one in the "
                 "same process, one core.")


if __name__ == "__main__":
    main()

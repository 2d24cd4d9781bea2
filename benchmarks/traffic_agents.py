"""The traffic policy on training-sized episodes, blind and shielded (issue 11).

    python benchmarks/traffic_agents.py --policy ARTIFACT_FOLDER [...] [--per-hour 60,70]
        [--samples 16] [--aircraft 8] [--write-results | --check-results]

Held-out operational samples of ``--aircraft`` aircraft at each density (the
curriculum's episodes: ``aircraft / per_hour`` hours), under the last training
stage's noise (``--start-delay``, ``--speed-dev``). Four ways to fly them, every
one on the same samples and noise (paired):

- ``blind``: the same policy's slot choice, always going (no slow, no hold where
  anything else is allowed): the shared policy of the study;
- ``policy``: the traffic policy, greedy;
- ``blind + shield``, ``policy + shield``: the same through the shield
  (``traffic.shield``: moves only onto a free stretch of the reactive layer's claims).

Figures per way (the planners' table's, per sample, averaged): encounters per 100
movements (exact detector, 95 % half-width), mean delay of the aircraft home,
aircraft home within ``traffic.max_taxi_s``, runway incursions and forbidden waits
per sample, aircraft removed from a wait cycle, the share of decisions where more
than one action was allowed (the others are forced: nothing but a hold, or the next
leg of a committed chain), and milliseconds of flying per decision.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from results import add_arguments, mirror_graph, publish

from pipeline.artifacts import ArtifactStore
from pipeline.config import SimulateConfig
from pipeline.rl.policy import load_policy
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.traffic_env import Pool, World
from pipeline.traffic.traffic_train import as_agent, env_config, sample_rows
from pipeline.traffic.zones import ConflictZones


class GoOnly(torch.nn.Module):
    """The policy's slot scores with slow and hold taken away: always go."""

    def __init__(self, actor: torch.nn.Module):
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.actor(obs).clone()
        out[..., 1::2] = float("-inf")   # slow moves
        out[..., -1] = float("-inf")     # hold (taken anyway where nothing else is allowed)
        return out


def flown(actor: torch.nn.Module, world: World, pool: Pool, cfg, sim: SimulateConfig
          ) -> dict[str, float]:
    """Every sample of ``pool`` flown greedily: the planners' table figures per sample
    (:func:`~pipeline.traffic.traffic_train.sample_rows`), averaged, and the rest of the
    module doc."""
    rows, env, seconds = sample_rows(actor, world, pool, cfg, sim)
    rate = rows["encounters_per_100"]
    return {**rows.mean().to_dict(),
            "ci": float(1.96 * rate.std(ddof=1) / np.sqrt(len(rate))),
            "removed": float(env.deadlocked.float().mean()),
            "ms_per_decision": 1000.0 * seconds / max(int(env.decisions.sum()), 1),
            "choice_share": float(env.choices.sum()) / max(int(env.decisions.sum()), 1)}


def policy_rows(parser: argparse.ArgumentParser, args: argparse.Namespace, folder: Path
                ) -> list[dict[str, str]]:
    """The four ways of one traffic policy at every density (module doc)."""
    policy = load_policy(ArtifactStore(folder.parents[1]), str(folder))
    agent = as_agent(policy)
    if agent is None:
        parser.error(f"{folder} is not a traffic policy (airground train configs/traffic.yaml)")
    graph = policy.prepare_graph(mirror_graph(args.airport).net, label=args.airport)
    cfg = env_config(agent.signature["traffic"])
    rows = []
    for per_hour in (float(x) for x in args.per_hour.split(",")):
        sim = SimulateConfig(pairs="operational", horizon_s=args.aircraft * 3600.0 / per_hour)
        zones = ConflictZones.build(graph, sim.separation_m)
        traffic = draw_traffic(RouteTable(graph), args.aircraft, args.samples, sim,
                               seed=args.seed)
        world = World.build(args.airport, graph, zones, traffic.destination.ravel(),
                            traffic.refs, sim, agent.slots_for(graph),
                            float(agent.signature["observation"].get("power", 1.0)))
        pool = Pool.of(traffic, graph.net.n_segments, args.start_delay, args.speed_dev, 1)
        for name, actor in (("blind", GoOnly(agent.actor)), ("policy", agent.actor)):
            for shield in (False, True):
                mode = args.shield if shield else "off"
                got = flown(actor, world, pool, cfg.model_copy(update={"shield": mode}), sim)
                way = f"{name} + shield" if shield else name
                if shield and args.shield != "chain":
                    way += f" ({args.shield})"
                print(f"{args.airport} {per_hour:g}/h {way:16s} "
                      f"{got['encounters_per_100']:6.2f} ± {got['ci']:.2f} per 100, "
                      f"delay {got['delay_mean_s']:6.1f} s, "
                      f"home {100 * got['reached_share']:.1f} %, "
                      f"{got['ms_per_decision']:.2f} ms / decision", flush=True)
                rows.append({"airport": args.airport, "movements / h": f"{per_hour:g}",
                             "policy": folder.name, "way": way,
                             "encounters / 100": f"{got['encounters_per_100']:.2f} ± "
                                                 f"{got['ci']:.2f}",
                             "delay mean s": f"{got['delay_mean_s']:.1f}",
                             "home": f"{100 * got['reached_share']:.1f} %",
                             "runway incursions": f"{got.get('runway_incursions', 0.0):.2f}",
                             "forbidden waits": f"{got['forbidden_waits']:.2f}",
                             "removed (wait cycles)": f"{100 * got['removed']:.1f} %",
                             "decisions with a choice": f"{100 * got['choice_share']:.1f} %",
                             "ms / decision": f"{got['ms_per_decision']:.2f}"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, nargs="+",
                        help="traffic policies (train artifact folders)")
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--per-hour", default="60,70")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--aircraft", type=int, default=8)
    parser.add_argument("--seed", type=int, default=7919, help="traffic seed (held out)")
    parser.add_argument("--start-delay", type=float, default=30.0)
    parser.add_argument("--speed-dev", type=float, default=0.1)
    parser.add_argument("--shield", default="chain", choices=["chain", "stretch", "book"],
                        help="traffic.shield of the shielded ways")
    parser.add_argument("--block", default="traffic_short",
                        help="docs/results.md block to write or check")
    add_arguments(parser)
    args = parser.parse_args()
    rows = []
    for one in args.policy:
        rows += policy_rows(parser, args, Path(one).resolve())
    publish(args, args.block, rows, list(rows[0]),
            stable=("airport", "movements / h", "policy", "way"),
            note=f"{args.samples} held-out operational samples of {args.aircraft} aircraft "
                 f"per density (seed {args.seed}), noise: start delay mean "
                 f"{args.start_delay:g} s, speed ±{100 * args.speed_dev:g} %; encounters by "
                 "the exact detector (95 % half-width); delay "
                 "over the aircraft that got home.")


if __name__ == "__main__":
    main()

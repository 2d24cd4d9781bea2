"""Target times at the destination: a policy that sees them against rules that do not (issue 11).

    python benchmarks/target_time.py --policy TARGET_POLICY --blind POLICY [--per-hour 60,70]
        [--samples 32] [--aircraft 8] [--shield book] [--write-results | --check-results]

Held-out operational samples of ``--aircraft`` aircraft at each density, under the
last training stage's noise, with the targets of the target policy's
``traffic.target`` (every way meets the same targets: they are drawn per sample
and aircraft). Each departure should reach its line-up at ``scheduled +
unimpeded taxi + slack``. Ways, on the same samples, noise and targets:

- ``blind``: a traffic policy trained without targets (``--blind``), which cannot
  see them;
- ``blind + gate rule``: the same, held at its gate while it has spare time (the
  A-CDM way: off-block at target minus unimpeded taxi time), then flown by it;
- ``target policy``: the policy trained with the target term, which sees its
  spare time.

All fly through the shield ``--shield`` (the policies were trained with it).
Figures: share of the targets met within the tolerance, early and late beyond
it, mean and 95th percentile of ``|arrival - target|``, the taxi time beyond the
unimpeded one from pushback (the engines-on time a gate hold saves), encounters
per 100 movements by the exact detector, and the share of aircraft home.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch
from results import add_arguments, mirror_graph, publish

from pipeline.artifacts import ArtifactStore
from pipeline.config import SimulateConfig
from pipeline.rl.policy import load_policy
from pipeline.router import RouteTable
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.targets import target_figures
from pipeline.traffic.traffic_env import N_OWN, N_TARGET, Pool, World
from pipeline.traffic.traffic_train import TrafficAgent, as_agent, env_config, fly, split_obs
from pipeline.traffic.zones import ConflictZones


class Blind(torch.nn.Module):
    """A policy trained without targets, fed the observation without the target features."""

    def __init__(self, actor: torch.nn.Module):
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs[..., :-N_TARGET])


class GateRule(torch.nn.Module):
    """Hold at the gate while there is spare time to the target; else ``actor``."""

    def __init__(self, actor: torch.nn.Module, n_max: int):
        super().__init__()
        self.actor, self.n_max = actor, n_max

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.actor(obs).clone()
        _, own = split_obs(obs, self.n_max, N_OWN + N_TARGET)
        # may hold here, has a target, spare time left (the spare time is largest at the
        # gate, so the holds are made there first)
        hold = (own[..., 2] > 0.5) & (own[..., N_OWN] > 0.5) & (own[..., N_OWN + 1] > 0)
        out[..., -1] = torch.where(hold, torch.full_like(out[..., -1], 1e6), out[..., -1])
        return out


def _agent(parser: argparse.ArgumentParser, folder: Path) -> tuple[TrafficAgent, Any]:
    """The traffic agent of a policy folder, and the loaded policy."""
    policy = load_policy(ArtifactStore(folder.parents[1]), str(folder))
    agent = as_agent(policy)
    if agent is None:
        parser.error(f"{folder} is not a traffic policy (airground train configs/traffic.yaml)")
    return agent, policy


def ways(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[dict[str, str]]:
    """Every way at every density (module doc)."""
    target_folder, blind_folder = Path(args.policy).resolve(), Path(args.blind).resolve()
    (agent, policy), (blind, _) = _agent(parser, target_folder), _agent(parser, blind_folder)
    if "target" not in agent.signature["traffic"]:
        parser.error(f"{target_folder} was trained without traffic.target; train it with "
                     "--set traffic.target.enabled=true")
    if "target" in blind.signature["traffic"]:
        parser.error(f"{blind_folder} was trained with targets; give one trained without")
    graph = policy.prepare_graph(mirror_graph(args.airport).net, label=args.airport)
    cfg = env_config(agent.signature["traffic"]).model_copy(update={"shield": args.shield})
    n_max = agent.slots_for(graph)
    flyers = (("blind", Blind(blind.actor)),
              ("blind + gate rule", GateRule(Blind(blind.actor), n_max)),
              ("target policy", agent.actor))
    rows = []
    for per_hour in (float(x) for x in args.per_hour.split(",")):
        sim = SimulateConfig(pairs="operational", horizon_s=args.aircraft * 3600.0 / per_hour)
        zones = ConflictZones.build(graph, sim.separation_m)
        traffic = draw_traffic(RouteTable(graph), args.aircraft, args.samples, sim,
                               seed=args.seed)
        world = World.build(args.airport, graph, zones, traffic.destination.ravel(),
                            traffic.refs, sim, n_max,
                            float(agent.signature["observation"].get("power", 1.0)))
        pool = Pool.of(traffic, graph.net.n_segments, args.start_delay, args.speed_dev, 1,
                       target=cfg.target)
        samples = np.arange(args.samples)
        for name, actor in flyers:
            trajs, env, _ = fly(actor, world, pool, cfg, samples)
            target = env.target.numpy()
            unimpeded = target - traffic.scheduled_s - pool.slack_s.numpy()
            arrived = np.where(env.terminated.numpy(), env.arrived_at.numpy(), np.nan)
            got = target_figures(arrived, target, cfg.target.tolerance_s)
            extra, enc = [], 0
            for e, t in enumerate(trajs):
                enc += len(detect_encounters(zones, t))
                taxi = t.arrival_s - t.start_s          # from pushback (after the gate hold)
                has = np.isfinite(target[e]) & np.isfinite(t.arrival_s)
                extra += list((taxi - unimpeded[e])[has])
            per_100 = 100.0 * enc / (args.samples * args.aircraft)
            print(f"{args.airport} {per_hour:g}/h {name:18s} within "
                  f"{100 * got['within_share']:5.1f} %, early {100 * got['early_share']:5.1f} %,"
                  f" late {100 * got['late_share']:5.1f} %, |dev| {got['abs_dev_mean_s']:6.1f} s"
                  f", extra taxi {np.mean(extra):6.1f} s, {per_100:.2f} enc/100", flush=True)
            rows.append({"airport": args.airport, "movements / h": f"{per_hour:g}",
                         "way": name, "targets": f"{got['targets']:.0f}",
                         "within tolerance": f"{100 * got['within_share']:.1f} %",
                         "early": f"{100 * got['early_share']:.1f} %",
                         "late": f"{100 * got['late_share']:.1f} %",
                         "mean abs dev s": f"{got['abs_dev_mean_s']:.1f}",
                         "p95 abs dev s": f"{got['abs_dev_p95_s']:.1f}",
                         "extra taxi s": f"{np.mean(extra):.1f}",
                         "encounters / 100": f"{per_100:.2f}",
                         "home": f"{100 * float(env.terminated.float().mean()):.1f} %"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True,
                        help="a traffic policy trained with traffic.target (artifact folder)")
    parser.add_argument("--blind", required=True,
                        help="a traffic policy trained without targets (artifact folder)")
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--per-hour", default="60,70")
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--aircraft", type=int, default=8)
    parser.add_argument("--seed", type=int, default=7919, help="traffic seed (held out)")
    parser.add_argument("--start-delay", type=float, default=30.0)
    parser.add_argument("--speed-dev", type=float, default=0.1)
    parser.add_argument("--shield", default="book", choices=["off", "chain", "stretch", "book"])
    parser.add_argument("--block", default="traffic_target")
    add_arguments(parser)
    args = parser.parse_args()
    rows = ways(parser, args)
    publish(args, args.block, rows, list(rows[0]),
            stable=("airport", "movements / h", "way"),
            note=f"{args.samples} held-out operational samples of {args.aircraft} aircraft "
                 f"per density (seed {args.seed}), noise: start delay mean "
                 f"{args.start_delay:g} s, speed ±{100 * args.speed_dev:g} %; shield "
                 f"{args.shield}; targets: departures, scheduled + unimpeded taxi + slack; "
                 "extra taxi: from pushback to the line-up, beyond the unimpeded taxi; "
                 "encounters by the exact detector.")


if __name__ == "__main__":
    main()

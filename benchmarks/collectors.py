"""Frames per second of TorchRL's multi-process collector against the single collector
``train`` uses, on the training env of configs/ppo.yaml (issue 15, item 5).

    python benchmarks/collectors.py [--mirror ../shared/osm] [--airport LFPO]
                                    [--batches 6] [--workers 2] [--threads 1]

In one process, the same tables (configs/ppo.yaml at ``--airport``: 1,024
aircraft, 16,384 frames per batch) and the same untrained actor:

- ``single``: :func:`pipeline.rl.train.make_collector` (``Collector``, the env in
  this process), torch threads ``--threads``;
- ``multi-sync``: ``MultiSyncCollector`` with ``--workers`` processes, each
  stepping its own env of ``num_aircraft / workers`` aircraft built from the same
  tables, ``frames_per_batch`` split between them (the batch PPO sees is the same
  size); the workers start before the clock starts.

Frames/s is over ``--batches`` batches after one warm-up batch (collection only:
no PPO update, which stays in the driver either way). The ratio is multi / single.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from results import machine
from torchrl.collectors import MultiSyncCollector

from pipeline.annotate_segments import graph_from_osm
from pipeline.config import load_config
from pipeline.rl.train import env_graph, frames_per_batch, make_collector, make_env, make_models
from pipeline.rl.train import make_tables as build

REPO = Path(__file__).resolve().parents[1]


def frames_per_s(collector: object, batches: int) -> float:
    """Frames collected per second over ``batches`` batches after one warm-up batch."""
    it = iter(collector)
    next(it)
    tic, frames = time.perf_counter(), 0
    for _ in range(batches):
        frames += next(it).numel()
    return frames / (time.perf_counter() - tic)


class EnvFactory:
    """A picklable ``() -> TaxiEnv`` for the worker processes."""

    def __init__(self, tables: object, cfg: object):
        self.tables, self.cfg = tables, cfg

    def __call__(self) -> object:
        return make_env(self.tables, self.cfg, self.cfg.curriculum.alpha_start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--airport", default="LFPO")
    parser.add_argument("--batches", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_config(REPO / "configs" / "ppo.yaml")
    net = graph_from_osm(args.mirror / f"{args.airport}.osm")
    tables = build([(args.airport, env_graph(net, args.airport, cfg))], cfg)
    fpb = frames_per_batch(cfg)
    total = fpb * (args.batches + 2)
    print(f"machine: {machine()}; {args.airport}, {cfg.env.num_aircraft} aircraft, "
          f"{fpb:,} frames per batch, torch threads {args.threads}")
    actor = make_models(cfg)[2]
    single = make_collector(make_env(tables, cfg, cfg.curriculum.alpha_start), actor, cfg, total)
    single_fps = frames_per_s(single, args.batches)
    single.shutdown()
    print(f"single collector      : {single_fps:10,.0f} frames/s")
    split = cfg.model_copy(update={"env": cfg.env.model_copy(
        update={"num_aircraft": cfg.env.num_aircraft // args.workers})})
    multi = MultiSyncCollector([EnvFactory(tables, split)] * args.workers, actor,
                               frames_per_batch=fpb, total_frames=total,
                               auto_register_policy_transforms=False)
    multi_fps = frames_per_s(multi, args.batches)
    multi.shutdown()
    print(f"multi-sync, {args.workers} workers: {multi_fps:10,.0f} frames/s")
    print(f"ratio multi / single: {multi_fps / single_fps:.2f} x")


if __name__ == "__main__":
    main()

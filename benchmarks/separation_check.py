"""Pairs of aircraft under 60 m in simulate's plans, by the brute-force sampled checker.

    PYTHONPATH=. python benchmarks/separation_check.py LFPO [--aircraft 50] [--seeds 20]
        [--dt 0.1] [--mirror ../shared/osm] [--set simulate.pairs=operational ...]

For each seed in ``0 .. seeds-1``: ``simulate --policy router --aircraft N --seed S``
(the library call, into a temporary artifact store built from the OSM mirror),
then :func:`tests.pipeline.traffic.sampled_separation.sampled_encounters` on its
``trajectories.parquet`` alone (positions every ``dt`` seconds along the
polylines). Prints, per method (``shared``: every aircraft on its optimal route,
no conflict management; the planner ``simulate.planner``, FCFS by default), the mean
per traffic sample of encounters, distinct unordered pairs, pairs under 30 m and
under 10 m, the samples with at least one pair, the smallest distance, and the
closest encounters of the first seed.

With ``--planners``, the same density through the zone planners instead (one
sample per seed, drawn by ``draw_traffic`` with that seed): per planner, the
encounters the checker finds under 60 m, the closest approach of any two
aircraft in the plans, and samples without a plan (PBS past its time limit).
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import Config, load_config
from pipeline.fetch_osm import run_fetch_osm
from pipeline.traffic.simulate import run_simulate
from tests.pipeline.traffic.sampled_separation import (
    Lines,
    close_samples,
    pair_summary,
    sampled_encounters,
    sampled_positions,
)

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("airport")
    parser.add_argument("--aircraft", type=int, default=50)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--dt", type=float, default=0.1)
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--set", action="append", default=[], dest="sets")
    parser.add_argument("--planners", action="store_true",
                        help="check the zone planners' plans instead of simulate's")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    cfg = load_config(overrides=args.sets)
    with tempfile.TemporaryDirectory() as tmp:
        store = ArtifactStore(tmp)
        run_fetch_osm(store, cfg, args.airport, mirror=args.mirror, environ={})
        run_build_graph(store, cfg, args.airport)
        run_annotate_segments(store, cfg, "latest")
        if args.planners:
            check_planners(store, cfg, args)
        else:
            check_simulate(store, cfg, args)


def check_simulate(store: ArtifactStore, cfg: Config, args: argparse.Namespace) -> None:
    """``simulate --policy router`` per seed; its shared and planned legs checked."""
    segments = store.resolve("annotate-segments", "latest").read_table("segments.parquet")
    methods = ("shared", cfg.simulate.planner)
    rows, first = [], None
    for seed in range(args.seeds):
        art = run_simulate(store, cfg, "router", n_aircraft=args.aircraft, seed=seed).artifact
        found = sampled_encounters(art.read_table("trajectories.parquet"), segments, dt=args.dt)
        first = found if first is None else first
        for method in methods:
            mine = found[found["method"] == method]
            rows.append({"method": method, "seed": seed, **pair_summary(mine),
                         "min_m": mine["min_distance_m"].min() if len(mine) else np.nan})
    table = pd.DataFrame(rows)
    print(f"{_title(cfg, args)}; means per traffic sample:")
    print(f"{'method':12} {'encounters':>10} {'pairs':>6} {'<30m':>6} {'<10m':>6} "
          f"{'with pairs':>10} {'min_m':>6}")
    for method in methods:
        t = table[table["method"] == method]
        print(f"{method:12} {t['encounters'].mean():10.2f} {t['pairs'].mean():6.2f} "
              f"{t['pairs_under_30_m'].mean():6.2f} {t['pairs_under_10_m'].mean():6.2f} "
              f"{(t['pairs'] > 0).sum():>4d} of {len(t):<3d} {t['min_m'].min():6.2f}")
    closest = first[first["method"] == methods[1]].nsmallest(5, "min_distance_m")
    print(f"closest {methods[1]} encounters, seed 0:")
    print(closest[["a", "b", "start_s", "end_s", "min_distance_m", "t_min_s", "segment_a",
                   "segment_b", "moving_a", "moving_b", "lon", "lat"]].to_string(index=False))


def check_planners(store: ArtifactStore, cfg: Config, args: argparse.Namespace) -> None:
    """The zone planners on one drawn sample per seed, their plans checked."""
    from pipeline.cost_model import StateGraph
    from pipeline.network import load_network
    from pipeline.router import RouteTable
    from pipeline.traffic.experiment import draw_traffic
    from pipeline.traffic.plan_fcfs import plan_fcfs
    from pipeline.traffic.plan_pbs import plan_pbs
    from pipeline.traffic.plan_priority import plan_best_of_k
    from pipeline.traffic.plan_sipp import plan_sipp
    from pipeline.traffic.zone_search import TimeModel
    from pipeline.traffic.zones import ConflictZones

    graph = StateGraph.build(load_network(store)[0], cfg.route)
    routes, model = RouteTable(graph), TimeModel(graph, cfg.simulate)
    zones = ConflictZones.build(graph, cfg.simulate.separation_m, piece_m=cfg.zones.piece_m,
                                strip_half_width_m=cfg.zones.strip_half_width_m)
    planners = {"fcfs": plan_fcfs, "sipp": plan_sipp,
                "best_of_k": lambda *a, **k: plan_best_of_k(*a, **k)[0], "pbs": plan_pbs}
    lines = Lines.from_segments(graph.net.segments)
    rows = []
    for seed in range(args.seeds):
        traffic = draw_traffic(routes, args.aircraft, 1, cfg.simulate, seed=seed)
        plan_args = (zones, model, traffic.origin[0], traffic.destination[0],
                     traffic.scheduled_s[0])
        for name, planner in planners.items():
            plan = planner(*plan_args, cfg=cfg.zones, ops=traffic.ops(zones, 0, cfg.simulate))
            if plan is None:
                rows.append({"planner": name, "seed": seed, "planned": False})
                continue
            positions = sampled_positions(plan.traj.legs_frame(graph), lines, args.dt)
            near = close_samples(positions, 200.0)  # the closest approach, under 60 m or not
            rows.append({"planner": name, "seed": seed, "planned": True,
                         "encounters": len(sampled_encounters(plan.traj.legs_frame(graph),
                                                              graph.net.segments, dt=args.dt)),
                         "closest_m": near["distance_m"].min() if len(near) else np.nan,
                         "delay_s": plan.total_delay_s})
    table = pd.DataFrame(rows)
    print(f"{_title(cfg, args)}; zone planners, one sample per seed:")
    print(f"{'planner':10} {'planned':>9} {'encounters':>10} {'closest_m':>9} {'delay_s':>8}")
    for name in planners:
        t = table[table["planner"] == name]
        done = t[t["planned"]]
        print(f"{name:10} {len(done):>4d} of {len(t):<2d} {done['encounters'].sum():10.0f} "
              f"{done['closest_m'].min():9.2f} {done['delay_s'].mean():8.1f}")


def _title(cfg: Config, args: argparse.Namespace) -> str:
    per_hour = args.aircraft * 3600.0 / cfg.simulate.horizon_s if cfg.simulate.horizon_s else 0
    return (f"{args.airport} {args.aircraft} aircraft in {cfg.simulate.horizon_s:.0f} s "
            f"({per_hour:.0f}/h, {cfg.simulate.pairs} pairs), seeds 0-{args.seeds - 1}, "
            f"dt {args.dt} s, separation 60 m")


if __name__ == "__main__":
    main()

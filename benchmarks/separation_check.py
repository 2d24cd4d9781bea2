"""Pairs of aircraft under 60 m in simulate's plans, by the brute-force sampled checker.

    PYTHONPATH=. python benchmarks/separation_check.py LFPO [--aircraft 50] [--seeds 20]
        [--dt 0.1] [--mirror ../shared/osm] [--set simulate.pairs=operational ...]

For each seed in ``0 .. seeds-1``: ``simulate --policy router --aircraft N --seed S``
(the library call, into a temporary artifact store built from the OSM mirror),
then :func:`tests.pipeline.traffic.sampled_separation.sampled_encounters` on its
``trajectories.parquet`` alone (positions every ``dt`` seconds along the
polylines). Prints, per method (``shared``: every aircraft on its optimal route,
no conflict management; ``reservation``: the "conflict-free" baseline), the mean
per traffic sample of encounters, distinct unordered pairs, pairs under 30 m and
under 10 m, the samples with at least one pair, the smallest distance, and the
closest encounters of the first seed.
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
from pipeline.config import load_config
from pipeline.fetch_osm import fetch_osm
from pipeline.traffic.simulate import run_simulate
from tests.pipeline.traffic.sampled_separation import pair_summary, sampled_encounters

REPO = Path(__file__).resolve().parents[1]
METHODS = ("shared", "reservation")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("airport")
    parser.add_argument("--aircraft", type=int, default=50)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--dt", type=float, default=0.1)
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--set", action="append", default=[], dest="sets")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    cfg = load_config(overrides=args.sets)
    rows, first = [], None
    with tempfile.TemporaryDirectory() as tmp:
        store = ArtifactStore(tmp)
        fetch_osm(args.airport, store, cfg.fetch_osm, mirror=args.mirror, environ={})
        run_build_graph(store, args.airport, cfg.build_graph)
        run_annotate_segments(store, "latest", cfg.annotate_segments)
        segments = store.resolve("annotate-segments", "latest").read_table("segments.parquet")
        for seed in range(args.seeds):
            art = run_simulate(store, cfg, "router", n_aircraft=args.aircraft, seed=seed).artifact
            found = sampled_encounters(art.read_table("trajectories.parquet"), segments,
                                       dt=args.dt)
            first = found if first is None else first
            for method in METHODS:
                mine = found[found["method"] == method]
                rows.append({"method": method, "seed": seed, **pair_summary(mine),
                             "min_m": mine["min_distance_m"].min() if len(mine) else np.nan})
    table = pd.DataFrame(rows)
    print(f"{args.airport} {args.aircraft} aircraft per hour, seeds 0-{args.seeds - 1}, "
          f"dt {args.dt} s, separation 60 m; means per traffic sample:")
    print(f"{'method':12} {'encounters':>10} {'pairs':>6} {'<30m':>6} {'<10m':>6} "
          f"{'with pairs':>10} {'min_m':>6}")
    for method in METHODS:
        t = table[table["method"] == method]
        print(f"{method:12} {t['encounters'].mean():10.2f} {t['pairs'].mean():6.2f} "
              f"{t['pairs_under_30_m'].mean():6.2f} {t['pairs_under_10_m'].mean():6.2f} "
              f"{(t['pairs'] > 0).sum():>4d} of {len(t):<3d} {t['min_m'].min():6.2f}")
    closest = first[first["method"] == "reservation"].nsmallest(5, "min_distance_m")
    print("closest reservation encounters, seed 0:")
    print(closest[["a", "b", "start_s", "end_s", "min_distance_m", "t_min_s", "segment_a",
                   "segment_b", "moving_a", "moving_b", "lon", "lat"]].to_string(index=False))


if __name__ == "__main__":
    main()

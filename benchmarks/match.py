"""Map matching on synthetic tracks with known routes: recovery, taxi-time error, speed.

For each airport: build its graph in memory from the OSM mirror
(``results.mirror_graph``), generate
``--flights`` synthetic flights (:mod:`pipeline.match.synthetic`: optimal routes,
holding, stationary periods at the stand, gaps, the runway roll; ``--noise``
metres per axis, one report every ``--period`` seconds), write them as a gzip CSV
in the traffic layout, read them back as a user's file would be, match them, and
compare with the truth:

- driven segments recovered: share of the true driven states found in order in
  the matched path (longest common subsequence), over all flights, and the
  share of flights recovered completely;
- taxi time: matched against simulated, relative error per flight;
- flights per second of :func:`pipeline.match.stage.match_flights`, and the
  ratio to a floor measured in the same process (one A* per flight on the same
  ends: the comparison's own routing).

Usage::

    nice python benchmarks/match.py [--airports LFPO EDDF] [--flights 200] [--write-results]
    nice python benchmarks/match.py --airports LFPO --flights 60 --sweep --sigma-from-noise
    nice python benchmarks/match.py --airports LFPO EDDF --flights 200 --columns

``--columns`` matches the same flights with all columns, without ``track``, and without
``track`` and ``groundspeed`` (what each adds).
``--write-results`` replaces the ``match`` (or ``match_sweep``, ``match_columns``) block of
docs/results.md;
``--check-results`` compares every column but the two timing ones.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path

import numpy as np
from results import add_arguments, markdown_table, mirror_graph, publish

from pipeline.config import Config
from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError
from pipeline.match.stage import match_flights
from pipeline.match.synthetic import SyntheticConfig, generate_tracks, lcs_share
from pipeline.match.tracks import read_tracks, split_flights
from pipeline.router import astar

TIMING = ("flights_per_s", "vs_astar_floor")  # the columns --check-results leaves out


def bench(icao: str, graph: StateGraph, n: int, noise: float, period: float, seed: int,
          folder: Path, sigma: float | None = None, without: tuple[str, ...] = ()) -> dict:
    tracks, truth = generate_tracks(graph, n, seed=seed,
                                    cfg=SyntheticConfig(noise_m=noise, period_s=period))
    path = folder / f"{icao}-tracks.csv.gz"
    tracks.drop(columns=list(without)).to_csv(path, index=False)
    cfg = Config().match
    if sigma is not None:  # the noise of the data, as a user sets match.sigma_m
        cfg = cfg.model_copy(update={"sigma_m": sigma})
    flights = split_flights(read_tracks([path]), cfg.flight_gap_s, cfg.min_points)
    tables = match_flights(graph, flights, cfg)
    out = tables.flights.merge(truth, on=["icao24", "callsign"], suffixes=("", "_true"))
    assert len(out) == n, f"{len(out)} of {n} flights matched back to their truth"
    recovered = [lcs_share(t, m) for t, m in zip(out["path_states"], out["driven_states"],
                                                  strict=True)]
    true_len = out["path_states"].map(len).to_numpy()
    error = np.abs(out["taxi_time_s"] / out["taxi_time_s_true"] - 1.0)
    started = time.perf_counter()
    for row in out.itertuples():  # a matched end pair may have no legal route: timed anyway
        with contextlib.suppress(RoutingError):
            astar(graph, graph.net.node_index(row.origin_id),
                  graph.net.node_index(row.destination_id))
    floor = time.perf_counter() - started
    return {"airport": icao, "flights": n, "reports": len(tracks),
            "segments": int(true_len.sum()),
            "recovered_pct": 100.0 * float(np.dot(recovered, true_len) / true_len.sum()),
            "complete_pct": 100.0 * float(np.mean(np.asarray(recovered) == 1.0)),
            "taxi_err_mean_pct": 100.0 * float(error.mean()),
            "taxi_err_p95_pct": 100.0 * float(np.percentile(error, 95)),
            "within_2pct": 100.0 * float((error <= 0.02).mean()),
            "kind_ok_pct": 100.0 * float((out["kind"] == out["kind_true"]).mean()),
            "flights_per_s": n / tables.seconds,
            "vs_astar_floor": tables.seconds / max(floor, 1e-9)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airports", nargs="+", default=["LFPO", "EDDF"])
    parser.add_argument("--flights", type=int, default=200)
    parser.add_argument("--noise", type=float, default=10.0)
    parser.add_argument("--period", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sweep", action="store_true",
                        help="Instead: noise 5/10/15 m x one report every 1/4/10 s at the "
                             "first airport (--flights each).")
    parser.add_argument("--sigma-from-noise", action="store_true",
                        help="With --sweep: set match.sigma_m to the noise (at least 10 m).")
    parser.add_argument("--columns", action="store_true",
                        help="Instead: every airport with all columns, without track, and "
                             "without track and groundspeed.")
    add_arguments(parser)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.sweep:
            graph = mirror_graph(args.airports[0])
            rows = [{"noise_m": noise, "period_s": period,
                     **bench(args.airports[0], graph, args.flights, noise, period, args.seed,
                             Path(tmp), sigma=max(noise, 10.0) if args.sigma_from_noise
                             else None)}
                    for noise in (5.0, 10.0, 15.0) for period in (1.0, 4.0, 10.0)]
        elif args.columns:
            rows = []
            for icao in args.airports:
                graph = mirror_graph(icao)
                for without in ((), ("track",), ("track", "groundspeed")):
                    rows.append({"without": "+".join(without) or "-",
                                 **bench(icao, graph, args.flights, args.noise, args.period,
                                         args.seed, Path(tmp), without=without)})
        else:
            rows = [bench(icao, mirror_graph(icao), args.flights, args.noise,
                          args.period, args.seed, Path(tmp)) for icao in args.airports]
    keys = list(rows[0])
    cells = [{k: f"{v:.2f}" if isinstance(v, float) else str(v) for k, v in row.items()}
             for row in rows]
    note = ("" if args.sweep else f"Noise {args.noise:g} m per axis, one report every "
            f"{args.period:g} s, seed {args.seed}.")
    print(note)
    print(markdown_table(cells, keys))
    stable = [k for k in keys if k not in TIMING]
    if args.sweep:
        publish(args, "match_sweep", cells, keys, stable=stable)
    elif args.columns:
        publish(args, "match_columns", cells, keys, stable=stable, note=note)
    else:
        publish(args, "match", cells, keys, stable=stable, note=note)

if __name__ == "__main__":
    main()

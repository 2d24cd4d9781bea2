"""build-graph + annotate-segments seconds per airport, as a ratio to a bare pyosmium pass.

    python benchmarks/build_graph.py [--mirror ../shared/osm] [--repeat 5] [AIRPORT ...]
        [--write-results | --check-results]

For each extract, in the same process: the baseline is one bare pyosmium pass
over the file (``osmium.FileProcessor`` counting nodes and ways); the measured
run is the two library calls ``run_build_graph`` + ``run_annotate_segments``
(force, into a temporary artifact store: reading, repairs, contraction,
Parquet, GeoJSON and PNG included). Each figure is the best of ``--repeat``
runs, after one warm-up run that pays the imports (reported separately).
Wall seconds are printed with the CPU seconds of the process (``cpu_s``,
pyosmium's reader threads included), which stay meaningful when other jobs
load the machine; the load average is printed first. Target: EDDF end to
end under 1 s.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

import osmium
from results import add_arguments, publish

from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import load_config

REPO = Path(__file__).resolve().parents[1]
TARGET = ("EDDF", 1.0)


def bare_pass(path: Path) -> float:
    """Seconds of one pyosmium pass that only counts nodes and ways."""
    start = time.perf_counter()
    nodes = ways = 0
    for obj in osmium.FileProcessor(str(path), osmium.osm.NODE | osmium.osm.WAY):
        if obj.is_node():
            nodes += 1
        else:
            ways += 1
    return time.perf_counter() - start


def pipeline_run(store: ArtifactStore, path: Path) -> tuple[float, float, float, dict]:
    """Wall seconds of build-graph and of annotate-segments, CPU seconds of both, summary."""
    cfg = load_config()
    cpu = time.process_time()
    start = time.perf_counter()
    run_build_graph(store, cfg, path, force=True)
    middle = time.perf_counter()
    art = run_annotate_segments(store, cfg, "latest", force=True).artifact
    end = time.perf_counter()
    return middle - start, end - middle, time.process_time() - cpu, art.summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("airports", nargs="*", help="ICAO codes (default: every extract)")
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--repeat", type=int, default=5)
    add_arguments(parser)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    files = sorted(args.mirror.glob("*.osm"))
    if args.airports:
        files = [f for f in files if f.stem in {a.upper() for a in args.airports}]
    print(f"load average (1 min) {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        store = ArtifactStore(tmp)
        first = time.perf_counter()
        pipeline_run(store, files[0])
        print(f"warm-up ({files[0].stem}, imports included): {time.perf_counter() - first:.3f} s")
        print(f"{'airport':8} {'MB':>5} {'bare_s':>7} {'build_s':>8} {'annot_s':>8} "
              f"{'total_s':>8} {'ratio':>6} {'cpu_s':>6} {'nodes':>6} {'segs':>6}")
        results, rows = {}, []
        for path in files:
            bare = min(bare_pass(path) for _ in range(args.repeat))
            runs = [pipeline_run(store, path) for _ in range(args.repeat)]
            build, annotate, _, summary = min(runs, key=lambda r: r[0] + r[1])
            cpu = min(r[2] for r in runs)
            total = build + annotate
            results[path.stem] = total
            print(f"{path.stem:8} {path.stat().st_size / 1e6:5.2f} {bare:7.3f} {build:8.3f} "
                  f"{annotate:8.3f} {total:8.3f} {total / bare:6.1f} {cpu:6.3f} "
                  f"{summary['nodes']:6d} {summary['segments']:6d}")
            rows.append({"airport": path.stem, "MB": f"{path.stat().st_size / 1e6:.2f}",
                         "nodes": summary["nodes"], "segments": summary["segments"],
                         "bare pass s": f"{bare:.3f}", "build-graph s": f"{build:.3f}",
                         "annotate s": f"{annotate:.3f}", "total s": f"{total:.3f}",
                         "x bare pass": f"{total / bare:.1f}", "CPU s": f"{cpu:.3f}"})
    name, limit = TARGET
    if name in results:
        verdict = "met" if results[name] < limit else "MISSED"
        print(f"target {name} end to end < {limit:.1f} s: {results[name]:.3f} s ({verdict})")
    publish(args, "build_graph", rows, list(rows[0]) if rows else [],
            stable=("airport", "MB", "nodes", "segments"),
            note=f"Best of {args.repeat} runs after a warm-up; load average "
                 f"{os.getloadavg()[0]:.2f} at the end. Target: EDDF end to end under 1 s.")


if __name__ == "__main__":
    main()

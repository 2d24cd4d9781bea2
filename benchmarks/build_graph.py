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
load the machine, and ``x bare CPU`` compares those with the bare pass's CPU
seconds; the load average is printed first. Targets: EDDF end to end under
1 s; in-process within 4x the bare pass at LFPG and EDDF.

Whole commands (``--whole``, default EGCC): the two CLI commands, each a new
Python process (``build-graph FILE`` then ``annotate-segments``), against a
whole-process pyosmium read of the file (start-up, ``import osmium``, one pass),
best of ``--repeat``, CPU seconds of the child processes. Target: within 8x.
The children run as a user's commands do after their first run, with the project's
bytecode cached: ``PYTHONDONTWRITEBYTECODE`` (set in some shells) is dropped for them
and the cache goes to a temporary ``PYTHONPYCACHEPREFIX``, filled by one warm-up run
(installed packages come with their bytecode; compiling the project's ~30 modules on
every start would add about 0.04 s a command). What remains is printed beside the
ratio: the start-up alone (``import cli.main``; ``import numpy, pyarrow.parquet,
osmium``), best of ``--repeat`` as well.
"""

from __future__ import annotations

import argparse
import logging
import os
import resource
import subprocess
import sys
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


def bare_pass(path: Path) -> tuple[float, float]:
    """Wall and CPU seconds of one pyosmium pass that only counts nodes and ways."""
    start, cpu = time.perf_counter(), time.process_time()
    nodes = ways = 0
    for obj in osmium.FileProcessor(str(path), osmium.osm.NODE | osmium.osm.WAY):
        if obj.is_node():
            nodes += 1
        else:
            ways += 1
    return time.perf_counter() - start, time.process_time() - cpu


BARE_SCRIPT = """import sys, osmium
n = 0
for obj in osmium.FileProcessor(sys.argv[1], osmium.osm.NODE | osmium.osm.WAY):
    n += 1
"""


def child_cpu(args: list[str], env: dict[str, str]) -> float:
    """CPU seconds (user + system) of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(args, check=True, env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def whole_commands(path: Path, repeat: int) -> dict[str, float]:
    """Best CPU seconds of the two CLI commands (new processes), of a bare read process and
    of the start-up imports alone."""
    run = [sys.executable, "-c", "from cli.main import main; main()", "-q"]
    commands = {
        "bare": [sys.executable, "-c", BARE_SCRIPT, str(path)],
        "build-graph": [*run, "build-graph", str(path), "--force"],
        "annotate-segments": [*run, "annotate-segments", "--force"],
        "import cli": [sys.executable, "-c", "import cli.main"],
        "import libraries": [sys.executable, "-c", "import numpy, pyarrow.parquet, osmium"],
    }
    best = dict.fromkeys(commands, float("inf"))
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "AIRGROUND_ARTIFACTS": tmp,
               "PYTHONPYCACHEPREFIX": str(Path(tmp) / "pycache"),
               "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        for args in commands.values():  # warm-up: bytecode cache, file cache
            child_cpu(args, env)
        for _ in range(repeat):
            for key, args in commands.items():
                best[key] = min(best[key], child_cpu(args, env))
    return best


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
    parser.add_argument("--whole", default="EGCC",
                        help="Airport of the whole-command measurement ('' to skip).")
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
              f"{'total_s':>8} {'ratio':>6} {'cpu_s':>6} {'bare_cpu':>8} {'x_cpu':>6} "
              f"{'nodes':>6} {'segs':>6}")
        results, rows = {}, []
        for path in files:
            passes = [bare_pass(path) for _ in range(args.repeat)]
            bare, bare_cpu = min(p[0] for p in passes), min(p[1] for p in passes)
            runs = [pipeline_run(store, path) for _ in range(args.repeat)]
            build, annotate, _, summary = min(runs, key=lambda r: r[0] + r[1])
            cpu = min(r[2] for r in runs)
            total = build + annotate
            results[path.stem] = total
            print(f"{path.stem:8} {path.stat().st_size / 1e6:5.2f} {bare:7.3f} {build:8.3f} "
                  f"{annotate:8.3f} {total:8.3f} {total / bare:6.1f} {cpu:6.3f} "
                  f"{bare_cpu:8.3f} {cpu / bare_cpu:6.1f} "
                  f"{summary['nodes']:6d} {summary['segments']:6d}")
            rows.append({"airport": path.stem, "MB": f"{path.stat().st_size / 1e6:.2f}",
                         "nodes": summary["nodes"], "segments": summary["segments"],
                         "bare pass s": f"{bare:.3f}", "build-graph s": f"{build:.3f}",
                         "annotate s": f"{annotate:.3f}", "total s": f"{total:.3f}",
                         "x bare pass": f"{total / bare:.1f}", "CPU s": f"{cpu:.3f}",
                         "bare CPU s": f"{bare_cpu:.3f}", "x bare CPU": f"{cpu / bare_cpu:.1f}"})
    name, limit = TARGET
    if name in results:
        verdict = "met" if results[name] < limit else "MISSED"
        print(f"target {name} end to end < {limit:.1f} s: {results[name]:.3f} s ({verdict})")
    note = ""
    whole_path = args.mirror / f"{args.whole}.osm"
    if args.whole and whole_path.exists():
        best = whole_commands(whole_path, args.repeat)
        both = best["build-graph"] + best["annotate-segments"]
        print(f"whole commands at {args.whole}: build-graph {best['build-graph']:.3f} + "
              f"annotate-segments {best['annotate-segments']:.3f} = {both:.3f} CPU-s; "
              f"whole-process pyosmium read {best['bare']:.3f} CPU-s; ratio "
              f"{both / best['bare']:.1f} (target <= 8)")
        print(f"start-up alone: import cli.main {best['import cli']:.3f}, import numpy, "
              f"pyarrow.parquet, osmium {best['import libraries']:.3f} CPU-s")
        note = (f" Whole commands at {args.whole} (new processes, bytecode cached, CPU s, "
                f"best of {args.repeat}): build-graph {best['build-graph']:.2f} + "
                f"annotate-segments {best['annotate-segments']:.2f} = {both:.2f}, a "
                f"whole-process pyosmium read {best['bare']:.2f}: {both / best['bare']:.1f}x "
                f"(target 8x); of each command, start-up alone: `import cli.main` "
                f"{best['import cli']:.2f}, `import numpy, pyarrow.parquet, osmium` "
                f"{best['import libraries']:.2f}.")
    publish(args, "build_graph", rows, list(rows[0]) if rows else [],
            stable=("airport", "MB", "nodes", "segments"),
            note=f"Best of {args.repeat} runs after a warm-up; load average "
                 f"{os.getloadavg()[0]:.2f} at the end. Targets: EDDF end to end under 1 s; "
                 "in-process within 4x the bare pass (CPU) at LFPG and EDDF." + note)


if __name__ == "__main__":
    main()

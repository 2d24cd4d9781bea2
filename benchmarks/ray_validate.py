"""Validate over the shared airports on the local engine and on Ray, as a ratio; a paper
estimate for 1,000 airports from the measured per-airport time and memory.

    python benchmarks/ray_validate.py [--mirror ../shared/osm] [--scenarios 400]
                                      [--num-cpus N] [--address auto|ray://HOST:10001]
                                      [AIRPORT ...]    (default: every airport of the mirror)

In one process, each engine in its own fresh artifact store (so both do all the
work: fetch from the mirror, build, annotate, validate, write), with the same
hand-set "oracle" policy (benchmarks/validate.py):

1. ``local``: :func:`pipeline.validate.run_validate` with ``execution.engine=local``;
   the seconds between airports (its progress callback) give the per-airport time,
   and the process's peak RSS before and after gives its memory growth;
2. ``ray``: the same call with ``execution.engine=ray`` on a Ray started here
   (``--num-cpus``, default all cores) or the cluster at ``--address``; ``ray_init_s``
   is measured apart; each worker's peak RSS is read after the run.

Ratio = local wall / Ray wall (the Ray wall without starting Ray; with it beside).
The tables of both runs are checked equal (same artifact id, same scenarios.parquet).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from results import machine
from validate import oracle_policy

from pipeline.artifacts import ArtifactStore, sha256_file
from pipeline.config import Config, ExecutionConfig, load_config
from pipeline.execution import connect, map_tasks

REPO = Path(__file__).resolve().parents[1]


def peak_rss_mib(_context: object = None, _item: object = None) -> float:
    """Peak resident memory of this process (MiB); a Ray task reads its worker's."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run(engine: str, root: Path, airports: list[str], mirror: Path, cfg: Config
        ) -> tuple[float, list[tuple[float, float]], object]:
    """One validation of every airport in a fresh store.

    Returns the wall seconds, ``(seconds, peak RSS MiB of this process)`` after each
    airport, and the result.
    """
    from pipeline.validate import run_validate

    store = ArtifactStore(root / engine)
    policy = oracle_policy(root / f"{engine}-policy")
    cfg = cfg.model_copy(update={"execution": cfg.execution.model_copy(update={"engine": engine})})
    stamps: list[tuple[float, float]] = []
    tic = time.perf_counter()
    result = run_validate(store, cfg, str(policy.artifact.path), [], targets=airports,
                          mirror=mirror, progress=lambda *a, **k: stamps.append(
                              (time.perf_counter(), peak_rss_mib())))
    wall = time.perf_counter() - tic
    times = [tic] + [t for t, _ in stamps]
    return wall, [(b - a, rss) for a, b, (_, rss) in zip(times, times[1:], stamps,
                                                         strict=False)], result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("airports", nargs="*")
    parser.add_argument("--mirror", type=Path, default=REPO.parent / "shared" / "osm")
    parser.add_argument("--scenarios", type=int, default=400)
    parser.add_argument("--num-cpus", type=int, default=None)
    parser.add_argument("--address", default=None)
    parser.add_argument("--estimate", type=int, default=1000, help="Airports to estimate for.")
    args = parser.parse_args()
    airports = args.airports or sorted(p.stem for p in args.mirror.glob("*.osm"))
    cfg = load_config(overrides=[f"validate.scenarios={args.scenarios}"])
    ray_cfg = ExecutionConfig(engine="ray", num_cpus=args.num_cpus, address=args.address)
    print(f"machine: {machine()}; {len(airports)} airports, {args.scenarios} scenarios each")
    with tempfile.TemporaryDirectory() as tmp:
        rss0 = peak_rss_mib()
        local_s, stamps, local = run("local", Path(tmp), airports, args.mirror, cfg)
        tic = time.perf_counter()
        ray = connect(ray_cfg)
        init_s = time.perf_counter() - tic
        cpus = int(ray.cluster_resources().get("CPU", 1))
        ray_s, _, remote = run("ray", Path(tmp), airports, args.mirror,
                               cfg.model_copy(update={"execution": ray_cfg}))
        workers = [o.value for o in map_tasks(peak_rss_mib, list(range(cpus)), ray_cfg)]
        same = (remote.artifact.id == local.artifact.id and
                sha256_file(remote.artifact.file("scenarios.parquet"))
                == sha256_file(local.artifact.file("scenarios.parquet")))
    failed = [a for a, e in zip(local.table["airport"], local.table.get("error", []),
                                strict=False) if isinstance(e, str)]
    per_airport = [s for s, _ in stamps]
    mean_s = sum(per_airport) / len(per_airport)
    # growth from the first airport on (the first one also pays the imports and the policy)
    first, last = stamps[0][1], stamps[-1][1]
    growth = (last - first) / max(len(stamps) - 1, 1)
    print(f"local engine : {local_s:8.1f} s  ({mean_s:.2f} s per airport, min "
          f"{min(per_airport):.2f}, max {max(per_airport):.2f}; peak RSS {rss0:.0f} at the "
          f"start, {first:.0f} after the first airport, {last:.0f} MiB after the last: "
          f"+{growth:.1f} MiB per airport)")
    print(f"ray engine   : {ray_s:8.1f} s on {cpus} CPUs (+ {init_s:.1f} s to start Ray); "
          f"worker peak RSS {min(workers):.0f}-{max(workers):.0f} MiB")
    print(f"ratio local / ray: {local_s / ray_s:.2f} x ({local_s / (ray_s + init_s):.2f} x "
          f"with the start); tables equal: {same}; failed airports: {failed or 'none'}")
    n = args.estimate
    efficiency = local_s / ray_s / cpus
    for c in (cpus, 16, 64, 256):
        ideal = n * mean_s / c / 60
        print(f"paper estimate, {n:,} airports on {c:>3} CPUs: {ideal:6.1f} min ideal, "
              f"{ideal / min(efficiency, 1.0):6.1f} min at the measured efficiency "
              f"{efficiency:.2f}; memory {c * max(workers) / 1024:5.1f} GiB in {c} workers "
              f"vs {(first + (n - 1) * growth) / 1024:.1f} GiB in one local process")

if __name__ == "__main__":
    main()

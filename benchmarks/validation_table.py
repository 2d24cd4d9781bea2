"""The per-airport validation table of a validate artifact, with the training run behind it.

    python benchmarks/validation_table.py [--artifacts DIR] [--validation latest|ID|PATH]
        [--block validation_ppo] [--write-results | --check-results]

Reads what ``airground validate`` (or ``make validate`` / ``make paper``)
wrote: the artifact's ``summary.parquet`` (one row per airport) and, from its
input train artifact, the training figures (env steps, training wall seconds,
held-back eval delta, frames to the eval target). Nothing is re-run, so the
figures are those of the run that made the artifact; ``--check-results``
compares every column but the training wall seconds.

    make validate && python benchmarks/validation_table.py --block validation_ppo --write-results
    make paper && python benchmarks/validation_table.py --block validation_paper --write-results
"""

from __future__ import annotations

import argparse

from results import add_arguments, publish

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.validate import load_validation

COLUMNS = ("airport", "scenarios", "delta mean %", "delta std %", "delta min %",
           "cost ratio %", "exact match %", "reached %")


def airport_rows(art: Artifact) -> list[dict[str, object]]:
    """One formatted row per airport of the validate artifact."""
    summary = art.read_table("summary.parquet").sort_values("airport")
    return [{"airport": r["airport"], "scenarios": int(r["scenarios"]),
             "delta mean %": f"{r['delta_mean']:.2f}", "delta std %": f"{r['delta_std']:.2f}",
             "delta min %": f"{r['delta_min']:.2f}", "cost ratio %": f"{r['cost_ratio_mean']:.2f}",
             "exact match %": f"{r['exact_match_rate']:.2f}",
             "reached %": f"{r['success_rate']:.2f}"} for r in summary.to_dict("records")]


def training_note(store: ArtifactStore, art: Artifact) -> str:
    """The policy and its training run, in one sentence."""
    trains = [i for i in art.manifest.get("inputs", []) if i["stage"] == "train"]
    if not trains:
        return f"Validation {art.id}; no train artifact among its inputs."
    train = store.resolve("train", trains[0]["artifact_id"])
    s = train.summary
    return (f"Validation {art.id} of policy {train.id} ({s.get('model_kind')}, trained at "
            f"{', '.join(s.get('airports', []))}): {s.get('env_steps')} env steps, "
            f"{s.get('wall_s')} s of training, held-back eval delta "
            f"{s.get('eval_delta_mean')} % (eval target first met at "
            f"{s.get('frames_to_eval_target')} frames).")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", default="artifacts")
    parser.add_argument("--validation", default="latest")
    parser.add_argument("--block", default="validation_ppo",
                        help="Block of docs/results.md (validation_ppo, validation_paper).")
    add_arguments(parser)
    args = parser.parse_args()
    store = ArtifactStore(args.artifacts)
    art = load_validation(store, args.validation)
    rows = airport_rows(art)
    note = training_note(store, art)
    print(note)
    for row in rows:
        print("  ".join(f"{row[c]}" for c in COLUMNS))
    publish(args, args.block, rows, list(COLUMNS), stable=COLUMNS, note=note)


if __name__ == "__main__":
    main()

"""``train --seeds``: one training run per seed, each its own ``train`` artifact.

Each seed is one task of :func:`pipeline.execution.map_tasks` (in this process,
or one Ray task per seed with ``execution.engine: ray``) calling
:func:`pipeline.rl.train.run_train` with ``train.seed`` set: the artifact is the
one ``airground train --set train.seed=S`` writes (same fingerprint), so a re-run
reuses every seed already trained and a seed that failed does not lose the
others. The graphs are resolved in the driver and handed to the tasks by
artifact folder (never ``latest``).

>>> parse_seeds("0-3,7")
[0, 1, 2, 3, 7]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import pandas as pd

from pipeline.artifacts import ArtifactStore
from pipeline.config import Config
from pipeline.errors import UsageError
from pipeline.execution import map_tasks
from pipeline.progress import ProgressCallback, no_progress
from pipeline.stages import ANNOTATE_SEGMENTS

SUMMARY_FIGURES = ("eval_delta_mean", "eval_success_rate", "env_steps", "wall_s")


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-9"``, ``"1,4,5"`` or both (``"0-4,9"``), in order, without repeats.

    Raises
    ------
    UsageError
        Not a list of non-negative integers and ranges.
    """
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",")):
            lo, dash, hi = part.partition("-")
            first, last = int(lo), int(hi) if dash else int(lo)
            if first < 0 or last < first:
                raise ValueError(part)
            seeds += range(first, last + 1)
    except ValueError:
        raise UsageError(f"--seeds {text!r}: expected seeds like 0-9, 1,4,5 or 0-4,9 "
                         "(non-negative, ranges low-high).") from None
    return list(dict.fromkeys(seeds))


@dataclass(frozen=True)
class _Sweep:
    root: str
    config: Config
    graphs: list[str]
    force: bool


def train_one(sweep: _Sweep, seed: int) -> tuple[str, bool, dict]:
    """One seed's training (the task): ``(artifact folder, reused, summary)``."""
    from pipeline.rl.train import run_train

    config = sweep.config.model_copy(
        update={"train": sweep.config.train.model_copy(update={"seed": seed})})
    result = run_train(ArtifactStore(sweep.root), config, graph_ref=sweep.graphs,
                       force=sweep.force)
    return str(result.artifact.path), result.reused, result.summary


def run_train_seeds(store: ArtifactStore, config: Config, seeds: Sequence[int], *,
                    graph_ref: str | None = None, force: bool = False,
                    progress: ProgressCallback = no_progress) -> pd.DataFrame:
    """Train every seed (see the module doc) and return one row per seed.

    Columns: ``seed, artifact, reused, error`` and the summary figures
    (``eval_delta_mean, eval_success_rate, env_steps, wall_s``).

    Raises
    ------
    ArtifactError
        A graph to train on is missing or stale (checked before any task starts).
    """
    graphs = resolve_graphs(store, config, graph_ref)
    sweep = _Sweep(str(store.root), config, graphs, force)
    outcomes = map_tasks(train_one, list(seeds), config.execution, context=sweep,
                         on_done=lambda k, n: progress("train seeds", k, n))
    rows = []
    for seed, outcome in zip(seeds, outcomes, strict=True):
        path, reused, summary = outcome.get() if outcome.ok else ("", False, {})
        rows.append({"seed": seed, "artifact": path, "reused": reused,
                     "error": outcome.error or "",
                     **{k: summary.get(k) for k in SUMMARY_FIGURES}})
    return pd.DataFrame(rows)


def resolve_graphs(store: ArtifactStore, config: Config, graph_ref: str | None) -> list[str]:
    """Folders of the graphs to train on: ``graph_ref``, else the latest of each airport."""
    refs: list[tuple[str, str | None]] = [("latest", code.upper())
                                          for code in config.env.airports]
    if graph_ref is not None and graph_ref != "latest":
        refs = [(graph_ref, None)]
    return [str(store.require_fresh(store.resolve(ANNOTATE_SEGMENTS, ref, label=label)).path)
            for ref, label in refs]


__all__ = ["parse_seeds", "resolve_graphs", "run_train_seeds", "train_one"]

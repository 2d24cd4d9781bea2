"""Tiny training configs for the CLI tests (a helper module, not a test module)."""

from __future__ import annotations

FAST = ["env.airports=[GRID]", "env.num_aircraft=64", "collector.frames_per_batch=512",
        "collector.total_frames=4096", "model.kind=candidate_scorer", "env.masked=true",
        "optim.lr_actor=0.003", "optim.lr_critic=0.003", "curriculum.kind=linear",
        "curriculum.decay_frames=2048", "train.eval_interval_frames=1024",
        "train.eval_pairs=50", "loss.mini_batch_size=256", "train.seed=1"]


def _sets(values: list[str]) -> list[str]:
    return [arg for v in values for arg in ("--set", v)]

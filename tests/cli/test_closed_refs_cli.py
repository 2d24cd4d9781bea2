"""``route.closed`` reaches every routing built from the config: simulate and validate.

On the street grid (tests/pipeline/traffic/layouts.py, segment ``k`` has ref ``T<k>``) the
refs the unconstrained run drives most are closed; no route of the constrained run, the
optimal ones and the agent's alike, drives them, and the runs still route everything.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pandas as pd

from pipeline.artifacts import ArtifactStore
from tests.policies import grid_root, hand_policy

SIM = ["-q", "simulate", "--policy", "router", "--aircraft", "8", "--seed", "2", "--json",
       "--set", "simulate.pairs=random"]  # the graph has no runway


def _busiest(segments: pd.Series, n: int = 3) -> list[int]:
    return [k for k, _ in Counter(int(k) for k in segments).most_common(n)]


def test_simulate_avoids_closed_refs(tmp_path: Path, invoke) -> None:
    root = grid_root(tmp_path)
    free = json.loads(invoke(root, *SIM).stdout)
    used = pd.read_parquet(Path(free["artifact"]) / "trajectories.parquet")["segment_id"]
    closed = _busiest(used)
    refs = "[" + ",".join(f"T{k}" for k in closed) + "]"
    out = json.loads(invoke(root, *SIM, "--set", f"route.closed={refs}").stdout)
    assert out["artifact"] != free["artifact"]
    legs = pd.read_parquet(Path(out["artifact"]) / "trajectories.parquet")
    assert not legs["segment_id"].isin(closed).any()
    assert all(a["reached"] for a in out["aircraft"])


def test_validate_avoids_closed_refs(tmp_path: Path, invoke) -> None:
    root = grid_root(tmp_path)
    policy = str(hand_policy(ArtifactStore(root), "oracle").path)
    args = ["-q", "validate", "--policy", policy, "--set", "validate.scenarios=40", "--json"]
    free = json.loads(invoke(root, *args).stdout)
    frame = pd.read_parquet(Path(free["artifact"]) / "scenarios.parquet")
    closed = _busiest(frame["optimal_segment_ids"].explode().dropna())
    refs = "[" + ",".join(f"T{k}" for k in closed) + "]"
    out = json.loads(invoke(root, *args, "--set", f"route.closed={refs}").stdout)
    frame = pd.read_parquet(Path(out["artifact"]) / "scenarios.parquet")
    for column in ("optimal_segment_ids", "agent_segment_ids"):
        assert not frame[column].explode().dropna().astype(int).isin(closed).any()
    assert frame["reached"].all() and len(frame) == 40

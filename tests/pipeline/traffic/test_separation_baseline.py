"""``simulate`` at LFPO 50/h, checked in metres by the brute-force sampled checker.

The checker (:mod:`tests.pipeline.traffic.sampled_separation`) reads only the
artifact's ``trajectories.parquet`` and the graph's polylines. Issue 10 asks
for plans with no pair of aircraft under 60 m: the planner's (``fcfs``, the
zone-reservation baseline that replaced the node holds, which had 6.35 pairs
under 60 m per sample here) must have none, the unplanned shared routes some.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.traffic.simulate import run_simulate
from tests.pipeline.traffic.sampled_separation import (
    Lines,
    pair_summary,
    sampled_encounters,
    sampled_positions,
)

pytestmark = pytest.mark.airports

SEED, AIRCRAFT = 1, 50  # LFPO 50/h: simulate.horizon_s is 3600 s


def simulate(store: ArtifactStore) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """``simulate --policy router --aircraft 50 --seed 1``: legs, segments and nodes."""
    art = run_simulate(store, load_config(), "router", n_aircraft=AIRCRAFT, seed=SEED).artifact
    graph = store.resolve("annotate-segments", "latest")
    return (art.read_table("trajectories.parquet"), graph.read_table("segments.parquet"),
            graph.read_table("nodes.parquet"))


def test_checker_reads_a_real_artifact(lfpo_store: ArtifactStore):
    legs, segments, nodes = simulate(lfpo_store)
    lines = Lines.from_segments(segments)
    # each leg starts at its from_node and ends at its to_node (geometry runs u -> v)
    node_xy = pd.DataFrame(lines.projection.xy(nodes["lon"], nodes["lat"]), columns=["x", "y"],
                           index=nodes["node_id"])
    rows = lines.rows(legs["segment_id"].to_numpy())
    forward = legs["forward"].to_numpy(float)
    for end, node in ((1.0 - forward, "from_node"), (forward, "to_node")):
        gap = lines.point(rows, end) - node_xy.loc[legs[node]].to_numpy()
        assert np.hypot(*gap.T).max() < 0.01
    # sampled every 0.1 s: present exactly from the first entry to the last exit, and never
    # faster than the leg's speed between ticks (waits sit at the node, no jumps)
    dt = 0.1
    positions = sampled_positions(legs[legs["method"] == "fcfs"], lines, dt)
    spans = legs[legs["method"] == "fcfs"].groupby("aircraft").agg(
        t0=("t_enter_s", "min"), t1=("t_exit_s", "max"), v=("speed_kt", "max"))
    ticks = positions.groupby("aircraft")["tick"].agg(["min", "max", "size"])
    assert ticks["size"].tolist() == (ticks["max"] - ticks["min"] + 1).tolist()
    assert (ticks["min"] * dt >= spans["t0"] - 1e-9).all()
    assert ((ticks["min"] - 1) * dt < spans["t0"]).all()
    assert (ticks["max"] * dt <= spans["t1"] + 1e-9).all()
    assert ((ticks["max"] + 1) * dt > spans["t1"]).all()
    step = np.hypot(positions.groupby("aircraft")["x"].diff(),
                    positions.groupby("aircraft")["y"].diff()).dropna()
    fastest = positions.loc[step.index, "aircraft"].map(spans["v"]) * 0.514444 * dt
    assert (step <= fastest * 1.01 + 1e-6).all()


def test_planned_plans_keep_60_m_at_lfpo_50_per_hour(lfpo_store: ArtifactStore,
                                                    record_property):
    legs, segments, _ = simulate(lfpo_store)
    found = sampled_encounters(legs[legs["method"] == "fcfs"], segments)
    summary = pair_summary(found)
    for key, value in summary.items():
        record_property(key, value)
    assert summary["encounters"] == 0, found.sort_values("min_distance_m").head(10).to_string()
    unplanned = pair_summary(sampled_encounters(legs[legs["method"] == "shared"], segments))
    assert unplanned["encounters"] > 0  # the same checker does find losses of separation

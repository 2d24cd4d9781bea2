"""Hand-set policies and hand-made graph artifacts shared by the validate, report,
simulate and train-multi tests.

The policies are real ``train`` artifacts written through the RL API whose
candidate-scorer weights are set by hand: ``oracle`` scores the optimal slot
highest, ``worst`` the worst viable slot, ``stuck`` an invalid slot; ``paper``
is an untrained paper MLP (seed 0). Their routes can be checked by hand.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import torch

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.config import ModelConfig, RouteConfig, section_dict
from pipeline.rl.models import make_networks
from pipeline.rl.policy import (
    CURVES_FILE,
    POLICY_FILE,
    SIGNATURE_FILE,
    make_signature,
    policy_bytes,
)
from pipeline.stages import ANNOTATE_SEGMENTS
from tests.graphs import make_frames

# A straight line A-B-C (north) with a detour B-D-C, and a spur C-E further north.
#        E (0, 300)
#        C (0, 200)
#       /|
#      D | (30, 150)
#       \|
#        B (0, 100)
#        A (0, 0)
A, B, C, D, E = 1, 2, 3, 4, 5
DETOUR_NODES = {A: (0, 0), B: (0, 100), C: (0, 200), D: (30, 150), E: (0, 300)}
DETOUR_SEGMENTS = [(A, B), (B, C), (B, D), (D, C), (C, E)]
HAND_WEIGHTS = {  # first layer of the one-hidden-unit scorer on (obs, valid, gap to best)
    "oracle": [0.0, 1.0, 10.0],   # valid and no gap: the optimal slot (1.0); invalid: 0
    "worst": [0.0, 10.0, -1.0],   # valid, the larger the gap the better: the worst viable slot
    "stuck": [-1.0, 0.0, 0.0],    # the lowest observation: an invalid slot (-1), never moves
}


def write_graph(store: ArtifactStore, label: str, nodes: dict, segments: list,
                version: int = 1, **kwargs: object) -> Artifact:
    """An annotate-segments artifact from a hand-made graph (tests/graphs.py)."""
    node_frame, seg_frame = make_frames(nodes, segments, **kwargs)
    writer = store.writer(ANNOTATE_SEGMENTS, label, config={"hand_made": label, "version": version})
    with writer:
        writer.write_table("nodes.parquet", node_frame)
        writer.write_table("segments.parquet", seg_frame)
        return writer.commit()


def hand_policy(store: ArtifactStore, kind: str = "oracle", n_max: int = 5,
                label: str = "HAND", inputs: tuple[Artifact, ...] = ()) -> Artifact:
    """A train artifact written through the RL API with hand-set scorer weights.

    ``kind="paper"`` is an untrained paper MLP (seed 0), whose signature fixes ``n_max``.
    """
    torch.manual_seed(0)
    model = ModelConfig(kind="paper_mlp" if kind == "paper" else "candidate_scorer",
                        hidden=15 if kind == "paper" else 1)
    actor, critic = make_networks(model, n_max)
    if kind != "paper":
        with torch.no_grad():
            actor.net[0].weight[:] = torch.tensor([HAND_WEIGHTS[kind]])
            actor.net[0].bias.zero_()
            actor.net[2].weight.fill_(1.0)
            actor.net[2].bias.zero_()
    writer = store.writer("train", label, stage_version=1, schema_version=1,
                          config={"hand_set": kind, "n_max": n_max}, inputs=inputs)
    with writer:
        (writer.path / POLICY_FILE).write_bytes(policy_bytes(actor, critic))
        writer.write_json(SIGNATURE_FILE, make_signature(n_max, False, model,
                                                         section_dict(RouteConfig())))
        writer.write_table(CURVES_FILE, pd.DataFrame({
            "steps": [0, 6000, 12000], "episode_length": [80.0, 40.0, 25.0],
            "episode_reward": [-90.0, -40.0, -13.0], "success": [0.1, 0.7, 1.0],
            "alpha": [10.0, 4.0, 1.0]}))
        return writer.commit()


def grid_root(tmp_path: Path) -> Path:
    """An artifacts folder holding the street-grid graph (label GRID)."""
    from tests.pipeline.traffic.layouts import GRID_NODES, GRID_SEGMENTS

    root = tmp_path / "artifacts"
    write_graph(ArtifactStore(root), "GRID", GRID_NODES, GRID_SEGMENTS)
    return root


def write_detour_graph(root: Path, label: str = "TEST") -> Path:
    """An annotate-segments artifact made from the DETOUR graph, with stand S1 at node 3."""
    from tests.graphs import DETOUR, DETOUR_SEGS

    nodes, segments = make_frames(DETOUR, DETOUR_SEGS)
    nodes.loc[nodes["node_id"] == 3, ["kind", "ref"]] = ["stand", "S1"]
    writer = ArtifactStore(root).writer(ANNOTATE_SEGMENTS, label, config={})
    with writer:
        writer.write_table("nodes.parquet", nodes)
        writer.write_table("segments.parquet", segments)
        return writer.commit().path


def traffic_hand_policy(store: ArtifactStore, label: str = "GRID",
                        inputs: tuple[Artifact, ...] = ()) -> Artifact:
    """A traffic policy's ``train`` artifact written through the RL API: the ``oracle``
    scorer as its base, the rest of the traffic networks untrained (seed 0)."""
    from pipeline.config import SimulateConfig, TrafficConfig
    from pipeline.rl.policy import read_signature
    from pipeline.traffic.traffic_train import traffic_networks, traffic_signature

    base = hand_policy(store, "oracle", label=f"{label}-BASE")
    signature = traffic_signature(read_signature(base), TrafficConfig(), SimulateConfig(), 16)
    torch.manual_seed(0)
    actor, critic = traffic_networks(signature)
    writer = store.writer("train", label, stage_version=1, schema_version=1,
                          config={"hand_set": "traffic"}, inputs=(*inputs, base))
    with writer:
        torch.save({"actor": actor.state_dict(), "critic": critic.state_dict()},
                   writer.path / POLICY_FILE)
        writer.write_json(SIGNATURE_FILE, signature)
        writer.write_table(CURVES_FILE, pd.DataFrame({"frames": [0], "eval/reached_share": [0.0]}))
        return writer.commit()

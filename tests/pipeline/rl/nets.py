"""Small hand-made graphs for the RL tests (metres east, north; see tests/graphs.py)."""

from __future__ import annotations

from pipeline.cost_model import StateGraph
from pipeline.stages import ANNOTATE_SEGMENTS
from tests.graphs import make_frames, make_network

# A fast training config on the grid (a few seconds).
FAST = ["env.airports=[GRID]", "env.num_aircraft=128", "collector.frames_per_batch=1024",
        "collector.total_frames=6144", "model.kind=candidate_scorer", "env.masked=true",
        "optim.lr_actor=0.003", "optim.lr_critic=0.003", "loss.mini_batch_size=512",
        "curriculum.kind=linear", "curriculum.decay_frames=4000",
        "train.eval_interval_frames=2048", "train.eval_pairs=50"]

#   3 ---- 5        1 -> 2 -> 3 -> 5 is optimal (one 90 degree turn at 3);
#   |      |        1 -> 2 -> 4 -> 5 turns 90 degrees twice.
#   2 ---- 4
#   |
#   1
LOOP_NODES = {1: (0, 0), 2: (0, 100), 3: (0, 200), 4: (100, 100), 5: (100, 200)}
LOOP_SEGMENTS = [(1, 2), (2, 3), (2, 4), (4, 5), (3, 5)]


def loop_graph() -> StateGraph:
    """The five-node picture above (every segment 100 m)."""
    return StateGraph.build(make_network(LOOP_NODES, LOOP_SEGMENTS))


def grid_graph(rows: int = 4, cols: int = 4, spacing: float = 100.0) -> StateGraph:
    """A rows x cols grid with slightly uneven spacing (so optimal routes rarely tie)."""
    return StateGraph.build(make_network(*_grid_layout(rows, cols, spacing)))


def grid_frames(rows: int = 4, cols: int = 4, spacing: float = 100.0):
    """Nodes and segments tables of :func:`grid_graph` (annotate-segments format)."""
    return make_frames(*_grid_layout(rows, cols, spacing))


def _grid_layout(rows: int, cols: int, spacing: float):
    nodes, segments = {}, []
    for i in range(rows):
        for j in range(cols):
            nodes[i * cols + j + 1] = (spacing * j + 7.0 * (i % 2) * j,
                                       spacing * i + 5.0 * (j % 3) * i)
            n = i * cols + j + 1
            if j < cols - 1:
                segments.append((n, n + 1))
            if i < rows - 1:
                segments.append((n, n + cols))
    return nodes, segments


def write_graph_artifact(store, label: str, nodes_frame, segments_frame):
    """A minimal annotate-segments artifact holding the two tables."""
    writer = store.writer(ANNOTATE_SEGMENTS, label, config={"test": label})
    with writer:
        writer.write_table("nodes.parquet", nodes_frame)
        writer.write_table("segments.parquet", segments_frame)
        return writer.commit()

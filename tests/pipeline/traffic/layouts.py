"""Hand-made layouts for the traffic tests (metres east, north; see tests/graphs.py)."""

from __future__ import annotations

from pipeline.cost_model import StateGraph
from tests.graphs import make_network


def grid_layout(n: int = 4, step: float = 200.0) -> tuple[dict, list]:
    """An n x n street grid: nodes ``1 + i * n + j`` at ``(j * step, i * step)``, every cell
    edge a segment (the rows' segments first, then the columns')."""
    nodes = {1 + i * n + j: (j * step, i * step) for i in range(n) for j in range(n)}
    segs = [(1 + i * n + j, 1 + i * n + j + 1) for i in range(n) for j in range(n - 1)]
    segs += [(1 + i * n + j, 1 + (i + 1) * n + j) for i in range(n - 1) for j in range(n)]
    return nodes, segs


GRID_SIDE = 4
GRID_NODES, GRID_SEGMENTS = grid_layout(GRID_SIDE)


def grid(n: int = 4, step: float = 200.0) -> StateGraph:
    """The :func:`grid_layout` street grid as a state graph."""
    return StateGraph.build(make_network(*grid_layout(n, step)))


def cross() -> StateGraph:
    """A plus sign: W(-300, 0) - C - E(300, 0) and S(0, -300) - C - N(0, 300).

    States: W->C 0, C->E 2, S->C 4, C->N 6.
    """
    nodes = {1: (-300, 0), 2: (0, 0), 3: (300, 0), 4: (0, -300), 5: (0, 300)}
    return StateGraph.build(make_network(nodes, [(1, 2), (2, 3), (4, 2), (2, 5)]))


def line() -> StateGraph:
    """One 600 m segment 1(0, 0) - 2(0, 600): state 0 northbound, 1 southbound."""
    return StateGraph.build(make_network({1: (0, 0), 2: (0, 600)}, [(1, 2)]))


def merge() -> StateGraph:
    """S(0, -300) - C(0, 0) - N(0, 600) with a side branch D(300, -300) - C.

    States: S->C 0, C->N 2, D->C 4. D->C heads 315 deg, C->N 0 deg: a 45 deg
    turn, so C->N is driven at 10 kt after D->C and at 30 kt after S->C.
    """
    nodes = {1: (0, -300), 2: (0, 0), 3: (0, 600), 4: (300, -300)}
    return StateGraph.build(make_network(nodes, [(1, 2), (2, 3), (4, 2)]))

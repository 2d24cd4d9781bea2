"""Operational scenarios on a hand-made runway with a parallel taxiway and two stands.

    S2 (0,200)            S1 (500,200)
     |                     |
    T0 (0,100) ------- T1 (500,100) ------- T2 (1000,100)     taxiway A
     |                     |                    |             links B0, B1, B2
    R0 (0,0) ========= R1 (500,0) ========== R2 (1000,0)      runway 09/27

09 starts at R0, 27 at R2; both runway segments are 500 m (taxiing along them is
forbidden). Hand-checked (every move below turns 90 degrees at most):

- to 09 from S1 the cheapest entry is R1 (S1-T1-R1, line up east), from S2 R0;
- to 27 from both stands R1 (line up west; R2 is farther for both);
- from 09 (exits R1, R2) to S1 or S2 the exit is R1; from 27 (exits R1, R0) to S1 it is
  R1, to S2 it is R0.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import GraphError
from pipeline.network import Network
from pipeline.operational import operational_pairs
from tests.graphs import make_frames

NODES = {1: (0, 0), 2: (500, 0), 3: (1000, 0), 4: (0, 100), 5: (500, 100), 6: (1000, 100),
         7: (500, 200), 8: (0, 200)}
SEGMENTS = [(1, 2), (2, 3), (4, 5), (5, 6), (4, 1), (5, 2), (6, 3), (5, 7), (4, 8)]
R0, R1, R2, S1, S2 = 0, 1, 2, 6, 7  # dense node indices


def runway_graph() -> StateGraph:
    nodes, segments = make_frames(NODES, SEGMENTS)
    segments["aeroway"] = ["runway", "runway", *["taxiway"] * 7]
    segments["ref"] = ["09/27", "09/27", "A", "A", "B0", "B1", "B2", "S1", "S2"]
    nodes.loc[nodes["node_id"] == 7, ["kind", "ref"]] = ["stand", "S1"]
    nodes.loc[nodes["node_id"] == 8, ["kind", "ref"]] = ["gate", "S2"]
    return StateGraph.build(Network.from_frames(nodes, segments), RouteConfig())


EXPECTED = {(S1, R1), (S2, R0), (S2, R1), (R1, S1), (R1, S2), (R0, S2)}


def test_pairs_are_the_hand_checked_movements() -> None:
    graph = runway_graph()
    pairs, departure = operational_pairs(graph, "HAND", 200, seed=3)
    assert len(pairs) == 200
    found = {tuple(p) for p in pairs.tolist()}
    assert found == EXPECTED  # 200 draws reach every movement, and nothing else
    assert np.isin(pairs[departure, 0], [S1, S2]).all()  # departures leave a stand
    assert np.isin(pairs[~departure, 1], [S1, S2]).all()  # arrivals reach one
    assert (S1, R2) not in found and (R2, S1) not in found


def test_share_and_seed() -> None:
    graph = runway_graph()
    pairs, departure = operational_pairs(graph, "HAND", 400, seed=1, departure_share=0.25)
    assert 0.18 < departure.mean() < 0.32
    again, same = operational_pairs(graph, "HAND", 400, seed=1, departure_share=0.25)
    np.testing.assert_array_equal(pairs, again)
    np.testing.assert_array_equal(departure, same)
    only, kinds = operational_pairs(graph, "HAND", 50, seed=1, departure_share=1.0)
    assert kinds.all() and {tuple(p) for p in only.tolist()} <= {(S1, R1), (S2, R0), (S2, R1)}


def test_departure_filter_and_airports_without_stands() -> None:
    graph = runway_graph()
    ok = np.ones(graph.net.n_nodes, bool)
    ok[S2] = False  # e.g. the policy's slots do not fit there
    pairs, _ = operational_pairs(graph, "HAND", 100, seed=0, departure_ok=ok)
    assert (pairs[:, 0] != S2).all()
    nodes, segments = make_frames(NODES, SEGMENTS)
    bare = StateGraph.build(Network.from_frames(nodes, segments), RouteConfig())
    with pytest.raises(GraphError, match="HAND: operational scenarios need stands"):
        operational_pairs(bare, "HAND", 10, seed=0)


def test_validate_draws_operational_pairs(tmp_path) -> None:
    """validate.pairs: operational scores the hand-checked movements (the oracle: 100 %)."""
    from pipeline.artifacts import ArtifactStore
    from pipeline.config import load_config
    from pipeline.stages import ANNOTATE_SEGMENTS
    from pipeline.validate import run_validate
    from tests.policies import hand_policy

    store = ArtifactStore(tmp_path)
    graph = runway_graph()
    writer = store.writer(ANNOTATE_SEGMENTS, "RWY", config={"hand_made": "RWY"})
    with writer:
        writer.write_table("nodes.parquet", graph.net.nodes)
        writer.write_table("segments.parquet", graph.net.segments)
        art = writer.commit()
    policy = hand_policy(store, "oracle")
    config = load_config(overrides=["validate.scenarios=60", "validate.pairs=operational"])
    result = run_validate(store, config, str(policy.path), [str(art.path)])
    frame = result.artifact.read_table("scenarios.parquet")
    ids = graph.net.node_ids
    expected = {(int(ids[a]), int(ids[b])) for a, b in EXPECTED}
    assert {(int(a), int(b)) for a, b in zip(frame["departure_id"], frame["destination_id"],
                                              strict=True)} == expected
    assert len(frame) == 60 and (frame["delta"] == 100).all()
    random = run_validate(store, load_config(overrides=["validate.scenarios=60"]),
                          str(policy.path), [str(art.path)])
    assert random.artifact.id != result.artifact.id  # the pairs setting is in the fingerprint


def test_via_to_a_runway_line_up_and_from_an_exit() -> None:
    """route_via with runway ends: S1 to 09 via taxiway A must go S1-T1-T0-R0 (the entry R1
    cannot be reached after A without a U-turn), lining up east at R0 (a 90-degree turn,
    9 s); from 27 to S2 via B1 the arrival leaves at R1, not R0."""
    from pipeline.router import node_ends, route_between, route_via
    from pipeline.runways import designators, exit_starts, lineup_ends

    graph = runway_graph()
    runways = designators(graph.net)
    ends = lineup_ends(graph, runways["9"])
    free = route_between(graph, [(S1, None)], ends)
    assert free.nodes.tolist() == [S1, 4, R1]
    forced = route_via(graph, [(S1, None)], ends, ["A"])
    assert forced.nodes.tolist() == [S1, 4, 3, R0]
    assert forced.end_cost_s == pytest.approx(9.0)
    assert forced.cost_s == pytest.approx(graph.route_cost(forced.states) + 9.0)
    starts = list(exit_starts(graph, runways["27"]))
    assert route_between(graph, starts, node_ends(graph, S2)).nodes[0] == R0
    assert route_via(graph, starts, node_ends(graph, S2), ["B1"]).nodes.tolist()[:3] == \
        [R1, 4, 3]

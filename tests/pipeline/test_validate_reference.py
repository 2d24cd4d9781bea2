"""The batched validation gives the figures of the one-scenario-at-a-time reference.

``validate_airport`` prices every route of a pass in one batch
(:func:`pipeline.router.price_routes`), builds only the tables the rollout reads,
and takes the plain baseline from one Dijkstra per destination (issue 14). The
reference (tests/pipeline/reference_validation.py) is the stage as it was: each
route priced alone by ``make_route``, the full env tables with their hop counts,
``rollout``'s own step limits, and one Dijkstra per origin. Every column of every
scenario must be equal (exact floats, same lists, same dtypes), at LFPO (400
scenarios) and at the small EHLE, for a policy that follows the cost-to-go, one
that takes the worst viable slot, and an untrained paper MLP sampled (it often
ends at its step limit, or stays put after an invalid slot).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.annotate_segments import graph_from_osm
from pipeline.artifacts import ArtifactStore
from pipeline.config import Config
from pipeline.rl.policy import load_policy
from pipeline.validate import validate_airport
from tests.pipeline.reference_validation import reference_validate_airport
from tests.policies import hand_policy


@pytest.mark.parametrize("airport", ["LFPO", "EHLE"])
@pytest.mark.parametrize(("kind", "greedy"), [("oracle", True), ("worst", True),
                                              ("paper", False)])
def test_batched_validation_equals_the_reference(tmp_path: Path, osm_mirror: Path,
                                                  airport: str, kind: str, greedy: bool) -> None:
    store = ArtifactStore(tmp_path)
    n_max = 20 if kind == "paper" else 5
    policy = load_policy(store, str(hand_policy(store, kind, n_max=n_max).path))
    config = Config()
    config = config.model_copy(update={"validate": config.validate.model_copy(
        update={"greedy": greedy})})
    graph = policy.prepare_graph(graph_from_osm(osm_mirror / f"{airport}.osm"), None, airport)
    fast = validate_airport(airport, graph, policy, config)
    slow = reference_validate_airport(airport, graph, policy, config)
    assert len(fast) == config.validate.scenarios
    pd.testing.assert_frame_equal(fast, slow, check_exact=True)
    # the figures are not degenerate: routes of many nodes, plain sharp turns, agents that
    # miss (worst, paper) or match (oracle) the optimum
    assert fast["n_optimal"].median() > 5 and fast["sharp_turn_plain"].any()
    if kind == "oracle":
        assert fast["exact_match"].all()
    else:
        assert (fast["delta"] < 100).any()

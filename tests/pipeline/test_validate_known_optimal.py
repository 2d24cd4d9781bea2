"""Validation reuses the optimal routes it computed: same figures as the tables' own counts.

``agent_routes(optimal=...)`` skips the env hop tables and the optimal rollout
(issue 14); the path without ``optimal`` recomputes both from the tables and is
kept as this test's check: same agent routes, step limits, delta and cost ratio
per scenario, at LFPO with an untrained paper MLP (many episodes end at the step
limit when sampled) and a hand-set worst policy.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.annotate_segments import graph_from_osm
from pipeline.artifacts import ArtifactStore
from pipeline.config import Config
from pipeline.rl.policy import load_policy
from pipeline.validate import agent_routes, draw_scenarios, optimal_routes, score
from tests.policies import hand_policy


@pytest.mark.parametrize(("kind", "greedy"), [("paper", False), ("paper", True),
                                              ("worst", True)])
def test_known_optimal_routes_give_the_same_figures(tmp_path: Path, osm_mirror: Path,
                                                    kind: str, greedy: bool) -> None:
    store = ArtifactStore(tmp_path)
    policy = load_policy(store, str(hand_policy(store, kind, n_max=20).path))
    cfg = Config().validate
    graph = policy.prepare_graph(graph_from_osm(osm_mirror / "LFPO.osm"), None, "LFPO")
    scen = draw_scenarios(graph, "LFPO", 150, cfg.seed, policy.slots_for(graph),
                          cfg.destination_pool)
    optimal = optimal_routes(graph, scen)
    kw = {"label": "LFPO", "greedy": greedy, "alpha": cfg.step_limit_alpha, "seed": 3}
    fast = agent_routes(graph, policy, scen, optimal=optimal, **kw)
    slow = agent_routes(graph, policy, scen, **kw)
    pd.testing.assert_frame_equal(fast, slow)
    a, b = (score(pd.concat([optimal, f], axis=1)) for f in (fast, slow))
    pd.testing.assert_series_equal(a["delta"], b["delta"])
    pd.testing.assert_series_equal(a["cost_ratio"], b["cost_ratio"])
    # the untrained MLP ends at its step limits (so they are the same), worst arrives
    assert (~fast["reached"]).any() if kind == "paper" else fast["reached"].any()

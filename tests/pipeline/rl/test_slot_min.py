"""``slot_min`` (the departures' cost-to-go rows) equals ``_slot_best``'s minimum exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.annotate_segments import graph_from_osm
from pipeline.config import RouteConfig
from pipeline.rl.scenarios import _slot_best, slot_min
from pipeline.rl.slots import departure_candidates, fit_graph
from pipeline.router import cost_to_go_table


def test_slot_min_is_the_slot_best_minimum_at_lfpo(osm_mirror: Path) -> None:
    graph = fit_graph(graph_from_osm(osm_mirror / "LFPO.osm"), RouteConfig(), 5, "drop", "LFPO")
    slots, cost, _ = departure_candidates(graph, 5)
    rng = np.random.default_rng(0)
    ctg = cost_to_go_table(graph, rng.choice(graph.net.n_nodes, 40, replace=False))
    ctg = np.asarray(ctg, np.float32)
    got = slot_min(slots, cost, ctg)
    want = _slot_best(slots, cost, ctg)[0]
    np.testing.assert_array_equal(got, want)
    assert np.isfinite(got).any() and np.isinf(got).any()

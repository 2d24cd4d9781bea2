"""The real LFPO graph (from the OSM mirror) and synthetic tracks on it, built once."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import Config
from pipeline.cost_model import StateGraph
from pipeline.fetch_osm import run_fetch_osm
from pipeline.match.synthetic import generate_tracks
from pipeline.network import load_network


@pytest.fixture(scope="session")
def lfpo_match_root(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("match-lfpo") / "artifacts"
    store, cfg = ArtifactStore(root), Config()
    run_fetch_osm(store, cfg, "LFPO", mirror=osm_mirror, environ={})
    run_build_graph(store, cfg, "LFPO")
    run_annotate_segments(store, cfg, "latest")
    return root


@pytest.fixture(scope="session")
def lfpo_match_graph(lfpo_match_root: Path) -> StateGraph:
    net, _ = load_network(ArtifactStore(lfpo_match_root))
    return StateGraph.build(net)


@pytest.fixture(scope="session")
def lfpo_synthetic(lfpo_match_graph: StateGraph) -> tuple[pd.DataFrame, pd.DataFrame]:
    """30 flights, 10 m noise per axis, a report every 4 s, gaps, holding, rolls."""
    return generate_tracks(lfpo_match_graph, 30, seed=7)

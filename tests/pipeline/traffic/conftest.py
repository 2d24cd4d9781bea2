"""The real LFPO (and LFPG) graphs, built once per session from the OSM mirror."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import Config, load_config
from pipeline.cost_model import StateGraph
from pipeline.fetch_osm import run_fetch_osm
from pipeline.network import load_network


@pytest.fixture(scope="session")
def lfpo_root(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An artifacts folder holding LFPO's fetch-osm, build-graph and annotate-segments."""
    root = tmp_path_factory.mktemp("lfpo-artifacts")
    store, cfg = ArtifactStore(root), Config()
    run_fetch_osm(store, cfg, "LFPO", mirror=osm_mirror, environ={})
    run_build_graph(store, cfg, "LFPO")
    run_annotate_segments(store, cfg, "latest")
    return root


@pytest.fixture()
def lfpo_store(lfpo_root: Path, tmp_path: Path) -> ArtifactStore:
    """A private copy of the LFPO store (tests may write simulate artifacts into it)."""
    root = tmp_path / "artifacts"
    shutil.copytree(lfpo_root, root)
    return ArtifactStore(root)


@pytest.fixture(scope="session")
def lfpo_graph(lfpo_root: Path) -> StateGraph:
    net, _ = load_network(ArtifactStore(lfpo_root))
    return StateGraph.build(net)


def _mirror_graph(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory,
                  label: str) -> StateGraph:
    """An airport's graph from the mirror, through the three stages in a fresh store."""
    store, cfg = ArtifactStore(tmp_path_factory.mktemp(f"{label.lower()}-artifacts")), Config()
    run_fetch_osm(store, cfg, label, mirror=osm_mirror, environ={})
    run_build_graph(store, cfg, label)
    run_annotate_segments(store, cfg, "latest")
    return StateGraph.build(load_network(store)[0])


@pytest.fixture(scope="session")
def lfpg_graph(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory) -> StateGraph:
    return _mirror_graph(osm_mirror, tmp_path_factory, "LFPG")


@pytest.fixture(scope="session")
def lfpo_trained_root(lfpo_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The LFPO store plus a policy trained there with configs/ppo.yaml (10-20 s).

    Returns the store's folder; its latest ``train`` artifact is the policy.
    """
    from pipeline.rl.train import run_train

    root = tmp_path_factory.mktemp("lfpo-trained") / "artifacts"
    shutil.copytree(lfpo_root, root)
    store = ArtifactStore(root)
    cfg = load_config(Path(__file__).resolve().parents[3] / "configs" / "ppo.yaml")
    graph = store.resolve("annotate-segments", "latest")
    run_train(store, cfg, graph_ref=str(graph.path))
    return root


@pytest.fixture(scope="session")
def eham_graph(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory) -> StateGraph:
    return _mirror_graph(osm_mirror, tmp_path_factory, "EHAM")

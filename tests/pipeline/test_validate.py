"""The validate stage on hand-made graphs and hand-set policies (built with the RL API).

The policies are real ``train`` artifacts whose candidate-scorer weights are set
by hand (``hand_policy``): ``oracle`` scores the optimal slot highest,
``worst`` the worst viable slot, ``stuck`` an invalid slot. Their routes, and so
every figure, can be checked by hand.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.config import Config, RouteConfig, load_config, section_dict
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.errors import ArtifactError, GraphError, TrainingError, ValidationFailed
from pipeline.network import Network, load_network
from pipeline.rl.policy import (
    load_policy,
)
from pipeline.router import astar
from pipeline.validate import (
    Scenarios,
    agent_routes,
    check_thresholds,
    draw_scenarios,
    optimal_routes,
    run_validate,
    score,
)
from tests.policies import (
    DETOUR_NODES,
    DETOUR_SEGMENTS,
    A,
    B,
    C,
    D,
    E,
    hand_policy,
    write_graph,
)


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    return ArtifactStore(tmp_path / "artifacts")


@pytest.fixture
def detour(store: ArtifactStore) -> Artifact:
    return write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)


def small_config(**validate: object) -> Config:
    sets = [f"validate.{k}={v}" for k, v in {"scenarios": 40, **validate}.items()]
    return load_config(overrides=sets)


def state_graph(art: Artifact) -> tuple[Network, StateGraph]:
    net, _ = load_network(ArtifactStore(art.path.parents[1]), str(art.path))
    return net, StateGraph.build(net)


def test_scenarios_are_seeded_reachable_pairs(detour: Artifact) -> None:
    _, graph = state_graph(detour)
    first = draw_scenarios(graph, "DTR", 60, seed=3, n_max=5)
    again = draw_scenarios(graph, "DTR", 60, seed=3, n_max=5)
    other = draw_scenarios(graph, "DTR", 60, seed=4, n_max=5)
    np.testing.assert_array_equal(first.pairs, again.pairs)
    assert not np.array_equal(first.pairs, other.pairs)
    assert first.pairs.shape == (60, 2)
    assert (first.pairs[:, 0] != first.pairs[:, 1]).all()
    for dep, dest in first.pairs.tolist():  # every pair has a legal route
        assert math.isfinite(astar(graph, dep, dest).cost_s)


def test_optimal_routes_equal_astar(detour: Artifact) -> None:
    _, graph = state_graph(detour)
    scen = draw_scenarios(graph, "DTR", 30, seed=0, n_max=5)
    optimal = optimal_routes(graph, scen)
    for (dep, dest), cost, n in zip(scen.pairs.tolist(), optimal["cost_optimal_s"],
                                    optimal["n_optimal"], strict=True):
        route = astar(graph, dep, dest)
        assert cost == pytest.approx(route.cost_s, rel=1e-12)
        assert n == route.n_nodes


def test_worst_policy_takes_the_detour_by_hand(store: ArtifactStore, detour: Artifact) -> None:
    net, graph = state_graph(detour)
    a, c = net.node_index(A), net.node_index(C)
    scen = Scenarios.of_pairs(graph, np.array([[a, c]]))
    policy = load_policy(store, str(hand_policy(store, "worst").path))
    frame = pd.concat([optimal_routes(graph, scen),
                       agent_routes(graph, policy, scen, label="DTR", greedy=True,
                                    alpha=3.0, seed=0)], axis=1)
    row = score(frame).iloc[0]
    assert net.node_ids[row["optimal_nodes"]].tolist() == [A, B, C]
    assert net.node_ids[row["agent_nodes"]].tolist() == [A, B, D, C]
    # Optimal: 2 x 100 m straight at 30 kt. Detour: 100 m straight, then B->D turning 30.96
    # degrees and D->C 61.93 degrees, both 58.31 m at 10 kt, plus 0.1 s per degree.
    straight, slow = 30 * KNOT_M_S, 10 * KNOT_M_S
    leg, t1 = math.hypot(30, 50), math.degrees(math.atan2(30, 50))
    cost_opt = 200 / straight
    cost_agent = 100 / straight + 2 * leg / slow + 0.1 * (t1 + 2 * t1)
    assert row["cost_optimal_s"] == pytest.approx(cost_opt)
    assert row["cost_agent_s"] == pytest.approx(cost_agent)
    assert row["delta"] == pytest.approx(75.0)  # 3 optimal nodes / 4 agent nodes
    assert row["cost_ratio"] == pytest.approx(100 * cost_opt / cost_agent)
    assert not row["exact_match"] and row["reached"]
    assert row["taxi_time_agent_s"] == pytest.approx(100 / straight + 2 * leg / slow)


def test_oracle_policy_scores_100_everywhere(store: ArtifactStore, detour: Artifact) -> None:
    policy = hand_policy(store, "oracle")
    result = run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    frame = result.artifact.read_table("scenarios.parquet")
    assert len(frame) == 40 and frame["reached"].all()
    assert (frame["delta"] == 100).all() and frame["exact_match"].all()
    np.testing.assert_allclose(frame["cost_ratio"], 100.0)
    row = result.table.iloc[0]
    assert row["airport"] == "DTR" and row["delta_mean"] == 100 and row["delta_std"] == 0
    assert result.missed == {"DTR": []}
    check_thresholds(result)  # does not raise


def test_worst_policy_cost_ratio_below_100_and_delta_by_hand(store: ArtifactStore,
                                                             detour: Artifact) -> None:
    policy = hand_policy(store, "worst")
    result = run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    frame = result.artifact.read_table("scenarios.parquet")
    assert (frame["cost_ratio"] <= 100 + 1e-9).all()
    # by hand: the worst policy takes the detour B-D-C wherever the optimal route drives
    # B-C (one end in {A, B}, the other in {C, E}): one node more; elsewhere it is optimal
    south, north = frame["departure_id"].isin([A, B]), frame["destination_id"].isin([C, E])
    crosses = (south & north) | (frame["departure_id"].isin([C, E])
                                 & frame["destination_id"].isin([A, B]))
    n = frame["n_optimal"]
    np.testing.assert_allclose(frame["delta"], np.where(crosses, 100 * n / (n + 1), 100.0))
    assert crosses.any() and not crosses.all()
    reached = frame[frame["reached"]]
    assert (reached["cost_agent_s"] >= reached["cost_optimal_s"] * (1 - 1e-9)).all()


def test_artifact_records_inputs_config_and_summary(store: ArtifactStore,
                                                    detour: Artifact) -> None:
    policy = hand_policy(store, "oracle")
    result = run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    manifest = result.artifact.manifest
    assert manifest["stage"] == "validate"
    assert [i["artifact_id"] for i in manifest["inputs"]] == [policy.id, detour.id]
    assert manifest["config"]["validate"]["scenarios"] == 40
    assert manifest["config"]["route"] == section_dict(RouteConfig())
    assert manifest["summary"]["airports"]["DTR"]["delta_mean"] == 100
    assert manifest["outputs"]["scenarios.parquet"]["rows"] == 40
    columns = set(result.artifact.read_table("scenarios.parquet").columns)
    assert {"airport", "departure_id", "destination_id", "agent_nodes", "optimal_nodes",
            "n_agent", "n_optimal", "delta", "cost_ratio", "exact_match", "reached", "steps",
            "invalid_actions", "taxi_time_agent_s", "sharp_turn_plain"} <= columns
    again = run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    assert again.reused and again.artifact.id == result.artifact.id


def test_missed_threshold_raises_after_writing(store: ArtifactStore, detour: Artifact) -> None:
    policy = hand_policy(store, "stuck")
    result = run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    assert result.artifact.path.is_dir()  # the evidence exists before the gate
    assert result.table.iloc[0]["success_rate"] == 0
    with pytest.raises(ValidationFailed, match=r"DTR: delta_mean 0 < 99") as info:
        check_thresholds(result)
    assert str(result.artifact.path) in str(info.value) and info.value.exit_code == 1


def test_per_airport_override(store: ArtifactStore, detour: Artifact) -> None:
    policy = hand_policy(store, "worst")
    base = run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    mean = float(base.table.iloc[0]["delta_mean"])
    assert mean < 100
    lenient = small_config(**{"thresholds.delta_mean": 0, "thresholds.success_rate": 0,
                              "thresholds.cost_ratio_mean": 0,
                              "airport_thresholds": "{dtr: {delta_mean: 100}}"})
    result = run_validate(store, lenient, str(policy.path), [str(detour.path)])
    assert result.missed == {"DTR": [f"delta_mean {mean:.4g} < 100"]}


def test_signature_that_does_not_fit_the_graph(store: ArtifactStore, detour: Artifact) -> None:
    # A paper MLP with n_max = 1 cannot see B's two allowed moves (to C and to D).
    policy = hand_policy(store, "paper", n_max=1)
    with pytest.raises(TrainingError, match=r"does not fit.*n_max"):
        run_validate(store, small_config(), str(policy.path), [str(detour.path)])
    assert not (store.root / "validate").exists()
    assert not any((store.root / ".tmp").glob("validate-*"))  # nor a half-written one


def test_airport_without_scenarios(store: ArtifactStore) -> None:
    # One node and a loop: the only move comes back to the departure.
    loop = write_graph(store, "LOOP", {1: (0, 0)}, [(1, 1, [(50, 50), (100, 0)])])
    policy = hand_policy(store, "oracle")
    with pytest.raises(GraphError, match=r"LOOP: no validation scenario can be drawn"):
        run_validate(store, small_config(), str(policy.path), [str(loop.path)])


def test_missing_policy(store: ArtifactStore, detour: Artifact) -> None:
    with pytest.raises(ArtifactError, match=r"no artifact of stage train.*airground train"):
        run_validate(store, small_config(), "latest", [str(detour.path)])


def test_several_airports_in_one_artifact(store: ArtifactStore, detour: Artifact) -> None:
    square = write_graph(store, "SQR", {1: (0, 0), 2: (0, 100), 3: (100, 100), 4: (100, 0)},
                         [(1, 2), (2, 3), (3, 4), (4, 1)])
    policy = hand_policy(store, "oracle")
    result = run_validate(store, small_config(), str(policy.path),
                          [str(detour.path), str(square.path)])
    assert result.table["airport"].tolist() == ["DTR", "SQR"]
    frame = result.artifact.read_table("scenarios.parquet")
    assert frame.groupby("airport").size().to_dict() == {"DTR": 40, "SQR": 40}
    assert result.artifact.label == "DTR_SQR"


@pytest.mark.airports
def test_ppo_policy_trained_at_lfpo_passes_zero_shot(tmp_path: Path, osm_mirror: Path) -> None:
    """configs/ppo.yaml at LFPO, validated at LFPO (>= 99.5 %) and KJFK, EHLE (>= 99 %)."""
    from pipeline.rl.train import run_train
    from pipeline.validate import graph_targets

    store = ArtifactStore(tmp_path)
    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "ppo.yaml")
    graphs = graph_targets(store, cfg, ["LFPO", "KJFK", "EHLE"], mirror=osm_mirror)
    trained = run_train(store, cfg, graph_ref=graphs[0])
    result = run_validate(store, cfg, str(trained.artifact.path), graphs)
    figures = result.table.set_index("airport")
    assert figures.loc["LFPO", "delta_mean"] >= 99.5
    assert (figures["delta_mean"] >= 99.0).all() and (figures["success_rate"] == 100).all()
    assert result.missed == {"LFPO": [], "KJFK": [], "EHLE": []}
    check_thresholds(result)


def test_sampled_mode_is_seeded(store: ArtifactStore, detour: Artifact) -> None:
    policy = hand_policy(store, "oracle")
    runs = [run_validate(store, small_config(greedy="false", seed=seed), str(policy.path),
                         [str(detour.path)]).artifact.read_table("scenarios.parquet")
            for seed in (5, 5, 6)]
    assert [list(x) for x in runs[0]["agent_nodes"]] == [list(x) for x in runs[1]["agent_nodes"]]
    assert runs[0]["delta"].tolist() != runs[2]["delta"].tolist()  # other seed, other draws
    # the oracle's logits are 1 (best slot) against 0 (others): sampling strays sometimes
    assert (runs[0]["delta"] < 100).any() and (runs[0]["delta"] == 100).any()

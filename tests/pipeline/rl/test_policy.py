"""The train stage end to end on a grid artifact: artifact files, reuse, rollout, Ctrl-C."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.cost_model import StateGraph
from pipeline.errors import TrainingError
from pipeline.rl.policy import load_policy, rollout
from pipeline.rl.train import checkpoint_path, run_train
from pipeline.stages import TRAIN
from tests.graphs import make_network
from tests.pipeline.rl.nets import FAST, grid_frames, grid_graph, write_graph_artifact


@pytest.fixture()
def store(tmp_path) -> ArtifactStore:
    store = ArtifactStore(tmp_path / "artifacts")
    write_graph_artifact(store, "GRID", *grid_frames(4, 5))
    return store


def test_train_writes_a_policy_artifact_and_reuses_it(store: ArtifactStore) -> None:
    cfg = load_config(overrides=FAST)
    result = run_train(store, cfg)
    art = result.artifact
    assert not result.reused and art.stage == "train" and art.label == "GRID"
    assert {"policy.pt", "signature.json", "curves.parquet"} <= set(art.manifest["outputs"])
    assert set(art.config) == {"route", "env", "model", "collector", "loss", "optim",
                               "curriculum", "train"}
    assert art.manifest["inputs"][0]["stage"] == "annotate-segments"
    signature = art.read_json("signature.json")
    assert signature["observation"] == {"key": "observation", "shape": [5], "dtype": "float32",
                                        "normalisation": "ctg_ratio_v1", "power": 1.0,
                                        "invalid_value": -1.0}
    assert signature["action"]["n"] == 5 and signature["masked"] is True
    curves = art.read_table("curves.parquet")
    assert len(curves) == 6 and curves["frames"].iloc[-1] == 6144
    assert {"train/alpha", "train/success_rate", "eval/delta_mean"} <= set(curves.columns)
    assert result.summary["env_steps"] == 6144
    again = run_train(store, cfg)
    assert again.reused and again.artifact.id == art.id


def test_rollout_of_a_loaded_policy(store: ArtifactStore) -> None:
    run_train(store, load_config(overrides=FAST))
    policy = load_policy(store)
    graph = grid_graph(4, 5)
    pairs = np.array([[0, 19], [5, 3], [19, 0], [12, 7]])
    frame = rollout(policy, graph, pairs)
    assert list(frame["departure"]) == [0, 5, 19, 12]
    assert frame["reached"].all()
    for row in frame.itertuples():
        assert row.node_path[0] == row.departure and row.node_path[-1] == row.destination
        assert row.node_ids_path[0] == graph.net.node_ids[row.departure]
        assert row.N_agent == len(row.node_path) == len(row.state_path) + 1
        assert row.cost_agent_s >= row.cost_optimal_s - 1e-6
        assert row.cost_agent_s == pytest.approx(graph.route_cost(row.state_path), rel=1e-12)
        assert row.N_optimal <= row.N_agent or row.cost_agent_s == pytest.approx(
            row.cost_optimal_s)
    # The caller's exact optimal figures replace the cost-to-go batch; n_optimal sets the limit.
    given = rollout(policy, graph, pairs, optimal={"n_optimal": frame["N_optimal"],
                                                   "cost_optimal_s": [1.0, 2.0, 3.0, 4.0]})
    assert list(given["cost_optimal_s"]) == [1.0, 2.0, 3.0, 4.0]
    columns = [c for c in frame.columns if c != "cost_optimal_s"]
    assert given[columns].equals(frame[columns])
    short = rollout(policy, graph, pairs, optimal={"n_optimal": [2, 2, 2, 2]})
    assert list(short["N_optimal"]) == [2] * 4 and (short["steps"] <= 2).all()
    assert list(short["cost_optimal_s"]) == list(frame["cost_optimal_s"])
    with pytest.raises(ValueError, match="n_optimal"):
        rollout(policy, graph, pairs, optimal={"cost_optimal_s": [1.0] * 4})


def test_paper_policy_refuses_a_graph_it_cannot_observe(store: ArtifactStore) -> None:
    run_train(store, load_config(overrides=[*FAST, "model.kind=paper_mlp"]))
    policy = load_policy(store)
    # A fan: from the south arm, six ways on within 75 degrees (> n_max = 5).
    fan = {k + 3: (100 * np.sin(np.radians(a)), 100 * np.cos(np.radians(a)))
           for k, a in enumerate(range(-75, 76, 30))}
    star = StateGraph.build(make_network({1: (0, 0), 2: (0, -100), **fan},
                                         [(2, 1)] + [(1, k) for k in fan]))
    with pytest.raises(TrainingError, match=r"expects observation \[5\] ctg_ratio_v1.*n_max"):
        policy.check_compatible(star, "STAR")
    with pytest.raises(TrainingError, match=r"env\.n_max=5"):
        policy.check_compatible(7)


def test_ctrl_c_leaves_a_checkpoint_and_resume_finishes(store: ArtifactStore) -> None:
    cfg = load_config(overrides=[*FAST, "train.checkpoint_interval_batches=100"])
    calls = []

    def interrupt(description: str, completed: float, total: float | None = None,
                  **fields: object) -> None:
        calls.append(completed)
        if len(calls) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_train(store, cfg, progress=interrupt)
    assert store.list("train") == []
    left = [p.name for p in (store.root / ".tmp").iterdir()]
    assert "checkpoints" in left  # kept for the resume
    assert [n for n in left if n.startswith("train-")] == []  # no half-written train artifact
    writer_fp = None
    ckpts = list((store.root / ".tmp" / "checkpoints").glob("train-*.pt"))
    assert len(ckpts) == 1
    result = run_train(store, cfg, resume=True)
    curves = result.artifact.read_table("curves.parquet")
    assert list(curves["batch"]) == [1, 2, 3, 4, 5, 6]
    writer_fp = result.artifact.fingerprint
    assert not checkpoint_path(store, writer_fp).exists()
    assert json.loads((result.artifact.path / "manifest.json").read_text())["summary"][
        "env_steps"] == 6144


def test_two_airports_train_one_policy(store: ArtifactStore) -> None:
    from tests.graphs import make_frames
    from tests.pipeline.rl.nets import LOOP_NODES, LOOP_SEGMENTS

    write_graph_artifact(store, "LOOP", *make_frames(LOOP_NODES, LOOP_SEGMENTS))
    cfg = load_config(overrides=[*FAST, "env.airports=[grid, LOOP]"])
    result = run_train(store, cfg)
    assert result.artifact.label == "GRID_LOOP"
    assert result.summary["airports"] == ["GRID", "LOOP"]
    assert {i["stage"] for i in result.artifact.manifest["inputs"]} == {"annotate-segments"}
    assert len(result.artifact.manifest["inputs"]) == 2


def _signed(store: ArtifactStore, text: str, policy: bytes | None = None):
    """A train artifact with a given signature.json text (and a real small policy.pt)."""
    from pipeline.config import ModelConfig
    from pipeline.rl.models import make_networks
    from pipeline.rl.policy import policy_bytes

    actor, critic = make_networks(ModelConfig(kind="candidate_scorer", hidden=4), 5)
    writer = store.writer(TRAIN, "GRID", config={"signature": text})
    with writer:
        (writer.path / "policy.pt").write_bytes(policy or policy_bytes(actor, critic))
        (writer.path / "signature.json").write_text(text)
        return writer.commit()


def _signature(**change) -> dict:
    from pipeline.config import ModelConfig
    from pipeline.rl.policy import make_signature

    sig = make_signature(5, True, ModelConfig(kind="candidate_scorer", hidden=4), {})
    for key, value in change.items():
        if value is None:
            del sig[key]
        else:
            sig[key] = value
    return sig


@pytest.mark.parametrize(("change", "problem"), [
    ({"model": None}, "missing key 'model'"),
    ({"model": {"kind": "candidate_scorer", "hidden": 4, "layers": 2}},
     "model.layers: Extra inputs are not permitted"),
    ({"model": {"kind": "transformer", "hidden": 4}}, "model.kind: Input should be"),
    ({"action": {"kind": "categorical"}}, "'action.n' should be a positive integer"),
    ({"cost_model": {"max_turn": 90}}, "cost_model.max_turn: Extra inputs"),
    ({"observation": {"shape": [5]}}, "missing key 'observation.normalisation'"),
])
def test_a_malformed_signature_is_an_artifact_error(tmp_path, change, problem) -> None:
    from pipeline.errors import ArtifactError

    store = ArtifactStore(tmp_path)
    art = _signed(store, json.dumps(_signature(**change)))
    with pytest.raises(ArtifactError, match=r"signature\.json is not a valid policy signature"
                       ) as info:
        load_policy(store, art.id)
    assert problem in str(info.value) and str(art.path) in str(info.value)
    assert str(info.value).endswith("re-run `airground train`.")
    assert "\n" not in str(info.value)


def test_a_corrupt_signature_or_policy_file_is_an_artifact_error(tmp_path) -> None:
    from pipeline.errors import ArtifactError

    store = ArtifactStore(tmp_path)
    assert load_policy(store, _signed(store, json.dumps(_signature())).id).n_max == 5
    with pytest.raises(ArtifactError, match=r"signature\.json .*not JSON.*airground train"):
        load_policy(store, _signed(store, "{'model': ").id)
    with pytest.raises(ArtifactError, match=r"policy\.pt does not hold the networks.*train"):
        load_policy(store, _signed(store, json.dumps(_signature()), b"not a torch file").id)


@pytest.mark.parametrize(("kind", "segments"), [("candidate_scorer", 10), ("paper_mlp", 3)])
def test_prepare_graph_drops_oversize_nodes_for_the_paper_mlp_only(tmp_path, kind, segments
                                                                   ) -> None:
    from pipeline.config import ModelConfig
    from pipeline.rl.models import make_networks
    from pipeline.rl.policy import make_signature, policy_bytes

    # A line 1-2-3-4-5 east and a fan of six stands at 5 (7 slots > n_max = 5): drop
    # removes the 7 segments at 5, the scorer keeps all 10.
    fan = {k + 10: (400 + 100 * np.sin(np.radians(a)), 100 * np.cos(np.radians(a)))
           for k, a in enumerate(range(15, 166, 30))}
    nodes = {k: (100 * (k - 1), 0) for k in range(1, 6)} | fan
    net = make_network(nodes, [(k, k + 1) for k in range(1, 5)] + [(5, k) for k in fan])
    model = ModelConfig(kind=kind, hidden=4)
    sig = make_signature(5, True, model, {}, oversize="drop")
    store = ArtifactStore(tmp_path)
    art = _signed(store, json.dumps(sig), policy_bytes(*make_networks(model, 5)))
    graph = load_policy(store, art.id).prepare_graph(net)
    assert graph.net.n_segments == segments

"""Artifacts: atomic writes, manifests, hash checks, staleness, skipping."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.artifacts import MANIFEST, ArtifactStore, sha256_file
from pipeline.errors import ArtifactError


def _write(store: ArtifactStore, stage: str = "build-graph", label: str = "lfpo",
           config: dict | None = None, inputs=(), rows: int = 3):
    writer = store.writer(stage, label, stage_version=1, schema_version=1,
                          config=config or {"k": 1}, inputs=list(inputs))
    with writer:
        writer.write_table("t.parquet", pd.DataFrame({"a": range(rows)}))
        writer.write_json("extra.json", {"x": 1})
        writer.summary = {"rows": rows}
        return writer.commit()


def test_manifest_records_files_config_inputs_and_versions(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    first = _write(store, stage="fetch-osm")
    art = _write(store, inputs=[first])
    manifest = json.loads((art.path / MANIFEST).read_text())
    assert manifest["stage"] == "build-graph" and manifest["label"] == "LFPO"
    assert art.id == f"LFPO-{manifest['fingerprint'][:10]}"
    assert manifest["outputs"]["t.parquet"]["rows"] == 3
    assert manifest["outputs"]["t.parquet"]["sha256"] == sha256_file(art.path / "t.parquet")
    assert manifest["inputs"] == [first.ref()]
    assert manifest["config"] == {"k": 1} and manifest["summary"] == {"rows": 3}
    assert {"python", "pandas"} <= set(manifest["packages"])
    assert list(manifest) == sorted(manifest)  # sorted keys
    assert art.path.parent == tmp_path / "build-graph"
    assert not any((tmp_path / ".tmp").iterdir())


def test_failure_inside_the_writer_leaves_no_artifact(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    writer = store.writer("build-graph", "x", stage_version=1, schema_version=1, config={})
    with pytest.raises(RuntimeError), writer:
        writer.write_json("half.json", {})
        raise RuntimeError("boom")
    assert store.list("build-graph") == []
    assert not any((tmp_path / ".tmp").iterdir())


def test_same_inputs_same_fingerprint_and_find_skips(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    art = _write(store)
    again = store.writer("build-graph", "lfpo", stage_version=1, schema_version=1,
                         config={"k": 1})
    assert again.fingerprint == art.fingerprint
    assert store.find("build-graph", again.fingerprint) == art
    other = store.writer("build-graph", "lfpo", stage_version=2, schema_version=1,
                         config={"k": 1})
    assert other.fingerprint != art.fingerprint


def test_a_flipped_byte_is_refused_naming_the_stage(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    art = _write(store)
    data = bytearray((art.path / "t.parquet").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (art.path / "t.parquet").write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match=r"corrupt: t\.parquet .*airground build-graph"):
        store.resolve("build-graph")
    downstream = _write(store, stage="annotate-segments", label="lfpo", inputs=[art])
    (downstream.path / "extra.json").write_text("{}")
    with pytest.raises(ArtifactError, match=rf"--force` on the input it was made from "
                                            rf"\(build-graph {art.id}\)"):
        store.resolve("annotate-segments")
    assert store.state(art) == "corrupt"
    assert store.find("build-graph", art.fingerprint) is None


def test_missing_manifest_and_unknown_schema(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    art = _write(store)
    with pytest.raises(ArtifactError, match="schema version 1, this airground reads version 2"):
        store.resolve("build-graph", schema_version=2)
    (art.path / MANIFEST).unlink()
    with pytest.raises(ArtifactError, match="no artifact of stage build-graph"):
        store.resolve("build-graph")
    with pytest.raises(ArtifactError, match="not a complete artifact"):
        store.resolve("build-graph", str(art.path))


def test_resolve_by_id_prefix_path_and_wrong_stage(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    art = _write(store)
    assert store.resolve("build-graph", art.id[:8]).path == art.path
    assert store.resolve("build-graph", str(art.path)).path == art.path
    with pytest.raises(ArtifactError, match="is a build-graph artifact, not train"):
        store.resolve("train", str(art.path))
    with pytest.raises(ArtifactError, match="no artifact 'nope'"):
        store.resolve("build-graph", "nope")


def test_rebuilt_input_makes_downstream_stale(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    graph = _write(store, config={"k": 1})
    annotated = _write(store, stage="annotate-segments", inputs=[graph])
    assert store.state(annotated) == "ok"
    _write(store, config={"k": 2})  # build-graph re-run with another config: newer input
    assert store.state(annotated) == "stale"
    with pytest.raises(ArtifactError, match=r"stale.*re-run `airground annotate-segments`"):
        store.require_fresh(store.resolve("annotate-segments"))


def test_force_rewrite_replaces_in_place(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    first = _write(store, rows=3)
    second = _write(store, rows=3)
    assert first.path == second.path and len(store.list("build-graph")) == 1


@settings(max_examples=25, deadline=None)
@given(values=st.lists(st.floats(allow_nan=False), max_size=50),
       names=st.lists(st.text(max_size=8), max_size=50))
def test_table_round_trip(tmp_path_factory: pytest.TempPathFactory, values: list[float],
                          names: list[str]) -> None:
    store = ArtifactStore(tmp_path_factory.mktemp("rt"))
    n = min(len(values), len(names))
    frame = pd.DataFrame({"v": pd.Series(values[:n], dtype="float64"),
                          "n": pd.Series(names[:n], dtype="object")})
    writer = store.writer("x", "y", stage_version=1, schema_version=1, config={})
    with writer:
        writer.write_table("f.parquet", frame)
        art = writer.commit()
    back = store.resolve("x").read_table("f.parquet")
    pd.testing.assert_frame_equal(back, frame, check_dtype=False)
    assert art.manifest["outputs"]["f.parquet"]["rows"] == n


def test_explicit_ids_stay_usable_and_experiments_coexist(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    graph = _write(store, config={"k": 1})
    annotated = _write(store, stage="annotate-segments", inputs=[graph])
    policy = _write(store, stage="train", inputs=[annotated], config={"model": "a"})
    zero_shot = _write(store, stage="validate", label="kjfk", inputs=[policy])
    _write(store, stage="train", inputs=[annotated], config={"model": "b"})  # another policy
    assert store.state(zero_shot) == "ok"  # other label, and a second policy supersedes nothing
    _write(store, config={"k": 2})  # the graph is rebuilt
    by_id = store.resolve("annotate-segments", annotated.id)
    assert store.require_fresh(by_id) is by_id  # named explicitly: still usable
    with pytest.raises(ArtifactError, match="stale"):
        store.require_fresh(store.resolve("annotate-segments"))  # found as latest: refused
    shutil.rmtree(graph.path)
    assert store.state(zero_shot) == "stale"  # an input of an input is gone
    with pytest.raises(ArtifactError, match="stale"):
        store.require_fresh(by_id)


def test_a_failed_move_keeps_the_previous_artifact(tmp_path: Path, monkeypatch) -> None:
    store = ArtifactStore(tmp_path)
    first = _write(store)
    before = (first.path / "t.parquet").read_bytes()

    def refuse(src: object, dst: object) -> None:
        raise OSError("injected: disk full")

    monkeypatch.setattr("pipeline.artifacts.os.replace", refuse)
    with pytest.raises(ArtifactError, match="previous artifact is unchanged"):
        _write(store)
    monkeypatch.undo()
    assert store.resolve("build-graph").path == first.path
    assert (first.path / "t.parquet").read_bytes() == before
    assert not any((tmp_path / ".tmp").iterdir())


def test_begin_reuses_an_up_to_date_artifact_unless_forced(tmp_path: Path) -> None:
    from pipeline.stages import Stage

    store = ArtifactStore(tmp_path)
    stage = Stage("demo", version=3, schema_version=2)
    writer, done = store.begin(stage, "lfpo", config={"k": 1})
    assert done is None
    with writer:
        writer.write_json("data.json", {"x": 1})
        made = store.finish(writer, {"rows": 1})
    assert not made.reused and made.summary == {"rows": 1}
    assert made.artifact.manifest["stage_version"] == 3
    assert made.artifact.manifest["schema_version"] == 2
    again_writer, again = store.begin(stage, "lfpo", config={"k": 1})
    assert again is not None and again.reused and again.artifact.id == made.artifact.id
    assert again_writer.fingerprint == made.artifact.fingerprint
    _, forced = store.begin(stage, "lfpo", config={"k": 1}, force=True)
    assert forced is None
    _, other = store.begin(stage, "lfpo", config={"k": 2})
    assert other is None  # another config: another fingerprint
    assert store.resolve(stage).id == made.artifact.id  # the record's schema version matches
    with pytest.raises(ArtifactError, match="schema version 2"):
        store.resolve(Stage("demo", schema_version=5))

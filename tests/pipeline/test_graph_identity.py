"""build-graph + annotate-segments write the same graph as before their speed-up (issue 14).

The hashes in ``OLD`` were computed once by the code at commit 1612b6a (before the
graph stages were made faster), with the default config, on the real extracts; the
code under test never computed them. What is hashed:

- each Parquet table's content: the Arrow schema (names, types, nullability) and every
  value (floats by ``repr``, so bit for bit), schema metadata aside;
- ``graph.geojson``: the file's bytes;
- ``graph.png``: the decoded pixels (mode, size, RGB bytes), not the zlib stream;
- ``report.json`` without its ``source`` path, and both stages' manifest summaries.

The Parquet schema metadata is checked apart: the tables pandas reads back keep the
``pandas`` key they had (the stages now write them with pyarrow directly).
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from PIL import Image

from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import Config

OLD = {
    "LFPO": {
        "annotate-segments/graph.geojson": "dde84672d1294af1",
        "annotate-segments/graph.png": "811726f1e1740e46",
        "annotate-segments/nodes.parquet": "0ba90dc8b6a09dc3",
        "annotate-segments/segments.parquet": "7c299d41df6a67b3",
        "build-graph/dropped.parquet": "b3df98377ada63cf",
        "build-graph/nodes.parquet": "0ba90dc8b6a09dc3",
        "build-graph/report.json": "3771c1035520b27d",
        "build-graph/segments.parquet": "b7a00c081b374c09",
        "build_summary": "b8b08ecf21d27369",
        "summary": "66c237d34183f6bc",
    },
    "LFPG": {
        "annotate-segments/graph.geojson": "a8f42eaf05cd17f6",
        "annotate-segments/graph.png": "3413b63b2c0788d2",
        "annotate-segments/nodes.parquet": "1f7573f57f80db87",
        "annotate-segments/segments.parquet": "84698ce460e9117e",
        "build-graph/dropped.parquet": "d186dbf769007721",
        "build-graph/nodes.parquet": "1f7573f57f80db87",
        "build-graph/report.json": "00b879f61d9ac0c6",
        "build-graph/segments.parquet": "6f2ed757446d4ad5",
        "build_summary": "3856fb0392c55510",
        "summary": "76bf509338b73de9",
    },
    "EDDF": {
        "annotate-segments/graph.geojson": "70a09b9cd132daad",
        "annotate-segments/graph.png": "dcbef602f4320c9d",
        "annotate-segments/nodes.parquet": "2388ddf368153fb5",
        "annotate-segments/segments.parquet": "c43d07159c0ae19f",
        "build-graph/dropped.parquet": "b3df98377ada63cf",
        "build-graph/nodes.parquet": "2388ddf368153fb5",
        "build-graph/report.json": "7f84723de4279245",
        "build-graph/segments.parquet": "7e1a2aead4d2edcb",
        "build_summary": "033869f0a6014cd7",
        "summary": "5ad9b50f9e24ebc5",
    },
    "EGCC": {
        "annotate-segments/graph.geojson": "a8baf3bca1a6a4ec",
        "annotate-segments/graph.png": "daed260eefad8d64",
        "annotate-segments/nodes.parquet": "afa93f034ee1df73",
        "annotate-segments/segments.parquet": "99f8db1fe1567978",
        "build-graph/dropped.parquet": "b3df98377ada63cf",
        "build-graph/nodes.parquet": "afa93f034ee1df73",
        "build-graph/report.json": "c0440ab306c41603",
        "build-graph/segments.parquet": "0cf3630f17b2f5e3",
        "build_summary": "e8aa1e222318b11d",
        "summary": "ae2516d7a1bc4353",
    },
}


def _h(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def _table_hash(path: Path) -> str:
    table = pq.read_table(path).replace_schema_metadata(None)
    return _h(repr(table.schema).encode()
              + json.dumps(table.to_pylist(), default=repr).encode())


def _file_hash(path: Path) -> str:
    if path.suffix == ".parquet":
        return _table_hash(path)
    if path.suffix == ".png":
        with Image.open(path) as img:
            return _h(repr((img.mode, img.size)).encode() + img.tobytes())
    if path.name == "report.json":
        report = json.loads(path.read_text(encoding="utf-8"))
        report.pop("source")
        return _h(json.dumps(report, sort_keys=True).encode())
    return _h(path.read_bytes())


def _hashes(artifacts: list[Artifact]) -> dict[str, str]:
    found = {f"{art.stage}/{name}": _file_hash(art.path / name)
             for art in artifacts for name in art.manifest["outputs"]}
    build, graph = artifacts
    found["build_summary"] = _h(json.dumps(build.summary, sort_keys=True).encode())
    found["summary"] = _h(json.dumps(graph.summary, sort_keys=True).encode())
    return found


@pytest.mark.parametrize("icao", sorted(OLD))
def test_graph_files_match_the_old_code(icao: str, osm_mirror: Path, tmp_path: Path,
                                        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    store, cfg = ArtifactStore(tmp_path), Config()
    build = run_build_graph(store, cfg, osm_mirror / f"{icao}.osm").artifact
    graph = run_annotate_segments(store, cfg, "latest").artifact
    assert _hashes([build, graph]) == OLD[icao]
    for art, name in ((build, "nodes.parquet"), (build, "dropped.parquet"),
                      (graph, "nodes.parquet")):
        meta = pq.read_schema(art.path / name).metadata
        pandas_meta = json.loads(meta[b"pandas"])
        assert pandas_meta["index_columns"] == []
        assert [c["name"] for c in pandas_meta["columns"]] == pq.read_schema(
            art.path / name).names

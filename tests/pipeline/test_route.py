"""Batch input and output of the ``route`` stage: reading pairs, writing routes atomically."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.errors import InputDataError, UsageError
from pipeline.route import ROUTE_COLUMNS, check_output, read_pairs, write_routes


def frame(cost: float = 12.5) -> pd.DataFrame:
    row = {"from": "1", "to": "S1", "from_node": 1, "to_node": 3, "nodes": [1, 2, 3],
           "segments": [{"segment_id": 0, "forward": True}, {"segment_id": 1, "forward": False}],
           "cost_s": cost, "taxi_time_s": 10.0, "length_m": 200.0, "n_nodes": 3,
           "max_turn_deg": 45.0, "sharp_turns": 0, "wrong_way": 0, "error": None}
    return pd.DataFrame([row], columns=ROUTE_COLUMNS)


def test_read_pairs_keeps_names_as_text(tmp_path: Path) -> None:
    path = tmp_path / "pairs.csv"
    path.write_text("to,from,extra\n007,S1,x\n", encoding="utf-8")
    assert read_pairs(path).to_dict("records") == [{"from": "S1", "to": "007"}]


def test_empty_pairs_file_names_the_file_and_the_columns(tmp_path: Path) -> None:
    path = tmp_path / "pairs.csv"
    path.write_bytes(b"")
    with pytest.raises(InputDataError, match=r"pairs\.csv is empty.*from,to"):
        read_pairs(path)


def test_non_utf8_pairs_file_names_the_file_and_the_columns(tmp_path: Path) -> None:
    path = tmp_path / "pairs.csv"
    path.write_bytes("from,to\n1,Stand é1\n".encode("latin-1"))
    with pytest.raises(InputDataError, match=r"pairs\.csv is not UTF-8 text .*from,to"):
        read_pairs(path)


def test_output_suffix_is_checked(tmp_path: Path) -> None:
    assert check_output(tmp_path / "r.csv") == tmp_path / "r.csv"
    for name in ("r.txt", "r"):
        with pytest.raises(UsageError, match=r"must end in \.parquet or \.csv"):
            check_output(tmp_path / name)
    with pytest.raises(UsageError):
        write_routes(frame(), tmp_path / "r.txt", {})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["routes.parquet", "routes.csv"])
def test_write_routes_replaces_the_output_and_leaves_no_temporary_file(tmp_path: Path,
                                                                       name: str) -> None:
    path = tmp_path / name
    write_routes(frame(1.0), path, {"run": 1})
    write_routes(frame(2.0), path, {"run": 2})
    if path.suffix == ".parquet":
        table = pq.read_table(path)
        assert json.loads(table.schema.metadata[b"airground"]) == {"run": 2}
        assert table.to_pandas()["cost_s"].tolist() == [2.0]
        expected = {name}
    else:
        assert pd.read_csv(path)["cost_s"].tolist() == [2.0]
        assert json.loads(Path(f"{path}.json").read_text(encoding="utf-8")) == {"run": 2}
        expected = {name, f"{name}.json"}
    assert {p.name for p in tmp_path.iterdir()} == expected


def test_a_failed_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "routes.csv"  # (a folder there is refused before writing: check_output)

    def refuse(src: object, dst: object) -> None:
        raise OSError("injected: the final rename fails")

    monkeypatch.setattr("pipeline.route.os.replace", refuse)
    with pytest.raises(OSError, match="injected"):
        write_routes(frame(), target, {})
    assert list(tmp_path.iterdir()) == []

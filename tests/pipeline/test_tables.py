"""pipeline.tables against pandas and pyarrow themselves (the references it stands in for)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline import tables


def _columns() -> dict[str, object]:
    return {"n": np.array([3, 1, 2], np.int64), "x": np.array([0.5, np.nan, -2.0]),
            "flag": np.array([True, False, True]), "kind": np.array(["a", "é", "c"]),
            "ref": ["A1", None, "ü\"q"], "none": [None, None, None]}


def test_frame_table_is_what_pandas_writes(tmp_path: Path) -> None:
    ours = tables.frame_table(_columns())
    theirs = pa.Table.from_pandas(pd.DataFrame(_columns()), preserve_index=False)
    assert ours.schema.equals(theirs.schema, check_metadata=True)
    assert ours.equals(theirs)
    pq.write_table(ours, tmp_path / "ours.parquet")
    pd.DataFrame(_columns()).to_parquet(tmp_path / "theirs.parquet", index=False)
    assert (tmp_path / "ours.parquet").read_bytes() == (tmp_path / "theirs.parquet").read_bytes()
    back = pd.read_parquet(tmp_path / "ours.parquet")
    pd.testing.assert_frame_equal(back, pd.read_parquet(tmp_path / "theirs.parquet"))


def test_empty_frame_table_matches_pandas() -> None:
    columns = {"n": np.zeros(0, np.int64), "s": np.array([], dtype=str)}
    theirs = pa.Table.from_pandas(pd.DataFrame(columns), preserve_index=False)
    assert tables.frame_table(columns).schema.equals(theirs.schema, check_metadata=True)


@pytest.mark.parametrize("values", [["b", "a", "b", "c", "a", "c", "d"], [2, 1, 1, 2, 3],
                                    ["x"], []])
def test_value_counts_order_is_pandas_order(values: list) -> None:
    expected = {k: int(v) for k, v in pd.Series(values, dtype=object).value_counts().items()}
    assert list(tables.value_counts(values).items()) == list(expected.items())


def test_arrays_from_buffers_equal_pa_array() -> None:
    rng = np.random.default_rng(0)
    for values in (rng.integers(-5, 5, 37), rng.normal(size=37), rng.random(37) < 0.5,
                   np.arange(5, dtype=np.int32)):
        assert tables.numeric(values).equals(pa.array(values))
    x = rng.normal(size=20)
    null = rng.random(20) < 0.3
    assert tables.numeric(x, null=null).equals(pa.array(x, mask=null))
    text = ["a", None, "", "ünï", None, "z" * 40]
    assert tables.strings(text).equals(pa.array(text, pa.string()))
    assert tables.strings(text, large=True).equals(pa.array(text, pa.large_string()))


def test_to_numpy_and_is_null_equal_pyarrow() -> None:
    x = pa.chunked_array([pa.array([1.5, None, 3.0]), pa.array([None, 5.0])])
    assert np.array_equal(tables.to_numpy(x), x.to_numpy(), equal_nan=True)
    assert tables.is_null(x).tolist() == x.is_null().to_pylist()
    sliced = pa.array([True, False, True, True, False])[1:4]
    assert tables.to_numpy(sliced).tolist() == sliced.to_pylist()
    assert tables.to_numpy(pa.array(np.arange(6))[2:]).tolist() == [2, 3, 4, 5]
    assert tables.is_null(pa.nulls(3)).tolist() == [True, True, True]


def test_read_parquet_equals_read_table(tmp_path: Path) -> None:
    pd.DataFrame(_columns()).to_parquet(tmp_path / "t.parquet", index=False)
    ours = tables.read_parquet(tmp_path / "t.parquet")
    assert ours.equals(pq.read_table(tmp_path / "t.parquet"))
    assert json.loads(ours.schema.metadata[b"pandas"])["index_columns"] == []

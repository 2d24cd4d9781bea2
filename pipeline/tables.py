"""Arrow tables laid out as pandas would write them, made without importing pandas.

The graph stages' node and dropped-edge tables were written with
``DataFrame.to_parquet``; they are now built from numpy arrays and lists and written
with pyarrow, which keeps the command's start-up free of pandas (whose import alone
costs more than the stage's work). :func:`frame_table` gives each column the Arrow
type ``pyarrow.Table.from_pandas`` gives it and the same ``pandas`` schema metadata,
so the Parquet files keep their bytes and pandas reads back the same frames
(``tests/pipeline/test_tables.py`` holds it against pandas itself).

>>> t = frame_table({"n": np.array([1, 2]), "x": np.array([0.5, np.nan]), "s": ["a", None]})
>>> [str(f.type) for f in t.schema], t.column("x").null_count
(['int64', 'double', 'large_string'], 1)
>>> value_counts(["b", "a", "b", "c", "a"])
{'b': 2, 'a': 2, 'c': 1}
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Mapping
from functools import cache
from typing import Any

import numpy as np
import pyarrow as pa

# Arrow type -> (pandas_type, numpy_type) in the pandas metadata, for the types used here
_PANDAS_TYPES = {"int64": ("int64", "int64"), "double": ("float64", "float64"),
                 "bool": ("bool", "bool"), "large_string": ("object", "str"),
                 "null": ("empty", "object")}


def frame_table(columns: Mapping[str, Any]) -> pa.Table:
    """A table of numpy arrays (int64, float64, bool, str) and lists of ``str | None``.

    As pandas would store the same frame: float NaN becomes null, strings are
    ``large_string``, and a list holding only None is a column of Arrow type null.
    """
    arrays = {name: _column(values) for name, values in columns.items()}
    return with_pandas_metadata(pa.table(arrays))


def _column(values: Any) -> pa.Array:
    if isinstance(values, np.ndarray) and values.dtype.kind in "iufb":
        return pa.array(values, from_pandas=True)
    values = values.tolist() if isinstance(values, np.ndarray) else list(values)
    if values and all(v is None for v in values):
        return pa.nulls(len(values))
    return pa.array(values, pa.large_string())


def with_pandas_metadata(table: pa.Table) -> pa.Table:
    """``table`` with the ``pandas`` schema metadata ``DataFrame.to_parquet`` writes."""
    columns = []
    for field in table.schema:
        pandas_type, numpy_type = _PANDAS_TYPES[str(field.type)]
        columns.append({"name": field.name, "field_name": field.name,
                        "pandas_type": pandas_type, "numpy_type": numpy_type,
                        "metadata": None})
    meta = {"index_columns": [], "column_indexes": [], "columns": columns, "attributes": {},
            "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": _pandas_version()}
    return table.replace_schema_metadata({"pandas": json.dumps(meta)})


@cache
def _pandas_version() -> str:
    from importlib.metadata import version

    return version("pandas")


def value_counts(values: Iterable[Any]) -> dict[Any, int]:
    """Counts by value, largest first, ties in order of first appearance (pandas' order)."""
    counts = Counter(values)
    return dict(sorted(counts.items(), key=lambda item: -item[1]))


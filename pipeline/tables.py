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

import contextlib
import json
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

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
    if isinstance(values, np.ndarray) and values.dtype.kind == "f":
        return numeric(values, null=np.isnan(values))
    if isinstance(values, np.ndarray) and values.dtype.kind in "iub":
        return numeric(values)
    values = values.tolist() if isinstance(values, np.ndarray) else list(values)
    if values and all(v is None for v in values):
        return pa.nulls(len(values))
    return strings(values, large=True)


# ``pa.array`` asks pandas whether its argument is a pandas object (importing pandas to
# know); these two build the same arrays from their buffers.
_NUMERIC = {np.dtype(np.int64): pa.int64(), np.dtype(np.int32): pa.int32(),
            np.dtype(np.float64): pa.float64(), np.dtype(np.bool_): pa.bool_()}


def numeric(values: Any, null: Any = None) -> pa.Array:
    """``pa.array`` of a 1-d int64, int32, float64 or bool array; nulls where ``null``."""
    values = np.ascontiguousarray(values)
    kind = _NUMERIC[values.dtype]
    data = np.packbits(values, bitorder="little") if values.dtype == np.bool_ else values
    validity, count = None, 0
    if null is not None and (count := int(np.count_nonzero(null))):
        validity = pa.py_buffer(np.packbits(~np.asarray(null, bool), bitorder="little"))
    return pa.Array.from_buffers(kind, len(values), [validity, pa.py_buffer(data)],
                                 null_count=count)


def strings(values: Sequence[str | None], *, large: bool = False) -> pa.Array:
    """``pa.array(values, pa.string())`` (``large_string`` when ``large``)."""
    null = np.array([v is None for v in values], dtype=bool)
    count = int(null.sum())
    text = [v if v is not None else "" for v in values]
    joined = "".join(text).encode("utf-8")
    lengths = list(map(len, text))  # characters: bytes where a value is ASCII
    if len(joined) != sum(lengths):
        for i in [i for i, v in enumerate(text) if not v.isascii()]:
            lengths[i] = len(text[i].encode("utf-8"))
    offsets = np.zeros(len(values) + 1, np.int64 if large else np.int32)
    np.cumsum(lengths, out=offsets[1:])
    validity = pa.py_buffer(np.packbits(~null, bitorder="little")) if count else None
    return pa.Array.from_buffers(pa.large_string() if large else pa.string(), len(values),
                                 [validity, pa.py_buffer(offsets), pa.py_buffer(joined)],
                                 null_count=count)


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


def read_parquet(path: str | Path) -> pa.Table:
    """A whole Parquet file as a table (``pq.read_table`` goes through pyarrow.dataset,
    which imports pandas)."""
    import pyarrow.parquet as pq

    with system_pool(), pq.ParquetFile(path) as handle:
        return handle.read()


@contextlib.contextmanager
def system_pool() -> Iterator[pa.MemoryPool]:
    """pyarrow allocates from the system allocator inside the block (yielded).

    For the graph stages' Parquet reads and writes: with pyarrow's default pool
    (mimalloc) the buffers of each new file come as fresh pages, which cost about twice
    the encoding itself. The default pool is process-wide; it is put back on leaving
    (a buffer remembers the pool it came from, so any thread's buffers stay valid).
    """
    pool, default = pa.system_memory_pool(), pa.default_memory_pool()
    pa.set_memory_pool(pool)
    try:
        yield pool
    finally:
        pa.set_memory_pool(default)


_NUMPY = {pa.int64(): np.int64, pa.int32(): np.int32, pa.float64(): np.float64}


def to_numpy(values: pa.Array | pa.ChunkedArray) -> NDArray:
    """A numeric or bool Arrow column as numpy (float nulls as NaN; ``to_numpy`` imports
    pandas). Nulls of int and bool columns are refused."""
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks() if values.num_chunks != 1 else values.chunk(0)
    data = values.buffers()[1]
    start, n = values.offset, len(values)
    if values.type == pa.bool_():
        bits = np.unpackbits(np.frombuffer(data, np.uint8), bitorder="little")
        out: NDArray = bits[start:start + n].astype(bool)
    else:
        dtype = np.dtype(_NUMPY[values.type])
        out = np.frombuffer(data, dtype, count=n, offset=start * dtype.itemsize)
    if values.null_count:
        if out.dtype != np.float64:
            raise ValueError(f"{values.type} column with nulls has no numpy form here")
        out = np.where(is_null(values), np.nan, out)
    return out


def is_null(values: pa.Array | pa.ChunkedArray) -> NDArray[np.bool_]:
    """Where an Arrow column is null (``Array.is_null`` imports pyarrow.compute)."""
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks() if values.num_chunks != 1 else values.chunk(0)
    if not values.null_count:
        return np.zeros(len(values), bool)
    if values.type == pa.null():
        return np.ones(len(values), bool)
    bits = np.unpackbits(np.frombuffer(values.buffers()[0], np.uint8), bitorder="little")
    return ~bits[values.offset:values.offset + len(values)].astype(bool)

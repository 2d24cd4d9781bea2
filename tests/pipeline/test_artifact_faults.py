"""Artifacts under faults: a --force commit killed at every step loses nothing (issue 17)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore


def _write(store: ArtifactStore, rows: int):
    writer = store.writer("build-graph", "lfpo", stage_version=1, schema_version=1,
                          config={"k": 1})
    with writer:
        writer.write_table("t.parquet", pd.DataFrame({"a": range(rows)}))
        return writer.commit()


class _Crash(BaseException):
    """The process dies here: this and every later file operation never happens."""


def _die_after(monkeypatch: pytest.MonkeyPatch, calls: int, first: type[BaseException]) -> None:
    """Let ``calls`` renames/removals through, fail the next with ``first``, crash the rest."""
    real_replace, real_rmtree = os.replace, shutil.rmtree
    done = {"n": 0}

    def step(real):
        def wrapped(*args, **kwargs):
            done["n"] += 1
            if done["n"] == calls + 1:
                raise first("injected fault")
            if done["n"] > calls + 1:
                raise _Crash("process gone")
            return real(*args, **kwargs)
        return wrapped

    monkeypatch.setattr("pipeline.artifacts.os.replace", step(real_replace))
    monkeypatch.setattr("pipeline.artifacts.shutil.rmtree", step(real_rmtree))


# A --force commit does: rename old -> .tmp/old-*, rename new -> final, remove old-*.
@pytest.mark.parametrize("first", [OSError, KeyboardInterrupt, _Crash])
@pytest.mark.parametrize("calls", [0, 1, 2])
def test_a_force_commit_killed_at_any_step_leaves_old_or_new_intact(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, calls: int,
        first: type[BaseException]) -> None:
    store = ArtifactStore(tmp_path)
    old = _write(store, rows=3)
    _die_after(monkeypatch, calls, first)
    with pytest.raises(BaseException):  # noqa: B017 - ArtifactError, KeyboardInterrupt or _Crash
        _write(store, rows=5)
    monkeypatch.undo()
    reopened = ArtifactStore(tmp_path)  # the next command
    art = reopened.resolve("build-graph")
    assert art.path == old.path
    rows = len(art.read_table("t.parquet"))
    assert rows == (5 if calls >= 2 else 3)  # the new one once it was moved in, else the old
    assert not list((tmp_path / ".tmp").glob("old-*"))
    assert reopened.state(art) == "ok"

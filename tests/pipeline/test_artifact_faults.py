"""Artifacts under faults: a --force commit killed at every step loses nothing (issue 17)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore
from tests.mirror import REPO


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


# ------------------------------------------------------------- 8. leftovers, status truth

CHILD = """
import sys, time
from pipeline.artifacts import SCHEMA_VERSIONS, ArtifactStore
from tests.mirror import REPO
writer = ArtifactStore(sys.argv[1]).writer("fetch-osm", "LFPO", stage_version=1,
                                           schema_version=1, config={})
writer.__enter__()
(writer.path / "extract.osm").write_bytes(b"x" * 1_000_000)
print("ready", flush=True)
time.sleep(120)
"""


def test_a_killed_writer_is_a_leftover_a_running_one_is_not(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], env=env,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        store = ArtifactStore(tmp_path)
        assert store.leftovers() == []  # in use: its writer holds the folder's lock
        assert store.clean() == [] and len(list((tmp_path / ".tmp").iterdir())) == 1
    finally:
        child.kill()  # SIGKILL: no cleanup runs, like a killed fetch-osm
        child.wait()
    left = ArtifactStore(tmp_path).leftovers()
    assert [(x.kind, x.bytes) for x in left] == [("unfinished", 1_000_000)]
    assert left[0].path.name.startswith("fetch-osm-LFPO-")


def _age(path: Path, days: float) -> None:
    then = time.time() - days * 86_400
    os.utime(path, (then, then))


def test_clean_removes_leftovers_by_age_but_keeps_checkpoints(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    tmp = tmp_path / ".tmp"
    (tmp / "build-graph-X-1").mkdir(parents=True)
    (tmp / "build-graph-X-1" / "part.parquet").write_bytes(b"1234")
    (tmp / "simulate-Y-2").mkdir()
    (tmp / "checkpoints").mkdir()
    (tmp / "checkpoints" / "train-abc.pt").write_bytes(b"ckpt")
    _age(tmp / "build-graph-X-1", 2)
    _age(tmp / "checkpoints" / "train-abc.pt", 2)
    kinds = {x.path.name: x.kind for x in store.leftovers()}
    assert kinds == {"build-graph-X-1": "unfinished", "simulate-Y-2": "unfinished",
                     "train-abc.pt": "checkpoint"}
    removed = store.clean(older_than_s=86_400)
    assert [x.path.name for x in removed] == ["build-graph-X-1"]
    assert store.clean() and sorted(p.name for p in tmp.iterdir()) == ["checkpoints"]
    assert not any((tmp / "checkpoints").iterdir())


def test_state_says_unreadable_for_an_unknown_schema(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    writer = store.writer("build-graph", "lfpo", stage_version=1, schema_version=99,
                          config={})
    with writer:
        writer.write_json("x.json", {})
        art = writer.commit()
    assert store.state(art) == "unreadable"
    assert store.state(_write(store, rows=2)) == "ok"
